"""The simulated walk (gait_support.simulate): equations of motion, derivatives, force bounds,
contact, GRF shape, gait events, decomposition closure, determinism.

Two walks per module (fixture, 200 Hz: the optimized construction's, the bundled walk, ~2 s; and
the GRF-first construction's, ~6 s); the shape and physics checks run on both, determinism on two
short coarse walks, and the committed bags/normal_walk.mcap is checked to be the optimized walk
(when present). The whole module takes ~25 s.
"""
import re
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from gait_support.decomposition import Decomposer
from gait_support.simulate import (WalkDesign, WalkParameters, simulate_walk, summarize,
                                   walk_parameters)

BAG = Path(__file__).resolve().parents[1] / "bags" / "normal_walk.mcap"


@pytest.fixture(scope="module")
def model():
    from gait_support.default_model import build_default_model
    return build_default_model()


@pytest.fixture(scope="module", params=("optimized", "grf"))
def walk(model, request):
    p = walk_parameters(request.param)
    d = WalkDesign(model, p).build()
    states = simulate_walk(model, params=p, design=d)
    return d, p, states


def _frames(model):
    pm = pin.Model(model.pin_model)
    ids = {}
    for c in model.contacts:
        b = model.bodies[c.body]
        pl = b.placement * pin.SE3(np.eye(3), np.asarray(c.location, float))
        ids[c.name] = pm.addFrame(pin.Frame(c.name, b.joint_id, pl, pin.FrameType.OP_FRAME))
    return pm, pm.createData(), ids


class _Eq1:
    """Eq. 1's residual of a state by routes independent of the simulator's force solver:
    Pinocchio's crba and nonLinearEffects, contact Jacobians of Pinocchio frames added here,
    moment arms by central differences of the muscle lengths, the ligament law written out."""

    def __init__(self, model):
        from gait_support.decomposition import MusclePaths
        self.model = model
        self.pm, self.data, self.ids = _frames(model)
        self.paths = MusclePaths(model)
        self.act = np.array([model.coordinate_index[a.coordinate] for a in model.actuators])

    def _lengths(self, x):
        pm, data, cm = self.pm, self.data, self.model.coordinate_map
        xf, _, _, _ = cm.full(x, np.zeros_like(x))
        pin.forwardKinematics(pm, data, xf)
        pin.computeJointJacobians(pm, data, xf)
        H = np.array([Mi.homogeneous for Mi in data.oMi])
        return self.paths.evaluate(data, H[:, :3, :3], H[:, :3, 3], data.J, x)[0]

    def relative_residual(self, st) -> float:
        """max |M q̈ + h − (R f_M + τ_lig + τ_act + Σ J_iᵀ f_i)| / (max |M q̈ + h| + BW)."""
        model, pm, data = self.model, self.pm, self.data
        q, qd, qdd = st.q, st.qd, st.qdd
        qf, vf, af, T = model.coordinate_map.full(q, qd)
        M = pin.crba(pm, data, qf)
        M = np.triu(M) + np.triu(M, 1).T
        h = pin.nonLinearEffects(pm, data, qf, vf)
        lhs = T.T @ (M @ (T @ qdd + af) + h)
        # muscle lengths by central differences in the model coordinates → R = −∂l/∂q
        R = np.zeros((model.n, len(model.muscles)))
        for j in range(model.n):
            e = np.zeros(model.n)
            e[j] = 1e-6
            R[j] = -(self._lengths(q + e) - self._lengths(q - e)) / 2e-6
        tau = R @ st.muscle_forces
        for L in model.ligaments:
            i = model.coordinate_index[L.coordinate]
            tau[i] += (L.k_lower * np.exp(-L.b_lower * (q[i] - L.lower))
                       - L.k_upper * np.exp(L.b_upper * (q[i] - L.upper)) - L.damping * qd[i])
        np.add.at(tau, self.act, st.actuator_forces)
        pin.forwardKinematics(pm, data, qf)
        pin.computeJointJacobians(pm, data, qf)
        pin.updateFramePlacements(pm, data)
        for name, f in zip(st.contact_names, st.contact_forces):
            J = pin.getFrameJacobian(pm, data, self.ids[name], pin.LOCAL_WORLD_ALIGNED)[:3] @ T
            tau += J.T @ f
        return float(np.max(np.abs(lhs - tau)) / (np.abs(lhs).max() + model.body_weight))


