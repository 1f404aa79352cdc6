"""The decomposition engine against independent answers: Pinocchio's own constrained dynamics,
superposition of dynamically consistent states, and clear errors on bad input."""
import numpy as np
import pinocchio as pin
import pytest

from gait_support.decomposition import Decomposer
from gait_support.state import GaitState, StateError

from biped import build_biped, standing_q


@pytest.fixture(scope="module")
def model():
    return build_biped()


def frame_tools(model):
    """A copy of the skeleton with a Pinocchio frame at every contact and path point (the test's
    own route to positions and Jacobians, apart from the engine's vectorized one)."""
    pm = pin.Model(model.pin_model)
    ids = {}

    def frame(body, loc, name):
        b = model.bodies[body]
        pl = b.placement * pin.SE3(np.eye(3), np.asarray(loc, float))
        ids[name] = pm.addFrame(pin.Frame(name, b.joint_id, pl, pin.FrameType.OP_FRAME))

    for c in model.contacts:
        frame(c.body, c.location, c.name)
    for m in model.muscles:
        for k, p in enumerate(m.points):
            frame(p.body, p.location, f"{m.name}#{k}")
    return pm, pm.createData(), ids


def point_jac(pm, data, fid):
    return pin.getFrameJacobian(pm, data, fid, pin.LOCAL_WORLD_ALIGNED)[:3]


def muscle_tau(model, pm, data, ids, F):
    """Σ_i F_i R_i with R = −∂l/∂q from frame Jacobians (Eq. 1's R(q) f_M)."""
    tau = np.zeros(pm.nv)
    for m, f in zip(model.muscles, F):
        P = [data.oMf[ids[f"{m.name}#{k}"]].translation for k in range(len(m.points))]
        Js = [point_jac(pm, data, ids[f"{m.name}#{k}"]) for k in range(len(m.points))]
        for a in range(len(P) - 1):
            u = (P[a + 1] - P[a]) / np.linalg.norm(P[a + 1] - P[a])
            tau -= f * u @ (Js[a + 1] - Js[a])
    return tau


def ligament_tau(model, q, qd):
    """Γ(q, q̇) of Eq. 1, written out from the Ligament docstring."""
    tau = np.zeros(model.n)
    for L in model.ligaments:
        i = model.coordinate_index[L.coordinate]
        tau[i] += (L.k_lower * np.exp(-L.b_lower * (q[i] - L.lower))
                   - L.k_upper * np.exp(L.b_upper * (q[i] - L.upper)) - L.damping * qd[i])
    return tau


def random_state(model, rng, feet=("r", "l")):
    """A state that obeys Eq. 1 exactly: random q, q̇, muscle and actuator forces and contact
    forces (fz > 1 % BW) at every point of the given feet, q̈ solved from the equations of motion."""
    pm, data, ids = frame_tools(model)
    q = standing_q(model) + rng.normal(0, 0.2, model.n)
    qd = rng.normal(0, 1.0, model.n)
    F = rng.uniform(0, 800, len(model.muscles))
    Fa = rng.normal(0, 20, len(model.actuators))
    pin.computeJointJacobians(pm, data, q)
    pin.framesForwardKinematics(pm, data, q)
    pts = [c for c in model.contacts if c.foot in feet]
    f = np.column_stack([rng.normal(0, 30, (len(pts), 2)), rng.uniform(20, 300, len(pts))])
    tau = muscle_tau(model, pm, data, ids, F)
    for a, fa in zip(model.actuators, Fa):
        tau[model.coordinate_index[a.coordinate]] += fa
    tau += ligament_tau(model, q, qd)
    for c, fc in zip(pts, f):
        tau += point_jac(pm, data, ids[c.name]).T @ fc
    qdd = np.linalg.solve(pin.crba(pm, data, q), tau - pin.nonLinearEffects(pm, data, q, qd))
    pos = np.array([data.oMf[ids[c.name]].translation for c in pts])
    return GaitState(time=0.0, coordinate_names=model.coordinates, q=q, qd=qd, qdd=qdd,
                     muscle_names=model.muscle_names, muscle_forces=F,
                     actuator_names=model.actuator_names, actuator_forces=Fa,
                     contact_names=tuple(c.name for c in pts), contact_positions=pos,
                     contact_forces=f, body_weight=model.body_weight)


