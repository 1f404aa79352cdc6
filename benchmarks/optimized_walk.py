"""Issue 9: the walk's kinematics chosen by one optimization over the whole cycle instead of by
construction. Since the ninth session its solution is the bundled walk: ``--walk-out`` writes the
Fourier series that ``gait-support simulate`` (construction "optimized") reads, and the package
uses nothing else from this script. The bundled series were made by

    PYTHONPATH=. .venv/bin/python benchmarks/optimized_walk.py --heel-back -0.03 --direct \
        --x-out X7.npy                                                          # ~80 s
    O="--w fx=20 --w fy=20 --cop-lead 0.045 --fx-peak 0.08 --fx-peak-at 0.12 --fx-split 0.45"
    PYTHONPATH=. .venv/bin/python benchmarks/optimized_walk.py $O --direct --init-x X7.npy \
        --x-out X9.npy                                                          # ~45 s
    PYTHONPATH=. .venv/bin/python benchmarks/optimized_walk.py $O --direct --init-x X9.npy \
        --set met_share=cop --walk-out gait_support/data/optimized_walk.json  # ~55 s

(10 of 10 on today's model; remade, the series agree to 6e-8 rad; X9, written with
``--walk-out`` instead, also meets 10 with thinner margins). The default model changed in
the ninth session: its heel points are 3 cm further back (so ``--heel-back 0.03`` in the notes
below is today's ``--heel-back 0``, and their ``--heel-back 0`` today's ``-0.03``) and the toes'
extension ligament is softer; the eighth session's numbers below were measured with the former
model. ``--w mtp=W --mtp-max A`` (ninth session) adds the squared excess of the MTP's extension
over A degrees (results in bags/README.md).

1. Fourier series (``--harmonics``, 10) of every coordinate, the left side the right one half a
   cycle later (the pelvis' and trunk's lateral coordinates antisymmetric, the rest of period
   T/2): 241 parameters on the default model; first guess the GRF-first construction;
2. least squares (scipy ``least_squares``, trf, finite differences) on ``--nodes`` (110) times of
   the cycle: leg, pelvis and trunk angles near normative (rad × 10), the right foot's loaded points
   (the design's schedule) on their footprints (m × ``contact``, 2000), no point below the ground,
   the total vertical GRF m(g + c̈_z) near the design's (BW × 5), the centre of pressure implied by
   the whole body's momentum near the design's (m × 20), high harmonics penalized (× 0.3 (k/H)³);
3. the walk: either the optimized series as they are (``--direct``: loaded points then move by up
   to ~1 mm a frame) or the construction made exact again — the optimized pelvis (6 DOF), trunk and
   right hindfoot pitch replace the design's, the stance legs by exact IK (``--drop`` m lower for
   reach), the swing legs by the design's join around the optimized ones — then static
   optimization, decomposition and the seed's check;
4. optionally (``--refine K``) the Fourier solution refitted as periodic cubic B-splines (K knots a
   cycle, the same symmetry, 1,150 parameters at K = 100) and optimized again on 3K nodes with the
   loaded points and the ground weighted 1e5 (``--rw``), a finite-difference Jacobian in 96
   evaluations (columns sharing no row perturbed together): the walk straight from it, its loaded
   points within ~10 µm. Optional targets for both stages (weights ``fx``, ``fy``, off by default):
   a normal fore-aft GRF per foot (braking half-sine to −0.2 BW, then propulsion of equal impulse,
   split at ``--fx-split`` of the stance) and a medial one (0.05 BW half-sine).

    PYTHONPATH=. .venv/bin/python benchmarks/optimized_walk.py --direct          # ~100 s
    PYTHONPATH=. .venv/bin/python benchmarks/optimized_walk.py --init-x X.npy --w contact=30000 \
        --w ground=30000 --drop 0.002 --lift 0       # the exact reconstruction (X: --x-out's)

Measured (seventh session, default model): the optimization ends (ftol, 147 evaluations, ~100 s)
with every joint within ~1–4° of its normative curve (right knee at 0 / 0.15 / 0.3 / 0.45 / 0.55 of
the cycle 5.0 / 18.5 / 9.3 / 6.1 / 24.4°, normative 4 / 19 / 9 / 6 / 21; the bundled walk 26 / 36 /
29 / 34 / 41) and the loaded points within 0.8 mm of their footprints. ``--direct``: GRF peaks
1.17 / 1.18 BW, valley 0.81, pelvis residuals 0.79 % BW RMS, 6 of 10 — mid-stance met (GMED 0.41 +
gravity 0.26 BW against VAS 0.23) and the first peak met with gluteus maximus in it (VAS, GMEDA,
GMAX, 53 %); not met: SOL/GAS 1.14, gravity 0.16 BW before foot flat (the default model's heel
points), the contralateral share 87 % at t = 0.04 s and muscles to 112 % (the ~1 mm per frame the
loaded points move). The exact reconstruction (the command above: 300 more evaluations with the
contact weight 3e4 from that solution): loaded points within 9 µm, but the stance IK's foot (the
flat pose turned by the optimized pitch) and the optimized foot differ at toe off and heel strike
by up to ~0.11 rad, 1.7–2.4 rad/s and 180–350 rad/s² in the legs' coordinates, which the swing
join cannot absorb: GRF peaks 1.22 / 1.28 BW, pelvis residuals 3.2 % BW, 5 of 10 (mid-stance met,
GMED 0.26 > GMAX 0.22 BW; the contralateral share 89 % at heel strike). Holding the heel on its
footprint for 0.015 of the cycle before heel strike and the metatarsal heads 0.01 after toe off
in the optimization, with the optimized pitch taken without ramps (tried, not kept as code),
lowers those accelerations to 50–75 rad/s² but not the rates (2.3–3.7 rad/s): GRF peaks 1.69 /
1.60 BW, 5 of 10. What is left: the exact walk straight from the optimization (contacts as
constraints of the optimization, e.g. the stance legs by IK inside it, or a collocation with the
feet's poses as variables), not a reconstruction after it.

Eighth session (X7: the parameters of the ``--direct`` run above, saved with ``--x-out``):

    … --load-x X7 --refine 100 --refine-nfev 150 --rw ridge=1e-4                  # ~7 min
    … --init-x X7 --w fx=20 --w fy=20 --x-out X8 --direct                     # ~1 min
    … --load-x X8 --w fx=20 --w fy=20 --refine 100 --refine-nfev 150 --rw ridge=1e-4
    … --heel-back 0.03 --init-x X8 --w fx=20 --w fy=20 --direct               # ~40 s

Exact contacts (``--refine``, from X7): loaded points within 9 µm, slip ≤ 22 µm a frame, joints as
before; 5 of 10 — mid-stance met (GMED 0.48 + gravity 0.26 BW against VAS 0.26), the first peak
lost (GMEDP, GMAX, GMEDA), and the contralateral share (74 % at t = 0.045 s) and the muscles'
line (104 %) still missed: not artifacts of the moving contacts, as read above, but of the
horizontal forces, which X7 leaves free. Its fore-aft GRF is 0.18 BW RMS off the normal curve
(oscillating by ±0.3 BW; the trailing foot brakes at −0.35 BW at right heel strike), its lateral
0.15 BW RMS off a 0.05 BW medial force, and at right heel strike the left hip abductors are at
their maximum force (1,012 N), giving −0.13 BW to the right foot. With the fx and fy targets
(X8): fore-aft within 0.016 BW RMS, lateral 0.008, contralateral share 26 %, the muscles' line
met, 6 of 10 (misses: the first peak VAS, GMEDA, RF; SOL/GAS 0.93; heel-strike gravity 0.17 BW;
contralateral 26 %); exact (``--refine``): the same 6, loaded points within 9 µm, second GRF peak
1.31 BW, pelvis residuals 1.28 % BW. With the heel points 3 cm back as well (``--heel-back 0.03``;
subject01's lie 6.5 cm behind the ankle centre, the default model's 2 cm): 8 of 10 — heel-strike
gravity 0.06 BW, contralateral 11 %, mid-stance GMED 0.29 + gravity 0.25 BW against VAS 0.24 —
missing the first peak (VAS, GMEDP, GMEDA: gluteus maximus 0 N at the peak, the net hip moment
already flexor, −0.46 N·m/kg against subject01's +0.67 extensor, with L̇_y rising to +0.9 N·m/kg)
and SOL/GAS 0.74 (gastrocnemius over soleus, as static optimization gives on subject01's walk).
Made exact (``--refine``, from that solution with ``--heel-back 0.03``): 7 of 10, loaded points
within 10 µm, GRF 1.18 / 1.20 / 0.82 BW, pelvis residuals 1.35 % BW; the same two misses (first
peak VAS, GMEDA, DF; SOL/GAS 0.83) and the muscles + ligaments' 10th percentile at 40 % (< 45 %;
muscles alone 64–104 %). The fore-aft split at 0.42 / 0.58 of the stance leaves the first-peak
hip moment flexor (−0.50 / −0.37 N·m/kg; 6 / 7 of 10).

Why the hip moment (right stance of the heels-back walk against
subject01's, at 0.20 / 0.25 of the stance): the hip 9.5 / 7.5 cm behind the centre of pressure
(the person's 19.5 / 16), the COP 2.3 / 1.2 cm behind the ankle (the person's 1.4 / 2.7 cm in
front), the right foot's Fx/Fz −0.15 (the person's −0.13 / −0.11): the GRF passes behind the hip.
The COP target moved forward in early stance (``--cop-lead``, a sin² bump over 0.45 of the
stance) and a smaller, earlier braking target (``--fx-peak``, ``--fx-peak-at``, ``--fx-split``)
turn it extensor. The walk that meets 9 of 10 (the slip of ``--direct``, loaded points within
1.6 mm, ≤ 1.0 mm a frame):

    … --heel-back 0.03 --w fx=20 --w fy=20 --cop-lead 0.045 --fx-peak 0.08 --fx-peak-at 0.12 \
        --fx-split 0.45 --direct --init-x X7                                    # ~40 s

first peak VAS 0.40, GMEDP 0.16, GMAX 0.16, GMEDA 0.13 BW (subject01: VAS 0.43, GMAX 0.07,
GMEDP 0.07, GMEDA 0.06) with the net hip moment +0.86 / +0.59 N·m/kg at 0.20 / 0.25 of the
stance (the person's +0.78 / +0.64); mid-stance GMED 0.28 + gravity 0.25 BW against VAS 0.17;
heel-strike gravity 0.05 BW; contralateral 13 % (limit 15); muscles + ligaments 46–99 % (line 45);
GRF 1.19 / 1.09 / 0.85 BW, pelvis residuals 0.46 % BW. Not met: SOL/GAS 1.26 (1.3–3). What it
takes is not a normal walk in every respect: the right foot's single-support braking is half the
person's (Fx/Fz −0.05 against −0.13 … −0.09), the braking impulse moving to the first 0.05 of the
stance (Fx/Fz −0.33 at 0.39 BW), and the hip sits 6 cm closer to the COP than the person's; the
same options from X8 give 8 of 10 (the first peak VAS, GMEDA, GMEDP). Made exact (``--refine 100
--refine-nfev 150``, ``--rw ridge=1e-4``; also with ``--rw ramp=0.1`` / ``0.3``, the contact
rows weighted by the designed load up to 0.1 / 0.3 BW, ``ridge=4e-4``, or ramp 0.3 with ridge
2e-4): 8 of 10 each, loaded points within 13–18 µm (0.17–0.22 mm with ramp 0.3); the first peak
lost (VAS, GMEDA, GMEDP, and it falls on the foot-flat frame, gluteus maximus 0 N there; around
foot flat the exact walk's contributions jump
from frame to frame, e.g. ILPSO −0.30 BW and DF +0.49 BW one frame apart, free moment −0.56
N·m/kg). So the first peak's GMAX-over-GMEDA margin (~0.03 BW; subject01's own is 0.01) does not
survive the exact foot-flat constraint. The hip abductor moment that feeds gluteus medius at the
first peak is twice the person's (+0.79 against +0.38 N·m/kg): the normative hip adduction (~6°
there; subject01 0°) puts the stance foot 4 cm medial of the hip (subject01: under it); taking
4° / 6° from it (``--add-offset``) lowers the moment to 0.70 / 0.65 but loses mid-stance (GMED
0.22 + gravity 0.26 BW is then < half the GRF) and the contralateral line (ADD_l 0.31 BW): 5 of 10.
SOL/GAS stays 0.67–1.28 on every near-normal walk here, with the "volume" or cubic criterion too
(0.67 / 0.88): static optimization meets a late-stance knee flexor moment (−0.5 … −1.0 N·m/kg
from 0.5 to 0.8 of the stance, as subject01's −0.38 … −0.73) with gastrocnemius, as on subject01
(SOL/GAS 0.78); the bundled walk meets it only because its crouched late-stance knee needs an
extensor moment there. That line's difference is the force-sharing estimate's (static
optimization against the seed's dynamic optimization), not the decomposition's.

The seed's contact is a spring (this model's law fz = a·exp(−b·z), Anderson & Pandy's): a point
at the designed load sinks 4–12 mm, so holding loaded points at z = 0 is stricter than the seed's
walk. ``--sink`` takes the loaded points' target height from that law at the designed load per
point (an unloaded point of the foot may go as deep as its loaded ones). With the 9-of-10
options plus ``--sink``, from X7 or from the 9-of-10 solution alike: 8 of 10 — the first peak
(VAS, GMAX, GMEDP), mid-stance (GMED 0.28 + gravity 0.26 against VAS 0.16), heel-strike gravity
and the muscles' line (56–99 %) met; not met SOL/GAS 1.30 (just under the line; 1.48 before the
unloaded points were allowed to sink, when the toes bent against the MTP ligament: ligaments
−0.40 BW at the second peak) and the contralateral share 22–23 % at t = 0.345 s (the swing
leg's GMEDA, RF and iliacus at 240–780 N in mid-swing). Loaded points move ≤ 0.24 mm a frame
horizontally, their height following the load (≤ 1.9 mm a frame). Its refinement (``--sink
--refine 100 --rw ridge=1e-4`` from either solution) does not converge: 150 evaluations, cost
2.9e5 → 3.7e4, GRF peaks 1.5 / 3.8 BW; 400, 3.1e4 with the knee hyperextended; contact and
ground weights 2e4, ftol at 2.8e3 with the points 1.2 mm off, 5 of 10. Not a result. A likely
reason: the target height jumps when a point set's load crosses the threshold (the law's depth
at 1 % BW shared by two points is 2.4 mm), which a C² spline cannot follow exactly; a depth
measured from the switch-on load would start at 0.
"""
import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
from scipy.interpolate import BSpline, make_smoothing_spline
from scipy.optimize import least_squares