def test_equations_of_motion_hold_to_round_off(model, walk):
    """M q̈ + h = R f_M + τ_lig + τ_act + Σ J_iᵀ f_i, with the moment arms from finite differences
    of the muscle lengths (the engine's MusclePaths) and contact Jacobians from Pinocchio frames."""
    _, _, states = walk
    eq1 = _Eq1(model)
    for st in states[::7]:
        # finite-difference moment arms: 1e-6 relative
        assert eq1.relative_residual(st) < 1e-6


def test_velocities_and_accelerations_are_the_derivatives(model, walk):
    d, p, _ = walk
    t = -0.02 + np.arange(4001) / 20000.0 * 1.25  # over the whole window, 16 kHz
    q, qd, qdd = d.evaluate(t)
    h = t[1] - t[0]
    fd1 = (q[2:] - q[:-2]) / (2 * h)
    fd2 = (qd[2:] - qd[:-2]) / (2 * h)
    assert np.max(np.abs(fd1 - qd[1:-1])) < 1e-4 * (1 + np.abs(qd).max())
    assert np.max(np.abs(fd2 - qdd[1:-1])) < 1e-3 * (1 + np.abs(qdd).max())


def test_accelerations_bounded(model, walk):
    """No spikes: pelvis translations < 15 m/s² and pelvis/trunk rotations < 30 rad/s² (the
    optimized walk's trunk: < 100, see below); leg joints below 600 rad/s² (a guard against spikes:
    the GRF-first swing join just before heel strike reaches 442 rad/s² at the knee, the optimized
    walk's toes 480 at toe off; the physiological goal of ~150 rad/s² is the xfail below)."""
    _, p, states = walk
    qdd = np.abs(np.array([s.qdd for s in states]))
    names = model.coordinates
    trans = [names.index(n) for n in ("pelvis_tx", "pelvis_ty", "pelvis_tz")]
    trunk = [i for i, n in enumerate(names) if n.startswith(("pelvis_", "lumbar_")) and i not in trans]
    legs = [i for i in range(model.n) if i not in trans and i not in trunk]
    assert qdd[:, trans].max() < 15.0
    # the optimized walk's trunk: up to 74 rad/s² (lumbar extension), its 8th harmonic 1.2°
    assert qdd[:, trunk].max() < (100.0 if p.construction == "optimized" else 30.0)
    assert qdd[:, legs].max() < 600.0


@pytest.mark.xfail(reason="GRF-first: the swing joins just before heel strike (knee 442, ankle "
                          "339 rad/s²) and after toe off (hip 175) exceed it (see the module "
                          "docstring); optimized: the toes at toe off (480), knee 151",
                   strict=True)
def test_accelerations_physiological(model, walk):
    _, _, states = walk
    qdd = np.abs(np.array([s.qdd for s in states]))
    assert qdd.max() < 150.0


def test_stance_feet_on_the_ground(model, walk):
    """Loaded points are on the ground (z = 0) and do not slip; no point is far below it. The
    optimized walk's are held by the optimization's contact rows, not exactly: within 0.51 mm of
    the ground while they carry more than 0.1 BW (a spring contact as the seed's sinks 4–12 mm),
    within 1.6 mm as they unload, sliding at most 0.06 mm a frame under load."""
    _, p, states = walk
    pos = np.array([s.contact_positions for s in states])
    f = np.array([s.contact_forces for s in states])
    loaded = np.any(f != 0, axis=2)
    both = loaded[1:] & loaded[:-1]
    slip = np.linalg.norm(pos[1:, :, :2] - pos[:-1, :, :2], axis=2)
    if p.construction == "optimized":
        heavy = f[..., 2] > 0.1 * model.body_weight
        assert np.abs(pos[..., 2][heavy]).max() < 0.8e-3
        assert np.abs(pos[..., 2][loaded]).max() < 2e-3
        assert slip[heavy[1:] & heavy[:-1]].max() < 0.15e-3
        assert slip[both].max() < 0.4e-3
    else:
        assert np.abs(pos[..., 2][loaded]).max() < 1e-6
        assert np.linalg.norm(pos[1:] - pos[:-1], axis=2)[both].max() < 1e-6
    # unloaded (swing) points: the late-swing heel dips < 0.1 mm (documented in simulate.py)
    assert pos[..., 2][~loaded].min() > -0.001