@pytest.mark.parametrize("contact_model", ["points", "weld"])
@pytest.mark.parametrize("feet", [("r",), ("l",), ("r", "l")])
def test_superposition_closes_to_round_off(model, feet, contact_model):
    dec = Decomposer(model, contact_model=contact_model)
    rng = np.random.default_rng(7)
    for _ in range(10):
        st = random_state(model, rng, feet)
        res = dec.decompose(st)
        if contact_model == "points":
            assert len(res.enforced_points) == len(st.contact_names)
        else:  # each hindfoot welded, each toe point alone
            assert len(res.enforced_points) == 2 * len(feet)
        assert res.closure_error_bw < 1e-9
        # each foot's whole resultant (not only fz) closes
        want_r = st.contact_forces[[model.contacts[dec.contact_index[n]].foot == "r"
                                    for n in st.contact_names]].sum(axis=0)
        assert np.allclose(res.force_right.sum(axis=0), want_r, atol=1e-9 * model.body_weight)
        # the COM accelerations add up to the real one: Σ fz / m − g
        assert res.com_az.sum() == pytest.approx(st.contact_forces[:, 2].sum() / model.mass
                                                 - model.g, abs=1e-9)


def _constrained(model, q, v, tau, points, gravity=True):
    """Pinocchio's own constrained forward dynamics with CONTACT_3D at the given points."""
    pm = pin.Model(model.pin_model)
    if not gravity:
        pm.gravity = pin.Motion.Zero()
    data = pm.createData()
    cms = pin.StdVec_RigidConstraintModel()
    for c in points:
        b = model.bodies[c.body]
        pl = b.placement * pin.SE3(np.eye(3), np.asarray(c.location, float))
        cms.append(pin.RigidConstraintModel(pin.ContactType.CONTACT_3D, pm, b.joint_id, pl,
                                            pin.LOCAL_WORLD_ALIGNED))
    cds = pin.StdVec_RigidConstraintData()
    for cm in cms:
        cds.append(cm.createData())
    pin.initConstraintDynamics(pm, data, cms, cds)
    prox = pin.ProximalSettings(1e-14, 1e-12, 50)
    pin.constraintDynamics(pm, data, q, v, tau, cms, cds, prox)
    return np.array([np.asarray(cd.contact_force.linear) for cd in cds])


def _wrench(points, forces):
    """Net force and moment about the ground origin of forces at the points' world positions."""
    return np.concatenate([forces.sum(axis=0), np.cross(points, forces).sum(axis=0)])


def test_each_action_agrees_with_pinocchio_constraint_dynamics(model):
    """Gravity and one muscle, each alone, against constraintDynamics. Three points on a rigid
    body already leave the split along the lines between them free (9 forces, 6 equations), so
    the comparison is per foot: the net force and moment, which are unique."""
    rng = np.random.default_rng(3)
    dec = Decomposer(model)
    # three points per hindfoot: the constraint forces are unique
    keep = ("heel_med_r", "heel_lat_r", "met_med_r", "heel_med_l", "heel_lat_l", "met_lat_l")
    points = [c for c in model.contacts if c.name in keep]
    for _ in range(5):
        st = random_state(model, rng)
        sel = [st.contact_names.index(n) for n in keep]
        st = GaitState(time=0.0, coordinate_names=st.coordinate_names, q=st.q, qd=st.qd,
                       qdd=st.qdd, muscle_names=st.muscle_names, muscle_forces=st.muscle_forces,
                       contact_names=keep, contact_positions=st.contact_positions[sel],
                       contact_forces=st.contact_forces[sel], body_weight=st.body_weight)
        res = dec.decompose(st)
        assert res.enforced_points == tuple(c.name for c in points)
        zero = np.zeros(model.n)
        lam_g = _constrained(model, st.q, zero, zero, points)
        pos = st.contact_positions
        feet = [slice(0, 3), slice(3, 6)]
        for f in feet:
            np.testing.assert_allclose(
                _wrench(pos[f], res.point_forces[dec.layout.index("gravity")][f]),
                _wrench(pos[f], lam_g[f]), rtol=1e-7, atol=1e-7)
        pm, data, ids = frame_tools(model)
        pin.computeJointJacobians(pm, data, st.q)
        pin.framesForwardKinematics(pm, data, st.q)
        i = 1  # one muscle alone
        F = np.zeros(len(model.muscles))
        F[i] = st.muscle_forces[i]
        lam_m = _constrained(model, st.q, zero, muscle_tau(model, pm, data, ids, F), points,
                             gravity=False)
        for f in feet:
            np.testing.assert_allclose(_wrench(pos[f], res.point_forces[i][f]),
                                       _wrench(pos[f], lam_m[f]), rtol=1e-7, atol=1e-7)