sys.path.insert(0, str(Path(__file__).parent))
from swing_sweep import model_variant, variant_arguments, walk_params  # noqa: E402

from gait_support.decomposition import Decomposer  # noqa: E402
from gait_support.findings import check  # noqa: E402
from gait_support.simulate import (LEG_ROLES, WalkDesign, _smoothstep, simulate_walk,  # noqa
                                   summarize)
from gait_support.summary import collect  # noqa: E402
from gait_support.walk_series import FourierWalk  # noqa: E402


class _Series:
    """q(t) from a basis (``B``: the nu-th derivatives on the grid ``ts``) and ``coeffs(x)``, the
    pelvis' forward translation plus v·t."""

    def q(self, x, nu=0, B=None, t=None):
        """The nu-th derivative of q on the grid (or with the basis B of times t)."""
        Q = (self.B[nu] if B is None else B) @ self.coeffs(x).T
        d = self.d
        if nu == 0:
            Q[:, self.tx] += d.trans_sign[0] * d.v * (self.ts if B is None else t)
        elif nu == 1:
            Q[:, self.tx] += d.trans_sign[0] * d.v
        return Q


class Fourier(_Series):
    """q(t) of every coordinate from a parameter vector, with the gait's symmetry."""

    def __init__(self, d: WalkDesign, H: int, N: int):
        self.d, self.H, self.N = d, H, N
        T = d.T
        self.ts = np.arange(N) * T / N
        k = np.arange(1, H + 1)
        w = 2 * np.pi * k / T
        self.w = w
        arg = np.outer(self.ts, w)
        C, S = np.cos(arg), np.sin(arg)
        one = np.ones((N, 1))
        # basis columns [1, cos k, sin k]; derivatives
        self.B = [np.hstack([one, C, S]), np.hstack([0 * one, -S * w, C * w]),
                  np.hstack([0 * one, -C * w ** 2, -S * w ** 2])]
        even = (k % 2 == 0)
        odd = ~even
        allk = np.ones(H, bool)
        self.shift = np.concatenate([[1.0], (-1.0) ** k, (-1.0) ** k])  # t → t − T/2
        n = d.n
        self.groups = []  # (coordinate, mask over [1, cos, sin], source coordinate, ratio)
        right = [d.idx[(r, "r")] for r in LEG_ROLES if d.idx[(r, "r")] is not None]
        self.right = right
        for r in LEG_ROLES:
            jr, jl = d.idx[(r, "r")], d.idx[(r, "l")]
            if jr is None:
                continue
            self.groups.append((jr, np.concatenate([[True], allk, allk]), None, 1.0))
            self.groups.append((jl, None, jr, d.sign[(r, "l")] / d.sign[(r, "r")]))
        tx, ty, tz = d.trans_idx
        for j, typ in ((tx, "even"), (ty, "odd"), (tz, "even"), (d.idx["tilt"], "even"),
                       (d.idx["list"], "odd"), (d.idx["rotation"], "odd"),
                       (d.idx["lumbar_extension"], "even"), (d.idx["lumbar_bending"], "odd"),
                       (d.idx["lumbar_rotation"], "odd")):
            if j is None:
                continue
            m = even if typ == "even" else odd
            self.groups.append((j, np.concatenate([[typ == "even"], m, m]), None, 1.0))
        self.own = [g for g in self.groups if g[1] is not None]
        self.sizes = [int(g[1].sum()) for g in self.own]
        self.n_params = sum(self.sizes)
        self.tx = tx
        self.n = n

    def coeffs(self, x):
        """Full coefficient rows (1 + 2H) per coordinate."""
        Cf = np.zeros((self.n, 1 + 2 * self.H))
        o = 0
        for (j, mask, _, _), sz in zip(self.own, self.sizes):
            Cf[j, mask] = x[o:o + sz]
            o += sz
        for j, mask, src, ratio in self.groups:
            if mask is None:
                Cf[j] = ratio * Cf[src] * self.shift
        return Cf

    def fit(self, ts, Q):
        """Parameters of the least-squares fit to samples Q at times ts (one cycle)."""
        T = self.d.T
        arg = np.outer(ts, self.w)
        B = np.hstack([np.ones((len(ts), 1)), np.cos(arg), np.sin(arg)])
        Y = Q.copy()
        Y[:, self.tx] -= self.d.trans_sign[0] * self.d.v * ts
        x = []
        for (j, mask, _, _) in self.own:
            c, *_ = np.linalg.lstsq(B[:, mask], Y[:, j], rcond=None)
            x.append(c)
        return np.concatenate(x)

    def regularizer(self, x):
        """High harmonics penalized, (k/H)³."""
        k = np.arange(1, self.H + 1)
        rid = np.concatenate([[0.0], (k / self.H) ** 3, (k / self.H) ** 3])
        return np.concatenate([rid[mask] for (_, mask, _, _) in self.own]) * x

    def at(self, x, t, nu=0):
        """q (or its nu-th derivative) at times t (any)."""
        t = np.atleast_1d(t)
        arg = np.outer(t, self.w)
        w = self.w
        C, S = np.cos(arg), np.sin(arg)
        one = np.ones((len(t), 1))
        B = [np.hstack([one, C, S]), np.hstack([0 * one, -S * w, C * w]),
             np.hstack([0 * one, -C * w ** 2, -S * w ** 2])][nu]
        return self.q(x, nu, B, t)