def test_forces_within_bounds_and_friction_cones(model, walk):
    _, p, states = walk
    fmax = np.array([m.max_isometric_force for m in model.muscles])
    mu = model.spring.mu
    thr = 0.01 * model.body_weight
    for st in states:
        assert np.all(st.muscle_forces >= 0) and np.all(st.muscle_forces <= fmax * (1 + 1e-12))
        f = st.contact_forces
        loaded = np.any(f != 0, axis=1)
        assert np.all(f[loaded, 2] > thr)
        assert np.all(np.hypot(f[:, 0], f[:, 1]) <= mu * f[:, 2] + 1e-9)


def test_residuals_small(model, walk):
    _, _, states = walk
    assert summarize(states)["residual_rms_bw"] < 0.05


def test_grf_shape(model, walk):
    """The double hump of normal walking: peaks 1.05–1.25 BW, the valley 0.7–0.9 BW."""
    s = summarize(walk[2])
    assert 1.05 <= s["peak1"] <= 1.25 and 1.05 <= s["peak2"] <= 1.25
    assert 0.7 <= s["valley"] <= 0.9
    BW = model.body_weight
    total = np.array([st.contact_forces[:, 2].sum() for st in walk[2]]) / BW
    assert total.max() < 1.25  # no spikes in double support either
    # smooth: no frame-to-frame jump of the total vertical GRF above 0.1 BW at 200 Hz
    assert np.abs(np.diff(total)).max() < 0.1


def test_timing(model, walk):
    _, p, states = walk
    assert p.cycle_time == pytest.approx(1.1) and p.speed == pytest.approx(1.1)
    assert states[1].time - states[0].time == pytest.approx(1 / 200.0)
    i, j = model.coordinate_index["pelvis_tx"], 220  # one cycle later (periodic design)
    assert abs(states[j].q[i] - states[0].q[i]) / 1.1 == pytest.approx(p.speed, rel=1e-6)
    assert np.allclose(states[j].q[i + 1:], states[0].q[i + 1:], atol=1e-9)


def test_events_in_order_and_closure(model, walk):
    _, _, states = walk
    dec = Decomposer(model)
    seq = {"r": [], "l": []}
    worst = 0.0
    for i, st in enumerate(states):
        r = dec.decompose(st)
        worst = max(worst, r.closure_error_bw)
        if i == 0:
            continue  # the first frame's events only say which foot is already down
        for e in r.events:
            name, foot = e.split("_")
            seq[foot].append(name)
    assert worst < 1e-6
    for foot in ("r", "l"):
        s = [e for e in seq[foot] if e in ("HS", "FF", "HO", "TO")]
        k = s.index("HS")
        assert s[k:k + 4] == ["HS", "FF", "HO", "TO"], (foot, s)


def test_deterministic(model):
    p = WalkParameters(grid=110, iterations=3, height_iterations=2)
    a = simulate_walk(model, params=p, duration=0.05)
    b = simulate_walk(model, params=p, duration=0.05)
    for x, y in zip(a, b):
        assert np.array_equal(x.q, y.q) and np.array_equal(x.muscle_forces, y.muscle_forces)
        assert np.array_equal(x.contact_forces, y.contact_forces)


@pytest.mark.skipif(not BAG.exists(), reason="bags/normal_walk.mcap not made")
def test_bundled_bag_is_this_walk(model):
    """bags/normal_walk.mcap is ``gait-support simulate`` of the current code and model (remake it
    with ``gait-support simulate --output bags/normal_walk.mcap`` when this fails)."""
    from gait_support.bag import read_states
    bag = list(read_states(BAG))
    states = simulate_walk(model)
    assert len(bag) == len(states)
    feet = np.array(states[0].contact_feet)
    bw = model.body_weight
    for a, b in zip(bag[::10], states[::10]):
        assert a.time == pytest.approx(b.time, abs=1e-9)
        assert np.allclose(a.q, b.q, atol=1e-9) and np.allclose(a.qdd, b.qdd, atol=1e-6)
        assert np.allclose(a.muscle_forces, b.muscle_forces, atol=1e-3 * bw)
        # each foot's resultant is unique; how it is split among the foot's loaded points is
        # decided only by the small regularization of the friction-cone weights, so the split can
        # move by a few newtons with the BLAS summation order (threads): compared loosely
        for f in "rl":
            on = feet == f
            assert np.allclose(a.contact_forces[on].sum(0), b.contact_forces[on].sum(0),
                               atol=1e-5 * bw)
        assert np.allclose(a.contact_forces, b.contact_forces, atol=1e-2 * bw)