def test_velocity_terms_agree_with_pinocchio_one_point_per_foot(model):
    rng = np.random.default_rng(5)
    dec = Decomposer(model)
    keep = ("met_med_r", "heel_lat_l")
    points = [c for c in model.contacts if c.name in keep]
    for _ in range(5):
        st = random_state(model, rng)
        sel = [st.contact_names.index(n) for n in keep]
        st = GaitState(time=0.0, coordinate_names=st.coordinate_names, q=st.q, qd=st.qd,
                       qdd=st.qdd, contact_names=keep, contact_positions=st.contact_positions[sel],
                       contact_forces=st.contact_forces[sel], body_weight=st.body_weight)
        res = dec.decompose(st)
        lam_v = _constrained(model, st.q, st.qd, np.zeros(model.n), points, gravity=False)
        np.testing.assert_allclose(res.point_forces[dec.layout.index("velocity")], lam_v,
                                   rtol=1e-6, atol=1e-6)


def test_small_regularization_leaves_the_answer(model):
    """Eq. 6 with a unit-free ε = δ·λ_max(A)²: a small δ changes no foot's force measurably, and
    the split among a foot's points is the least-norm one either way (ε → 0⁺ selects it)."""
    rng = np.random.default_rng(11)
    st = random_state(model, rng)
    a = Decomposer(model).decompose(st)
    b = Decomposer(model, regularization=1e-14).decompose(st)
    g = a.layout.index("gravity")
    for x, y in ((a.force_right, b.force_right), (a.force_left, b.force_left)):
        assert np.allclose(x[:g + 1], y[:g + 1], atol=1e-6 * model.body_weight, rtol=0)
    # the seed's unweighted ε = 1 in SI units lets the force term decide (notes: −97 % of gravity)
    c = Decomposer(model, regularization=1.0).decompose(st)
    assert abs(c.fz_total[g] - a.fz_total[g]) > 0.1 * abs(a.fz_total[g])


def test_gravity_alone_with_both_feet_flat_agrees_with_pinocchio(model):
    """Standing with both feet flat (every point enforced: redundant), gravity alone: each foot's
    vertical force is that of Pinocchio's own constrained dynamics (per rigid body the resultant
    is unique), and the total lies between 0 and 1 BW (seed §4)."""
    rng = np.random.default_rng(2)
    st = random_state(model, rng)
    st.q[:] = standing_q(model)
    st.q[model.coordinate_index["knee_r"]] = st.q[model.coordinate_index["knee_l"]] = 0.0
    dec = Decomposer(model)
    res = dec.decompose(st)
    assert len(res.enforced_points) == len(model.contacts)
    points = [model.contacts[dec.contact_index[n]] for n in res.enforced_points]
    zero = np.zeros(model.n)
    lam = _constrained(model, st.q, zero, zero, points)
    g = res.layout.index("gravity")
    for foot, fz in (("r", res.fz_right[g]), ("l", res.fz_left[g])):
        want = sum(lam[i, 2] for i, c in enumerate(points) if c.foot == foot)
        assert fz == pytest.approx(want, rel=1e-7, abs=1e-7 * model.body_weight), foot
    assert 0.0 < res.fz_total[g] <= model.body_weight * (1 + 1e-9)


