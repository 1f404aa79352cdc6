"""A simulated normal walk on a musculoskeletal model: gait states that obey its equations of motion.

Issue 4 (simulated part). ``simulate_walk(model)`` returns a list of :class:`~.state.GaitState`;
``main_simulate(path)`` writes them to a bag (``gait-support simulate --output bags/walk.mcap``).
Three constructions (``construction``, ``--construction``) make the kinematics; the forces are the
same static optimization for all three (step 5 below). Deterministic: no random numbers anywhere.

**The optimized construction: the bundled walk** (``construction="optimized"``, the default;
issue 9). The kinematics of one gait cycle are one Fourier series per coordinate (10 harmonics,
the left side the right one half a cycle later), stored in ``gait_support/data/optimized_walk.json``
and evaluated by :class:`~.walk_series.FourierWalk` (q̇, q̈ exact derivatives). They come from a
least-squares optimization over the cycle, ``benchmarks/optimized_walk.py`` (the commands that
remade the file to 6e-8 rad are in its ``made_by`` field; three stages, ~3 min), whose targets on
110 times of the cycle are: every leg, pelvis and trunk angle near the normative curves of step
1; the stance feet's loaded points (this design's schedule, with the forefoot loaded from foot
flat as the centre of pressure moves there: :data:`OPTIMIZED_PRESET`) on their footprints and no
point below the ground; and the whole body's momentum (Pinocchio's centroidal dynamics) giving
the designed double-hump vertical GRF, a centre of pressure 4.5 cm ahead of the design's in early
stance, a fore-aft GRF per foot that brakes to −0.08 BW at 0.12 of the stance and propels after
0.45 of it, and a 0.05 BW medial force. The first guess is the GRF-first construction. 1.1 m/s and
a 1.1 s cycle only (another speed or schedule is refused). Measured on it (``summarize``, the
actuators; right foot): vertical GRF peaks 1.19 / 1.09 BW, valley 0.84 BW, at most 0.023 BW change
per frame; pelvis residual RMS 0.34 % BW; largest reserves hip flexion 46 N m, mtp 38, hip
adduction 19; equations of motion to round-off. Stance knee 7° at heel strike, 7–18° from foot
flat to heel off, 24° at 0.55 of the cycle (normative 4 / 19 / 5 / 21°); foot flat (the event)
at 8 % of the cycle, before the other foot's toe off. The loaded points are held by the
optimization's contact rows, not exactly: within 0.51 mm of the ground while they carry more than
0.1 BW (a spring contact as the seed's sinks 4–12 mm under such loads), within 1.6 mm as they
unload (a metatarsal point at toe off), sliding at most 0.06 mm a frame under load (0.28 mm
lightly loaded); swing points at most 0.18 mm below the ground. The decomposition's inertial term
(Eq. 7) carries those accelerations (≤ 0.08 BW) and the contributions sum to the GRF to 2e-14 BW.
Not normal: the toes extend to 66° at toe off (a person's 40–55°; the mtp ligament is soft enough
for it, see the model's notes), the lumbar joint accelerates at up to 74 rad/s² (a 1.2° 8th
harmonic that the optimization uses for its GRF and COP targets), the right foot's single-support
braking is half a person's (the braking impulse moves into the first 0.05 of the stance), and
the dorsiflexors reach their maximum force before foot flat and around toe off, the ankle and mtp
reserves taking the rest (the actuators' share of the support averages +0.09 BW over HS→CTO;
bags/README.md has the phases).

The seed's findings on it (``gait-support decompose bags/normal_walk.mcap -o x.mcap &&
gait-support check-findings x.mcap``; right foot, the left the same): 10 of 10 — DF give most
support before foot flat (0.38 BW mean); the first peak (1.19 BW) VAS 0.31, GMAX 0.18, GMEDP 0.17
BW (GMEDA 0.13 next), 55 %; mid-stance GMED 0.30 + gravity 0.28 BW against VAS 0.19; SOL+GAS 87 %
of the second peak; SOL/GAS 1.38 (SOL 0.42, GAS 0.30 BW over HO→TO); gravity ≤ 0.34 BW, 0.05 BW
before foot flat and 0.04 after heel off; velocity forces mean −0.016 BW, largest 0.044;
contralateral ≤ 11 %; muscles + ligaments 63–99 % (10th–90th percentile). The margins: SOL/GAS
1.38 against the check's 1.3, contralateral 11 against 15 %, GMAX over GMEDA by 0.05 BW at the
first peak (subject01's own margin is 0.01), muscles + ligaments 99 against 100 %. Soleus over
gastrocnemius is the force estimate's more than the walk's: per newton the two give nearly the
same support in late stance (0.35 against 0.32 / 0.28 N/N), so at equal activations soleus gives
2.0 times gastrocnemius, the seed's ratio; static optimization activates gastrocnemius ~1.4 times
soleus there (0.43 against 0.30) because the late-stance knee needs a flexor moment (−0.5 N·m/kg at
half the stance; subject01 −0.4 to −0.7), and on subject01's walk it gives SOL/GAS 0.78. Variants
(numbers in bags/README.md): the forefoot's smooth share (the series bundled first, X9): 10 of
10 with thinner margins; with the toes' former stiffer ligament X9 met 9 (SOL/GAS 1.26, an 815 N m
mtp reserve at toe off); from another start 9; made exact (``--refine``, loaded points within
16 µm of the ground) 8, the first peak lost (GMAX 0 N after foot flat; X9 made exact: 9); the
toes held below 45–57° (weight ``mtp``, on X9) 8–9, the contralateral share rising to 14–29 %.

**The GRF-first construction** (``construction="grf"``; the bundled walk until the ninth session).
In what follows about it, "the bundled walk" means that walk, measured on the default model as it
then was: the heel points 2 cm behind the subtalar point (now 5 cm, at the heel's end) and the
stiffer toe ligament. With today's model it meets 8 of 10 (``benchmarks/swing_sweep.py``):
heel-strike gravity is now met (0.09 BW) and SOL/GAS 2.71; missed are the first peak (VAS,
GMEDP, DF; GMAX fifth, 0.04 BW) and mid-stance (VAS 0.48 > GMED 0.20 BW), its crouched knee's.

Route of the GRF-first construction:

1. **Normative kinematics.** Sagittal hip, knee and ankle angles, hip ab/adduction and rotation and
   the pelvis' tilt, obliquity and rotation are smooth periodic functions of gait-cycle phase
   (Fourier series, 8 harmonics) fitted to control points that are an *approximate reproduction of
   the published mean curves* of normal-cadence walking in Winter, D.A. (2009) *Biomechanics and
   Motor Control of Human Movement*, 4th ed., Wiley (Appendix A kinematic tables, normal cadence),
   and Kadaba, M.P., Ramakrishnan, H.K., Wootten, M.E. (1990) *Measurement of lower extremity
   kinematics during level walking*, J. Orthop. Res. 8, 383–392 (frontal/transverse plane and pelvis).
   The values were written from knowledge of those curves, not copied from the tables. The left side
   is the right side shifted by half a cycle (frontal/transverse pelvis motion antisymmetric).
2. **Feet on the ground.** Each stance foot follows the three rockers of Perry & Burnfield (2010):
   heel rocker (the hindfoot turns about the line through its two heel points, which stay fixed),
   foot flat (hindfoot fixed), forefoot rocker (the hindfoot turns about the line through its two
   metatarsal points; the toes stay on the ground through the MTP joint). Both pitches are
   designed quintic smooth steps: the heel rocker lowers the normative heel-strike pitch (from the
   normative angles' forward kinematics) to flat at foot flat, starting ``heel_rocker_lead`` (8 %
   of the cycle) before heel strike; the heel rise goes from 0 at heel off to ``max_heel_rise``
   (40°) ``heel_rise_span`` (0.32 of the cycle) later, i.e. ~38° at toe off (the MTP, which keeps
   the toe point on the ground, then extends ~40°, where the MTP ligament still gives < 50 N m).
   The pose is C² everywhere and loaded points never slip. The stance leg (hip 3, knee, ankle,
   subtalar) is solved exactly (Newton) from the pelvis pose and the foot pose. The swing leg is
   the normative curve plus an offset that meets the stance solution (value, velocity,
   acceleration from exact IK solves and 5-point stencils) at toe off and at the next heel strike
   (C²): the value offsets are joined by a quintic smooth step over the whole swing, the velocity
   and acceleration mismatches decay within ``swing_tau_v`` / ``swing_tau_a`` (0.20 / 0.10 of the
   cycle) after toe off and ``swing_tau_v_hs`` / ``swing_tau_a_hs`` (0.08 / 0.04) before heel
   strike (:func:`_swing_correction`), plus a C² bump of ``swing_knee_lift`` (10°) extra knee
   flexion over the first 0.3 of the cycle of swing for toe clearance. (A quintic Hermite over
   the whole swing overshot by > 200° at the knee; the earlier IK of a foot carried with the pelvis
   could not reach its targets: the 9 BW spikes.)
3. **Centre of mass from the ground-reaction force.** The total vertical GRF is designed as the sum
   of the two feet's classic double-hump curve (peaks ~1.15 BW, valley ~0.7 BW, mean over the cycle
   exactly 1 BW); the vertical COM path is its double integral (periodic). The horizontal COM path is
   the periodic solution of the moment balance about the COM,
   m z c̈_x = (c_x − p_x) F_z − L̇_y,  m z c̈_y = (c_y − p_y) F_z + L̇_x,
   with the centre of pressure p moving from heel to metatarsal heads under each foot (its share of
   load weighting the two feet in double support) and L̇ the whole body's rate of change of angular
   momentum about the COM (Pinocchio, from the current kinematics). The pelvis translation is set so
   that the model's COM follows that path (fixed-point iteration, ~10 passes); the mean height so the
   stance knee never straightens past ``min_knee_flexion`` (25°; reached at heel strike).
4. **Splines.** q on a fine periodic grid → periodic quintic splines; q̇, q̈ are their exact
   derivatives (pelvis_tx as v·t plus a periodic spline).
5. **Forces per frame** (static optimization): unknowns muscle forces 0 ≤ F ≤ F_max, contact forces
   at the loaded points as f = f_min e_z + Σ_k β_k e_k, β ≥ 0 (e_k: edges of an 8-sided pyramid
   inscribed in the friction cone μ), and the coordinate actuators; minimize Σ(F/F_max)² +
   w Σ(τ_act/τ_ref)² + ε Σβ² subject to M(q)q̈ + h(q, q̇) = R f_M + τ_lig + τ_act + Σ J_iᵀ f_i.
   The actuators are eliminated (each coordinate's actuators take the remainder of its equation),
   which leaves a bounded linear least-squares problem (``scipy.optimize.lsq_linear``, BVLS) and the
   equations of motion hold to round-off. Loaded points carry f_z ≥ f_min = 1.2 % BW (the
   decomposition enforces points above 1 % BW); the others exactly zero. τ_lig is the Decomposer's
   ligament law (:class:`~.model.Ligament`).

Which points are loaded: heel points from heel strike (once the foot's designed load exceeds the
threshold) until their share of the foot's load falls below it before heel off; metatarsal points
from soon after foot flat until toe off; the toe point touches the ground but is not loaded (so no
metatarsal-off phase; the MTP ligament's moment in late stance is taken by the mtp reserve).

**The GRF-first walk** (then ``bags/normal_walk.mcap``; now ``.venv/bin/gait-support simulate
--construction grf --output walk.mcap``; defaults: default model,
1.1 m/s, 1.1 s cycle (109 steps/min, 0.605 m steps), 200 Hz, 251 states over 1.25 s from just
before right heel strike; ~10 s on one core, most of it the design). Its numbers (right foot;
``summarize`` and the actuators): vertical GRF peaks 1.18 / 1.17 BW, mid-stance valley 0.80 BW,
total GRF 0.80–1.19 BW with at most 0.026 BW change per frame; pelvis residual RMS 0.64 % BW
(largest: pelvis_rotation 44 N m, pelvis_tx 15 N, at the other foot's toe off); largest reserves
hip flexion 111 N m (early swing), hip rotation 43, mtp 42 (late stance / early swing: the MTP
ligament, the toe point being unloaded), hip adduction 17 N m; loaded points within 1e-8 m of the
ground and slipping < 3e-8 m per frame, swing points at most 0.5 µm below it; decomposition
closure ~1e-14 BW. Stance knee (right): 26° at heel strike, 26–35° to the other foot's toe off,
28–37° from there to heel off, 26–42° in late stance; ankle dorsiflexion up to 29° (t = 0.515 s),
MTP extension 42° at toe off.

Why 1.1 m/s (``speed``; 1.3 m/s until this version): the designed GRF (single-foot peaks 1.18 BW,
valley 0.80 BW) is the GRF of a slowish walk — the shared OpenSim trial subject01_walk1 (~1.12 m/s,
the heel marker's speed in stance on a treadmill, 1.24 s cycle) has single-foot peaks 1.07–1.13 BW
and a 0.80 BW valley — and on this model the crouch of the stance knee comes from the
double-support reach of the two legs, which grows with the step length: with this GRF, 1.3 / 1.25 /
1.2 / 1.15 / 1.1 m/s (0.715–0.605 m steps) give a mid-stance knee of 39–47 / 37–44 / 34–42 / 31–39
/ 28–37° and meet 5 / 6 / 7 / 8 / 8 of the 10 findings (strength-weighted criterion below). At 1.1
m/s the normative angles' own pelvis excursion (the height at which the stance legs' exact-IK
angles are nearest normative, :meth:`WalkDesign.stance_heights` on this walk's horizontal path:
0.900 m at heel strike, 0.930 m at 30 % of the cycle) is 3.0 cm, the designed GRF's 3.2 cm: the two
now agree, and what is left of the crouch is the whole path lying 2.2–2.4 cm below those heights in
mid-stance (the mean height is set so that the knee is at ``min_knee_flexion``, 25°, at heel
strike) and 2.7–4.5 cm below from 40 to 50 % (the trailing leg in terminal stance: the COM falls
toward the double support while the normative late-stance leg, knee 5–10°, would keep it up; the
leading leg's reach at heel strike caps the double-support height). At 1.3 m/s those heights rose
5.6 cm from heel strike to mid-stance against the GRF's 3.2 cm.

Static-optimization options (``WalkParameters``; the defaults make both walks):
``muscle_weighting`` = "strength" (the default: Σ w_i a_i² with w_i ∝ F_max,i, i.e.
Σ F_i²/F_max,i — see :func:`muscle_weights`: it does not change when a muscle is modelled as
several actuators, which the plain Σ a_i² does; this model has the vasti and soleus as one actuator
each but gastrocnemius as two heads and gluteus maximus as three parts), "none" (w_i = 1, the
criterion Anderson & Pandy (2001) found practically equivalent to dynamic optimization for gait,
with their own division of the muscles) or "volume" (w_i ∝ F_max,i · l_opt,i, fibre volume: the
static analogue of a metabolic-energy cost); ``muscle_cost_power`` = 2 or 3 (Crowninshield &
Brand 1981, solved by iteratively reweighted least squares, ``muscle_cost_iterations``).
Soleus/gastrocnemius support over HO→TO (the seed: ~2): on this walk "strength" 2.51, "none" 5.33;
on the former 1.3 m/s walk "strength" 4.02, "none" 8.6, cubed 5.1, "volume" 11.2; on the
kinematics-first walk "strength" 2.10, "none" 4.7. Force–length–velocity scaling (F ≤
F_max·f_l·f_v) is not used: with rigid tendons the default model's tendon slack lengths give
soleus, gastrocnemius and vasti fibre lengths of 1.5–2.3 l_opt over the walk (the slack lengths
are not fitted to this model's paths), where f_l falls from ~0.3 to ~0, so the scaled problem
would leave plantarflexion and knee extension to the reserves unless the model's tendons were
refitted first.

**The seed's findings on the bundled walk** (``gait-support decompose bags/normal_walk.mcap -o
x.mcap && gait-support check-findings x.mcap``; right foot, the left is the same): 8 of 10 met —
DF give most support before foot flat (0.39 BW mean); GMAX+VAS+GMEDP make the first peak (VAS,
GMEDP, GMAX the top three, 117 %; met only formally: VAS 1.11, GMEDP 0.22, GMAX 0.055 BW, GMAX
third by 0.012 BW over the hamstrings, and iliopsoas −0.23 BW: the crouched knee puts nearly the
whole peak on the vasti, and the stance hip's iliopsoas is at its maximum (800 N, t = 0.165–0.21 s)
while the other thigh, just off the ground, is driven into flexion at up to 175 rad/s² by the
toe-off join (below): the stance hip holds the pelvis against that reaction instead of extending;
with ``swing_tau_v`` 0.25 or 0.3, which lowers the hip flexion reserve to 79 / 58 N m, the
hamstrings take third place and the count is 7; a 5° or 8° forward trunk lean (``trunk_lean``,
normal walkers lean a few degrees): GMAX 0.076 BW, the same 8); SOL+GAS 55 % of the second peak (VAS 31 %, ligaments −4 %);
SOL/GAS 2.51 (SOL 0.37 BW, GAS 0.15 BW mean over HO→TO); gravity ≤ 0.19 BW < 0.5 BW; velocity
forces small and negative (mean −0.013 BW, largest 0.125 BW); contralateral muscles ≤ 9 %;
muscles + ligaments 73–100 % (10th–90th percentile; met only just: the 90th percentile is 99.8 %
against the check's 100 % limit, the median 97 %, above the seed's 95 %, because gravity's share
is small in the crouched mid-stance; the former walk missed it at 100.3 %). Not met, and why:

* *Mid-stance (CTO→HO) by gluteus medius with gravity*: GMED 0.19 BW, gravity 0.15 BW, VAS
  0.54 BW. The stance knee is 28–37° there (normal ~5–20°), so the vasti hold the knee. The cause
  is the height of the pelvis path (above: 2.2–2.4 cm below the normative-angle heights), which is
  held down by heel strike: the stance knee there is the straightest of the stance, and a
  straighter one must flex faster just after heel strike (the leg shortens as the hip moves over
  the planted heel), which the swing knee, extending toward the normative 3°, has to join within
  ~0.09 s. ``min_knee_flexion`` 18° (1.1 m/s): mid-stance knee 21–33°, GMED 0.26 < VAS 0.45 BW,
  knee q̈ 584 rad/s², velocity forces 0.16 BW (7 of 10); 12°: 16–31°, GMED 0.30 < VAS 0.39 BW,
  q̈ 773 rad/s², velocity 0.19 BW, contralateral 17 % (6 of 10). Why the straighter knee must
  flex so fast: the ankle stands nearly over the heel pivot at heel strike (next item), so
  lowering the foot about the heel moves the ankle forward but hardly down, and the leg must
  shorten by the knee alone as the hip moves over the heel. With the heel points 2 cm further
  back (under the model's own calcaneal tuberosity, whose Achilles insertion it places 50 mm
  behind the ankle; an experiment, not the model) the heel rocker lowers the ankle, the join is
  gentle and a near-normal heel-strike knee is possible: ``min_knee_flexion`` 8°: knee 16° at
  heel strike, 13–28° in mid-stance, knee q̈ 455 rad/s², velocity forces 0.08 BW, and mid-stance
  is met (GMED 0.34 > VAS 0.30 BW, gravity 0.21 and up to 0.30 BW with the foot flat; SOL+GAS
  61 % of the second peak, SOL/GAS 1.95; also at 1.05 and 1.15 m/s: GMED 0.34 > VAS 0.28–0.30),
  but then the contralateral muscles reach 16 % (16–19 % over min_knee_flexion 4–8°,
  speeds 1.05–1.15, ``swing_tau_v`` 0.2–0.25): the swing leg's anterior gluteus medius, recruited
  as a hip flexor for the early-swing join (hip flexion reserve 139 N m), gives −0.15 BW on the
  stance foot in mid-stance; with ``swing_tau_v`` 0.3 the hip flexion reserve falls below 44 N m
  and contralateral to 14 %, but the first peak then has RF in its top three and mid-stance goes
  back to VAS 0.37 > GMED 0.31 BW. Over these variants the count stays 6–9 of 10 with the set
  changing at the margins (mid-stance met for min_knee_flexion ≤ 10°, contralateral met for
  ≥ 10°, the first peak's third group GMAX or DF within a few per cent), so none was kept: the
  remaining flaw is the swing legs' joins (heel strike and toe off), whose accelerations are not
  physiological.
* *Gravity < 0.1 BW when the foot is not flat*: after heel off it is 0.00–0.02 BW (met; a test);
  before foot flat it is 0.19 BW at heel strike (0.07 BW of load on the foot), falling to 0.10 BW
  by t = 0.085 s and 0.10–0.12 BW until the decomposition's FF at t = 0.155 s (the metatarsal
  points then carry > 1 % BW; the hindfoot is flat from t = 0.12 s, but the designed forefoot
  share rises from zero slope). The mechanism is the seed's: a foot on its heel transmits the
  shank's load only as far as the heel pivot lies under the ankle. Here the two heel points are
  2.5 cm behind the ankle centre; at the heel-strike pitch (22° toe up) that puts the ankle 0.3 cm
  behind the pivot line, so the skeleton can hold gravity up through the heel. With the heel
  points 2 cm further back (the experiment above; the contact points are estimated, see the
  model's notes) gravity is 0.11 BW at heel strike and 0.05–0.06 BW until FF (with the
  heel-strike knee at 16°: 0.106 BW at heel strike), but at the FF frame itself, the first frame
  with the forefoot loaded, which the check's window includes, the foot is flat and gravity is
  0.16–0.20 BW; at ``min_knee_flexion`` 25° the first peak then has DF among its top three
  (7 of 10). A forefoot share rising at once from foot flat (``met_share`` "prompt",
  1 − (1 − x)³) moves FF to the designed foot flat but loads the forefoot so early that soleus
  enters the first peak and heel off comes at t = 0.305 s (7 of 10); "cop" (0.3 of that plus 0.7
  of the quintic step: the forefoot carries ~20 % of the foot's load 0.05 of the cycle after foot
  flat, as the centre of pressure does): FF at t = 0.12 s, but hamstrings replace gluteus maximus
  among the first peak's top three (7 of 10).
* *Re-checked (issue 9, both causes), heel points 2 cm further back combined with a straighter
  stance knee* (the heel points at 4.5 cm behind the ankle centre are where the heel's own
  geometry puts its posterior-inferior contact: the model's foot COM, 6.1 cm ahead of the ankle,
  at de Leva's 44 % of the 262 mm heel–toe length places the back of the heel ~5.5 cm behind the
  ankle; in gait2354 the calcn origin lies 4.9 cm (generic) – 5.4 cm (subject01) behind the
  ankle centre, the subject's heel marker 2 cm further back). Cause (2) holds: gravity at heel strike 0.19 →
  0.10–0.11 BW and 0.05–0.06 BW over the heel rocker (base: 0.10–0.12). But the check's window
  before foot flat was closed, HS ≤ t ≤ FF (now HS ≤ t < FF), and at the FF frame itself the forefoot points are
  loaded (that is how FF is detected), the foot is flat and gravity is 0.15 BW on the bundled
  walk, 0.16–0.21 BW with the heels moved back (14–18 % of the 1.17 BW GRF; the seed gives 20–50 %
  of the GRF with the foot flat, i.e. ≥ 0.23 BW at that GRF). So no walk that also agrees with
  the seed's flat-foot figure gets under 0.1 BW in that frame: the miss is the FF frame, where the
  foot is already flat. On every frame strictly before FF the heel-back walks give ≤ 0.11 BW.
  Cause (1) holds too: with the heels back and ``min_knee_flexion`` 25 / 15 / 12 / 10 / 9 / 5°
  (heel-strike knee 26 / 20 / 18 / 17 / 17 / 15°, CTO→HO 27–34 / 18–30 / 15–29 / 14–28 / 13–28 /
  11–27°), mid-stance VAS 0.48 / 0.37 / 0.34 / 0.32 / 0.31 / 0.27 BW against GMED 0.20 / 0.28 /
  0.31 / 0.32 / 0.33 / 0.35 (met from 10° down), while the contralateral share rises 7 / 12 / 14 /
  15 / 16 / 18 % (GMEDA_l as a hip flexor at t ≈ 0.29 s; hip flexion reserve 111 / 130 / 135 /
  137 / 138 / 140 N m): 7 / 8 / 8 / 9 / 8 / 8 of 10 met (at 25° the first peak has DF third).
  10° meets 9 (all but the FF frame) only as a tie: GMED 0.32 = VAS 0.32 BW, contralateral 15 %,
  muscles + ligaments 49 % at the 10th percentile (check: 45 %); ``swing_tau_v`` 0.25,
  ``swing_tau_a`` 0.15 or a 44° heel rise over 0.28 at 5° trade the same margins (7 of 10). Not
  kept: a tie picked by a scan is not a result. What couples the two: a higher pelvis makes the
  trailing leg reach further in pre-swing; at 5° the left leg ends stance (t = 0.13 s) with the
  hip at −15° extending at 4 rad/s and the knee at 24° (the
  bundled walk: −11°, 3.3 rad/s, 34°; normative −6° flexing, 35°), and the swing offset must
  reverse it (hip q̈ 216 rad/s², 140 N m reserve). Fixing pre-swing (a push-off that folds the leg,
  which needs the toe loaded after metatarsal-off, see "Loading the toe") comes before the knee.
* *Toe rocker (issue 9, last part; ``met_off``, ``toe_rise``, ``toe_rise_span``; off by default,
  bundled walk unchanged).* The switch from the metatarsal pivot to the toe point can be C² and
  slip-free only if the MTP axis lies on the metatarsal line (both points at rest at metatarsal-off
  otherwise force the hindfoot's angular velocity and acceleration to zero there). Experiment, a
  model variant (not the default model): the MTP joint 2 cm lower (on the metatarsal line; the
  toes' COM and toe point moved with it, world positions unchanged) and the heel points 2 cm
  back. Then the toes stay flat and fixed from heel off (toe point loaded: it takes the MTP
  ligament's moment, the windlass), the hindfoot turns about the MTP axis, and from metatarsal-off
  the whole foot turns about the toe line (heel rise as above, 38° MTP at toe off). Metatarsal-off
  at 0.50 of the cycle (the second peak) leaves 1.1 BW on the toe alone, whose MTP moment only the
  mtp reserve holds (actuators +1.1 BW, SOL+GAS 0 % of the second peak; 5 of 10). At 0.555
  (foot load ~0.5 BW), ``toe_rise`` 25° over 0.10 of the cycle, pre-swing is physiological:
  ``min_knee_flexion`` 25°: knee 43° and hip −5° flexing at 61°/s at toe off (bundled: 34°, −11°
  extending), hip flexion reserve < 14 N m (bundled 111), largest reserves subtalar 21 / ankle
  14 N m, pelvis residual RMS 0.25 % BW (0.64), GRF 1.18 / 1.18 / 0.80 BW; but 7 of 10: the first
  peak's third group is ADM (not GMAX), mid-stance VAS 0.51 > GMED 0.11 BW (knee 27–33°), gravity
  0.11 BW at heel strike (t = 0.030 s). ``min_knee_flexion`` 20 / 15 / 10°: knee 22 / 19 / 16° at
  heel strike, 23–30 / 19–28 / 15–26° in mid-stance, VAS 0.46 / 0.41 / 0.36 against GMED 0.14 /
  0.18 / 0.21 BW, contralateral ≤ 15 % / 15 % / 17 %, first peak third ADM / GMAX / GMEDA: 7 / 8 /
  6 of 10 (15° meets 8 with contralateral at the 15 % limit: a scan's point, not kept). Gravity
  at heel strike stays 0.10–0.11 BW (the t = 0.030 s frame, GRF 0.07 BW; every later frame before
  FF lower). On the 330-sample grid the metatarsal points just before metatarsal-off are up to
  1.5e-7 m off the ground and slip 1.3e-7 m per frame (the quintic step's jump in the third
  derivative rings in the splines); ``grid`` 660: 8.0e-9 m and 8.6e-9 m per frame (the check:
  1e-8 m), friction ratio ≤ 0.78, the same findings (7 of 10 at 25°; contralateral ≤ 9 %).
  So neither mid-stance nor heel-strike gravity is fixed by pre-swing. Mid-stance with a
  near-normal knee (10°: 15–26° over CTO→HO) is VAS 0.36 > GMED 0.21 BW, where the heel-back walk
  without the toe rocker tied (GMED 0.32 = VAS 0.32): the difference is GMEDP late in mid-stance
  (t = 0.26–0.34 s: 0.29–0.35 BW there, 0.06–0.09 BW here), the interval in which that walk's
  swing hip needed its 137 N m flexion reserve (31 N m here) — consistent with that walk's
  GMEDP holding the pelvis against the swing join rather than supporting the body, i.e. the
  earlier "straighter knee → GMED beats VAS" rested on the unphysiological join (not proven: a
  reading of the two time courses).
* *Physiological swing joins (issue 9; ``swing_join="spline"``, off by default, bundled walk
  unchanged; ``benchmarks/swing_sweep.py`` runs one variant).* Per swing leg, a quintic B-spline
  (40 intervals) meets the stance solution's value, velocity and acceleration at toe off and at the
  next heel strike exactly and minimizes ∫ q⃛² + w ∫ (q − target)² (w = (2π·3.5 Hz)⁶; target: the
  normative curve + knee lift + the stance value offsets joined by a quintic step), with the swing
  foot's five points held ≥ 0.2 mm above the ground (linearized QP, LDP/NNLS; 2–3 constraints
  active). Tried first: ∫ q̈² (order 2: q̈ leaves its end value within the first interval, knee
  −310 rad/s² 5 ms after toe off), the bare normative target (the toe 3 cm into the ground in
  mid-swing: the crouched pelvis is 2–3 cm low for a normative swing leg). Swing |q̈| max hip /
  knee / ankle: bundled 175 / 442 / 339 rad/s² → 119 / 185 / 108 (25°); with the heel points 2 cm
  back and ``min_knee_flexion`` 15 / 10 / 8 / 5°: offset join 200–228 / 397–479 / 387–400, spline
  127–136 / 202–221 / 119–123; peak swing knee 65–69° (75° at 25°). It does what it was for — the
  hip flexion reserve falls from 130–140 to 45–49 N m, pelvis residual RMS from 0.72–0.84 to
  0.33–0.39 % BW, and the contralateral share from 12 / 15 / 16 / 18 % to 10 / 11 / 11 / 12 %
  (GMEDA_l no longer pulls at t ≈ 0.29 s) — but mid-stance is then *not* met at any knee floor:
  GMED 0.25 / 0.28 / 0.30 / 0.31 against VAS 0.43 / 0.39 / 0.38 / 0.36 BW (offset join: 0.28 /
  0.32 / 0.34 / 0.35 against 0.37 / 0.32 / 0.30 / 0.27), so the earlier GMED-over-VAS at a
  straight knee was the stance hip's GMEDP holding the pelvis against the violent join (the
  suspicion above, now measured). Gravity before FF stays 0.10–0.11 BW (t = 0.030 s), and the
  first peak's third group is GMAX only at 10° (HAMS or GMEDA otherwise): 7 / 8 / 7 / 7 of 10
  (offset join 8 / 9 / 8 / 8); the default heel points: 7 (25°), 6 (15, 10, 8°), 5° out of
  reach. Cut-offs 3 and 5 Hz (with the heels back, 10° and 5°) trade the same margins: GMED
  0.24–0.32 < VAS 0.29–0.40 BW, 7–8 of 10, swing knee q̈ 177–310 rad/s². Loaded points stay within
  2.5–8e-8 m of the ground (bundled 8.8e-9 m: the quintic fit of the grid rings a little at the
  joins). No variant meets 10 of 10; not kept. On the kinematics-first construction (69 variants,
  ``benchmarks/swing_sweep.py --construction kinematics``; bags/README.md has the table's
  summary): swing knee q̈ 531 → 170 rad/s², hip flexion reserve 150 → ~30 N m; mid-stance goes
  to gluteus medius only with ``knee_loading_extra`` −3…−9° (below normative), heel-strike
  gravity < 0.1 BW only with the heels 3 cm back; the best, 9 of 10 (heels 3 cm, harmonics 6,
  drop 4 mm, knee_loading_extra −4.5, pelvis_tilt_offset −1, foot_flat 0.07, heel_rocker_lead
  0.06), misses the first peak (GMAX ~0 there), with the contralateral share at the 15 % limit
  and a 538 N m mtp reserve at toe off (bundled 42); not kept.
* *A designed pre-swing (issue 9; ``preswing_start``, ``preswing_pitch``, ``preswing_rate``,
  ``preswing_acc``; off by default, bundled walk unchanged).* From ``preswing_start`` to toe off
  the hindfoot's pitch is a quintic that leaves the floored normative pitch C² and reaches toe off
  at a designed heel rise, rate and acceleration (with the met-line pivot alone the ankle passes
  over the top of its arc near 50–60° of pitch and the leg decelerates into toe off whatever the
  pitch). With the toe rocker on the best kinematics-first variant (MTP 2 cm lower, ``met_off``
  0.555, ``toe_rise`` 35° over 0.15, pre-swing 0.5 / 45° / 300°/s / 2000°/s²): the trailing hip
  leaves stance flexing at 70°/s, the stance hip's moment is extensor from 4 to 38 % of the cycle,
  residuals 0.27 % BW, mtp reserve 189 N m — but 8 of 10: gluteus maximus gives 0 at the first
  peak (the stance hip's internal-rotation and abduction demand as the other foot leaves; GMAX is
  an external rotator here) and mid-stance goes to the vasti (GMED 0.21 < VAS 0.28 BW). Numbers in
  bags/README.md; not kept.

Tried and rejected (each a full simulate + decompose + check; numbers are the right foot).
This version (1.1 m/s, strength-weighted unless stated): the speeds above; a 1.2 s cycle at 1.1 and
1.2 m/s (the same steps take longer; peaks unchanged): 6 and 5 of 10, the knee no straighter (the
step length, not the cycle time, sets the reach); the pelvis tilted 10° anteriorly or 5°
posteriorly (``pelvis_tilt_offset``; at 1.3 m/s, unweighted): 5 and 4 of 10 (in this construction
the tilt moves only the trunk and the hips' angles, not the legs' reach); the single-foot GRF with
the trailing foot unloading later so that the double-support total reaches 1.32 BW, as in
subject01 (1.26 BW; valley then 0.71 BW): the COM excursion 3.5 cm, but the COM falls earlier in
late stance, the knee 41–47° in mid-stance, 4 of 10 (1.3 m/s, unweighted). The former walk
(1.3 m/s, unweighted criterion, 5 of 10: DF, first peak, gravity < 0.5 BW, velocity,
contralateral; mid-stance VAS 0.64 > GMED 0.12 BW, SOL+GAS 36 % of the second peak with the
crouched trailing ankle on its ligament, SOL/GAS 8.6, gravity 0.16 BW at heel strike, muscles +
ligaments 68–100 %): ``min_knee_flexion`` 20° (a crouch 2–4° less): knee q̈ 690 rad/s² before
heel strike, the swing
heel 1.2 mm below the ground, velocity forces 0.16 BW; 15°: q̈ 1016 rad/s², a 4.3 kN m knee
reserve (the swing knee joins a fast-flexing near-straight stance knee). Heel rise 50° at toe off
(``max_heel_rise`` 50, ``heel_rise_span`` 0.30; the normative angles' foot pitch at toe off is 51°):
7 of 10 met, but the MTP then extends to 57° against its ligament (272 N m), held by the mtp
reserve because the toe point is unloaded — actuator +6.3 BW and ligaments −6.7 BW of support at
toe off — and the count falls back to 5 with 45° or a 0.34 span: a knife edge, not a better walk.
The normative foot pitch itself (``heel_rise_span`` 0): ankle 43° dorsiflexion, SOL+GAS 0 % at
the second peak. Centre of pressure 4 cm further forward (COM nearer the leading foot at heel
strike): toe off then limits the height, knee 38° at heel strike. Longer swing joins before heel
strike (``swing_tau_v_hs``/``swing_tau_a_hs`` 0.10–0.12/0.06–0.10): knee q̈ 494–538 rad/s² but the
swing heel 2.4–8.8 mm below the ground; the knee's alone (0.12–0.20/0.08–0.15, the others as they
are): knee q̈ 510–402 rad/s² and no heel dip, but hip flexion reserves of 264–402 N m and pelvis
residuals of 1.5–2.6 % BW RMS. Loading the toe after metatarsal-off: the model's MTP axis
is parallel to the metatarsal line and 20 mm above it, so the toe point and the metatarsal points
cannot both stay fixed while the hindfoot pivots, and switching the pivot from the one line to the
other at MO makes the foot's velocity jump by ω·20 mm (~0.1 m/s): loaded points would slip.

**Kinematics first** (``construction="kinematics"``, ``gait-support simulate --construction
kinematics``; :data:`KINEMATICS_PRESET`; an experiment, *not* the bundled walk). The other
construction order: the normative joint angles (the stance knee included) are the input, the feet
follow the same rockers, and the pelvis height is solved (:meth:`WalkDesign.stance_heights`): in
single support the height at which the stance leg's exact-IK angles are nearest (weighted least
squares, ``height_weights``) to the normative ones; in double support both feet are held and the
two legs' deviations are weighted by a quintic step from the trailing leg (weight 1 at heel
strike) to the leading one (weight 1 at toe off), so the height is C². The horizontal COM path
is the same moment balance as above, with the vertical GRF now m(g + c̈_z) of the resulting COM
(split between the feet in the ratio of the designed curves, which only decides the loaded point
sets); the pelvis height is then smoothed (``height_harmonics``, lowered by ``height_drop`` so the
legs still reach it) and corrected so that the COM height keeps its first ``com_harmonics``
harmonics (this takes the swing legs' joins out of the GRF; fixed-point passes as above); forces
by the same static optimization, so the physics is the same: on the preset walk (1.1 m/s, 1.1 s
cycle) the equations of motion hold to round-off, loaded points are within 1.2e-8 m of the
ground and slip < 3e-8 m per frame, swing points < 0.05 mm below it, friction cones hold, pelvis
residuals 1.02 % BW RMS, knee q̈ ≤ 531 rad/s². Its flaw at toe off: the normative foot pitch
(~60°) with the toe point kept on the ground extends the MTP to 63°, against its ligament, held
by a 579 N·m mtp reserve (the decomposition shows ligaments −6 BW, the reserve +6 BW at toe off;
the GRF-first walk: 42°, 42 N·m); hip flexion reserves reach 150 N·m (111). ``max_heel_rise`` 45°:
MTP 50°, mtp reserve 107 N·m, but hip flexion 200 N·m, residuals 1.31 % BW, GRF 1.22 / 1.22 /
0.62 BW, the same five findings.

What it gives, measured (right foot): stance knee 21° at heel strike, 30° peak in loading
response, 20–22° in mid-stance (the GRF-first walk at 1.3 m/s: 27°, 47°, 37–46°; at 1.1 m/s, the
bundled walk: 26°, 35°, 28–37°); vertical GRF peaks 1.14 /
1.22 BW, valley 0.65 BW, total 0.65–1.22 BW with up to 0.042 BW change per frame (the GRF-first
walk at 1.3 m/s: 1.18 / 1.17, 0.80, 0.027) — a normal-looking GRF. With the strength-weighted
criterion it meets 6 of 10: the dorsiflexors before foot flat, SOL+GAS 80 % of the second peak,
SOL/GAS 2.10, gravity ≤ 0.22 BW < 0.5, contralateral ≤ 15 %, muscles + ligaments 68–100 %; not
met: first peak (VAS, GMEDP, RF on top, 93 %: rectus femoris instead of gluteus maximus),
mid-stance (VAS 0.41 > GMED 0.23 BW, gravity 0.18), gravity 0.22 BW at heel strike, velocity
forces up to 0.17 BW. The variants below were measured with the unweighted criterion (5 of 10,
SOL/GAS 4.7, mid-stance VAS 0.39 > GMED 0.25 BW). Without the COM correction
(``com_harmonics`` 0) the GRF peaks at 1.18 / 1.40 BW with 0.15 BW per frame (same five met);
with 16 harmonics 1.17 / 1.30 BW, 0.050 (same five); ``height_drop`` 8 mm, or 3° instead of
6° more loading-response knee flexion: the same five (GRF 1.14 / 1.23 and 1.13 / 1.23 BW). Why it
is not the bundled walk: it meets fewer findings than the GRF-first walk at the same speed (6
against 8), its toe off needs the 579 N·m mtp reserve, and every variant that met more had an
abnormal GRF.
The causes: (1) the geometry of the normative curves on this model does not close in double
support: at heel strike the leading leg (knee 3°) can only just
reach the height the trailing leg prefers, at toe off the trailing leg (knee 35°) prefers a height
13 mm below the leading one's at 1.2 m/s, so the pelvis must turn from falling to rising within
the double support; unfiltered, that gives GRF spikes from −0.9 to 1.9–2.3 BW (1.1–1.2 m/s, pelvis
tilt −2…−3.5°). Reach decided the settings (leading minus trailing least-squares height): the
normative foot pitch rather than the designed heel rise (at heel strike, 1.3 m/s: −32 → −6 mm),
1.2 m/s (−1.6 mm), a posterior pelvis tilt (−3°: +4.0 mm, −5°: +7.6 mm), 1.1 m/s (at toe off
+12.8 → +1.5 mm), 6° more loading-response knee flexion (the trailing leg's reach at toe off
−1.9 → +1.9 mm); a 1.05 s cycle at 1.15 m/s diverged (legs out of reach in the first pass).
(2) Smoothing the height needs a lower pelvis (the legs must still reach the filtered path), and
a lower pelvis bends the stance knee (``height_harmonics`` / ``height_drop``): 10 / 4 mm: peaks
1.39 / 1.96 BW, 6 of 10; 8 / 8 mm: 1.35 / 1.71, 5; with the longer swing joins of (3): 8 / 8 mm
1.35 / 1.63, 6 / 12 mm 1.26 / 1.47, 4 / 12 mm 1.18 / 1.37, 6 / 16 mm 1.26 / 1.46 (GMED 0.21,
VAS 0.44 BW), all 5 of 10; 4 / 12 mm with the default joins (the preset): 1.18 / 1.40, 5. (3) The swing legs' joins (knee q̈ 460–560 rad/s² before heel strike, the
swing knee's dip after toe off) now enter the GRF through the COM, where the GRF-first design
hid them in the pelvis path; longer joins before heel strike (``swing_tau_v_hs``/``_a_hs``
0.12/0.08) lowered the second peak to 1.37 BW but put the swing heel 2.5 mm below the ground.
A smoothed height in place of the filter and drop — nearest to the least-squares
height with a penalty λ on its acceleration, bounded above by each loaded leg's reach with the
knee at 5° (bounded least squares on the grid) — kept the knee straighter (15° at heel strike,
22° peak, 12–18° in mid-stance; GMED 0.35–0.37 > VAS 0.21–0.23 BW, SOL+GAS 96 % of the second
peak) but not the GRF (λ = 1e-5 / 4e-5 s⁴: peaks 1.18 / 1.50 and 1.16 / 1.41 BW, up to 0.18–0.20
BW per frame, velocity forces 0.20 BW, contralateral 17–18 %, muscles + ligaments from 37 %;
4 of 10) and put the swing heel 0.8–1.8 mm below the ground; not kept. The COM correction on a
less smoothed pelvis: height harmonics 0 / drop 4 mm: knee 16° at heel strike, 12–16° in
mid-stance, 6 of 10 (GMED 0.32 > VAS 0.27 BW, SOL/GAS 2.97) but peaks 1.43 / 1.70 BW (0.13 BW
per frame); 6 harmonics / 6 mm: 1.16 / 1.37 BW, 5 of 10 (VAS 0.30 > GMED 0.29). Unfiltered at 1.2 m/s
with a 3.5° tilt it met 6 of 10 (mid-stance GMED 0.40 > VAS 0.23 BW,
SOL/GAS 2.34, SOL+GAS 63 % of the second peak) — on a GRF peaking at 2.36 BW, so not a result.
What would be needed: swing kinematics whose accelerations are physiological (< ~150 rad/s²) and
normative curves made consistent with this model's segment lengths in double support (a
smoother height alone, filtered or reach-bounded, was not enough).

Known shortfalls (design, not numerics): |q̈| peaks at 441 rad/s² (knee, just before heel strike:
the swing knee, extending, must join the stance knee's flexion at +2.4 rad/s within 0.04–0.09 s),
338 (ankle, also just before heel strike), 175 (hip flexion, early swing), 151 (mtp), 110
(subtalar), the rest < 35; pelvis translations < 5 m/s². Pre-swing runs backwards: from the
other foot's heel strike to toe off (t = 0.08–0.13 s for the left leg) the trailing knee extends
from 41° to 27° at up to 5 rad/s and the hip extends from −4° to −16° at up to 3.8 rad/s, while
the normative knee flexes at 5 rad/s and the hip at 2 rad/s: the COM rises in double support and
the designed heel rise (37° at toe off, rising at 1.4 rad/s) lifts the ankle ~3 cm in pre-swing,
where a normal push-off (foot pitch ~20° → ~55°) lifts it ~7 cm, so the leg must lengthen instead
of fold. The swing offset then reverses both within ~0.07 s after toe off: hip q̈ 169 rad/s² and
the 104–111 N m hip flexion reserve at t = 0.19–0.2 s, and it is this join that recruits the swing
leg's anterior gluteus medius as a hip flexor (the contralateral support of the heel-point
experiment). A normal heel rise needs the toe loaded from metatarsal-off (the MTP at ~50° held by
the ground, not by a reserve), which the contact design does not have (see "Loading the toe"
above); faster heel rises with the toe unloaded (``heel_rise_span`` 0.28 / 0.24, 40°; 0.28, 44°)
leave the hip reserve at 118 / 103 / 109 N m and meet 8 / 6 / 8 of 10. The stance knee is held ≥ 25° (``min_knee_flexion``), the toe point is
never loaded (no metatarsal-off phase; the MTP ligament's ~40 N m at 42° extension is taken by the
mtp reserve).
"""
from __future__ import annotations