def test_static_optimization_options_keep_the_equations(model):
    """The alternative criteria (cubed activations by IRLS, fibre-volume weights, unweighted
    squared activations) still give forces within their bounds that satisfy the equations of
    motion (the actuators take the remainder)."""
    from dataclasses import replace
    p = WalkParameters(grid=110, iterations=3, height_iterations=2)
    d = WalkDesign(model, p).build()
    fmax = np.array([m.max_isometric_force for m in model.muscles])
    base = simulate_walk(model, params=p, design=d, duration=0.04)
    for kw in ({"muscle_cost_power": 3.0}, {"muscle_weighting": "volume"},
               {"muscle_weighting": "none"}):
        pk = replace(p, **kw)
        states = simulate_walk(model, params=pk, design=d, duration=0.04)
        eq1 = _Eq1(model)
        differs = False
        for st, b0 in zip(states[::2], base[::2]):
            assert np.all(st.muscle_forces >= 0) and np.all(st.muscle_forces <= fmax * (1 + 1e-12))
            assert eq1.relative_residual(st) < 1e-6
            differs |= not np.allclose(st.muscle_forces, b0.muscle_forces)
        assert differs, kw


def test_optimized_walk_has_a_normal_stance_knee(model, walk):
    """The optimized walk's stance knee from foot flat to heel off stays near normative (5–20°,
    Winter 2009: ~18° at loading response, ~5° before heel off), not the GRF-first design's
    crouch (26–42°)."""
    d, p, _ = walk
    ik, sg = d.idx[("knee", "r")], d.sign[("knee", "r")]
    ph = np.mod(d.phase(d.ts, "r"), 1.0)
    knee = np.rad2deg(sg * d.Q[(ph > p.foot_flat) & (ph < p.heel_off), ik])
    if p.construction == "optimized":
        assert 3.0 < knee.min() and knee.max() < 22.0
    else:
        assert knee.min() > 22.0  # the crouch the README and the module docstring state


def test_a_bad_walk_series_file_names_the_file_and_field(model, tmp_path):
    import json
    from gait_support.walk_series import DATA_FILE, WalkSeriesError
    spec = json.loads(DATA_FILE.read_text())
    cases = {"period": lambda d: d.pop("period"),
             "coordinates' lacks knee_angle_r": lambda d: d["coordinates"].pop("knee_angle_r"),
             "coordinates.hip_flexion_r": lambda d: d["coordinates"]["hip_flexion_r"]["cos"].pop()}
    for field, spoil in cases.items():
        bad = json.loads(json.dumps(spec))
        spoil(bad)
        f = tmp_path / "walk.json"
        f.write_text(json.dumps(bad))
        d = WalkDesign(model, walk_parameters("optimized"))
        with pytest.raises(WalkSeriesError, match=re.escape(str(f)) + ".*" + re.escape(field)):
            d._build_optimized(f)
    # the stored walk is 1.1 m/s only: another speed is refused, naming the file; so is another
    # loaded-point schedule than the one the series were optimized with
    with pytest.raises(WalkSeriesError, match=re.escape(str(DATA_FILE)) + ".*rate"):
        WalkDesign(model, walk_parameters("optimized", speed=1.3)).build()
    from dataclasses import replace
    other = replace(walk_parameters("optimized"), met_share="smooth")
    with pytest.raises(WalkSeriesError, match=re.escape(str(DATA_FILE)) + ".*walk_parameters"):
        WalkDesign(model, other).build()