FX_PEAK = 0.2  # BW, the fore-aft GRF target's braking and propulsive peaks (weight "fx")
FX_SPLIT = 0.5  # of the stance: braking before, propulsion after (equal impulses)


FX_PEAK_AT = None  # of the stance, the braking peak (default FX_SPLIT / 2; --fx-peak-at)


def fore_aft(s):
    """The fore-aft GRF target (BW) of one foot at stance fraction s: a braking half-sine to
    FX_SPLIT (peak −FX_PEAK at FX_PEAK_AT, by a power warp of its phase), then a propulsive
    half-sine of equal impulse."""
    g = 1.0 if FX_PEAK_AT is None else np.log(0.5) / np.log(FX_PEAK_AT / FX_SPLIT)
    if s < FX_SPLIT:
        return -FX_PEAK * np.sin(np.pi * (s / FX_SPLIT) ** g)
    u = np.linspace(0, 1, 2001)
    brake = FX_SPLIT * np.mean(np.sin(np.pi * u ** g)) / np.mean(np.sin(np.pi * u))
    return FX_PEAK * brake / (1 - FX_SPLIT) * np.sin(np.pi * (s - FX_SPLIT) / (1 - FX_SPLIT))


SINK = False  # the loaded points sunk by the spring law at their designed load (--sink)
ADD_OFFSET = 0.0  # deg taken from the hips' normative adduction (--add-offset)
COP_LEAD = 0.0  # m, the COP target's forward shift in early stance (--cop-lead)
FY_PEAK = 0.05  # BW, the medial GRF target's peak per foot (weight "fy")
MTP_MAX = np.deg2rad(50.0)  # the MTP extension above which weight "mtp" counts (--mtp-max)