import time as _time
from dataclasses import dataclass, field, replace

import numpy as np
import pinocchio as pin
from scipy.interpolate import PchipInterpolator, make_interp_spline
from scipy.optimize import lsq_linear

from .decomposition import MusclePaths
from .model import LigamentTorques, Model
from .state import GaitState

# --------------------------------------------------------------------------------------------
# Normative curves (degrees vs % of the gait cycle from right heel strike), anatomical signs:
# flexion, knee flexion, dorsiflexion, adduction, internal rotation, MTP extension positive.
# Approximate reproduction of the published mean curves (Winter 2009; Kadaba et al. 1990).
# --------------------------------------------------------------------------------------------
NORMATIVE_LEG = {
    "hip_flexion": [(0, 25), (5, 24), (10, 21), (15, 17), (20, 13), (25, 9), (30, 5), (35, 1),
                    (40, -3), (45, -7), (50, -10), (55, -10), (60, -6), (65, 1), (70, 9), (75, 17),
                    (80, 23), (85, 27), (90, 28), (95, 27)],
    "knee": [(0, 3), (5, 10), (10, 16), (15, 19), (20, 17), (25, 13), (30, 9), (35, 6), (40, 5),
             (45, 6), (50, 10), (55, 20), (60, 35), (65, 50), (70, 60), (73, 62), (76, 61),
             (80, 55), (85, 42), (90, 25), (95, 9)],
    "ankle": [(0, 0), (4, -4), (8, -5), (12, -2), (16, 1), (20, 4), (25, 6), (30, 8), (35, 9),
              (40, 10), (45, 11), (50, 9), (55, 2), (60, -12), (63, -16), (66, -16), (70, -11),
              (75, -5), (80, -1), (85, 0), (90, 1), (95, 1)],
    "hip_adduction": [(0, 2), (5, 5), (10, 7), (15, 8), (20, 7), (30, 5), (40, 3), (50, 1),
                      (55, -2), (60, -5), (65, -7), (70, -7), (80, -5), (90, -2)],
    "hip_rotation": [(0, 2), (15, 4), (30, 2), (50, -2), (60, -4), (70, -3), (85, 0)],
    "subtalar": [(0, 0), (50, 0)],
    "mtp": [(0, 0), (40, 0), (50, 10), (58, 30), (62, 30), (68, 15), (75, 0), (90, 0)],
}
#: whole-body pelvis motion (right heel strike at 0): tilt (anterior +, deviation from the mean),
#: obliquity (rotation about the forward axis, left side up +), rotation (about vertical, +: right
#: side forward). Obliquity and rotation are antisymmetric over half a cycle, tilt repeats per step.
NORMATIVE_PELVIS = {
    "tilt": [(0, -0.5), (10, -1.2), (20, -0.6), (30, 0.4), (40, 1.1), (50, -0.5), (60, -1.2),
             (70, -0.6), (80, 0.4), (90, 1.1)],
    "list": [(0, 0), (5, -2.5), (12, -4.5), (20, -3.5), (30, -2), (40, -1), (50, 0), (55, 2.5),
             (62, 4.5), (70, 3.5), (80, 2), (90, 1)],
    "rotation": [(0, 4), (12.5, 2.8), (25, 0), (37.5, -2.8), (50, -4), (62.5, -2.8), (75, 0),
                 (87.5, 2.8)],
}
LEG_ROLES = ("hip_flexion", "hip_adduction", "hip_rotation", "knee", "ankle", "subtalar", "mtp")
IK_ROLES = LEG_ROLES[:6]
_NAMES = {  # role → candidate coordinate names (default model first, then tests/biped.py)
    "hip_flexion": ("hip_flexion_{s}",), "hip_adduction": ("hip_adduction_{s}",),
    "hip_rotation": ("hip_rotation_{s}",), "knee": ("knee_angle_{s}", "knee_{s}"),
    "ankle": ("ankle_angle_{s}", "ankle_{s}"), "subtalar": ("subtalar_angle_{s}", "subtalar_{s}"),
    "mtp": ("mtp_angle_{s}", "mtp_{s}"),
    "tx": ("pelvis_tx",), "ty": ("pelvis_ty",), "tz": ("pelvis_tz",), "tilt": ("pelvis_tilt",),
    "list": ("pelvis_list",), "rotation": ("pelvis_rotation", "pelvis_rot"),
    "lumbar_extension": ("lumbar_extension",), "lumbar_bending": ("lumbar_bending",),
    "lumbar_rotation": ("lumbar_rotation",),
}