@pytest.mark.parametrize("field,mutate,msg", [
    ("q", lambda s: s.q.__setitem__(0, np.nan), "q: not finite"),
    ("muscle_forces", lambda s: setattr(s, "muscle_forces", s.muscle_forces[:-1]), "muscle_forces"),
    ("coordinate_names", lambda s: setattr(s, "coordinate_names",
                                           ("nope",) + s.coordinate_names[1:]), "unknown"),
    ("muscle_names", lambda s: setattr(s, "muscle_names",
                                       ("nope",) + s.muscle_names[1:]), "muscle_names: unknown"),
    ("contact_forces", lambda s: s.contact_forces.__setitem__((0, 2), np.inf), "contact_forces"),
    ("muscle_forces", lambda s: s.muscle_forces.__setitem__(1, -3e13),
     r"muscle_forces: a value of magnitude 3e\+13, above 1e\+12"),
    # knee ligament: 2 N·m·exp(20/rad · 0.8 rad) = 1.78e7 N·m at 0.8 rad past its 2.2-rad limit
    ("q", lambda s: s.q.__setitem__(s.coordinate_names.index("knee_r"), 3.0),
     r"q: coordinate knee_r = 3 rad is 0.8 rad beyond its ligament limits \[0, 2.2\]: the "
     r"ligament torque \(-1.78e\+07 N·m\) is not physical"),
    # and its damping, 0.5 N·m·s/rad, at 1e7 rad/s
    ("qd", lambda s: (s.q.__setitem__(s.coordinate_names.index("knee_r"), 1.0),
                      s.qd.__setitem__(s.coordinate_names.index("knee_r"), 1e7)),
     r"qd: coordinate knee_r moves at 1e\+07 rad/s: the ligament torque \(-5e\+06 N·m\)"),
])
def test_bad_states_are_named(model, field, mutate, msg):
    st = random_state(model, np.random.default_rng(0))
    mutate(st)
    with pytest.raises(StateError, match=msg):
        Decomposer(model).decompose(st)


def test_force_plate_state_closes_with_the_rolling_contact(model):
    """A recording's per-foot load (force at the centre of pressure and free torque), applied
    through Eq. 1, is taken apart by the rolling contact (model b) and put back together."""
    rng = np.random.default_rng(4)
    pm, data, ids = frame_tools(model)
    dec = Decomposer(model, contact_model="rolling")
    for _ in range(10):
        q = standing_q(model) + rng.normal(0, 0.2, model.n)
        qd = rng.normal(0, 1.0, model.n)
        pin.computeJointJacobians(pm, data, q)
        pin.framesForwardKinematics(pm, data, q)
        tau = ligament_tau(model, q, qd) - pin.nonLinearEffects(pm, data, q, qd)
        loads = []
        for foot in ("r", "l"):
            b = model.bodies[f"calcn_{foot}"]
            loc = np.array([rng.uniform(-0.04, 0.16), rng.uniform(-0.03, 0.03), -0.08])
            fid = pm.addFrame(pin.Frame(f"cop_{foot}_{_}", b.joint_id,
                                        b.placement * pin.SE3(np.eye(3), loc), pin.FrameType.OP_FRAME))
            data = pm.createData()
            pin.computeJointJacobians(pm, data, q)
            pin.framesForwardKinematics(pm, data, q)
            Jf = pin.getFrameJacobian(pm, data, fid, pin.LOCAL_WORLD_ALIGNED)
            F = np.array([rng.normal(0, 40), rng.normal(0, 20), rng.uniform(50, 600)])
            Tz = rng.normal(0, 3)
            tau += Jf[:3].T @ F + Jf[5] * Tz
            loads.append((foot, f"calcn_{foot}", F, data.oMf[fid].translation.copy(), [0, 0, Tz]))
        qdd = np.linalg.solve(pin.crba(pm, data, q), tau)
        st = GaitState(time=0.0, coordinate_names=model.coordinates, q=q, qd=qd, qdd=qdd,
                       foot_names=[x[0] for x in loads], foot_bodies=[x[1] for x in loads],
                       foot_forces=[x[2] for x in loads], foot_cops=[x[3] for x in loads],
                       foot_torques=[x[4] for x in loads], body_weight=model.body_weight)
        res = dec.decompose(st)
        assert res.enforced_points == ("rolling_r", "rolling_l")
        assert res.closure_error_bw < 1e-9
        assert np.allclose(res.force_right.sum(axis=0), loads[0][2], atol=1e-8)