class PeriodicSpline(_Series):
    """q(t) of every coordinate as a periodic cubic B-spline (``K`` uniform knots a cycle, K
    even), with the same symmetry as ``Fourier``: local support, so the loaded points can be held
    on their footprints to the micrometre where a few harmonics cannot."""

    def __init__(self, d: WalkDesign, K: int, N: int):
        if K % 2:
            raise ValueError("K must be even (the half-cycle shift is K/2 knots)")
        self.d, self.K, self.N, self.n = d, K, N, d.n
        T = d.T
        self.h = T / K
        self.ts = np.arange(N) * T / N
        self.knots = self.h * np.arange(-3, K + 4)
        self.B = [self._basis(self.ts, nu) for nu in range(3)]
        self.groups = []  # (coordinate, kind, source coordinate, ratio)
        for r in LEG_ROLES:
            jr, jl = d.idx[(r, "r")], d.idx[(r, "l")]
            if jr is None:
                continue
            self.groups.append((jr, "full", None, 1.0))
            self.groups.append((jl, "shift", jr, d.sign[(r, "l")] / d.sign[(r, "r")]))
        tx, ty, tz = d.trans_idx
        for j, kind in ((tx, "even"), (ty, "odd"), (tz, "even"), (d.idx["tilt"], "even"),
                        (d.idx["list"], "odd"), (d.idx["rotation"], "odd"),
                        (d.idx["lumbar_extension"], "even"), (d.idx["lumbar_bending"], "odd"),
                        (d.idx["lumbar_rotation"], "odd")):
            if j is not None:
                self.groups.append((j, kind, None, 1.0))
        self.own = [g for g in self.groups if g[1] != "shift"]
        self.sizes = [K if g[1] == "full" else K // 2 for g in self.own]
        self.n_params = sum(self.sizes)
        self.tx = tx

    def _basis(self, t, nu):
        # K + 3 B-splines on the extended knots, the last three folded onto the first (period T)
        t = np.mod(np.atleast_1d(np.asarray(t, float)), self.d.T)
        b = BSpline(self.knots, np.eye(self.K + 3), 3)
        M = (b.derivative(nu) if nu else b)(t)
        M[:, :3] += M[:, self.K:]
        return M[:, :self.K]

    def coeffs(self, x):
        K, Cf, o = self.K, np.zeros((self.n, self.K)), 0
        for (j, kind, _, _), sz in zip(self.own, self.sizes):
            c = x[o:o + sz]
            Cf[j] = c if kind == "full" else np.concatenate([c, c if kind == "even" else -c])
            o += sz
        for j, kind, src, ratio in self.groups:
            if kind == "shift":
                Cf[j] = ratio * np.roll(Cf[src], K // 2)  # q_l(t) = ratio q_r(t − T/2)
        return Cf

    def at(self, x, t, nu=0):
        t = np.atleast_1d(np.asarray(t, float))
        return self.q(x, nu, self._basis(t, nu), t)

    def fit(self, ts, Q):
        """Parameters of the least-squares fit to samples Q at times ts (one cycle or more)."""
        B = self._basis(ts, 0)
        Y = Q.copy()
        Y[:, self.tx] -= self.d.trans_sign[0] * self.d.v * ts
        K, x = self.K, []
        for (j, kind, _, _) in self.own:
            sign = 1 if kind == "even" else -1
            Bj = B if kind == "full" else B[:, :K // 2] + sign * B[:, K // 2:]
            c, *_ = np.linalg.lstsq(Bj, Y[:, j], rcond=None)
            x.append(c)
        return np.concatenate(x)

    def regularizer(self, x):
        """The third derivative (rad/s³, m/s³) of every coordinate, on the knots."""
        Cf = self.coeffs(x)
        return ((np.roll(Cf, -3, 1) - 3 * np.roll(Cf, -2, 1) + 3 * np.roll(Cf, -1, 1) - Cf)
                / self.h ** 3).ravel()

    def dependence(self):
        """(nodes × parameters) bool: which parameters move q at each node."""
        D = np.zeros((self.N, self.n_params), bool)
        B = np.abs(self.B[0]) > 0
        for p_ in range(self.n_params):
            e = np.zeros(self.n_params)
            e[p_] = 1.0
            D[:, p_] = (B @ (np.abs(self.coeffs(e)).T > 0)).any(axis=1)
        return D


def grouped_jacobian(fun, S):
    """A finite-difference Jacobian (dense) of fun with the sparsity S (rows × params), in as
    few evaluations as columns sharing no row allow (greedy colouring)."""
    cols = [set(np.nonzero(S[:, p_])[0]) for p_ in range(S.shape[1])]
    groups, used = [], []
    for p_ in range(S.shape[1]):
        for g, u in zip(groups, used):
            if not (cols[p_] & u):
                g.append(p_)
                u |= cols[p_]
                break
        else:
            groups.append([p_])
            used.append(set(cols[p_]))
    Sd = S.astype(bool)

    def jac(x):
        f0 = fun(x)
        J = np.zeros((len(f0), len(x)))
        for g in groups:
            xp = x.copy()
            hs = 1e-7 * np.maximum(1.0, np.abs(x[g]))
            xp[g] += hs
            df = fun(xp) - f0
            for p_, h_ in zip(g, hs):
                rows = Sd[:, p_]
                J[rows, p_] = df[rows] / h_
        return J
    jac.n_groups = len(groups)
    return jac


class Problem:
    def __init__(self, d: WalkDesign, F: Fourier, weights):
        self.d, self.F, self.W = d, F, weights
        m = d.model
        self.m = m
        self.kin = d.kin
        self.BW = m.body_weight
        foot = d.foot["r"]
        R, pos = d.flat_pose("r", 0)
        self.names = {"heel": foot["names"]["heel"], "met": foot["names"]["met"]}
        self.target = {}
        for role in ("heel", "met"):
            for nme, loc in zip(foot["names"][role], foot[role]):
                self.target[nme] = R @ loc + pos
        self.allpts = [c.name for c in m.contacts if c.foot == "r"]
        ts = F.ts
        self.sched, self.load_w, self.sink = [], [], []
        self.Fd = np.zeros(len(ts))
        self.copd = np.zeros((len(ts), 2))
        for i, t in enumerate(ts):
            heel, met, Fe, sh = d.loaded_sets(t, "r")
            k, ph = d.stance_index(t, "r")
            if k != 0 and ph < d.p.stance:  # (the grid is one cycle from right heel strike)
                heel = met = False
            self.sched.append((heel and k == 0, met and k == 0))
            # the contact rows' weight by the point set's designed load (W["ramp"] BW: full
            # weight; off at 0): a lightly loaded set may still be settling, as a real foot does
            ramp = weights.get("ramp", 0.0) * self.BW
            loads = (("heel", (1 - sh) * Fe), ("met", sh * Fe))
            self.load_w.append({role: 1.0 if ramp <= 0 else min(1.0, load / ramp)
                                for role, load in loads})
            # --sink: the loaded points' height is the model's spring law at the designed load
            # (fz = a·exp(−b·z), Anderson & Pandy's; a point's share of its set's load)
            spring = d.model.spring
            self.sink.append({role: (np.log(max(load / len(self.names[role]), spring.a)
                                            / spring.a) / spring.b if SINK else 0.0)
                              for role, load in loads})
            self.Fd[i], self.copd[i] = d.cop(t)
            if COP_LEAD:
                # the COP target moved forward in early stance (a sin² bump to 0.45 of it)
                num = den = 0.0
                for s_ in ("r", "l"):
                    Fe = d.loaded_sets(t, s_)[2]
                    sf = (d.phase(t, s_) % 1.0) / d.p.stance
                    den += Fe
                    if sf < 0.45:
                        num += Fe * COP_LEAD * np.sin(np.pi * sf / 0.45) ** 2
                if den > 0:
                    self.copd[i, 0] += num / den
        self.qn = np.array([d.q_normative(t) for t in ts])
        for s_ in ("r", "l"):  # the hips' normative adduction less ADD_OFFSET (--add-offset)
            j = d.idx[("hip_adduction", s_)]
            if j is not None and ADD_OFFSET:
                self.qn[:, j] -= d.sign[("hip_adduction", s_)] * np.deg2rad(ADD_OFFSET)
        # a normal fore-aft GRF per foot in stance (braking, then propulsion, ±fx_peak BW)
        # and a medial one (fy_peak BW at mid-stance)
        self.fxd, self.fyd = np.zeros(len(ts)), np.zeros(len(ts))
        for i, t in enumerate(ts):
            for s_ in ("r", "l"):
                ph = d.phase(t, s_) % 1.0
                if ph < d.p.stance:
                    self.fxd[i] += fore_aft(ph / d.p.stance) * self.BW
                    medial = -np.sign(d.flat_pose(s_, 0)[1][1])
                    self.fyd[i] += medial * FY_PEAK * self.BW * np.sin(np.pi * ph / d.p.stance)
        wt = np.zeros(m.n)
        tw = {"hip_flexion": 1.0, "hip_adduction": 1.0, "hip_rotation": 0.5, "knee": 1.0,
              "ankle": 1.0, "subtalar": 0.3, "mtp": 0.3}
        for r, w in tw.items():
            j = d.idx[(r, "r")]
            if j is not None:
                wt[j] = w
        for r, w in (("tilt", 1.0), ("list", 0.5), ("rotation", 0.5), ("lumbar_extension", 0.5),
                     ("lumbar_bending", 0.5), ("lumbar_rotation", 0.5)):
            if d.idx[r] is not None:
                wt[d.idx[r]] = w
        self.wt = wt
        self.track = np.nonzero(wt)[0]

    def residuals(self, x):
        F, d, m, kin, W = self.F, self.d, self.m, self.kin, self.W
        Q, V, A = F.q(x, 0), F.q(x, 1), F.q(x, 2)
        r = [W["track"] * ((Q - self.qn)[:, self.track] * self.wt[self.track]).ravel()]
        pm, data, cm = kin.pm, kin.data, m.coordinate_map
        rc, rg, rf, rp, rx, ry = [], [], [], [], [], []
        nc, ng, np_ = [], [], []  # the node of each row
        err = 0.0
        for i in range(F.N):
            qf, vf, af, T = cm.full(Q[i], V[i])
            pin.computeCentroidalMomentumTimeVariation(pm, data, qf, vf, T @ A[i] + af)
            pin.updateFramePlacements(pm, data)
            c = data.com[0]
            Fv = data.dhg.linear.copy()
            Fv[2] += m.mass * m.g
            Ld = data.dhg.angular
            heel, met = self.sched[i]
            for nme in self.allpts:
                p = data.oMf[kin.fid["pt:" + nme]].translation
                if (heel and nme in self.names["heel"]) or (met and nme in self.names["met"]):
                    role = "heel" if nme in self.names["heel"] else "met"
                    tz = np.array([0.0, 0.0, self.sink[i][role]])
                    off = p - self.target[nme] + tz
                    err = max(err, float(np.abs(off).max()))
                    rc.append(off * self.load_w[i][role])
                    nc += [i] * 3
                else:
                    # (with --sink an unloaded point may go as deep as the foot's loaded ones)
                    rg.append(min(p[2] + max(self.sink[i].values()), 0.0))
                    ng.append(i)
            rf.append((Fv[2] - self.Fd[i]) / self.BW)
            rx.append((Fv[0] - self.fxd[i]) / self.BW)
            ry.append((Fv[1] - self.fyd[i]) / self.BW)
            if self.Fd[i] > 0.1 * self.BW:
                Fz = max(Fv[2], 0.05 * self.BW)
                px = c[0] - (Ld[1] + c[2] * Fv[0]) / Fz
                py = c[1] + (Ld[0] - c[2] * Fv[1]) / Fz
                rp.append([px - self.copd[i, 0], py - self.copd[i, 1]])
                np_ += [i, i]
        self.contact_max = err  # the largest offset from a target, unweighted
        r.append(W["contact"] * np.ravel(rc))
        r.append(W["ground"] * np.asarray(rg))
        r.append(W["grf"] * np.asarray(rf))
        r.append(W["cop"] * np.ravel(rp))
        r.append(W.get("fx", 0.0) * np.asarray(rx))
        r.append(W.get("fy", 0.0) * np.asarray(ry))
        # the MTP's extension beyond MTP_MAX (weight "mtp", off by default; rad): the former toe
        # ligament held 58 N·m at 45°, 210 at 55° (today's: 16, 27)
        jm = d.idx[("mtp", "r")]
        r.append(W.get("mtp", 0.0) * np.maximum(d.sign[("mtp", "r")] * Q[:, jm] - MTP_MAX, 0.0))
        r.append(W["ridge"] * F.regularizer(x))
        self.row_nodes = np.concatenate([np.repeat(np.arange(F.N), len(self.track)), nc, ng,
                                         np.arange(F.N), np_, np.arange(F.N),
                                         np.arange(F.N), np.arange(F.N)]).astype(int)
        return np.concatenate(r)

    def sparsity(self, x):
        """(rows × parameters) bool of the residuals at x (rows of a node from its
        parameters; the regularizer's from its linear map)."""
        F = self.F
        self.residuals(x)
        S = F.dependence()[self.row_nodes]
        R = np.array([F.regularizer(e) for e in np.eye(F.n_params)]).T != 0
        return np.vstack([S, R])

    def report(self, x, label):
        F, d = self.F, self.d
        res = self.residuals(x)
        Q = F.q(x, 0)
        ik = d.idx[("knee", "r")]
        kn = np.rad2deg(d.sign[("knee", "r")] * Q[:, ik])
        knn = np.rad2deg(d.sign[("knee", "r")] * self.qn[:, ik])
        ph = F.ts / d.T
        print(f"{label}: cost {0.5 * res @ res:.4g}; right knee at 0/0.15/0.3/0.45/0.55: "
              + " ".join(f"{kn[np.argmin(abs(ph - p))]:.1f}({knn[np.argmin(abs(ph - p))]:.0f})"
                         for p in (0, 0.15, 0.3, 0.45, 0.55)), flush=True)


class OptimizedDesign(WalkDesign):
    """The construction with the optimization's pelvis, trunk and hindfoot pitch."""

    def use(self, F: Fourier, x, pitch):
        self._F, self._x, self._pitch = F, x, pitch
        self._rot = [self.idx[r] for r in ("tilt", "list", "rotation", "lumbar_extension",
                                           "lumbar_bending", "lumbar_rotation")
                     if self.idx[r] is not None]

    def q_normative(self, t, nu=0):
        # the optimized coordinates stand in for the normative ones (the swing joins' base),
        # pelvis translations zero as in the design's
        if getattr(self, "_F", None) is None:
            return super().q_normative(t, nu)
        q = self._F.at(self._x, t, nu)[0]
        q[list(self.trans_idx)] = 0.0
        return q

    def _base_q(self, t):
        # the optimized coordinates (legs too: the stance IK starts from them), the pelvis
        # translation from the (lowered) path
        q = self._F.at(self._x, t, 0)[0]
        q[self.trans_idx] = np.multiply(self.trans_sign, self.pelvis_at(t))
        return q

    def _boundary(self, tb, s, k, warm, h=1e-3):
        D = super()._boundary(tb, s, k, warm, h)
        if getattr(self, "_debug", False):
            print(f"   boundary {s} k={k} t={tb:.3f}: |value| {np.abs(D[0]).max():.3g} rad, "
                  f"|rate| {np.abs(D[1]).max():.3g}, |acc| {np.abs(D[2]).max():.3g}")
        return D

    def _stance_solve(self, t, s, k, q, warm):
        return super()._stance_solve(t, s, k, q, None)  # from the optimized leg, not the last

    def theta_stance(self, t, s, k):
        th, which = super().theta_stance(t, s, k)
        if getattr(self, "_pitch", None) is not None:
            ph = self.phase(t, s) - k
            return float(self._pitch(ph)), which
        return th, which

    def build_from(self, drop=0.0):
        p, T = self.p, self.T
        N = p.grid
        ts = np.arange(N) * T / N
        self.ts = ts
        self._mtp0()
        Qo = self._F.at(self._x, ts, 0)
        P = np.column_stack([self.trans_sign[a] * Qo[:, self.trans_idx[a]] for a in range(3)])
        P[:, 2] -= drop
        self._set_pelvis(ts, P)
        self.strict = True
        self.ik_error = 0.0
        Q = self.grid_q(ts)
        self.fit(ts, Q)
        self.Q = Q
        return self


def pitch_from(F: Fourier, x, d: WalkDesign, sched_ph, stance):
    """The right hindfoot's pitch (toe up +) of the optimized kinematics over the stance, a
    smoothing spline of stance phase, exactly 0 while both heel and metatarsal points are loaded
    (joined by quintic steps)."""
    ff, ho = sched_ph
    ph = np.linspace(-0.04, stance + 0.04, 240)
    Q = F.at(x, np.mod(ph, 1.0) * d.T, 0)
    # (phases < 0 are the previous cycle's late swing: the same times mod T on the cycle)
    f = d.foot["r"]
    fwd0 = (f["mc"] - f["hc"]) / np.linalg.norm(f["mc"] - f["hc"])
    th = []
    for q in Q:
        d.kin.fk(q)
        R = d.kin.pose(f["calcn"]).rotation
        th.append(np.arcsin(np.clip((R @ fwd0)[2], -1, 1)))
    spl = make_smoothing_spline(ph, np.array(th), lam=1e-7)

    def pitch(p_):
        v = float(spl(p_))
        if p_ < ff:
            return max(v, 0.0) * (1.0 - float(_smoothstep((p_ - (ff - 0.03)) / 0.03)))
        if p_ > ho:
            return min(v, 0.0) * float(_smoothstep((p_ - ho) / 0.04))
        return 0.0
    return pitch


def write_series(F: Fourier, x, d: WalkDesign, path, schedule):
    """The Fourier solution as a walk-series file (gait_support.walk_series.FourierWalk);
    ``schedule``: the WalkParameters set on the command line that the product's walk must share."""
    Cf, H = F.coeffs(x), F.H
    rate = np.zeros(F.n)
    rate[F.tx] = d.trans_sign[0] * d.v
    fw = FourierWalk(d.model.coordinates, d.T, Cf[:, 1:H + 1], Cf[:, H + 1:], Cf[:, 0], rate,
                     schedule)
    made_by = "PYTHONPATH=. .venv/bin/python benchmarks/optimized_walk.py " + " ".join(sys.argv[1:])
    Path(path).write_text(json.dumps(fw.to_dict(made_by), indent=1) + "\n")
    q = fw.evaluate(F.ts)[0]
    print(f"  {path}: the series (max |q − the optimization's| {np.abs(q - F.q(x)).max():.1e})")


def main():
    ap = variant_arguments(argparse.ArgumentParser())
    ap.set_defaults(join="spline")
    ap.add_argument("--harmonics", type=int, default=10)
    ap.add_argument("--nodes", type=int, default=110)
    ap.add_argument("--max-nfev", type=int, default=300)
    ap.add_argument("--w", action="append", default=[], help="weight key=value")
    ap.add_argument("--save", default=None)
    ap.add_argument("--load-x", default=None)
    ap.add_argument("--init-x", default=None)
    ap.add_argument("--x-out", default=None, help="save the optimized parameters (.npy)")
    ap.add_argument("--walk-out", default=None, help="write the optimized Fourier series as a "
                    "walk-series file (JSON, gait_support.walk_series; the bundled walk's is "
                    "gait_support/data/optimized_walk.json)")
    ap.add_argument("--debug", action="store_true")
    ap.add_argument("--direct", action="store_true", help="the optimized series as the walk")
    ap.add_argument("--drop", type=float, default=0.0, help="m, the pelvis lowered for reach")
    ap.add_argument("--refine", type=int, default=0, metavar="K",
                    help="then a periodic cubic B-spline with K knots a cycle, from the Fourier "
                    "solution, optimized again with the --rw weights; the walk from it (direct)")
    ap.add_argument("--refine-nodes", type=int, default=0, help="(default 3K)")
    ap.add_argument("--refine-nfev", type=int, default=40)
    ap.add_argument("--rw", action="append", default=[], help="refinement weight key=value")
    ap.add_argument("--refine-out", default=None, help="save the spline's parameters (.npy)")
    ap.add_argument("--refine-load", default=None, help="the spline's parameters (.npy)")
    ap.add_argument("--fx-split", type=float, default=FX_SPLIT, help="fore-aft target's "
                    "braking-to-propulsion point, fraction of the stance")
    ap.add_argument("--fx-peak", type=float, default=FX_PEAK, help="BW, the braking peak")
    ap.add_argument("--fx-peak-at", type=float, default=None, help="the braking peak, fraction "
                    "of the stance (default: half of --fx-split)")
    ap.add_argument("--sink", action="store_true", help="the loaded points' target height: "
                    "the model's spring law at the designed load, not 0")
    ap.add_argument("--add-offset", type=float, default=0.0, help="deg taken from the hips' "
                    "normative adduction")
    ap.add_argument("--cop-lead", type=float, default=COP_LEAD, help="m, the COP target moved "
                    "forward in early stance (a sin² bump over the first 0.45 of each stance)")
    ap.add_argument("--mtp-max", type=float, default=50.0, help="deg, the MTP extension "
                    "above which the weight 'mtp' counts")
    a = ap.parse_args()
    globals()["MTP_MAX"] = np.deg2rad(a.mtp_max)
    globals()["FX_SPLIT"] = a.fx_split
    globals()["COP_LEAD"] = a.cop_lead
    globals()["FX_PEAK_AT"] = a.fx_peak_at
    globals()["FX_PEAK"] = a.fx_peak
    globals()["ADD_OFFSET"] = a.add_offset
    globals()["SINK"] = a.sink
    t0 = time.time()
    model = model_variant(a.heel_back, a.mtp_down)
    p, kw = walk_params(a)
    base = WalkDesign(model, p).build()  # the construction: the first guess
    F = Fourier(base, a.harmonics, a.nodes)
    x0 = F.fit(base.ts, base.Q)
    W = dict(track=10.0, contact=2000.0, ground=2000.0, grf=5.0, cop=20.0, ridge=0.3)
    for kv in a.w:
        k_, v = kv.split("=")
        W[k_] = float(v)
    prob = Problem(base, F, W)
    prob.report(x0, f"first guess ({F.n_params} parameters, {time.time() - t0:.0f} s)")
    if a.init_x:
        x0 = np.load(a.init_x)
    if a.load_x:
        x = np.load(a.load_x)
    else:
        sol = least_squares(prob.residuals, x0, method="trf", x_scale="jac",
                            max_nfev=a.max_nfev, verbose=1)
        x = sol.x
        if a.x_out:
            np.save(a.x_out, x)
    prob.report(x, f"optimized ({time.time() - t0:.0f} s)")
    if a.walk_out:
        write_series(F, x, base, a.walk_out, {k: v for k, v in kw.items()
                                               if not k.startswith("swing_")})
    prob.residuals(x)
    print("  loaded points off their targets by at most %.2e m" % prob.contact_max)
    ph = F.ts / base.T
    met = np.array([m_ for _, m_ in prob.sched])
    heel = np.array([h_ for h_, _ in prob.sched])
    ff = float(ph[np.argmax(met)])
    ho = float(ph[np.nonzero(met & ~heel & (ph > ff))[0][0]])
    print(f"  foot flat {ff:.3f}–{ho:.3f} of the cycle (both point sets loaded)")
    if a.refine:
        S = PeriodicSpline(base, a.refine, a.refine_nodes or 3 * a.refine)
        td = np.arange(8 * a.refine) * base.T / (8 * a.refine)
        xs = S.fit(td, F.at(x, td))
        W2 = dict(W, contact=1e5, ground=1e5, ridge=2e-5)
        for kv in a.rw:
            k_, v = kv.split("=")
            W2[k_] = float(v)
        prob2 = Problem(base, S, W2)
        prob2.report(xs, f"spline fit ({S.n_params} parameters)")
        print("  loaded points off their targets by at most %.2e m; RMS jerk %.3g" % (
            prob2.contact_max, np.sqrt(np.mean(S.regularizer(xs) ** 2))))
        if a.refine_load:
            xs = np.load(a.refine_load)
        else:
            jac = grouped_jacobian(prob2.residuals, prob2.sparsity(xs))
            print(f"  {jac.n_groups} evaluations a Jacobian", flush=True)
            sol = least_squares(prob2.residuals, xs, jac=jac, method="trf", x_scale="jac",
                                max_nfev=a.refine_nfev, verbose=1)
            xs = sol.x
            if a.refine_out:
                np.save(a.refine_out, xs)
        prob2.report(xs, f"refined ({time.time() - t0:.0f} s)")
        print("  loaded points off their targets by at most %.2e m; RMS jerk %.3g" % (
            prob2.contact_max, np.sqrt(np.mean(S.regularizer(xs) ** 2))))
        F, x, a.direct = S, xs, True
    d = OptimizedDesign(model, p)
    d.use(F, x, pitch_from(F, x, base, (ff, ho), p.stance))
    if a.direct:
        # the optimized series as they are (loaded points within the optimization's tolerance)
        d.evaluate = lambda t: tuple(F.at(x, np.atleast_1d(np.asarray(t, float)), nu)
                                     for nu in range(3))
        d._mtp0()
    else:
        d._debug = a.debug
        d.build_from(drop=a.drop)
        if a.debug:
            for side in ("r", "l"):
                j = d.idx[("knee", side)]
                kn = np.rad2deg(d.sign[("knee", side)] * d.Q[:, j])
                bad = np.nonzero(kn < 0.5)[0]
                print(side, "knee < 0.5° at phases", np.round(d.ts[bad] / d.T, 3)[:20],
                      "stance" if len(bad) and d.stance_mask[side][bad[0]] else "", kn.min())
    states = simulate_walk(model, params=p, design=d)
    s = summarize(states)
    dec = Decomposer(model)
    sr = collect([dec.decompose(st) for st in states])
    fs = check(sr, "r")
    print(f"{sum(bool(f_.met) for f_ in fs)} of 10 ({time.time() - t0:.0f} s); GRF peaks "
          f"{s['peak1']:.2f}/{s['peak2']:.2f} valley {s['valley']:.2f}; residual RMS "
          f"{100 * s['residual_rms_bw']:.2f} % BW")
    for f_ in fs:
        print("  " + f_.line())
    pos = np.array([st.contact_positions for st in states])
    f = np.array([st.contact_forces for st in states])
    loaded = np.any(f != 0, axis=2)
    both = loaded[1:] & loaded[:-1]
    print("  loaded points: |z| ≤ %.2e m, motion ≤ %.2e m per frame (horizontal %.2e)" % (
        np.abs(pos[..., 2][loaded]).max(), np.linalg.norm(pos[1:] - pos[:-1], axis=2)[both].max(),
        np.linalg.norm(pos[1:, :, :2] - pos[:-1, :, :2], axis=2)[both].max()))
    if a.save:
        import pickle
        pickle.dump((model, states, x), open(a.save, "wb"))


if __name__ == "__main__":
    sys.exit(main())