class FourierCurve:
    """A periodic function of phase φ (period 1) through control points (φ in %, value), degrees in,
    radians out: PCHIP through the periodic points, then the first ``harmonics`` Fourier terms."""

    def __init__(self, points, harmonics: int = 8, scale: float = np.pi / 180.0):
        p = np.array(sorted(points), float)
        x, y = p[:, 0] / 100.0, p[:, 1] * scale
        xx = np.concatenate([x - 1.0, x, x + 1.0])
        f = PchipInterpolator(xx, np.tile(y, 3))
        n = 512
        g = f(np.arange(n) / n)
        c = np.fft.rfft(g) / n
        self.a0 = c[0].real
        k = np.arange(1, harmonics + 1)
        self.k = k
        self.a = 2 * c[k].real  # cos
        self.b = -2 * c[k].imag  # sin

    def __call__(self, phi, nu: int = 0):
        phi = np.asarray(phi, float)
        w = 2 * np.pi * self.k
        arg = np.multiply.outer(phi, w)
        c, s = np.cos(arg), np.sin(arg)
        if nu == 0:
            return self.a0 + c @ self.a + s @ self.b
        # d^nu/dphi^nu
        wn = w ** nu
        ph = [(c, s), (-s, c), (-c, -s), (s, -c)][nu % 4]
        return ph[0] @ (self.a * wn) + ph[1] @ (self.b * wn)