def test_kinematics_construction_keeps_the_physics(model):
    """``construction="kinematics"`` (the normative angles first, the pelvis height by least
    squares, the GRF from the COM): on a coarse design, the equations of motion hold to round-off,
    the loaded points are on the ground without slip and in their friction cones, and the stance
    knee stays near the normative one (no crouch)."""
    from dataclasses import replace
    from gait_support.simulate import walk_parameters
    p = replace(walk_parameters("kinematics"), grid=220, iterations=3)
    assert p.construction == "kinematics"
    d = WalkDesign(model, p).build()
    states = simulate_walk(model, params=p, design=d, duration=0.2)
    eq1 = _Eq1(model)
    fmax = np.array([m.max_isometric_force for m in model.muscles])
    mu = model.spring.mu
    for st in states[::3]:
        assert np.all(st.muscle_forces >= 0) and np.all(st.muscle_forces <= fmax * (1 + 1e-12))
        assert eq1.relative_residual(st) < 1e-6
        f = st.contact_forces
        assert np.all(np.hypot(f[:, 0], f[:, 1]) <= mu * f[:, 2] + 1e-9)
    pos = np.array([s.contact_positions for s in states])
    f = np.array([s.contact_forces for s in states])
    loaded = np.any(f != 0, axis=2)
    assert loaded.any()
    assert np.abs(pos[..., 2][loaded]).max() < 1e-6
    both = loaded[1:] & loaded[:-1]
    assert np.linalg.norm(pos[1:] - pos[:-1], axis=2)[both].max() < 1e-6
    # the stance knee from foot flat to heel off: ~20–30° here (the height is lowered 12 mm for
    # reach), not the GRF-first design's crouch (37–46°)
    ik, sg = d.idx[("knee", "r")], d.sign[("knee", "r")]
    ph = np.mod(d.phase(d.ts, "r"), 1.0)
    knee = np.rad2deg(sg * d.Q[(ph > p.foot_flat) & (ph < p.heel_off), ik])
    assert knee.max() < 33.0


def test_strength_weights_do_not_depend_on_how_a_muscle_is_divided(model):
    """The default weights are w_i ∝ F_max,i (mean 1), so a muscle divided into actuators whose
    F_max add up costs the same at the same activation (with w_i = 1, n parts cost n times)."""
    from gait_support.simulate import muscle_weights
    w = muscle_weights(model, "strength")
    fmax = np.array([m.max_isometric_force for m in model.muscles])
    assert np.allclose(w / fmax, (w / fmax)[0]) and w.mean() == pytest.approx(1.0)
    assert WalkParameters().muscle_weighting == "strength"
    assert np.array_equal(muscle_weights(model, "none"), np.ones(len(model.muscles)))
    with pytest.raises(ValueError):
        muscle_weights(model, "pcsa")


def test_forefoot_share_options(model):
    """The metatarsal points' share of a foot's load goes 0 → 1 from foot flat to heel off for
    every ``met_share``; "prompt" and "cop" load the forefoot sooner than the quintic step."""
    from dataclasses import replace
    p = WalkParameters()
    sh = {}
    for kind in ("smooth", "prompt", "cop"):
        d = WalkDesign(model, replace(p, met_share=kind))
        T = d.T
        vals = [d.foot_load(ph * T, "r")[1] for ph in (p.foot_flat, p.foot_flat + 0.02, p.heel_off)]
        assert vals[0] == pytest.approx(0.0, abs=1e-12) and vals[2] == pytest.approx(1.0)
        sh[kind] = vals[1]
    assert sh["smooth"] < sh["cop"] < sh["prompt"]


def test_unknown_construction_is_refused(model):
    with pytest.raises(ValueError, match="construction"):
        WalkDesign(model, WalkParameters(construction="magic")).build()


def test_spline_swing_join_is_c2_smooth_and_clears_the_ground(model):
    """The experimental swing join (``swing_join="spline"``, issue 9; off by default): on the
    design's own splines q̈ has no jump at toe off or heel strike, the swing foot's points stay
    above the ground, and the swing legs' accelerations are well below the bundled walk's
    (hip 175, knee 442, ankle 339 rad/s²)."""
    p = WalkParameters(swing_join="spline")
    d = WalkDesign(model, p).build()
    T = p.cycle_time
    names = model.coordinates
    legs = [names.index(n) for n in ("hip_flexion_r", "knee_angle_r", "ankle_angle_r")]
    t = np.arange(0.0, T, 1e-3)
    ph = np.mod(d.phase(t, "r"), 1.0)
    _, _, qdd = d.evaluate(t)
    swing = ph > p.stance
    assert np.abs(qdd[swing][:, legs]).max() < 250.0
    for tb in (p.stance * T, T):  # toe off and the next heel strike, right leg
        a = d.evaluate(np.array([tb - 1e-4, tb + 1e-4]))[2]
        assert np.abs(a[1, legs] - a[0, legs]).max() < 5.0  # rad/s², i.e. no jump
    pts = [c.name for c in model.contacts if c.foot == "r"]
    q = d.evaluate(t[swing & (ph < 0.995)][::5])[0]
    zmin = np.inf
    for qi in q:
        d.kin.fk(qi)
        zmin = min(zmin, min(d.kin.point(c)[2] for c in pts))
    assert zmin > -1e-4