def test_views_of_pinocchio_data_give_the_per_joint_answer(model, monkeypatch):
    """The engine reads data.oMi, data.v and data.a through strided views when Pinocchio's memory
    layout is the expected one (checked at binding); any other layout falls back to one Python
    call per joint. Both give the same frame."""
    from gait_support import decomposition as D
    rng = np.random.default_rng(11)
    states = [random_state(model, rng, feet) for feet in (("r",), ("r", "l"))]
    fast = Decomposer(model)
    got = [fast.decompose(s) for s in states]
    assert fast._kin._views is not None  # this Pinocchio: the views are in use

    def no_views(self, data):
        self._bound, self._views = data, None
    monkeypatch.setattr(D._JointKinematics, "_bind", no_views)
    slow = Decomposer(model)
    for s, a in zip(states, got):
        b = slow.decompose(s)
        assert slow._kin._views is None
        for f in ("fz_right", "fz_left", "force_right", "force_left", "point_forces", "com_az"):
            np.testing.assert_allclose(getattr(b, f), getattr(a, f), rtol=0,
                                       atol=1e-9 * model.body_weight)


@pytest.mark.parametrize("rank", [3, 5, 8])
def test_delassus_inverse_plain_and_pivoted_agree_with_the_pseudoinverse(model, rank):
    """A⁺ of an (8 × 8) positive semidefinite A of the given rank: the plain Cholesky branch (full
    rank only), the pivoted one, and numpy's SVD pseudo-inverse agree."""
    rng = np.random.default_rng(rank)
    B = rng.normal(size=(8, rank)) * np.array([30.0, 1.0, 0.2, 5.0, 10.0, 0.3, 7.0, 0.5])[:, None]
    A = B @ B.T
    want = np.linalg.pinv(A, rcond=1e-9, hermitian=True)
    dec = Decomposer(model)
    first = dec._pinv(A)  # plain Cholesky tried first (and kept only at full rank)
    assert dec._full_rank[8] is (rank == 8)
    dec._full_rank[8] = False
    pivoted = dec._pinv(A)
    scale = np.abs(want).max()
    np.testing.assert_allclose(first, want, rtol=0, atol=1e-8 * scale)
    np.testing.assert_allclose(pivoted, want, rtol=0, atol=1e-8 * scale)


def test_states_whose_contact_points_lie_off_the_models_are_reported(tmp_path, capsys):
    """A bag whose contact positions are not the model's points at q (states made with another
    contacts file): ``decompose`` names the point, the distance and the time on one stderr line
    (serial and on 2 processes) and decomposes as before (the positions do not enter Eqs. 4–6);
    the bundled walk's positions are the model's and give no such line."""
    import dataclasses
    import math
    from pathlib import Path

    from gait_support import bag
    from gait_support.cli import main
    from gait_support.decomposition import CONTACT_CHECK_EVERY
    from gait_support.model import load_model
    walk = Path(__file__).resolve().parent.parent / "bags" / "normal_walk.mcap"
    states = list(bag.read_states(walk))
    dec = Decomposer(load_model("default"))
    checked = [o for o in (dec.decompose(st).contact_offset for st in states) if not math.isnan(o)]
    assert len(checked) >= len(states) // CONTACT_CHECK_EVERY and max(checked) < 1e-9
    moved = tmp_path / "moved.mcap"
    bag.write_states(moved, [dataclasses.replace(st, contact_positions=st.contact_positions
                                                 + np.array([0.05, 0.0, 0.0])) for st in states])
    for j in ("1", "2"):
        assert main(["decompose", str(moved), "-o", str(tmp_path / f"m{j}.mcap"), "-j", j]) == 0
        lines = [x for x in capsys.readouterr().err.splitlines() if "contact_positions" in x]
        assert len(lines) == 1 and str(moved) in lines[0] and "5.0 cm" in lines[0], lines
    assert main(["decompose", str(walk), "-o", str(tmp_path / "w.mcap")]) == 0
    assert "contact_positions" not in capsys.readouterr().err
    fz = [[fr.fz_total for _, fr in bag.read_support(tmp_path / f)] for f in ("m1.mcap", "w.mcap")]
    np.testing.assert_array_equal(fz[0], fz[1])