def _smoothstep(x):
    """Quintic smooth step 0 → 1 on [0, 1] with zero first and second derivatives at both ends."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (10 - 15 * x + 6 * x * x)



def _quintic_hermite(y0, y1):
    """Coefficients (ascending) of the quintic on [0, 1] with value, first and second
    derivatives y0 at 0 and y1 at 1."""
    a0, a1, a2 = y0[0], y0[1], 0.5 * y0[2]
    A = np.array([[1.0, 1.0, 1.0], [3.0, 4.0, 5.0], [6.0, 12.0, 20.0]])
    b = np.array([y1[0] - a0 - a1 - a2, y1[1] - a1 - 2 * a2, y1[2] - 2 * a2])
    return [a0, a1, a2, *np.linalg.solve(A, b)]


def _poly_eval(c, s):
    return sum(c[k] * s ** k for k in range(6))


def _decay(s, tau):
    """(1 − S(s/τ)) for s ≥ 0: 1 with zero 1st and 2nd derivatives at 0, exactly 0 from τ on."""
    return 1.0 - _smoothstep(s / tau)


def _swing_correction(s, h, y0, y1, tau_v, tau_a, tau_v1=None, tau_a1=None):
    """Swing-leg offset from the normative curve at s ∈ [0, h] after toe off that meets the stance
    solution's offset y0 = (value, velocity, acceleration) at s = 0 and y1 at s = h (C²): the values
    are joined by a quintic smooth step over the whole swing, the velocity and acceleration
    mismatches decay within τ_v and τ_a of each end (their Taylor terms times 1 − S(s/τ)), so a large
    stance-side acceleration is not carried into a large excursion in mid swing."""
    S = _smoothstep(s / h)
    r = h - s
    tau_v1 = tau_v if tau_v1 is None else tau_v1
    tau_a1 = tau_a if tau_a1 is None else tau_a1
    return ((1 - S) * y0[0] + S * y1[0]
            + _decay(s, tau_v) * s * y0[1] - _decay(r, tau_v1) * r * y1[1]
            + _decay(s, tau_a) * 0.5 * s * s * y0[2] + _decay(r, tau_a1) * 0.5 * r * r * y1[2])


def _swing_spline(h, ts_q, target, d0, d1, w, n_int=40, order=3, clearance=None, maxit=30,
                  end_gap=0.01, margin=2e-4, max_step=0.05):
    """Swing trajectory on s ∈ [0, h] (s: time after toe off) per column of ``target``: the quintic
    B-spline (``n_int`` uniform intervals) that minimizes ∫ (dᵐq/dsᵐ)² ds + w ∫ (q − target)² ds
    (m = ``order``; the data term by Gauss–Legendre quadrature at the nodes ``ts_q``, on which
    ``target`` is sampled, shape (len(ts_q), n)) subject to q, q̇, q̈ = d0 at s = 0 and = d1 at
    s = h exactly (d0, d1: shape (3, n)); the equality-constrained least squares is solved by its
    KKT system, per coordinate. w = ω_c^(2m) makes it a low-pass of the target with cut-off ω_c.
    (Order 2 lets q̈ leave its prescribed end value within the first interval — a jerk spike; 3
    keeps q̈ continuous in effect.)

    ``clearance(Y)``, if given, takes the trajectory at the nodes (shape (len(ts_q), n)) and returns
    (z, G): the heights of the swing foot's points at the nodes (shape (len(ts_q), n_pts)) and
    their gradients (len(ts_q), n_pts, n); the points are then kept at z ≥ ``margin`` at the nodes
    more than ``end_gap`` s from either end: a QP in the coefficients (the coordinates coupled),
    the boundary conditions eliminated by a null-space basis and the linearized inequalities
    solved by least-distance programming (Lawson & Hanson: LSI → LDP → NNLS), relinearized with
    steps of at most ``max_step`` per coefficient until every node is at z ≥ −1 µm.
    Returns (BSpline with coefficients (n_basis, n), number of clearance constraints active)."""
    from scipy.interpolate import BSpline
    k = 5
    n = target.shape[1]
    t = np.concatenate([np.zeros(k), np.linspace(0.0, h, n_int + 1), np.full(k, h)])
    nb = len(t) - k - 1
    basis = BSpline(t, np.eye(nb), k)
    xs, ws = swing_spline_nodes(h, n_int)  # both integrals on these nodes (ts_q are they)
    if len(ts_q) != len(xs) or not np.allclose(ts_q, xs):
        raise ValueError("ts_q: the nodes of swing_spline_nodes(h, n_int)")
    Dm = basis(xs, order)
    B0 = basis(xs)
    G = Dm.T @ (ws[:, None] * Dm)
    H = G + w * B0.T @ (ws[:, None] * B0)
    rhs = w * B0.T @ (ws[:, None] * target)
    C = np.vstack([basis(np.array([0.0, h]), nu) for nu in range(3)])  # q(0), q(h), q̇(0), ...
    dvec = np.vstack([np.stack([d0[nu], d1[nu]]) for nu in range(3)])
    nc = len(C)
    K = np.block([[H, C.T], [C, np.zeros((nc, nc))]])
    coef = np.linalg.solve(K, np.vstack([rhs, dvec]))[:nb]
    if clearance is None:
        return BSpline(t, coef, k), 0
    # coupled problem: x = vec(coef) (coordinate-major), the boundary conditions per coordinate,
    # plus the clearance rows
    Hb = np.kron(np.eye(n), H)
    Cb = np.kron(np.eye(n), C)
    rb = rhs.T.ravel()
    db = dvec.T.ravel()
    # x = x_p + N y (the boundary conditions), then the QP in y with the linearized clearance
    # rows by least-distance programming (Lawson & Hanson: LSI → LDP → NNLS); relinearized
    from scipy.linalg import null_space, solve_triangular
    from scipy.optimize import nnls
    x_p = np.linalg.lstsq(Cb, db, rcond=None)[0]
    N = null_space(Cb)
    Hn = N.T @ Hb @ N
    L = np.linalg.cholesky(0.5 * (Hn + Hn.T))
    rn = N.T @ (rb - Hb @ x_p)
    y0 = solve_triangular(L.T, solve_triangular(L, rn, lower=True), lower=False)
    inner = (ts_q > end_gap) & (ts_q < h - end_gap)
    ii = np.nonzero(inner)[0]
    x = x_p + N @ y0
    coef = x.reshape(n, nb).T
    nact = 0
    for it in range(maxit):
        Y = B0 @ coef
        z, Gz = clearance(Y)
        if z[ii].min() >= -1e-6 and it > 0:
            break
        if z[ii].min() >= margin and it == 0:
            break
        rows, rhs_ = [], []
        for i in ii:
            for j in range(z.shape[1]):
                rows.append(np.kron(Gz[i, j], B0[i]))
                rhs_.append(margin - z[i, j] + Gz[i, j] @ Y[i])
        A = np.array(rows) @ N
        bb = np.array(rhs_) - np.array(rows) @ x_p
        # y = L⁻ᵀ (u + L⁻¹ rn): ½ yᵀHn y − rnᵀy = ½|u|² + const; A y ≥ bb ⇔ G u ≥ hh
        Gm = solve_triangular(L, A.T, lower=True).T  # A L⁻ᵀ
        hh = bb - A @ y0
        E = np.vstack([Gm.T, hh[None, :]])
        f_ = np.zeros(E.shape[0])
        f_[-1] = 1.0
        v, _ = nnls(E, f_, maxiter=50 * E.shape[1])
        res = E @ v - f_
        if abs(res[-1]) < 1e-12:
            break  # infeasible: keep the last solution
        u = -res[:-1] / res[-1]
        y = solve_triangular(L.T, u, lower=False) + y0
        x_new = x_p + N @ y
        # damped step: the linearization of the heights holds only near the current trajectory
        dx = x_new - x
        alpha = min(1.0, max_step / max(np.abs(dx).max(), 1e-300))
        x = x + alpha * dx
        coef = x.reshape(n, nb).T
        nact = int(np.sum(v > 0))
    return BSpline(t, coef, k), nact


def swing_spline_nodes(h, n_int=40):
    """Quadrature nodes and weights on [0, h]: 6 Gauss–Legendre points on each of n_int
    intervals (the swing spline's integrals; its target is sampled at the nodes)."""
    xg, wg = np.polynomial.legendre.leggauss(6)
    edges = np.linspace(0.0, h, n_int + 1)
    a, b = edges[:-1, None], edges[1:, None]
    return (0.5 * (b - a) * xg + 0.5 * (a + b)).ravel(), (0.5 * (b - a) * wg).ravel()


# --------------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------------
@dataclass
class WalkParameters:
    """Timing and shape of the simulated walk (fractions of the gait cycle unless stated)."""
    # m/s: 0.605 m steps at 109 steps/min. The designed GRF below (single-foot peaks 1.18 BW,
    # valley 0.80 BW) is that of a ~1.1 m/s walk (the shared OpenSim trial subject01_walk1 at
    # 1.12 m/s: peaks 1.07-1.13, valley 0.80 BW), and on this model the double-support reach of
    # the two legs, which sets the pelvis height and so the stance knee's crouch, grows with the
    # step length (see the module docstring: 1.3 m/s, 0.715 m steps, crouched the knee to 47 deg)
    speed: float = 1.1
    cycle_time: float = 1.1  # s (two steps)
    stance: float = 0.60  # toe off of the same foot
    foot_flat: float = 0.08
    heel_off: float = 0.34
    step_width: float = 0.12  # m, between the two feet's heel centres
    toe_out: float = 6.0  # deg, foot progression angle
    # single-foot vertical GRF in BW at phases (fractions): the classic double hump
    # (phase, BW); the valley value (None) is solved so that the cycle's mean GRF is 1 BW. The two
    # feet's curves overlap in double support to ~1.15 BW (the COM turns upward there).
    grf_points: tuple = ((0.0, 0.0), (0.02, 0.20), (0.04, 0.50), (0.06, 0.82), (0.08, 1.03),
                         (0.10, 1.13), (0.13, 1.18), (0.17, 1.09), (0.22, 0.86), (0.29, None),
                         (0.36, 0.80), (0.42, 0.98), (0.47, 1.14), (0.50, 1.16), (0.52, 0.97),
                         (0.54, 0.67), (0.56, 0.37), (0.58, 0.14), (0.60, 0.0))
    min_knee_flexion: float = 25.0  # deg, the most the stance knee straightens (reach margin)
    grid: int = 330  # samples per cycle of the kinematic design
    max_heel_rise: float = 40.0  # deg, the hindfoot's largest toe-down pitch in late stance
    heel_rise_softness: float = 4.0  # deg
    # the metatarsal points' share of the foot's load from foot flat to heel off: "smooth" (a
    # quintic step from zero slope: the forefoot is down but below the load threshold for ~40 ms),
    # "prompt" (1 − (1 − x)³: the forefoot takes load at once) or "cop" (0.7 smooth + 0.3 prompt:
    # ~20 % on the forefoot 0.05 of the cycle after foot flat); tried, see the module docstring
    met_share: str = "smooth"
    heel_rocker_lead: float = 0.08  # of the cycle (0: the normative pitch blended from heel strike)
    heel_rise_span: float = 0.32  # of the cycle (0: the normative foot pitch, floored)
    # toe rocker: from metatarsal-off (``met_off``, 0: none) the toes turn about the line through
    # the toe point (parallel to the metatarsal line) by a quintic step to ``toe_rise`` deg,
    # reached ``toe_rise_span`` later; the toe point is loaded from heel off to toe off, the
    # metatarsal points until metatarsal-off. Needs the MTP axis on the metatarsal line.
    met_off: float = 0.0
    toe_rise: float = 20.0  # deg
    toe_rise_span: float = 0.14  # of the cycle
    swing_tau_v: float = 0.20  # of the cycle: the stance velocity offset decays after toe off
    swing_tau_a: float = 0.10  # of the cycle: the stance acceleration offset decays after toe off
    swing_tau_v_hs: float = 0.08  # of the cycle: the same before heel strike
    swing_tau_a_hs: float = 0.04
    # swing-leg trajectory: "offset" (the bundled walk: the normative curve plus the offset of
    # :func:`_swing_correction`) or "spline" (experiment, issue 9, see the module docstring: the
    # quintic B-spline of :func:`_swing_spline` that meets the stance solution's value, velocity
    # and acceleration at toe off and heel strike exactly (C²) and otherwise minimizes
    # ∫ (dᵐq/dtᵐ)² + w ∫ (q − target)², m = swing_order, w = (2π·swing_cutoff)^(2m); target: the
    # normative curve plus the knee lift plus the stance value offsets joined by a quintic step
    # (swing_value_offset); the swing foot's points kept above the ground (swing_clearance))
    swing_join: str = "offset"
    swing_cutoff: float = 3.5  # Hz (swing_join "spline")
    swing_intervals: int = 40  # B-spline intervals over the swing (swing_join "spline")
    swing_order: int = 3  # the penalized derivative (2: acceleration, 3: jerk)
    swing_clearance: bool = True  # keep the swing foot's points at z ≥ 0 (swing_join "spline")
    swing_value_offset: bool = True  # the target includes the stance value offsets (spline)
    swing_knee_lift: float = 10.0  # deg, extra knee flexion in early swing (toe clearance)
    swing_lift_span: float = 0.30  # of the cycle, from toe off
    iterations: int = 12
    height_iterations: int = 8  # the mean height is adapted in the first passes only
    f_min: float = 0.012  # BW, least vertical force of a loaded point
    load_margin: float = 1.25  # a point set is loaded when its designed share ≥ margin·n·f_min
    # costs: Σ (F/F_max)² + Σ weight·(τ/τ_ref)² + contact_weight·Σ (β/BW)²
    residual_ref: float = 1.0e-3  # BW (N, or N·m for the pelvis rotations)
    residual_weight: float = 1.0
    reserve_ref: float = 1.0  # N·m
    reserve_weight: float = 1.0
    contact_weight: float = 1.0e-6
    hard_weight: float = 1.0e12  # a coordinate without any actuator
    mu: float | None = None  # friction coefficient (default: the model's spring law, 0.8)
    # muscle cost weights (:func:`muscle_weights`): "strength" (w_i ∝ F_max,i: Σ F_i²/F_max,i, the
    # criterion that does not change when a muscle is modelled as several actuators), "volume"
    # (w_i ∝ F_max,i · l_opt,i, fibre volume) or "none" (Σ (F/F_max)², one unit per actuator)
    muscle_weighting: str = "strength"
    # exponent of the activation cost Σ w_i a_i^p: 2 (the seed's companion static optimization,
    # Anderson & Pandy 2001) or 3 (Crowninshield & Brand 1981, "endurance"), solved by IRLS
    muscle_cost_power: float = 2.0
    muscle_cost_iterations: int = 30
    # construction order: "grf" (the vertical GRF designed, the COM its double integral, the
    # stance legs by IK from the pelvis) or "kinematics" (the normative angles first: the pelvis
    # height chosen per stance foot so that its leg's angles are nearest to normative, blended in
    # double support; the vertical GRF then m(g + c̈_z) of the resulting COM) or "optimized" (the
    # kinematics stored as Fourier series, gait_support.walk_series: the bundled walk, made with
    # walk_parameters("optimized"); only the loaded-point schedule and the forces' options apply)
    construction: str = "grf"
    # weights of the stance-leg angles' deviations from normative (kinematics construction):
    # hip flexion, adduction, rotation, knee, ankle, subtalar
    height_weights: tuple = (1.0, 1.0, 0.5, 1.0, 1.0, 0.5)
    knee_loading_extra: float = 0.0  # deg of extra normative knee flexion in loading response
    pelvis_tilt_offset: float = 0.0  # deg added to the pelvis tilt (anterior +; the hips' frame)
    trunk_lean: float = 0.0  # deg of constant forward lean of the torso (lumbar flexion)
    height_harmonics: int = 0  # keep the pelvis height's first n harmonics of the cycle (0: all)
    height_drop: float = 0.0  # m, the pelvis lowered by this (reach margin for a filtered height)
    # pre-swing foot pitch (kinematics construction, heel_rise_span 0): from phase
    # preswing_start (0: off) to toe off the hindfoot's pitch is the quintic that leaves the
    # floored normative pitch there with its value, rate and acceleration (C²) and reaches toe off
    # at preswing_pitch deg of heel rise, rising at preswing_rate deg/s with preswing_acc deg/s²:
    # a push-off that keeps its rate through toe off (the floor then only in swing)
    preswing_start: float = 0.0
    preswing_pitch: float = 50.0  # deg
    preswing_rate: float = 400.0  # deg/s
    preswing_acc: float = 0.0  # deg/s²
    com_harmonics: int = 0  # the COM height kept to its first n harmonics by small pelvis
    #                         corrections (the swing legs' joins taken out of the GRF; 0: off)


# --------------------------------------------------------------------------------------------
# Kinematics helper on a private copy of the skeleton (frames at the bodies and contact points)
# --------------------------------------------------------------------------------------------
class _Kin:
    def __init__(self, model: Model):
        self.model = model
        self.pm = pin.Model(model.pin_model)
        pm = self.pm
        self.fid = {}
        for name, b in model.bodies.items():
            if name == "ground":
                continue
            self.fid[name] = pm.addFrame(pin.Frame("sim:" + name, b.joint_id, b.placement,
                                                   pin.FrameType.OP_FRAME))
        for c in model.contacts:
            b = model.bodies[c.body]
            pl = b.placement * pin.SE3(np.eye(3), np.asarray(c.location, float))
            self.fid["pt:" + c.name] = pm.addFrame(pin.Frame("sim:pt:" + c.name, b.joint_id, pl,
                                                             pin.FrameType.OP_FRAME))
        self.data = pm.createData()
        self.cm = model.coordinate_map

    def fk(self, q):
        qf, _, _, T = self.cm.full(q, np.zeros_like(q))
        pin.forwardKinematics(self.pm, self.data, qf)
        pin.updateFramePlacements(self.pm, self.data)
        self.T = T
        self.qf = qf
        return qf

    def pose(self, name) -> pin.SE3:
        return self.data.oMf[self.fid[name]]

    def point(self, cname) -> np.ndarray:
        return self.data.oMf[self.fid["pt:" + cname]].translation.copy()

    def jac(self, name, ref=pin.LOCAL):
        """6 × n Jacobian in model coordinates (after fk)."""
        J = pin.computeFrameJacobian(self.pm, self.data, self.qf, self.fid[name], ref)
        return J @ self.T

    def com(self, q):
        qf, _, _, _ = self.cm.full(q, np.zeros_like(q))
        return pin.centerOfMass(self.pm, self.data, qf).copy()


def _find(model: Model, role: str, side: str = "") -> str | None:
    for pat in _NAMES[role]:
        n = pat.format(s=side)
        if n in model.coordinate_index:
            return n
    return None


# --------------------------------------------------------------------------------------------
# The walk design
# --------------------------------------------------------------------------------------------
class WalkDesign:
    """Builds the periodic kinematics of one gait cycle on a model (see the module docstring)."""

    def __init__(self, model: Model, params: WalkParameters):
        self.model, self.p = model, params
        self.kin = _Kin(model)
        self.T = params.cycle_time
        self.v = params.speed
        n = model.n
        ci = model.coordinate_index
        self.idx = {}
        for s in ("r", "l"):
            for r in LEG_ROLES:
                nm = _find(model, r, s)
                if nm is None and r != "mtp" and r != "subtalar":
                    raise ValueError(f"{model.name}: no coordinate for {r} ({s})")
                self.idx[(r, s)] = ci[nm] if nm is not None else None
        for r in ("tx", "ty", "tz", "tilt", "list", "rotation", "lumbar_extension",
                  "lumbar_bending", "lumbar_rotation"):
            nm = _find(model, r)
            self.idx[r] = ci[nm] if nm is not None else None
        for r in ("tx", "ty", "tz", "tilt", "list", "rotation"):
            if self.idx[r] is None:
                raise ValueError(f"{model.name}: no pelvis coordinate for {r}")
        self.n = n
        self.series = None  # the optimized construction's FourierWalk
        legs = dict(NORMATIVE_LEG)
        if params.knee_loading_extra:
            # more knee flexion in loading response: a bump 0 → extra → 0 over 0–30 % of the cycle
            legs["knee"] = [(x, y + params.knee_loading_extra * np.sin(np.pi * x / 30.0) ** 2
                             if x <= 30 else y) for x, y in NORMATIVE_LEG["knee"]]
        self.curves = {r: FourierCurve(legs[r]) for r in LEG_ROLES}
        self.pelvis_curves = {r: FourierCurve(NORMATIVE_PELVIS[r]) for r in NORMATIVE_PELVIS}
        self._signs()
        self._feet()

    # ---- conventions -----------------------------------------------------------------------
    def _q_stand(self):
        q = np.zeros(self.n)
        return q

    def _signs(self):
        """Anatomical sign of each coordinate, probed from the forward kinematics at q = 0."""
        kin = self.kin
        q = self._q_stand()
        kin.fk(q)
        sign = {}
        ey, ez, ex = np.array([0, 1.0, 0]), np.array([0, 0, 1.0]), np.array([1.0, 0, 0])

        def lin(body, i):
            return kin.jac(body, pin.LOCAL_WORLD_ALIGNED)[:3, i]

        def ang(body, i):
            return kin.jac(body, pin.LOCAL_WORLD_ALIGNED)[3:, i]

        for s in ("r", "l"):
            med = 1.0 if s == "r" else -1.0  # medial direction along world y
            femur, tibia, calcn, toes = (self._body(b, s) for b in ("femur", "tibia", "calcn", "toes"))
            probes = {
                "hip_flexion": lambda i: lin(tibia, i) @ ex,
                "hip_adduction": lambda i: med * (lin(tibia, i) @ ey),
                "hip_rotation": lambda i: med * (ang(femur, i) @ ez),
                "knee": lambda i: -(lin(calcn, i) @ ex),
                "ankle": lambda i: lin(toes, i) @ ez if toes else -(ang(calcn, i) @ ey),
                "subtalar": lambda i: med * (ang(calcn, i) @ ex),
                "mtp": lambda i: -(ang(toes, i) @ ey),
            }
            for r in LEG_ROLES:
                i = self.idx[(r, s)]
                if i is None:
                    continue
                val = probes[r](i)
                if abs(val) < 1e-9:
                    raise ValueError(f"{self.model.name}: cannot tell the sign of "
                                     f"{self.model.coordinates[i]}")
                sign[(r, s)] = float(np.sign(val))
        pel = "pelvis"
        # pelvis translations: which coordinate moves the pelvis along world x, y, z (and sign)
        self.trans_idx, self.trans_sign = [None] * 3, [1.0] * 3
        for r in ("tx", "ty", "tz"):
            i = self.idx[r]
            v = lin(pel, i)
            ax = int(np.argmax(np.abs(v)))
            if abs(abs(v[ax]) - 1.0) > 1e-9:
                raise ValueError(f"{self.model.name}: {self.model.coordinates[i]} is not a "
                                 "translation along a world axis")
            self.trans_idx[ax], self.trans_sign[ax] = i, float(np.sign(v[ax]))
        if None in self.trans_idx:
            raise ValueError(f"{self.model.name}: pelvis translations do not span x, y, z")
        sign["tilt"] = float(np.sign(ang(pel, self.idx["tilt"]) @ ey))
        sign["list"] = float(np.sign(ang(pel, self.idx["list"]) @ ex))
        sign["rotation"] = float(np.sign(ang(pel, self.idx["rotation"]) @ ez))
        torso = "torso" if "torso" in self.model.bodies else None
        for r, axis, sg in (("lumbar_extension", ey, -1.0), ("lumbar_bending", ex, 1.0),
                            ("lumbar_rotation", ez, 1.0)):
            i = self.idx[r]
            if i is not None and torso:
                sign[r] = float(np.sign(sg * (ang(torso, i) @ axis)))
        self.sign = sign

    def _body(self, stem, s):
        for n in (f"{stem}_{s}",):
            if n in self.model.bodies:
                return n
        return None

    # ---- feet --------------------------------------------------------------------------------
    def _feet(self):
        """Per foot: hindfoot points in the calcn frame, the flat orientation, pivot lines."""
        m = self.model
        self.foot = {}
        for s in ("r", "l"):
            calcn = self._body("calcn", s)
            pts = {c.role: [] for c in m.contacts if c.foot == s}
            names = {c.role: [] for c in m.contacts if c.foot == s}
            for c in m.contacts:
                if c.foot != s:
                    continue
                if c.body != calcn and c.role != "toe":
                    raise ValueError(f"contact {c.name}: heel/met points must be on {calcn}")
                loc = np.asarray(c.location, float)
                if c.body == calcn:
                    pts[c.role].append(loc)
                names[c.role].append(c.name)
            heel, met = np.array(pts["heel"]), np.array(pts["met"])
            if len(heel) != 2 or len(met) != 2:
                raise ValueError(f"foot {s}: need two heel and two met points on {calcn}")
            allp = np.vstack([heel, met])
            ctr = allp.mean(axis=0)
            _, sv, Vt = np.linalg.svd(allp - ctr)
            nrm = Vt[2]
            hc, mc = heel.mean(axis=0), met.mean(axis=0)
            fwd = mc - hc
            fwd -= nrm * (nrm @ fwd)
            fwd /= np.linalg.norm(fwd)
            # the normal must point from the sole into the foot: toward the calcn's mass centre
            com = np.asarray(m.pin_model.inertias[m.bodies[calcn].joint_id].lever)
            # (that is in the joint frame; the body placement maps body → joint)
            com_b = m.bodies[calcn].placement.actInv(com)
            if nrm @ (com_b - ctr) < 0:
                nrm = -nrm
            lat = np.cross(nrm, fwd)  # body-frame 'left' of the foot
            B = np.column_stack([fwd, lat, nrm])  # body axes → foot axes (columns)
            psi = np.deg2rad(self.p.toe_out) * (-1.0 if s == "r" else 1.0)
            Rz = pin.utils.rpyToMatrix(0, 0, psi)
            R_flat = Rz @ B.T  # world ← body
            self.foot[s] = dict(calcn=calcn, toes=self._body("toes", s), heel=heel, met=met,
                                hc=hc, mc=mc, R_flat=R_flat, names=names, planarity=sv[2])

    def flat_pose(self, s, k):
        """Calcn pose (world) of foot s flat on the ground for its k-th stance."""
        f = self.foot[s]
        L = self.v * self.T
        x = (k + (0.5 if s == "l" else 0.0)) * L
        y = (-0.5 if s == "r" else 0.5) * self.p.step_width
        R = f["R_flat"]
        # the heel centre at (x, y, z0) with the sole plane at z = 0
        hc_w = R @ f["hc"]
        z_sole = (R @ f["heel"][0])[2]
        pos = np.array([x, y, 0.0]) - np.array([hc_w[0], hc_w[1], z_sole])
        return R, pos

    def pivot(self, s, k, which):
        """(point on the line, unit axis) of foot s's heel or met line, rotation +θ lifts the toes."""
        R, pos = self.flat_pose(s, k)
        pts = self.foot[s][which]
        a, b = R @ pts[0] + pos, R @ pts[1] + pos
        u = b - a
        u /= np.linalg.norm(u)
        fwd = R @ (self.foot[s]["mc"] - self.foot[s]["hc"])
        if u @ np.cross(fwd, [0, 0, 1.0]) < 0:
            u = -u
        return 0.5 * (a + b), u

    # ---- timing ----------------------------------------------------------------------------------
    def phase(self, t, s):
        return (t / self.T - (0.5 if s == "l" else 0.0))

    def stance_index(self, t, s):
        """Index k of the stance that time t belongs to (or is nearest to) and phase within it."""
        ph = self.phase(t, s)
        k = np.floor(ph)
        return int(k), ph - k

    # ---- normative values --------------------------------------------------------------------
    def q_normative(self, t, nu=0):
        """Model-coordinate vector of the normative angles (pelvis translations zero)."""
        q = np.zeros(self.n)
        w = (1.0 / self.T) ** nu
        for s in ("r", "l"):
            ph = self.phase(t, s)
            for r in LEG_ROLES:
                i = self.idx[(r, s)]
                if i is None:
                    continue
                q[i] = self.sign[(r, s)] * self.curves[r](ph, nu) * w
        ph = t / self.T
        off = {"tilt": np.deg2rad(self.p.pelvis_tilt_offset) if nu == 0 else 0.0}
        for r in ("tilt", "list", "rotation"):
            q[self.idx[r]] = self.sign[r] * (self.pelvis_curves[r](ph, nu) * w + off.get(r, 0.0))
        # trunk: counter the pelvis so the torso stays near upright and facing forward (the tilt
        # offset fully)
        for r, src, gain in (("lumbar_extension", "tilt", 0.8), ("lumbar_bending", "list", -0.8),
                             ("lumbar_rotation", "rotation", -0.6)):
            i = self.idx[r]
            if i is not None and r in self.sign:
                q[i] = self.sign[r] * (gain * self.pelvis_curves[src](ph, nu) * w
                                       + off.get(src, 0.0))
        i = self.idx["lumbar_extension"]
        if nu == 0 and self.p.trunk_lean and i is not None and "lumbar_extension" in self.sign:
            q[i] -= self.sign["lumbar_extension"] * np.deg2rad(self.p.trunk_lean)
        return q

    # ---- single-foot GRF design and loads ----------------------------------------------------
    def grf_shape(self):
        """(PCHIP of the single-foot vertical GRF in BW vs stance phase, scale 1, last phase);
        the valley point is set so that the two feet's curves average exactly 1 BW per cycle."""
        if not hasattr(self, "_grf"):
            pts = list(self.p.grf_points)
            j = next((i for i, (_, v) in enumerate(pts) if v is None), None)

            def curve(v):
                P = np.array([(x, v if y is None else y) for x, y in pts], float)
                return PchipInterpolator(P[:, 0], P[:, 1]), P[-1, 0]

            def area(v):
                f, end = curve(v)
                x = np.linspace(0, end, 6001)
                return np.trapezoid(f(x), x) - 0.5

            kappa = 1.0
            if j is not None:
                lo, hi = 0.0, 2.0
                for _ in range(80):
                    mid = 0.5 * (lo + hi)
                    lo, hi = (mid, hi) if area(mid) < 0 else (lo, mid)
                self.valley = 0.5 * (lo + hi)
                f, end = curve(self.valley)
            else:
                f, end = curve(0.0)
                x = np.linspace(0, end, 6001)
                kappa = 0.5 / np.trapezoid(f(x), x)
                self.valley = float("nan")
            self._grf = (f, kappa, end)
        return self._grf

    def foot_load(self, t, s):
        """Designed vertical load (N) of foot s at time t, and its met share."""
        f, kappa, end = self.grf_shape()
        _, ph = self.stance_index(t, s)
        p = self.p
        if ph >= end:
            return 0.0, 0.0
        F = float(f(ph)) * kappa * self.model.body_weight
        if getattr(self, "_fz_total", None) is not None:
            # kinematics construction: the total from the COM's acceleration, split between the
            # feet in the ratio of their designed curves (the design's load transfer)
            o = "l" if s == "r" else "r"
            _, pho = self.stance_index(t, o)
            Fo = float(f(pho)) * kappa * self.model.body_weight if pho < end else 0.0
            tot = max(float(self._fz_total(np.mod(t, self.T))), 0.0)
            F = tot * max(F, 0.0) / max(F + max(Fo, 0.0), 1e-12)
        x = float(np.clip((ph - p.foot_flat) / (p.heel_off - p.foot_flat), 0.0, 1.0))
        if p.met_share == "cop":
            share = 0.7 * float(_smoothstep(x)) + 0.3 * (1.0 - (1.0 - x) ** 3)
        elif p.met_share == "prompt":
            # the forefoot takes load as soon as it is down: the share rises with nonzero slope
            # at foot flat and reaches 1 at heel off with zero 1st and 2nd derivatives
            share = 1.0 - (1.0 - x) ** 3
        else:  # "smooth": a quintic step, zero slope at foot flat (mets unloaded for ~40 ms)
            share = float(_smoothstep(x))
        return max(F, 0.0), share

    def loaded_sets(self, t, s):
        """(heel loaded, met loaded, effective foot load N, effective met share)."""
        F, share = self.foot_load(t, s)
        thr = self.p.load_margin * 2 * self.p.f_min * self.model.body_weight
        heel = (1 - share) * F >= thr
        met = share * F >= thr
        if self.p.met_off and self.stance_index(t, s)[1] >= self.p.met_off:
            met = False  # the toe rocker: the metatarsal heads are off the ground
            if not heel:
                return False, False, F, 1.0
        if heel and met:
            return True, True, F, share
        if heel:
            return True, False, F, 0.0
        if met:
            return False, True, F, 1.0
        if F >= thr:  # neither share alone is enough but the foot is: the larger share takes it
            return (share < 0.5), (share >= 0.5), F, float(share >= 0.5)
        return False, False, 0.0, 0.0

    def cop(self, t):
        """Designed total vertical GRF (N) and centre of pressure (x, y) at time t."""
        Ftot, num, den = 0.0, np.zeros(2), 0.0
        for s in ("r", "l"):
            F, _ = self.foot_load(t, s)
            Ftot += F
            h, m_, Fe, sh = self.loaded_sets(t, s)
            if Fe <= 0:
                continue
            k, _ = self.stance_index(t, s)
            R, pos = self.flat_pose(s, k)
            hc = (R @ self.foot[s]["hc"] + pos)[:2]
            mc = (R @ self.foot[s]["mc"] + pos)[:2]
            if self.p.met_off:
                # the centre of pressure moves from the metatarsal heads to the toe point over
                # the toe rocker's first half (the toe point loaded from heel off)
                ph = self.stance_index(t, s)[1]
                x = float(_smoothstep((ph - self.p.met_off + 0.02) / 0.04))
                mc = (1 - x) * mc + x * self.toe_line(s, k)[0][:2]
            num += Fe * ((1 - sh) * hc + sh * mc)
            den += Fe
        if den <= 0 and getattr(self, "_fz_total", None) is not None:
            # no load from the COM's acceleration (a flight instant): the designed split's COP
            fz, self._fz_total = self._fz_total, None
            try:
                _, c = self.cop(t)
            finally:
                self._fz_total = fz
            return Ftot, c
        return Ftot, num / den

    # ---- stance foot -------------------------------------------------------------------------
    def theta_norm(self, t, s):
        """Pitch of the hindfoot (toe up +, rad) implied by the normative angles at time t."""
        q = self.q_normative(t)
        self.kin.fk(q)
        R = self.kin.pose(self.foot[s]["calcn"]).rotation
        f = self.foot[s]
        fwd = R @ ((f["mc"] - f["hc"]) / np.linalg.norm(f["mc"] - f["hc"]))
        return float(np.arcsin(np.clip(fwd[2], -1, 1)))

    def theta_stance(self, t, s, k):
        p = self.p
        ph = self.phase(t, s) - k
        th = self._theta_n(t, s)
        eps = np.deg2rad(1.0)
        if ph < 0.5 * (p.foot_flat + p.heel_off):
            if p.heel_rocker_lead:
                # designed heel rocker: the normative pitch at heel strike, lowered to flat by a
                # quintic step that starts heel_rocker_lead before heel strike (in late swing)
                th0 = self._theta_n((0.5 if s == "l" else 0.0) * self.T, s)
                th0 = eps * np.logaddexp(0.0, th0 / eps)
                span = p.foot_flat + p.heel_rocker_lead
                th0 /= 1 - _smoothstep(p.heel_rocker_lead / span)
                return th0 * (1 - _smoothstep((ph + p.heel_rocker_lead) / span)), "heel"
            # smooth max(θ, 0): the heel rocker only lifts the toes
            th = eps * np.logaddexp(0.0, th / eps)
            return th * (1 - _smoothstep(ph / p.foot_flat)), "heel"
        if p.heel_rise_span:
            # designed heel rise: a quintic smooth step from heel off to max_heel_rise, reached
            # heel_rise_span after heel off (past toe off: the pitch rate is small at toe off)
            x = (ph - p.heel_off) / p.heel_rise_span
            return -np.deg2rad(p.max_heel_rise) * _smoothstep(x), "met"
        if p.preswing_start and ph >= p.preswing_start:
            x = (ph - p.preswing_start) / (p.stance - p.preswing_start)
            return float(_poly_eval(self._preswing_coeffs(s), x)), "met"
        return self._floored_pitch(t, s, ph), "met"

    def _floored_pitch(self, t, s, ph):
        """After heel off: the normative pitch, toe-down only and floored at max_heel_rise."""
        p = self.p
        eps = np.deg2rad(1.0)
        th = self._theta_n(t, s)
        th = -eps * np.logaddexp(0.0, -th / eps)  # smooth min(θ, 0): the forefoot rocker lifts the heel
        # the heel rises at most max_heel_rise (smooth floor)
        lo, e2 = -np.deg2rad(p.max_heel_rise), np.deg2rad(p.heel_rise_softness)
        th = lo + e2 * np.logaddexp(0.0, (th - lo) / e2)
        th -= lo + e2 * np.logaddexp(0.0, -lo / e2)  # (zero stays zero)
        return th * _smoothstep((ph - p.heel_off) / (p.stance - p.heel_off))

    def _preswing_coeffs(self, s):
        """Quintic (in x = (phase − preswing_start)/(stance − preswing_start)) of the pre-swing
        pitch of foot s: value, rate, acceleration of the floored normative pitch at x = 0 (central
        differences) and the designed ones at toe off (x = 1)."""
        cache = self.__dict__.setdefault("_psw", {})
        if s not in cache:
            p, T = self.p, self.T
            span = p.stance - p.preswing_start
            off = 0.5 if s == "l" else 0.0
            t0 = (p.preswing_start + off) * T
            h = 1e-4 * T
            f = [self._floored_pitch(t0 + j * h, s, self.phase(t0 + j * h, s))
                 for j in (-2, -1, 0, 1, 2)]
            d1 = (f[0] - 8 * f[1] + 8 * f[3] - f[4]) / (12 * h)
            d2 = (-f[0] + 16 * f[1] - 30 * f[2] + 16 * f[3] - f[4]) / (12 * h * h)
            D = span * T  # s per unit x
            y0 = (f[2], d1 * D, d2 * D * D)
            y1 = (-np.deg2rad(p.preswing_pitch), -np.deg2rad(p.preswing_rate) * D,
                  -np.deg2rad(p.preswing_acc) * D * D)
            cache[s] = _quintic_hermite(y0, y1)
        return cache[s]

    def _theta_n(self, t, s):
        if not hasattr(self, "_thn"):
            N = 400
            ts = np.arange(N + 1) * self.T / N
            self._thn = {}
            for ss in ("r", "l"):
                v = np.array([self.theta_norm(x, ss) for x in ts[:-1]])
                v = np.append(v, v[0])
                self._thn[ss] = make_interp_spline(ts, v, k=5, bc_type="periodic")
        return float(self._thn[s](np.mod(t, self.T)))

    def toe_pitch(self, t, s, k):
        """The toe rocker's pitch (toe up +, rad; ≤ 0) about the toe line at time t."""
        p = self.p
        if not p.met_off:
            return 0.0
        ph = self.phase(t, s) - k
        return -np.deg2rad(p.toe_rise) * float(_smoothstep((ph - p.met_off) / p.toe_rise_span))

    def toe_line(self, s, k):
        """(toe point, unit axis parallel to the metatarsal line) of foot s flat in stance k."""
        R, pos = self.flat_pose(s, k)
        _, u = self.pivot(s, k, "met")
        cache = self.__dict__.setdefault("_toe_c", {})
        if s not in cache:  # (toe_in_calcn moves the kinematics: once per foot)
            cache[s] = self.toe_in_calcn(s, self.mtp0[s])[0]
        return R @ cache[s] + pos, u

    def foot_target(self, t, s, k):
        """Calcn pose (SE3) of foot s at time t during (or extending) its k-th stance."""
        R0, p0 = self.flat_pose(s, k)
        th, which = self.theta_stance(t, s, k)
        c, u = self.pivot(s, k, which)
        Rr = pin.AngleAxis(th, u).matrix()
        R1, p1 = Rr @ R0, c + Rr @ (p0 - c)
        psi = self.toe_pitch(t, s, k) if which == "met" else 0.0
        if psi:
            # toe rocker: the whole foot (toes fixed to the hindfoot's rotation above) turns
            # about the toe line; the MTP keeps the rocker's relative angle
            ct, ut = self.toe_line(s, k)
            Rt = pin.AngleAxis(psi, ut).matrix()
            R1, p1 = Rt @ R1, ct + Rt @ (p1 - ct)
        return pin.SE3(R1, p1), th + psi

    def toe_loaded(self, t, s):
        """Whether the toe point of foot s carries load at time t (toe rocker walks only)."""
        p = self.p
        if not p.met_off:
            return False
        _, ph = self.stance_index(t, s)
        F, _ = self.foot_load(t, s)
        thr = p.load_margin * p.f_min * self.model.body_weight
        return p.heel_off <= ph < p.stance and F >= thr

    # ---- inverse kinematics -----------------------------------------------------------------
    def solve_leg(self, q, s, target: pin.SE3, tol=1e-11, maxit=60, strict=True):
        """Hip, knee, ankle, subtalar of leg s so that its calcn has the pose ``target``
        (Levenberg–Marquardt on the SE(3) log error; exact when the pose is reachable). A straight
        knee is a singular start: it is bent a little first, and a failed solve is retried."""
        ik, sg = self.idx[("knee", s)], self.sign[("knee", s)]
        q0 = q.copy()
        if sg * q[ik] < np.deg2rad(2.0):
            q[ik] = sg * np.deg2rad(2.0)
        q, err = self._lm(q, s, target, tol, maxit)
        if err > 1e-8:
            q1 = q0.copy()
            for r in IK_ROLES:
                i = self.idx[(r, s)]
                if i is not None:
                    q1[i] = 0.0
            q1[ik] = sg * np.deg2rad(25.0)
            q2, err2 = self._lm(q1, s, target, tol, 3 * maxit)
            if err2 < err:
                q, err = q2, err2
        if strict and err > 1e-8:
            raise RuntimeError(f"leg IK ({s}) did not converge: error {err:.2e}, "
                               f"pelvis at {q[self.trans_idx]}, foot at {target.translation}")
        self.ik_error = max(getattr(self, "ik_error", 0.0), float(err))
        return q

    def _lm(self, q, s, target, tol, maxit):
        kin = self.kin
        idx = [self.idx[(r, s)] for r in IK_ROLES if self.idx[(r, s)] is not None]
        calcn = self.foot[s]["calcn"]
        lam = 1e-6
        kin.fk(q)
        err = pin.log6(kin.pose(calcn).actInv(target)).vector
        e2 = err @ err
        for it in range(maxit):
            if np.max(np.abs(err)) < tol:
                break
            J = kin.jac(calcn, pin.LOCAL)[:, idx]
            H = J.T @ J
            g = J.T @ err
            while True:
                dq = np.linalg.solve(H + lam * np.diag(np.diag(H) + 1e-9), g)
                qn = q.copy()
                qn[idx] += dq
                # stay on the flexed-knee branch (no hyperextension)
                ik, sg = self.idx[("knee", s)], self.sign[("knee", s)]
                if sg * qn[ik] < 0.0:
                    qn[ik] = 0.0
                kin.fk(qn)
                en = pin.log6(kin.pose(calcn).actInv(target)).vector
                if en @ en < e2:
                    q, err, e2 = qn, en, en @ en
                    lam = max(lam / 10, 1e-12)
                    break
                lam *= 10
                if lam > 1e8:
                    break
            if lam > 1e8:
                break
        return q, float(np.max(np.abs(err)))

    def toe_in_calcn(self, s, mtp):
        """Lowest toe point in the calcn frame for an MTP angle (the chain calcn → toes only)."""
        q = np.zeros(self.n)
        i = self.idx[("mtp", s)]
        if i is not None:
            q[i] = mtp
        self.kin.fk(q)
        P = self.kin.pose(self.foot[s]["calcn"])
        return [P.actInv(self.kin.point(c)) for c in self.foot[s]["names"].get("toe", [])]

    def solve_mtp(self, q, s, calcn_pose: pin.SE3, th):
        """MTP angle: the flat-foot value while the hindfoot is pitched toe up (or flat), else the
        angle that keeps the toe point on the ground."""
        i = self.idx[("mtp", s)]
        if i is None or not self.foot[s]["names"].get("toe"):
            return q
        if th >= 0:
            q[i] = self.mtp0[s]
            return q
        q[i] = self._mtp_for(s, calcn_pose, q[i] if np.isfinite(q[i]) else self.mtp0[s])
        return q

    def _mtp_for(self, s, calcn_pose, x):
        def z(m):
            return min((calcn_pose.act(p))[2] for p in self.toe_in_calcn(s, m))
        for _ in range(40):
            z0 = z(x)
            if abs(z0) < 1e-13:
                break
            dz = (z(x + 1e-7) - z0) / 1e-7
            if abs(dz) < 1e-9:
                break
            x = x - float(np.clip(z0 / dz, -0.3, 0.3))
        return float(x)

    def _mtp0(self):
        self.mtp0 = {}
        for s in ("r", "l"):
            R, p = self.flat_pose(s, 0)
            self.mtp0[s] = (self._mtp_for(s, pin.SE3(R, p), 0.0)
                            if self.idx[("mtp", s)] is not None and self.foot[s]["names"].get("toe")
                            else 0.0)

    def _standing(self):
        """Standing with the legs straight and the heels' soles at z = 0: the COM, and its offset
        from the pelvis origin."""
        q0 = np.zeros(self.n)
        self.kin.fk(q0)
        z_stand = -min(self.kin.point(c.name)[2] for c in self.model.contacts if c.role == "heel")
        q0[self.trans_idx[2]] = self.trans_sign[2] * z_stand
        com_stand = self.kin.com(q0)
        return com_stand, com_stand - np.array([0.0, 0.0, z_stand])

    # ---- pelvis translation (periodic splines of tx − v·t, ty, tz) ----------------------------
    def _balanced_pelvis(self, ts, Fz, cop, cz, D2, offset):
        """The pelvis path whose COM (at height cz) obeys m cz c̈ = (c − p) F_z horizontally
        (periodic, spectral D2), without L̇: the first guess of the fixed-point iteration."""
        om2 = Fz / (self.model.mass * cz)
        Aop = D2 - np.diag(om2)
        dx = np.linalg.solve(Aop, -om2 * (cop[:, 0] - self.v * ts))
        cy = np.linalg.solve(Aop, -om2 * cop[:, 1])
        return np.column_stack([self.v * ts + dx, cy, cz]) - offset

    def _set_pelvis(self, ts, P):
        T = self.T
        x = np.append(ts, T)
        self._pel = []
        for j in range(3):
            y = P[:, j] - (self.v * ts if j == 0 else 0.0)
            self._pel.append(make_interp_spline(x, np.append(y, y[0]), k=5, bc_type="periodic"))

    def pelvis_at(self, t):
        tt = np.mod(t, self.T)
        return np.array([float(self._pel[0](tt)) + self.v * t, float(self._pel[1](tt)),
                         float(self._pel[2](tt))])

    def _base_q(self, t):
        q = self.q_normative(t)
        q[self.trans_idx] = np.multiply(self.trans_sign, self.pelvis_at(t))
        return q

    def _leg_idx(self, s):
        return [self.idx[(r, s)] for r in LEG_ROLES if self.idx[(r, s)] is not None]

    def normative_foot(self, t, s) -> pin.SE3:
        """Calcn pose with the normative angles on the current pelvis path."""
        self.kin.fk(self._base_q(t))
        return pin.SE3(self.kin.pose(self.foot[s]["calcn"]))

    def _stance_mtp(self, t, s, k, guess=None):
        tgt, th = self.foot_target(t, s, k)
        i = self.idx[("mtp", s)]
        if i is None:
            return 0.0
        q = np.zeros(self.n)
        q[i] = self.mtp0[s] if guess is None else guess
        return float(self.solve_mtp(q, s, tgt, th)[i])

    def _stance_solve(self, t, s, k, q, warm):
        ik_idx = [self.idx[(r, s)] for r in IK_ROLES if self.idx[(r, s)] is not None]
        tgt, th = self.foot_target(t, s, k)
        if warm is not None:
            q[ik_idx] = warm
        e0 = getattr(self, "ik_error", 0.0)
        self.ik_error = 0.0
        q = self.solve_leg(q, s, tgt, strict=self.strict)
        if self.ik_error > 1e-7:
            self.ik_fail.append((s, round(float(np.mod(self.phase(t, s), 1.0)), 3), True,
                                 self.ik_error))
        self.ik_error = max(e0, self.ik_error)
        i = self.idx[("mtp", s)]
        if i is not None:
            self._mtp_guess[s] = q[i] = self._stance_mtp(t, s, k, self._mtp_guess.get(s))
        return q


    def _boundary(self, tb, s, k, warm, h=1e-3):
        """Leg coordinates minus normative: value, 1st, 2nd derivative of the (extended) stance k
        at time tb, by a 5-point stencil of exact IK solves continued from ``warm``."""
        idx = self._leg_idx(s)
        ik_idx = [self.idx[(r, s)] for r in IK_ROLES if self.idx[(r, s)] is not None]
        D = []
        w = warm
        for j in (-2, -1, 0, 1, 2):
            t = tb + j * h
            q = self._stance_solve(t, s, k, self._base_q(t), w)
            w = q[ik_idx].copy()
            D.append(q[idx] - self.q_normative(t)[idx])
        D = np.array(D)
        return np.stack([D[2], (D[0] - 8 * D[1] + 8 * D[3] - D[4]) / (12 * h),
                         (-D[0] + 16 * D[1] - 30 * D[2] + 16 * D[3] - D[4]) / (12 * h * h)])

    def grid_q(self, ts):
        """q on the grid times ts (one cycle) for the current pelvis path: stance legs by exact IK
        (each solve continued from the previous one), swing legs normative plus a quintic Hermite
        correction that meets the stance solution (value, velocity, acceleration) at both ends."""
        N = len(ts)
        p = self.p
        Q = np.array([self._base_q(t) for t in ts])
        self.stance_mask = {}
        self._mtp_guess = {}
        self.ik_fail = []
        self.swing_error = 0.0
        for s in ("r", "l"):
            idx = self._leg_idx(s)
            ik_idx = [self.idx[(r, s)] for r in IK_ROLES if self.idx[(r, s)] is not None]
            off = 0.5 if s == "l" else 0.0
            # one stance in absolute time: k = 0, from HS to TO, on the grid's times (mod T)
            t_hs = off * self.T
            t_to = (off + p.stance) * self.T
            n_st = np.nonzero(np.mod(self.phase(ts, s), 1.0) < p.stance)[0]
            tt = t_hs + np.mod(ts[n_st] - t_hs, self.T)  # times within [t_hs, t_hs + T)
            order = np.argsort(tt)
            tt, n_st = tt[order], n_st[order]
            mid = int(np.argmin(np.abs(tt - (t_hs + 0.25 * self.T))))
            sol = {}
            self._mtp_guess.pop(s, None)
            warm = None
            for j in list(range(mid, len(tt))):
                q = self._stance_solve(tt[j], s, 0, self._base_q(tt[j]), warm)
                warm = q[ik_idx].copy()
                sol[j] = q
            warm_to = warm
            warm = sol[mid][ik_idx].copy()
            self._mtp_guess.pop(s, None)
            for j in range(mid - 1, -1, -1):
                q = self._stance_solve(tt[j], s, 0, self._base_q(tt[j]), warm)
                warm = q[ik_idx].copy()
                sol[j] = q
            warm_hs = warm
            mask = np.zeros(N, bool)
            for j, i in enumerate(n_st):
                Q[i, idx] = sol[j][idx]
                mask[i] = True
            self.stance_mask[s] = mask
            # swing: the normative curve plus a quintic Hermite correction that meets the stance
            # solution (value, velocity, acceleration: exact IK solves, 5-point stencils) at toe
            # off and at the next heel strike; C² and bounded by construction
            sw = np.nonzero(~mask)[0]
            if len(sw):
                t_hs1 = t_hs + self.T
                self._mtp_guess.pop(s, None)
                y0 = self._boundary(t_to, s, 0, warm_to)
                self._mtp_guess.pop(s, None)
                y1 = self._boundary(t_hs1, s, 1, warm_hs)
                tsw = t_to + np.mod(ts[sw] - t_to, self.T)
                ik_knee = self.idx[("knee", s)]
                if p.swing_join == "spline":
                    Q[np.ix_(sw, idx)] = self._swing_spline_q(s, idx, t_to, t_hs1, y0, y1,
                                                              tsw - t_to)
                    continue
                if p.swing_join != "offset":
                    raise ValueError(f"swing_join: 'offset' or 'spline', not {p.swing_join!r}")
                for i, t in zip(sw, tsw):
                    Q[i, idx] = self.q_normative(t)[idx] + _swing_correction(
                        t - t_to, t_hs1 - t_to, y0, y1, p.swing_tau_v * self.T,
                        p.swing_tau_a * self.T, p.swing_tau_v_hs * self.T,
                        p.swing_tau_a_hs * self.T)
                    # toe clearance in early swing: extra knee flexion, a C² bump from toe off
                    x = np.clip((t - t_to) / (p.swing_lift_span * self.T), 0.0, 1.0)
                    Q[i, ik_knee] += (self.sign[("knee", s)] * np.deg2rad(p.swing_knee_lift)
                                      * 64.0 * x ** 3 * (1 - x) ** 3)
        return Q

    def _swing_target(self, s, idx, t_to, t):
        """The swing leg's coordinates ``idx`` at time t: normative plus the knee lift."""
        p = self.p
        y = self.q_normative(t)[idx]
        x = np.clip((t - t_to) / (p.swing_lift_span * self.T), 0.0, 1.0)
        j = idx.index(self.idx[("knee", s)])
        y[j] += self.sign[("knee", s)] * np.deg2rad(p.swing_knee_lift) * 64.0 * x ** 3 * (1 - x) ** 3
        return y

    def _swing_spline_q(self, s, idx, t_to, t_hs1, y0, y1, s_eval):
        """Swing coordinates ``idx`` at s_eval (s after toe off) by :func:`_swing_spline`; y0, y1:
        the stance offsets from normative (value, velocity, acceleration) at toe off and at the
        next heel strike."""
        p = self.p
        h = t_hs1 - t_to
        nodes, _ = swing_spline_nodes(h, p.swing_intervals)
        target = np.array([self._swing_target(s, idx, t_to, t_to + x) for x in nodes])
        if p.swing_value_offset:  # plus the stance value offsets, joined by a quintic step
            S = _smoothstep(nodes / h)[:, None]
            target += (1 - S) * y0[0] + S * y1[0]
        d0 = np.stack([self.q_normative(t_to, nu)[idx] for nu in range(3)]) + y0
        d1 = np.stack([self.q_normative(t_hs1, nu)[idx] for nu in range(3)]) + y1
        w = (2 * np.pi * p.swing_cutoff) ** (2 * p.swing_order)
        clear = None
        if p.swing_clearance:
            pts = [c.name for c in self.model.contacts if c.foot == s]
            base = [self._base_q(t_to + x) for x in nodes]

            def clear(Y):
                z = np.zeros((len(nodes), len(pts)))
                Gz = np.zeros((len(nodes), len(pts), len(idx)))
                for i, q in enumerate(base):
                    q = q.copy()
                    q[idx] = Y[i]
                    self.kin.fk(q)
                    for j, c in enumerate(pts):
                        z[i, j] = self.kin.point(c)[2]
                        Gz[i, j] = self.kin.jac("pt:" + c, pin.LOCAL_WORLD_ALIGNED)[2, idx]
                return z, Gz
        spl, _ = _swing_spline(h, nodes, target, d0, d1, w, p.swing_intervals, p.swing_order,
                               clear)
        return spl(s_eval)

    def fit(self, ts, Q):
        """Periodic quintic splines of q (pelvis_tx as v·t + periodic part)."""
        T = self.T
        x = np.append(ts, T)
        Y = Q.copy()
        Y[:, self.trans_idx[0]] -= self.trans_sign[0] * self.v * ts
        Y = np.vstack([Y, Y[:1]])
        self.spline = make_interp_spline(x, Y, k=5, bc_type="periodic")

    def evaluate(self, t):
        """q, q̇, q̈ at time(s) t (exact derivatives of the splines, or of the series)."""
        if self.series is not None:
            return self.series.evaluate(t)
        t = np.atleast_1d(np.asarray(t, float))
        tt = np.mod(t, self.T)
        q, qd, qdd = self.spline(tt), self.spline(tt, 1), self.spline(tt, 2)
        j = self.trans_idx[0]
        q[:, j] += self.trans_sign[0] * self.v * t
        qd[:, j] += self.trans_sign[0] * self.v
        return q, qd, qdd

    # ---- COM path from the designed GRF -----------------------------------------------------------
    def com_and_hdot(self, ts):
        pm, data, cm = self.kin.pm, self.kin.data, self.kin.cm
        q, qd, qdd = self.evaluate(ts)
        C = np.zeros((len(ts), 3))
        H = np.zeros((len(ts), 3))
        for i in range(len(ts)):
            qf, vf, af, T = cm.full(q[i], qd[i])
            pin.computeCentroidalMomentumTimeVariation(pm, data, qf, vf, T @ qdd[i] + af)
            C[i] = data.com[0]
            H[i] = data.dhg.angular
        return C, H

    # ---- kinematics first: pelvis height from the normative angles ---------------------------
    def _ls_pose(self, t, legs, q, warm, maxit=80, rho=1.0e8):
        """Pelvis height and stance-leg angles at time t: the height at which the loaded legs'
        angles are nearest (weighted least squares, leg weights ``legs`` = {side: weight}) to the
        normative ones while each loaded calcn has its rocker pose (the stance that t is in).
        Levenberg–Marquardt on [√ρ·log6(pose⁻¹·target) per foot; √(w·w_j)·(θ_j − θ_n,j)] over
        (θ_r, θ_l, z); the poses are then made exact by the leg IK at that height."""
        jz = self.trans_idx[2]
        qn_all = self.q_normative(t)
        parts = []
        for s, wl in legs.items():
            ik_idx = [self.idx[(r, s)] for r in IK_ROLES if self.idx[(r, s)] is not None]
            wts = np.array([w for r, w in zip(IK_ROLES, self.p.height_weights)
                            if self.idx[(r, s)] is not None])
            k, _ = self.stance_index(t, s)
            tgt, _ = self.foot_target(t, s, k)
            ik, sg = self.idx[("knee", s)], self.sign[("knee", s)]
            q[ik_idx] = warm[s] if warm.get(s) is not None else qn_all[ik_idx]
            if sg * q[ik] < np.deg2rad(2.0):
                q[ik] = sg * np.deg2rad(2.0)
            parts.append((s, ik_idx, np.sqrt(wl * wts), tgt, ik, sg, k))
        var = [i for _, ik_idx, *_ in parts for i in ik_idx] + [jz]
        col = {i: c for c, i in enumerate(var)}
        sr = np.sqrt(rho)

        def resid(x):
            self.kin.fk(x)
            r = []
            for s, ik_idx, sw, tgt, *_ in parts:
                r.append(sr * pin.log6(self.kin.pose(self.foot[s]["calcn"]).actInv(tgt)).vector)
                r.append(-sw * (x[ik_idx] - qn_all[ik_idx]))
            return np.concatenate(r)

        def jac():
            rows = []
            for s, ik_idx, sw, *_ in parts:
                J = self.kin.jac(self.foot[s]["calcn"], pin.LOCAL)
                Jv = np.zeros((6, len(var)))
                Jv[:, [col[i] for i in ik_idx]] = J[:, ik_idx]
                Jv[:, -1] = J[:, jz]
                rows.append(sr * Jv)
                D = np.zeros((len(ik_idx), len(var)))
                D[np.arange(len(ik_idx)), [col[i] for i in ik_idx]] = sw
                rows.append(D)
            return np.vstack(rows)

        r = resid(q)
        c = r @ r
        lam = 1e-8
        for _ in range(maxit):
            A = jac()
            H = A.T @ A
            g = A.T @ r
            done = False
            while True:
                dx = np.linalg.solve(H + lam * np.diag(np.diag(H) + 1e-12), g)
                qt = q.copy()
                qt[var] += dx
                for _s, _i, _w, _t, ik, sg, _k in parts:
                    if sg * qt[ik] < 0.0:
                        qt[ik] = 0.0
                rn = resid(qt)
                if rn @ rn < c:
                    q, r, c = qt, rn, rn @ rn
                    lam = max(lam / 10, 1e-14)
                    done = np.max(np.abs(dx)) < 1e-11
                    break
                lam *= 10
                if lam > 1e6:
                    done = True
                    break
            if done:
                break
            self.kin.fk(q)
        e0 = getattr(self, "ik_error", 0.0)
        for s, ik_idx, _w, tgt, ik, sg, k in parts:
            self.ik_error = 0.0
            q = self.solve_leg(q, s, tgt, strict=self.strict)
            if self.ik_error > 1e-7:
                self.ik_fail.append((s, round(float(np.mod(self.phase(t, s), 1.0)), 3), True,
                                     self.ik_error))
            e0 = max(e0, self.ik_error)
        self.ik_error = e0
        return q

    def stance_heights(self, ts):
        """Pelvis height on the grid (:meth:`_ls_pose`): in single support the height at which
        the stance leg's angles are nearest to normative; in double support both feet are held
        and the two legs' deviations are weighted by a quintic smooth step from the trailing leg
        (weight 1 at the leading foot's heel strike) to the leading one (at the trailing foot's
        toe off), so the height is C² through the change of support."""
        p = self.p
        jz = self.trans_idx[2]
        ds = (p.stance - 0.5) * self.T  # double-support duration
        out = np.zeros(len(ts))
        warm = {"r": None, "l": None}
        # in time order from mid single support (0.3 of the cycle) round the cycle, each solve
        # continued from the previous one of the same leg
        i0 = int(np.argmin(np.abs(ts - 0.3 * self.T)))
        for i in np.roll(np.arange(len(ts)), -i0):
            t = ts[i]
            on = [s for s in ("r", "l") if np.mod(self.phase(t, s), 1.0) <= p.stance + 1e-12]
            if len(on) == 2:
                lead = min(on, key=lambda s_: np.mod(self.phase(t, s_), 1.0))
                trail = "l" if lead == "r" else "r"
                w = float(_smoothstep(np.mod(self.phase(t, lead), 1.0) * self.T / ds))
                legs = {trail: 1.0 - w, lead: w}
            else:
                legs = {on[0]: 1.0}
            for s in ("r", "l"):
                if s not in on:
                    warm[s] = None
            q = self._base_q(t)
            q = self._ls_pose(t, legs, q, warm)
            for s in on:
                ik_idx = [self.idx[(r, s)] for r in IK_ROLES if self.idx[(r, s)] is not None]
                warm[s] = q[ik_idx].copy()
            out[i] = self.trans_sign[2] * q[jz]
        return out

    def _heights(self, ts):
        z = self.stance_heights(ts)
        k = self.p.height_harmonics
        if k:
            Z = np.fft.rfft(z)
            Z[k + 1:] = 0.0
            z = np.fft.irfft(Z, len(z))
        z = z - self.p.height_drop
        return z + getattr(self, "_z_corr", 0.0)

    def _build_kinematics(self, verbose: bool = False, strict: bool = True):
        p, T, m = self.p, self.T, self.model
        N = p.grid
        ts = np.arange(N) * T / N
        self.ts = ts
        self._mtp0()
        self._mtp_guess = {}
        self.ik_fail = []
        com_stand, offset = self._standing()
        wf = 2 * np.pi * np.fft.fftfreq(N, T / N)
        D2 = np.real(np.fft.ifft(-(wf ** 2)[:, None] * np.fft.fft(np.eye(N), axis=0), axis=0))
        # first guess: the designed GRF's COP, the standing height less 3 cm
        self._fz_total = None
        Fz = np.zeros(N)
        cop = np.zeros((N, 2))
        for i, t in enumerate(ts):
            Fz[i], cop[i] = self.cop(t)
        P = self._balanced_pelvis(ts, Fz, cop, np.full(N, com_stand[2] - 0.03), D2, offset)
        self._set_pelvis(ts, P)
        self.history = []
        self.strict = False
        self._z_corr = np.zeros(N)
        for it in range(p.iterations):
            self.ik_error = 0.0
            z = self._heights(ts)
            dz = float(np.max(np.abs(z - P[:, 2])))
            P[:, 2] = z
            self._set_pelvis(ts, P)
            Q = self.grid_q(ts)
            self.fit(ts, Q)
            C, H = self.com_and_hdot(ts)
            if p.com_harmonics:
                # the pelvis corrected so that the COM height keeps its first harmonics only
                Zc = np.fft.rfft(C[:, 2])
                Zc[p.com_harmonics + 1:] = 0.0
                self._z_corr = self._z_corr + (np.fft.irfft(Zc, N) - C[:, 2])
            Fz = m.mass * (m.g + D2 @ C[:, 2])
            self.Fz_design = Fz
            x = np.append(ts, T)
            self._fz_total = make_interp_spline(x, np.append(Fz, Fz[0]), k=5, bc_type="periodic")
            cop = np.zeros((N, 2))
            for i, t in enumerate(ts):
                _, cop[i] = self.cop(t)
            cz = C[:, 2]
            # (bounded: an early pass's swing legs may be far from the final ones)
            om2 = np.clip(Fz, 0.0, 3.0 * m.body_weight) / (m.mass * cz)
            Aop = D2 - np.diag(om2)
            dx = np.linalg.solve(Aop, -om2 * (cop[:, 0] - self.v * ts) - H[:, 1] / (m.mass * cz))
            cy = np.linalg.solve(Aop, -om2 * cop[:, 1] + H[:, 0] / (m.mass * cz))
            target = np.column_stack([self.v * ts + dx, cy])
            err = target - C[:, :2]
            P[:, :2] += err
            self._set_pelvis(ts, P)
            e = float(np.max(np.abs(err)))
            kmin = min(np.min(self.sign[("knee", s)] * Q[self.stance_mask[s], self.idx[("knee", s)]])
                       for s in ("r", "l"))
            self.history.append((e, float(np.rad2deg(kmin)), dz))
            if verbose:
                bw = m.body_weight
                print(f"iteration {it}: |COM − target| xy {e:.1e} m, height change {dz:.1e} m, "
                      f"GRF {Fz.min() / bw:.2f}–{Fz.max() / bw:.2f} BW, min stance knee "
                      f"{np.rad2deg(kmin):.1f}°, IK error {self.ik_error:.1e}")
            if e < 1e-6 and dz < 1e-7:
                break
        self.strict = strict
        z = self._heights(ts)
        P[:, 2] = z
        self._set_pelvis(ts, P)
        Q = self.grid_q(ts)
        self.fit(ts, Q)
        C, _ = self.com_and_hdot(ts)
        Fz = m.mass * (m.g + D2 @ C[:, 2])
        self.Fz_design = Fz
        self._fz_total = make_interp_spline(np.append(ts, T), np.append(Fz, Fz[0]), k=5,
                                            bc_type="periodic")
        self.Q = Q
        self.com_target = C
        return self

    def _build_optimized(self, path=None):
        """The optimized construction: the kinematics are the stored Fourier series (every
        coordinate over the cycle, gait_support.walk_series); the loaded point sets follow this
        design's schedule, the forces the same static optimization as the other constructions."""
        from .walk_series import DATA_FILE, FourierWalk, WalkSeriesError
        path = DATA_FILE if path is None else path
        fw = FourierWalk.load(path, self.model.coordinates)
        j = self.trans_idx[0]
        if abs(fw.T - self.T) > 1e-9 or abs(fw.r[j] - self.trans_sign[0] * self.v) > 1e-9:
            raise WalkSeriesError(f"{path}: field 'period' {fw.T:g} s and pelvis_tx 'rate' "
                                  f"{fw.r[j]:g} m/s are this walk's only (asked for a cycle of "
                                  f"{self.T:g} s at {self.v:g} m/s)")
        for k, v in fw.parameters.items():
            if getattr(self.p, k, None) != v:
                raise WalkSeriesError(f"{path}: field 'walk_parameters.{k}' is {v!r}, the walk "
                                      f"asked for {getattr(self.p, k, None)!r} (the series hold "
                                      f"only for the schedule they were optimized with)")
        N = self.p.grid
        self.ts = np.arange(N) * self.T / N
        self._mtp0()
        self.series = fw
        self.Q = fw.evaluate(self.ts)[0]
        return self

    def build(self, verbose: bool = False, strict: bool = True):
        p, T, m = self.p, self.T, self.model
        if p.construction == "kinematics":
            return self._build_kinematics(verbose, strict)
        if p.construction == "optimized":
            return self._build_optimized()
        if p.construction != "grf":
            raise ValueError(f"construction: {', '.join(map(repr, CONSTRUCTIONS))}, not "
                             f"{p.construction!r}")
        N = p.grid
        ts = np.arange(N) * T / N
        self.ts = ts
        self._mtp0()
        com_stand, offset = self._standing()
        self.h0 = com_stand[2] - 0.05
        # designed vertical GRF and COP on the grid
        Fz = np.zeros(N)
        cop = np.zeros((N, 2))
        for i, t in enumerate(ts):
            Fz[i], cop[i] = self.cop(t)
        self.Fz_design = Fz
        acc = Fz / m.mass - m.g
        acc -= acc.mean()
        w = 2 * np.pi * np.fft.rfftfreq(N, T / N)
        A = np.fft.rfft(acc)
        Z = np.zeros_like(A)
        Z[1:] = -A[1:] / w[1:] ** 2
        zeta = np.fft.irfft(Z, N)
        # spectral second derivative (periodic)
        wf = 2 * np.pi * np.fft.fftfreq(N, T / N)
        D2 = np.real(np.fft.ifft(-(wf ** 2)[:, None] * np.fft.fft(np.eye(N), axis=0), axis=0))
        # first guess of the pelvis path: the COM path without L̇, at the standing COM offset
        cz = self.h0 + zeta
        P = self._balanced_pelvis(ts, Fz, cop, cz, D2, offset)
        self._set_pelvis(ts, P)
        self.history = []
        self.strict = False
        use_hdot = False
        for it in range(p.iterations):
            self.ik_error = 0.0
            Q = self.grid_q(ts)
            self.fit(ts, Q)
            C, H = self.com_and_hdot(ts)
            if not use_hdot:
                H = np.zeros_like(H)
            cz = self.h0 + zeta
            om2 = Fz / (m.mass * cz)
            Aop = D2 - np.diag(om2)
            dx = np.linalg.solve(Aop, -om2 * (cop[:, 0] - self.v * ts) - H[:, 1] / (m.mass * cz))
            cy = np.linalg.solve(Aop, -om2 * cop[:, 1] + H[:, 0] / (m.mass * cz))
            target = np.column_stack([self.v * ts + dx, cy, cz])
            err = target - C
            P = P + err
            # mean height: the stance knee straightens to min_knee_flexion at most
            kmin = np.inf
            for s in ("r", "l"):
                ik = self.idx[("knee", s)]
                kmin = min(kmin, np.min(self.sign[("knee", s)] * Q[self.stance_mask[s], ik]))
            l = 0.42
            if it >= p.height_iterations:
                dh = 0.0
            elif self.ik_error > 1e-7:  # a stance foot out of reach: lower the body first
                dh = -min(0.02, max(0.002, self.ik_error))
            else:
                dh = 2 * l * (np.cos(np.deg2rad(p.min_knee_flexion) / 2) - np.cos(kmin / 2))
                dh *= 0.7
            self.h0 += dh
            P[:, 2] += dh
            self._set_pelvis(ts, P)
            e = np.max(np.abs(err), axis=0)
            self.history.append((float(e.max()), float(np.rad2deg(kmin)), float(dh)))
            if verbose:
                print(f"iteration {it}: |COM − target| x {e[0]:.1e} y {e[1]:.1e} z {e[2]:.1e} m, "
                      f"min stance knee {np.rad2deg(kmin):.2f}°, height step {dh:+.4f} m, "
                      f"IK error {self.ik_error:.1e} (swing {self.swing_error:.1e}), L̇ {'on' if use_hdot else 'off'}")
                if self.ik_fail:
                    ph = sorted({(f[0], f[1], f[2]) for f in self.ik_fail})
                    print("   out of reach:", ph[:3], "...", ph[-3:], len(ph))
            if it + 1 >= p.height_iterations // 2:
                use_hdot = True
            if use_hdot and e.max() < 1e-6 and dh == 0.0:
                break
        self.strict = strict
        Q = self.grid_q(ts)
        self.fit(ts, Q)
        self.Q = Q
        self.com_target = target
        return self


# --------------------------------------------------------------------------------------------
# Forces per frame: static optimization with contact forces (bounded least squares)
# --------------------------------------------------------------------------------------------
def muscle_weights(model: Model, kind: str = "strength") -> np.ndarray:
    """Per-muscle weights w_i of the activation cost Σ w_i (F_i/F_max,i)², mean 1 over the muscles.

    "strength" (the default): w_i ∝ F_max,i, so the cost is Σ F_i²/F_max,i ∝ Σ PCSA_i σ_i² (the
    squared fibre stress summed over the muscles' cross-sections, F_max ∝ PCSA). Why: the plain
    Σ a_i² counts every *actuator* once, so its answer depends on how a model divides muscles into
    actuators — a muscle split into n equal parts costs n times as much at the same activation.
    This model lumps the vasti into one actuator of 4530 N and soleus into one of 2839 N, but
    splits gastrocnemius into two heads (1113 + 488 N) and gluteus maximus into three parts; the
    seed's 54-muscle model divided them otherwise. Σ F_max,i a_i² is the same however a muscle is
    divided (the parts' F_max add up), and for muscles sharing one joint it makes the forces
    proportional to F_max · moment arm (the plain criterion: to F_max² · moment arm, which favours
    the largest actuators quadratically). On the bundled walk it moves soleus/gastrocnemius
    support over late stance from 5.3 to 2.5 (8.6 to 4.0 at 1.3 m/s).

    "volume": w_i ∝ F_max,i · l_opt,i, the muscle's fibre volume (PCSA ∝ F_max times optimal fibre
    length), so the cost is a volume-weighted sum of squared activations. Metabolic rate scales
    with the active muscle volume; the seed's forces came from dynamic optimization of metabolic
    energy, and a volume-weighted activation cost is the static criterion closest to it. It also
    makes long-fibred muscles cost more per unit activation than short-fibred pennate ones of the
    same strength. Muscles without an optimal fibre length get the mean weight. "none": w_i = 1."""
    nm = len(model.muscles)
    if kind == "none":
        return np.ones(nm)
    if kind == "strength":
        v = np.array([m.max_isometric_force for m in model.muscles], float)
    elif kind == "volume":
        v = np.array([m.max_isometric_force * m.optimal_fiber_length for m in model.muscles],
                     float)
    else:
        raise ValueError(f"muscle_weighting: 'strength', 'volume' or 'none', not {kind!r}")
    ok = np.isfinite(v) & (v > 0)
    if not ok.any():
        return np.ones(nm)
    v[~ok] = v[ok].mean()
    return v / v.mean()


class ForceSolver:
    """Muscle, contact and actuator forces of one frame that satisfy the equations of motion.

    Unknowns u = F/F_max ∈ [0, 1] and v = β/BW ≥ 0 (f_i = f_min e_z + BW Σ_k v_ik e_k, e_k the
    edges of an 8-sided pyramid inscribed in the friction cone); the actuators take each
    coordinate's remainder r_j, cost Σ_j c_j r_j² with c_j from the actuators' reference torques.
    """

    def __init__(self, model: Model, kin: _Kin, params: WalkParameters):
        self.model, self.kin, self.p = model, kin, params
        self.paths = MusclePaths(model)
        self.Fmax = np.array([mu.max_isometric_force for mu in model.muscles], float)
        self.w_muscle = muscle_weights(model, params.muscle_weighting)
        BW = model.body_weight
        mu = params.mu if params.mu is not None else model.spring.mu
        ang = np.arange(8) * np.pi / 4
        self.E = np.column_stack([mu * np.cos(ang), mu * np.sin(ang), np.ones(8)]).T  # 3 × 8
        self.f_min = params.f_min * BW
        # actuator costs per coordinate
        n = model.n
        self.act_coord = np.array([model.coordinate_index[a.coordinate] for a in model.actuators],
                                  int)
        ref = np.array([params.residual_ref * BW if a.kind == "residual" else params.reserve_ref
                        for a in model.actuators], float)
        w = np.array([params.residual_weight if a.kind == "residual" else params.reserve_weight
                      for a in model.actuators], float)
        self.act_share_num = ref ** 2 / w
        den = np.zeros(n)
        np.add.at(den, self.act_coord, self.act_share_num)
        self.den = den
        self.has_act = den > 0
        self.c = np.where(self.has_act, 1.0 / np.where(den > 0, den, 1.0), params.hard_weight)
        self.ligament_torque = LigamentTorques(model.ligaments, model.coordinate_index, n)

    def dynamics(self, q, qd, qdd):
        """M q̈ + h − τ_lig (model coordinates), R = −∂l/∂q, and the kinematics for contacts."""
        pm, data, cm = self.kin.pm, self.kin.data, self.model.coordinate_map
        qf, vf, af, T = cm.full(q, qd)
        pin.forwardKinematics(pm, data, qf, vf)
        pin.computeJointJacobians(pm, data, qf)
        pin.updateFramePlacements(pm, data)
        H = np.array([Mi.homogeneous for Mi in data.oMi])
        rot, trans = H[:, :3, :3], H[:, :3, 3]
        _, dldq = self.paths.evaluate(data, rot, trans, data.J, q)
        R = -(dldq @ T).T
        M = pin.crba(pm, data, qf)
        M = np.triu(M) + np.triu(M, 1).T
        h = pin.nonLinearEffects(pm, data, qf, vf)
        b = T.T @ (M @ (T @ qdd + af) + h) - self.ligament_torque(q, qd)
        self.T = T
        return b, R

    def contact_jacobian(self, name):
        J = pin.getFrameJacobian(self.kin.pm, self.kin.data, self.kin.fid["pt:" + name],
                                 pin.LOCAL_WORLD_ALIGNED)[:3]
        return J @ self.T

    def solve(self, q, qd, qdd, loaded: list[str]):
        m, p = self.model, self.p
        BW = m.body_weight
        b, R = self.dynamics(q, qd, qdd)
        n, nm = m.n, len(m.muscles)
        Jc = [self.contact_jacobian(c) for c in loaded]
        nb = 8 * len(loaded)
        G = np.zeros((n, nb))
        b0 = b.copy()
        for i, J in enumerate(Jc):
            G[:, 8 * i:8 * i + 8] = J.T @ self.E * BW
            b0 -= J.T @ np.array([0.0, 0.0, self.f_min])
        sc = np.sqrt(self.c)
        A = np.zeros((nm + n + nb, nm + nb))
        A[:nm, :nm] = np.diag(np.sqrt(self.w_muscle))
        A[nm:nm + n, :nm] = sc[:, None] * (R * self.Fmax[None, :])
        A[nm:nm + n, nm:] = sc[:, None] * G
        A[nm + n:, nm:] = np.sqrt(p.contact_weight) * np.eye(nb)
        y = np.zeros(nm + n + nb)
        y[nm:nm + n] = sc * b0
        lb = np.zeros(nm + nb)
        ub = np.concatenate([np.ones(nm), np.full(nb, np.inf)])
        res = lsq_linear(A, y, bounds=(lb, ub), method="bvls", tol=1e-12, lsmr_tol=None,
                         max_iter=2000)
        x = np.clip(res.x, lb, ub)
        if p.muscle_cost_power != 2:
            # Σ w_i a_i^p by iteratively reweighted least squares: weights (p/2)·a^(p-2) of the
            # previous solution make the quadratic problem's stationary point the p-power one's
            pw = p.muscle_cost_power
            a = x[:nm].copy()
            for _ in range(p.muscle_cost_iterations):
                wk = self.w_muscle * (pw / 2.0) * np.maximum(a, 1e-3) ** (pw - 2)
                A[:nm, :nm] = np.diag(np.sqrt(wk))
                res = lsq_linear(A, y, bounds=(lb, ub), method="bvls", tol=1e-12,
                                 lsmr_tol=None, max_iter=2000)
                xn = np.clip(res.x, lb, ub)
                a_new = 0.5 * (a + xn[:nm])
                x = xn
                if np.max(np.abs(a_new - a)) < 1e-4:
                    break
                a = a_new
            A[:nm, :nm] = np.diag(np.sqrt(self.w_muscle))
        F = self.Fmax * x[:nm]
        fc = np.zeros((len(loaded), 3))
        for i in range(len(loaded)):
            fc[i] = np.array([0.0, 0.0, self.f_min]) + self.E @ x[nm + 8 * i:nm + 8 * i + 8] * BW
        r = b - R @ F
        for i, J in enumerate(Jc):
            r -= J.T @ fc[i]
        # the actuators take each coordinate's remainder (shares by their costs)
        tau_a = np.zeros(len(m.actuators))
        if len(m.actuators):
            tau_a = r[self.act_coord] * self.act_share_num / self.den[self.act_coord]
        violation = np.where(self.has_act, 0.0, r)
        return F, fc, tau_a, violation, res.status


# --------------------------------------------------------------------------------------------
# The walk
# --------------------------------------------------------------------------------------------
def _default_window(params: WalkParameters):
    """(start, end) times: one gait cycle from the right heel strike, extended so that each
    foot's whole stance (HS → FF → HO → TO) is inside."""
    T = params.cycle_time
    return -0.02 * T, (0.5 + params.stance + 0.02) * T


#: the kinematics construction's settings (an experiment, not the bundled walk: see the module
#: docstring): 1.1 m/s at 109 steps/min (0.605 m steps), the pelvis tilted 2° posteriorly (both
#: feet reach the ground in double support), the normative foot pitch (no designed heel rise; the
#: heel rise up to 55°), 6° more knee flexion in loading response, the pelvis height cut to its
#: first 4 harmonics and lowered 12 mm (the legs must still reach it), the COM height kept to its
#: first 10 harmonics by sub-millimetre pelvis corrections
KINEMATICS_PRESET = dict(construction="kinematics", speed=1.1, pelvis_tilt_offset=-2.0,
                         heel_rise_span=0.0, max_heel_rise=55.0, knee_loading_extra=6.0,
                         height_harmonics=4, height_drop=0.012, com_harmonics=10)


#: the constructions, the bundled walk's first
CONSTRUCTIONS = ("optimized", "grf", "kinematics")

#: the optimized construction's settings: the schedule its series were optimized with (the
#: series file records it, :meth:`WalkDesign._build_optimized` checks it): the forefoot takes
#: load from foot flat as the centre of pressure moves there (``met_share`` "cop")
OPTIMIZED_PRESET = dict(construction="optimized", met_share="cop")


def walk_parameters(construction: str = "optimized",
                    speed: float | None = None) -> WalkParameters:
    """The default parameters of a construction ("optimized": the bundled walk, its kinematics
    stored (1.1 m/s only); "grf"; "kinematics": :data:`KINEMATICS_PRESET`), with the speed (m/s)
    if given."""
    if construction == "optimized":
        p = WalkParameters(**OPTIMIZED_PRESET)
    elif construction == "grf":
        p = WalkParameters()
    elif construction == "kinematics":
        p = WalkParameters(**KINEMATICS_PRESET)
    else:
        raise ValueError(f"construction: {', '.join(map(repr, CONSTRUCTIONS))}, not "
                         f"{construction!r}")
    return p if speed is None else replace(p, speed=float(speed))


def simulate_walk(model: Model | None = None, duration: float | None = None, rate: float = 200.0,
                  speed: float | None = None, params: WalkParameters | None = None,
                  verbose: bool = False, design: WalkDesign | None = None,
                  construction: str = "optimized") -> list[GaitState]:
    """Simulate normal walking on ``model`` (default: the embedded default model).

    duration: s of states (default: one gait cycle extended so each foot's whole stance is in,
    ~1.25 s); rate: Hz; speed: m/s (default: the construction's, 1.1 for all three; the
    optimized walk has no other); construction: "optimized", "grf" or "kinematics" (see the
    module docstring; ignored when ``params`` is given). The states start at the instant just
    before right heel strike, time 0.
    """
    if model is None:
        from .model import load_model
        model = load_model("default")
    p = params if params is not None else walk_parameters(construction, speed)
    t_start, t_end = _default_window(p)
    if duration is not None:
        t_end = t_start + float(duration)
    d = design or WalkDesign(model, p).build(verbose=verbose)
    solver = ForceSolver(model, d.kin, p)
    nfr = int(np.floor((t_end - t_start) * rate + 1e-9)) + 1
    times = t_start + np.arange(nfr) / rate
    q, qd, qdd = d.evaluate(times)
    names = model.contact_names
    feet = tuple(c.foot for c in model.contacts)
    roles = {c.name: c.role for c in model.contacts}
    states = []
    for i, t in enumerate(times):
        loaded = []
        for s in ("r", "l"):
            heel, met, _, _ = d.loaded_sets(t, s)
            toe = d.toe_loaded(t, s)
            for c in model.contacts:
                if c.foot == s and ((roles[c.name] == "heel" and heel)
                                    or (roles[c.name] == "met" and met)
                                    or (roles[c.name] == "toe" and toe)):
                    loaded.append(c.name)
        F, fc, tau_a, viol, status = solver.solve(q[i], qd[i], qdd[i], loaded)
        forces = np.zeros((len(names), 3))
        for c, f in zip(loaded, fc):
            forces[names.index(c)] = f
        d.kin.fk(q[i])
        pos = np.array([d.kin.point(c) for c in names])
        states.append(GaitState(
            time=float(t - t_start), coordinate_names=model.coordinates, q=q[i], qd=qd[i],
            qdd=qdd[i], muscle_names=model.muscle_names, muscle_forces=F,
            actuator_names=model.actuator_names, actuator_forces=tau_a, contact_names=names,
            contact_feet=feet, contact_positions=pos, contact_forces=forces,
            model=model.name, body_weight=model.body_weight))
    return states


def main_simulate(output_path, duration: float | None = None, rate: float = 200.0,
                  speed: float | None = None, model=None, verbose: bool = True,
                  construction: str = "optimized") -> list[GaitState]:
    """``gait-support simulate --output bags/<name>.mcap [--construction grf]``: simulate
    the walk and write its states (MCAP through :func:`gait_support.bag.write_states`; ``.npz``
    for a path ending in .npz)."""
    import os
    import sys
    t0 = _time.perf_counter()
    states = simulate_walk(model, duration=duration, rate=rate, speed=speed, verbose=False,
                           construction=construction)
    d = os.path.dirname(str(output_path))
    if d:
        os.makedirs(d, exist_ok=True)
    if str(output_path).endswith(".npz"):
        save_npz(output_path, states)
    else:
        from .bag import write_states
        write_states(output_path, states)
    if verbose:
        s = summarize(states)
        print(f"{output_path}: {len(states)} states, {states[-1].time:.3f} s at {rate:g} Hz, "
              f"{time_text(_time.perf_counter() - t0)}; GRF peaks {s['peak1']:.2f}/{s['peak2']:.2f} "
              f"BW, valley {s['valley']:.2f} BW; residual RMS {100 * s['residual_rms_bw']:.2f} % BW",
              file=sys.stderr)
    return states


def time_text(sec: float) -> str:
    return f"{sec:.1f} s"


def save_npz(path, states: list[GaitState]):
    st0 = states[0]
    np.savez_compressed(
        path, time=np.array([s.time for s in states]), q=np.array([s.q for s in states]),
        qd=np.array([s.qd for s in states]), qdd=np.array([s.qdd for s in states]),
        muscle_forces=np.array([s.muscle_forces for s in states]),
        actuator_forces=np.array([s.actuator_forces for s in states]),
        contact_positions=np.array([s.contact_positions for s in states]),
        contact_forces=np.array([s.contact_forces for s in states]),
        coordinate_names=np.array(st0.coordinate_names), muscle_names=np.array(st0.muscle_names),
        actuator_names=np.array(st0.actuator_names), contact_names=np.array(st0.contact_names),
        contact_feet=np.array(st0.contact_feet), model=st0.model, body_weight=st0.body_weight)


def summarize(states: list[GaitState], model: Model | None = None) -> dict:
    """GRF peaks and valley of the right foot's stance (BW), pelvis residual RMS (BW)."""
    BW = states[0].body_weight
    feet = np.array(states[0].contact_feet)
    fr = np.array([s.contact_forces[feet == "r", 2].sum() for s in states]) / BW
    on = np.nonzero(fr > 0)[0]
    # the first complete right stance
    seg = on[np.concatenate([[True], np.diff(on) == 1])] if len(on) else on
    runs = np.split(on, np.nonzero(np.diff(on) > 1)[0] + 1) if len(on) else []
    run = max(runs, key=len) if runs else np.array([], int)
    f = fr[run]
    n = len(f)
    out = {"peak1": float("nan"), "peak2": float("nan"), "valley": float("nan")}
    if n > 10:
        a, b = int(0.1 * n), int(0.9 * n)
        half = n // 2
        out["peak1"] = float(f[:half].max())
        out["peak2"] = float(f[half:].max())
        i1, i2 = int(np.argmax(f[:half])), half + int(np.argmax(f[half:]))
        out["valley"] = float(f[i1:i2 + 1].min())
    names = states[0].actuator_names
    res = np.array([s.actuator_forces for s in states])
    ri = [i for i, n_ in enumerate(names) if n_.endswith("_residual")]
    out["residual_rms_bw"] = float(np.sqrt(np.mean(res[:, ri] ** 2))) / BW if ri else 0.0
    return out
