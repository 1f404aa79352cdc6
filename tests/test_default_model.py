"""The embedded default model against anatomy (seed §2.1 and the published tables it cites),
not against numbers the code produced: structure, mass, standing posture, the signs and rough sizes
of muscle moment arms, left–right symmetry, analytic moment arms vs. finite differences, and a
quiet-standing decomposition."""
import math

import numpy as np
import pinocchio as pin
import pytest
from scipy.optimize import nnls

from gait_support.decomposition import Decomposer
from gait_support.default_model import (PELVIS_COORDINATES, SEGMENTS, build_default_model,
                                        load_model_file, DATA_FILE, standing_pose)
from gait_support.model import load_model
from gait_support.muscle_geometry import moment_arms
from gait_support.state import GaitState

CM = 0.01
LEG = ("hip_flexion", "hip_adduction", "hip_rotation", "knee_angle", "ankle_angle",
       "subtalar_angle", "mtp_angle")
LUMBAR = ("lumbar_extension", "lumbar_bending", "lumbar_rotation")
SEED_GROUPS = {"DF", "GMAX", "VAS", "GMEDA", "GMEDP", "SOL", "GAS", "HAMS", "RF", "ADM", "ILPSO"}


@pytest.fixture(scope="module")
def model():
    return build_default_model()


@pytest.fixture(scope="module")
def standing(model):
    return standing_pose(model)


def pose(model, q0, **deg):
    q = q0.copy()
    for k, v in deg.items():
        q[model.coordinate_index[k]] = math.radians(v)
    return q


def world_points(model, q, items):
    pm = model.pin_model
    data = pm.createData()
    pin.forwardKinematics(pm, data, model.coordinate_map.full(q, np.zeros(model.n))[0])
    out = []
    for body, loc in items:
        b = model.bodies[body]
        out.append(data.oMi[b.joint_id].act(b.placement.act(np.asarray(loc, float))))
    return np.array(out)


# --------------------------------------------------------------------------------------------
# Structure (seed §2.1)
# --------------------------------------------------------------------------------------------
def test_cached_and_loadable_by_name(model):
    assert build_default_model() is model
    assert load_model("default") is model
    fresh = load_model_file(DATA_FILE)
    assert fresh.coordinates == model.coordinates and fresh.muscle_names == model.muscle_names


def test_23_dof_and_their_names(model):
    assert model.n == 23 and model.pin_model.nv == 23 and model.pin_model.nq == 23
    want = set(PELVIS_COORDINATES) | set(LUMBAR) | {f"{c}_{s}" for c in LEG for s in "rl"}
    assert set(model.coordinates) == want
    assert model.coordinates[:6] == PELVIS_COORDINATES


def test_10_segments_with_mass(model):
    bodies = [b for b in model.bodies if b != "ground"]
    assert sorted(bodies) == sorted(SEGMENTS)
    assert all(model.bodies[b].mass > 0 for b in bodies)
    # the pelvis has 6 DOF to the ground, everything else branches from it
    pm = model.pin_model
    assert pm.nvs[model.bodies["pelvis"].joint_id] == 6
    assert pm.parents[model.bodies["torso"].joint_id] == model.bodies["pelvis"].joint_id
    for s in "rl":
        chain = [f"femur_{s}", f"tibia_{s}", f"calcn_{s}", f"toes_{s}"]
        dofs = [pm.nvs[model.bodies[b].joint_id] for b in chain]
        assert dofs == [3, 1, 2, 1]  # ball-and-socket, hinge, universal, hinge


def test_pelvis_dofs_are_ground_translations_then_rotations(model, standing):
    """pelvis_tx/ty/tz translate along ground x, y, z (z up); then tilt, list, rotation."""
    pm, ci = model.pin_model, model.coordinate_index
    q0 = standing
    origin = world_points(model, q0, [("pelvis", (0, 0, 0))])[0]
    for k, axis in zip(("pelvis_tx", "pelvis_ty", "pelvis_tz"), np.eye(3)):
        q = q0.copy()
        q[ci[k]] += 0.1
        moved = world_points(model, q, [("pelvis", (0, 0, 0))])[0]
        np.testing.assert_allclose(moved - origin, 0.1 * axis, atol=1e-12)
    # posterior tilt raises the front, positive list raises the left side, rotation turns left
    front, left = ("pelvis", (0.1, 0, 0)), ("pelvis", (0, 0.1, 0))
    base = world_points(model, q0, [front, left])
    assert world_points(model, pose(model, q0, pelvis_tilt=10), [front])[0][2] > base[0][2]
    assert world_points(model, pose(model, q0, pelvis_list=10), [left])[0][2] > base[1][2]
    assert world_points(model, pose(model, q0, pelvis_rotation=10), [front])[0][1] > base[0][1]
    assert pm.gravity.linear[2] < 0 and abs(pm.gravity.linear[2]) == pytest.approx(9.80665)


def test_joint_sign_conventions_move_segments_anatomically(model, standing):
    q0 = standing
    for s, med in (("r", 1.0), ("l", -1.0)):
        knee = ("femur_" + s, (0, 0, -0.43))
        ankle = ("tibia_" + s, (0, 0, -0.44))
        toe_tip = ("calcn_" + s, (0.15, 0, -0.04))
        k0, a0, t0 = world_points(model, q0, [knee, ankle, toe_tip])
        assert world_points(model, pose(model, q0, **{f"hip_flexion_{s}": 20}), [knee])[0][0] > k0[0] + 0.1
        # adduction moves the knee medially on both sides
        k = world_points(model, pose(model, q0, **{f"hip_adduction_{s}": 10}), [knee])[0]
        assert (k[1] - k0[1]) * med > 0.05
        # internal rotation turns the front of the thigh medially
        f0 = world_points(model, q0, [("femur_" + s, (0.1, 0, -0.2))])[0]
        f = world_points(model, pose(model, q0, **{f"hip_rotation_{s}": 20}),
                         [("femur_" + s, (0.1, 0, -0.2))])[0]
        assert (f[1] - f0[1]) * med > 0.02
        # knee flexion is negative: the ankle goes back
        assert world_points(model, pose(model, q0, **{f"knee_angle_{s}": -30}), [ankle])[0][0] < a0[0] - 0.1
        # dorsiflexion lifts the forefoot; inversion lifts the medial border of the foot
        assert world_points(model, pose(model, q0, **{f"ankle_angle_{s}": 15}), [toe_tip])[0][2] > t0[2] + 0.02
        med_edge = ("calcn_" + s, (0.10, med * 0.035, -0.04))
        lat_edge = ("calcn_" + s, (0.10, -med * 0.035, -0.04))
        m0, l0 = world_points(model, q0, [med_edge, lat_edge])
        m1, l1 = world_points(model, pose(model, q0, **{f"subtalar_angle_{s}": 15}), [med_edge, lat_edge])
        assert (m1[2] - m0[2]) - (l1[2] - l0[2]) > 0.01
        # mtp extension lifts the toe tip
        tip = ("toes_" + s, (0.07, 0, -0.02))
        z0 = world_points(model, q0, [tip])[0][2]
        assert world_points(model, pose(model, q0, **{f"mtp_angle_{s}": 20}), [tip])[0][2] > z0 + 0.01


def test_ankle_and_subtalar_axes_are_anatomical(model):
    """Inman 1976: the talocrural axis is near mediolateral, its lateral end lower (~8°); the
    subtalar axis runs up (~42°) and medially (~23°) from the heel to the talar neck."""
    for s, med in (("r", 1.0), ("l", -1.0)):
        jm = model.pin_model.joints[model.bodies[f"calcn_{s}"].joint_id]
        comp = jm.extract()
        ankle, sub = (np.asarray(j.extract().axis) for j in comp.joints)
        lateral = ankle if ankle @ np.array([0, -med, 0]) > 0 else -ankle  # pointing laterally
        assert abs(math.degrees(math.asin(-lateral[2]))) == pytest.approx(8, abs=4)
        assert lateral[2] < 0  # lateral end lower
        fwd = sub if sub[0] > 0 else -sub
        assert math.degrees(math.asin(fwd[2])) == pytest.approx(42, abs=6)
        assert math.degrees(math.atan2(med * fwd[1], fwd[0])) == pytest.approx(23, abs=6)
        # the subtalar axis lies below the ankle axis (an offset, not the same point)
        assert comp.jointPlacements[1].translation[2] < -0.01


def test_54_muscles_24_per_leg_6_trunk_and_seed_groups(model):
    sides = [m.side for m in model.muscles]
    assert len(model.muscles) == 54
    assert sides.count("r") == 24 and sides.count("l") == 24 and sides.count("") == 6
    for s in "rl":
        groups = {m.group for m in model.muscles if m.side == s}
        assert SEED_GROUPS <= groups
        assert all(m.name.endswith("_" + s) for m in model.muscles if m.side == s)
    trunk = sorted(m.group for m in model.muscles if m.side == "")
    assert trunk == ["EO", "EO", "ERCSPN", "ERCSPN", "IO", "IO"]
    for m in model.muscles:
        assert 50 < m.max_isometric_force < 6000
        assert 0.02 < m.optimal_fiber_length < 0.6 and 0.0 < m.tendon_slack_length < 0.6
        assert 0 <= m.pennation_angle < math.radians(30)


def test_10_contact_points_5_per_foot_with_roles(model):
    assert len(model.contacts) == 10
    for s in "rl":
        pts = {c.name: c for c in model.contacts if c.foot == s}
        assert set(pts) == {f"heel_med_{s}", f"heel_lat_{s}", f"met_med_{s}", f"met_lat_{s}", f"toe_{s}"}
        assert [c.role for c in pts.values()].count("heel") == 2
        assert [c.role for c in pts.values()].count("met") == 2
        assert pts[f"toe_{s}"].role == "toe" and pts[f"toe_{s}"].body == f"toes_{s}"
        assert all(c.body == f"calcn_{s}" for n, c in pts.items() if not n.startswith("toe"))
        # the engine takes a foot's first point as its hindfoot
        assert [c for c in model.contacts if c.foot == s][0].body == f"calcn_{s}"


def test_actuators_residuals_and_reserves(model):
    res = [a for a in model.actuators if a.kind == "residual"]
    rsv = [a for a in model.actuators if a.kind == "reserve"]
    assert [a.coordinate for a in res] == list(PELVIS_COORDINATES)
    assert [a.name for a in res] == [f"{c}_residual" for c in PELVIS_COORDINATES]
    assert sorted(a.coordinate for a in rsv) == sorted(c for c in model.coordinates
                                                        if c not in PELVIS_COORDINATES)


# --------------------------------------------------------------------------------------------
# Mass, inertia, standing posture
# --------------------------------------------------------------------------------------------
def test_mass_and_inertias(model):
    assert model.mass == pytest.approx(70.1, abs=0.1)
    share = {b: model.bodies[b].mass / model.mass for b in SEGMENTS}
    # head-arms-torso about half the body, a thigh ~10-15 %, a shank ~4-5 %, a foot ~1-2 %
    assert 0.45 < share["torso"] < 0.55 and 0.08 < share["pelvis"] < 0.15
    for s in "rl":
        assert 0.10 < share[f"femur_{s}"] < 0.15 and 0.035 < share[f"tibia_{s}"] < 0.06
        assert 0.01 < share[f"calcn_{s}"] + share[f"toes_{s}"] < 0.02
    for Y in model.pin_model.inertias[1:]:
        I = np.linalg.eigvalsh(Y.inertia)
        assert np.all(I > 0) and I[0] + I[1] >= I[2] - 1e-12  # physical (triangle inequality)
    # a thigh about its transverse axis: m (0.3 L)^2 within a factor of 2 (L = 0.43 m)
    Yf = model.pin_model.inertias[model.bodies["femur_r"].joint_id]
    assert 0.5 < Yf.inertia[0, 0] / (Yf.mass * (0.3 * 0.43) ** 2) < 2.0


def test_standing_pose_puts_the_soles_on_the_ground(model, standing):
    q = standing
    assert np.count_nonzero(q) == 1 and q[model.coordinate_index["pelvis_tz"]] > 0.85
    P = world_points(model, q, [(c.body, c.location) for c in model.contacts])
    assert np.all(np.abs(P[:, 2]) < 0.005)
    for s, side in (("r", -1), ("l", 1)):
        p = {c.name: P[i] for i, c in enumerate(model.contacts) if c.foot == s}
        ankle = world_points(model, q, [(f"tibia_{s}", (0, 0, -0.4412))])[0]
        assert p[f"heel_med_{s}"][0] < ankle[0] < p[f"met_lat_{s}"][0] < p[f"toe_{s}"][0]
        assert 0.2 < p[f"toe_{s}"][0] - p[f"heel_med_{s}"][0] + 0.03 < 0.3  # foot length
        assert np.sign(p[f"met_med_{s}"][1] - p[f"met_lat_{s}"][1]) == -side  # medial is inside
        assert 0.05 < ankle[2] < 0.10


def test_standing_com_height(model, standing):
    pm = model.pin_model
    com = pin.centerOfMass(pm, pm.createData(), standing)
    assert 0.9 < com[2] < 1.05
    # above the feet: between the heels and the metatarsal heads, midway between the feet
    P = world_points(model, standing, [(c.body, c.location) for c in model.contacts])
    assert P[:, 0].min() < com[0] < P[:, 0].max() and abs(com[1]) < 1e-9


# --------------------------------------------------------------------------------------------
# Moment arms: signs and rough sizes (Delp 1990, Arnold 2010, Herzog & Read 1993, Klein 1996)
# --------------------------------------------------------------------------------------------
# (muscle, coordinate, lower cm, upper cm, pose): positive = drives the coordinate positive
#   hip: +flexion, +adduction; knee: +extension; ankle: +dorsiflexion; lumbar: +extension
FACTS = [
    ("vas_int_r", "knee_angle_r", 3.0, 6.0, {}),
    ("vas_int_r", "knee_angle_r", 3.0, 6.0, {"knee_angle_r": -45}),
    ("soleus_r", "ankle_angle_r", -6.5, -4.0, {}),
    ("med_gas_r", "ankle_angle_r", -6.5, -3.5, {}),
    ("lat_gas_r", "ankle_angle_r", -6.5, -3.5, {}),
    ("med_gas_r", "knee_angle_r", -4.0, -1.0, {}),
    ("lat_gas_r", "knee_angle_r", -4.0, -1.0, {}),
    ("tib_ant_r", "ankle_angle_r", 3.0, 4.5, {}),
    ("ext_dig_r", "ankle_angle_r", 2.5, 5.0, {}),
    ("glut_max1_r", "hip_flexion_r", -8.0, -5.0, {}),
    ("glut_max2_r", "hip_flexion_r", -8.0, -5.0, {}),
    ("glut_max3_r", "hip_flexion_r", -8.0, -5.0, {}),
    ("glut_med1_r", "hip_adduction_r", -7.0, -4.0, {}),
    ("glut_med2_r", "hip_adduction_r", -7.0, -4.0, {}),
    ("glut_med1_r", "hip_flexion_r", 0.2, 2.5, {}),  # GMEDA flexes a little at neutral
    ("glut_med2_r", "hip_flexion_r", -2.5, -0.2, {}),  # GMEDP extends
    ("iliacus_r", "hip_flexion_r", 2.0, 5.0, {}),
    ("psoas_r", "hip_flexion_r", 2.0, 5.0, {}),
    ("iliacus_r", "hip_flexion_r", 2.0, 5.0, {"hip_flexion_r": 30}),
    ("semimem_r", "hip_flexion_r", -8.0, -4.0, {}),
    ("bifemlh_r", "hip_flexion_r", -8.0, -4.0, {}),
    ("semimem_r", "knee_angle_r", -4.5, -1.5, {}),
    ("bifemlh_r", "knee_angle_r", -4.5, -1.5, {}),
    ("semimem_r", "knee_angle_r", -6.0, -3.0, {"knee_angle_r": -60}),
    ("bifemsh_r", "knee_angle_r", -4.0, -1.0, {}),
    ("rect_fem_r", "hip_flexion_r", 2.5, 5.5, {}),
    ("rect_fem_r", "knee_angle_r", 3.0, 6.0, {}),
    ("add_mag_r", "hip_adduction_r", 3.0, 8.0, {}),
    ("add_long_r", "hip_adduction_r", 3.0, 8.0, {}),
    ("tfl_r", "hip_adduction_r", -8.0, -3.0, {}),
    ("tib_post_r", "subtalar_angle_r", 1.0, 4.0, {}),  # invertor
    ("per_long_r", "subtalar_angle_r", -4.0, -1.0, {}),  # evertor
    ("per_long_r", "ankle_angle_r", -3.0, -0.3, {}),
    ("flex_dig_r", "mtp_angle_r", -2.0, -0.3, {}),
    ("ext_dig_r", "mtp_angle_r", 0.3, 3.0, {}),
    ("ercspn_r", "lumbar_extension", 4.0, 8.0, {}),
    ("intobl_r", "lumbar_extension", -12.0, -4.0, {}),
    ("extobl_r", "lumbar_extension", -12.0, -4.0, {}),
    # ankle plantarflexors keep their action over the stance range
    ("soleus_r", "ankle_angle_r", -7.0, -3.0, {"ankle_angle_r": 15}),
    ("soleus_r", "ankle_angle_r", -7.0, -3.5, {"ankle_angle_r": -20}),
    ("tib_ant_r", "ankle_angle_r", 2.0, 4.5, {"ankle_angle_r": -20}),
]


@pytest.mark.parametrize("muscle, coord, lo, hi, at", FACTS,
                         ids=[f"{m}-{c}-{'-'.join(f'{k}{v}' for k, v in a.items()) or 'neutral'}"
                              for m, c, _, _, a in FACTS])
def test_moment_arm_facts(model, standing, muscle, coord, lo, hi, at):
    q = pose(model, standing, **at)
    _, R = moment_arms(model, q)
    r = R[model.coordinate_index[coord], model.muscle_names.index(muscle)] / CM
    assert lo <= r <= hi, f"{muscle} about {coord}: {r:.2f} cm, expected {lo}..{hi}"


def test_muscles_act_only_on_the_joints_they_cross(model, standing):
    _, R = moment_arms(model, pose(model, standing, hip_flexion_r=20, knee_angle_r=-30,
                                   ankle_angle_r=5, lumbar_extension=5))
    ci = model.coordinate_index

    def acts(name, coords):
        col = R[:, model.muscle_names.index(name)]
        on = {c for c in model.coordinates if abs(col[ci[c]]) > 1e-9}
        assert on <= set(coords), f"{name} acts on {sorted(on - set(coords))}"

    hip = [f"hip_{k}_r" for k in ("flexion", "adduction", "rotation")] + list(PELVIS_COORDINATES)
    foot = ["ankle_angle_r", "subtalar_angle_r"]
    acts("glut_max1_r", hip)
    acts("vas_int_r", ["knee_angle_r"])
    acts("soleus_r", foot)
    acts("med_gas_r", ["knee_angle_r"] + foot)
    acts("rect_fem_r", hip + ["knee_angle_r"])
    acts("ercspn_r", list(LUMBAR))


def test_trunk_muscles_bend_and_turn_the_trunk(model, standing):
    """Right erector spinae and both right obliques bend the trunk to the right; the right
    external oblique turns it to the left, the right internal oblique to the right."""
    _, R = moment_arms(model, standing)
    ci, mi = model.coordinate_index, model.muscle_names.index
    bend, turn = ci["lumbar_bending"], ci["lumbar_rotation"]
    for name in ("ercspn_r", "intobl_r", "extobl_r"):
        assert R[bend, mi(name)] > 0.01
        assert R[bend, mi(name.replace("_r", "_l"))] < -0.01
    assert R[turn, mi("extobl_r")] > 0.01 and R[turn, mi("intobl_r")] < -0.01


# --------------------------------------------------------------------------------------------
# Symmetry and numerics of the moment arms
# --------------------------------------------------------------------------------------------
_FLIP = {"pelvis_ty": -1, "pelvis_list": -1, "pelvis_rotation": -1,
         "lumbar_bending": -1, "lumbar_rotation": -1}


def _swap(name):
    return name[:-2] + "_l" if name.endswith("_r") else name[:-2] + "_r" if name.endswith("_l") else name


def _mirror_q(model, q):
    ci = model.coordinate_index
    out = np.zeros_like(q)
    for c in model.coordinates:
        out[ci[_swap(c)]] = _FLIP.get(c, 1) * q[ci[c]]
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_left_and_right_mirror_each_other(model, standing, seed):
    """At a pose and its mirror image, each muscle and its twin have the same length and the same
    moment arms about mirrored coordinates (sign flips only for the coordinates whose positive
    direction is to the left: pelvis_ty, pelvis_list, pelvis_rotation, lumbar bending/rotation)."""
    rng = np.random.default_rng(seed)
    q = standing + (rng.normal(0, 0.25, model.n) if seed else 0.0)
    qm = _mirror_q(model, q)
    L, R = moment_arms(model, q)
    Lm, Rm = moment_arms(model, qm)
    ci, mi = model.coordinate_index, {n: i for i, n in enumerate(model.muscle_names)}
    for name, i in mi.items():
        j = mi[_swap(name)]
        assert L[i] == pytest.approx(Lm[j], abs=1e-12)
        for c in model.coordinates:
            assert R[ci[c], i] == pytest.approx(_FLIP.get(c, 1) * Rm[ci[_swap(c)], j], abs=1e-12)
    # and the contact points mirror too
    P = world_points(model, q, [(c.body, c.location) for c in model.contacts])
    Pm = world_points(model, qm, [(c.body, c.location) for c in model.contacts])
    idx = {c.name: k for k, c in enumerate(model.contacts)}
    for c in model.contacts:
        np.testing.assert_allclose(P[idx[c.name]] * [1, -1, 1], Pm[idx[_swap(c.name)]], atol=1e-12)


@pytest.mark.parametrize("seed", [0, 3, 4])
def test_moment_arms_equal_finite_differences_of_length(model, standing, seed):
    """R = −∂l/∂q from the point Jacobians (incl. the moving patella point) against central
    differences of the path lengths: agreement to 1e-7 m."""
    rng = np.random.default_rng(seed)
    q = standing + (rng.normal(0, 0.3, model.n) if seed else 0.0)
    q[model.coordinate_index["knee_angle_r"]] = -abs(q[model.coordinate_index["knee_angle_r"]])
    _, R = moment_arms(model, q)
    h = 1e-6
    fd = np.zeros_like(R)
    for k in range(model.n):
        e = np.zeros(model.n)
        e[k] = h
        fd[k] = -(moment_arms(model, q + e)[0] - moment_arms(model, q - e)[0]) / (2 * h)
    assert np.max(np.abs(R - fd)) < 1e-7


def test_muscle_lengths_near_fibre_plus_tendon_at_neutral(model, standing):
    L, _ = moment_arms(model, standing)
    for m, l in zip(model.muscles, L):
        ref = m.optimal_fiber_length + m.tendon_slack_length
        assert 0.8 * ref <= l <= 1.2 * ref, f"{m.name}: {l:.3f} m vs {ref:.3f} m"


# --------------------------------------------------------------------------------------------
# Ligaments
# --------------------------------------------------------------------------------------------
def _lig_torque(lig, q):
    return (lig.k_lower * math.exp(-lig.b_lower * (q - lig.lower))
            - lig.k_upper * math.exp(lig.b_upper * (q - lig.upper)))


def test_ligaments_limit_every_joint_and_stay_quiet_in_range(model):
    by_coord = {x.coordinate: x for x in model.ligaments}
    need = set(LUMBAR) | {f"{c}_{s}" for c in LEG for s in "rl"}
    assert set(by_coord) == need
    for c, x in by_coord.items():
        assert x.lower < 0 <= x.upper  # neutral (0) is inside the range
        assert 0.5 <= x.k_lower <= 10 and 0.5 <= x.k_upper <= 10  # a few N m at the limit
        # resists beyond the limits
        assert _lig_torque(x, x.lower - 0.1) > 2 * x.k_lower
        if c.startswith("mtp_angle"):
            continue  # the soft extension ligament of the toes: the next test
        assert _lig_torque(x, x.upper + 0.1) < -2 * x.k_upper
        assert 5 <= x.b_lower <= 30 and 5 <= x.b_upper <= 30
        mid = 0.5 * (x.lower + x.upper)
        assert abs(_lig_torque(x, mid)) < 0.1  # near zero mid-range
    # the knee cannot hyperextend much; flexion to beyond 90° is free
    knee = by_coord["knee_angle_r"]
    assert math.radians(-5) <= knee.upper <= math.radians(10)
    assert abs(_lig_torque(knee, math.radians(-90))) < 0.1


def test_mtp_ligament_carries_the_toe_load_after_metatarsal_off(model, standing):
    """Seed: from MO to TO the mtp ligaments generate all the support. At 30° of mtp extension the
    ligament must balance a toe force of 0.15 BW acting at the toe point's lever about the mtp
    axis; it must not stop the toes' push-off extension (≤ 50 N m at 65°: the optimized walk's
    toe off; a person's passive extension reaches 60–90°) yet limit it (≥ 100 N m at 90°). One
    exponential that soft leaves ~1.5 N m of toe flexion at neutral (< 2 asserted)."""
    for s in "rl":
        lig = next(x for x in model.ligaments if x.coordinate == f"mtp_angle_{s}")
        toe = next(c for c in model.contacts if c.foot == s and c.role == "toe")
        lever = abs(toe.location[0])  # forward distance of the toe point from the mtp centre
        need = 0.15 * model.body_weight * lever
        assert -_lig_torque(lig, math.radians(30)) >= need
        assert -_lig_torque(lig, math.radians(65)) <= 50.0
        assert -_lig_torque(lig, math.radians(90)) >= 100.0
        assert abs(_lig_torque(lig, 0.0)) < 2.0


# --------------------------------------------------------------------------------------------
# Quiet standing through the engine
# --------------------------------------------------------------------------------------------
def quiet_standing_state(model, q, min_load_bw=0.02):
    """q̇ = q̈ = 0, no muscle force; vertical contact forces at the 10 points that balance gravity
    on the pelvis DOFs with zero residuals, every point carrying at least min_load_bw (a
    non-negative least-squares split above that floor, made left-right symmetric; q must be a
    symmetric pose); reserves take the rest."""
    pm = model.pin_model
    data = pm.createData()
    pin.forwardKinematics(pm, data, q)
    pin.computeJointJacobians(pm, data, q)
    pin.updateFramePlacements(pm, data)
    Jz, pos = [], []
    for c in model.contacts:
        b = model.bodies[c.body]
        p = data.oMi[b.joint_id].act(b.placement.act(np.asarray(c.location, float)))
        Jj = pin.getJointJacobian(pm, data, b.joint_id, pin.WORLD)
        Jv = Jj[:3] + np.cross(Jj[3:].T, p).T  # v_p = v_O + ω × p (WORLD Jacobian)
        Jz.append(Jv[2])
        pos.append(p)
    Jz, pos = np.array(Jz), np.array(pos)
    g = pin.computeGeneralizedGravity(pm, data, q)  # τ_G = −g
    tau_lig = np.zeros(model.n)
    for x in model.ligaments:
        k = model.coordinate_index[x.coordinate]
        tau_lig[k] += _lig_torque(x, q[k])
    # pelvis rows: Jzᵀ fz − g + τ_lig = 0 (residuals zero)
    A = Jz.T[:6]
    b = (g - tau_lig)[:6]
    floor = np.full(len(model.contacts), min_load_bw * model.body_weight)
    fz = floor + nnls(A, b - A @ floor)[0]
    # the split between the feet is not fixed by the pelvis rows alone: take the symmetric one
    # (the mean of the solution and its mirror image also solves them, the model being symmetric)
    names = [c.name for c in model.contacts]
    twin = [names.index(_swap(n)) for n in names]
    fz = 0.5 * (fz + fz[twin])
    tau_c = Jz.T @ fz
    act = np.zeros(len(model.actuators))
    for i, a in enumerate(model.actuators):
        k = model.coordinate_index[a.coordinate]
        if a.kind == "reserve":
            act[i] = g[k] - tau_lig[k] - tau_c[k]
    F = np.column_stack([np.zeros((10, 2)), fz])
    st = GaitState(time=0.0, coordinate_names=model.coordinates, q=q, qd=np.zeros(model.n),
                   qdd=np.zeros(model.n), muscle_names=model.muscle_names,
                   muscle_forces=np.zeros(len(model.muscles)), actuator_names=model.actuator_names,
                   actuator_forces=act, contact_names=model.contact_names,
                   contact_feet=tuple(c.foot for c in model.contacts), contact_positions=pos,
                   contact_forces=F, body_weight=model.body_weight)
    return st, fz, A @ fz - b


def _check_quiet_standing(model, q):
    st, fz, pelvis_residual = quiet_standing_state(model, q)
    BW = model.body_weight
    assert np.max(np.abs(pelvis_residual)) < 1e-9 * BW  # the feet alone hold the pelvis
    assert np.all(fz > 0.01 * BW)  # every point is loaded, so enforced
    assert fz.sum() == pytest.approx(BW, rel=1e-9)
    res = Decomposer(model).decompose(st)
    assert len(res.enforced_points) == 10
    mus = res.layout.mask(kind="muscle")
    assert np.all(res.fz_total[mus] == 0.0) and np.all(res.fz_right[mus] == 0.0)
    assert res.closure_error_bw < 1e-9
    # the load is shared equally by the feet (the model is symmetric)
    assert res.measured_right[2] == pytest.approx(0.5 * BW, abs=0.1 * BW)
    assert res.measured_right[2] == pytest.approx(res.measured_left[2], rel=1e-9)
    grav = res.layout.index("gravity")
    assert res.fz_right[grav] == pytest.approx(res.fz_left[grav], rel=1e-9)
    return st, res, grav


def balanced_standing_pose(model, q0):
    """Standing with every segment's weight passing through the joint below it (no joint torque
    needed): the torso COM above the lumbar joint, the pelvis + torso COM above the hip centres,
    thighs and shanks vertical. Computed from the model's inertias (anterior pelvic tilt and
    lumbar extension)."""
    pm, ci = model.pin_model, model.coordinate_index
    jt, jp = model.bodies["torso"].joint_id, model.bodies["pelvis"].joint_id
    Yt, Yp = pm.inertias[jt], pm.inertias[jp]
    lumbar = pm.jointPlacements[jt].translation
    # a point (x0, z0) of the pelvis or torso turned about -y by a: x = x0 cos a - z0 sin a
    torso = math.atan2(Yt.lever[0], Yt.lever[2])
    tilt = math.atan2(Yt.mass * lumbar[0] + Yp.mass * Yp.lever[0],
                      Yt.mass * lumbar[2] + Yp.mass * Yp.lever[2])
    q = q0.copy()
    q[ci["pelvis_tilt"]] = tilt
    q[ci["lumbar_extension"]] = torso - tilt
    q[ci["hip_flexion_r"]] = q[ci["hip_flexion_l"]] = -tilt
    return q


def test_quiet_standing_with_balanced_segments_gravity_carries_body_weight(model, standing):
    """When gravity needs no joint torque to be held, it alone accounts for the whole support:
    its vertical GRF is body weight (1 %), half on each foot (± 0.1 BW)."""
    q = balanced_standing_pose(model, standing)
    assert math.degrees(q[model.coordinate_index["pelvis_tilt"]]) == pytest.approx(-17, abs=8)
    _, res, grav = _check_quiet_standing(model, q)
    BW = model.body_weight
    assert res.fz_total[grav] == pytest.approx(BW, rel=0.01)
    assert res.fz_right[grav] == pytest.approx(0.5 * BW, abs=0.1 * BW)
    assert res.fz_left[grav] == pytest.approx(0.5 * BW, abs=0.1 * BW)


def test_quiet_standing_neutral_pose_gravity_as_constrained_dynamics(model, standing):
    """In the neutral pose the head-arms-torso COM is 4 cm anterior to the lumbar joint and the
    lumbar joint 4.5 cm posterior to the hips: with the feet held, gravity alone lets the pelvis
    tilt back and the trunk fold (a falling motion), so its share of the support is below body
    weight and the reserve actuators (standing in for the erector spinae and hip muscles) and
    ligaments provide the rest. The engine's gravity GRF must equal an independent dense solve of
    the constrained dynamics [M Jᵀ; J 0] with gravity alone."""
    st, res, grav = _check_quiet_standing(model, standing)
    BW = model.body_weight
    pm = model.pin_model
    data = pm.createData()
    q = standing
    pin.forwardKinematics(pm, data, q)
    pin.computeJointJacobians(pm, data, q)
    J = []
    for c in model.contacts:
        b = model.bodies[c.body]
        p = data.oMi[b.joint_id].act(b.placement.act(np.asarray(c.location, float)))
        Jj = pin.getJointJacobian(pm, data, b.joint_id, pin.WORLD)
        J.append(Jj[:3] + np.cross(Jj[3:].T, p).T)
    J = np.vstack(J)
    M = pin.crba(pm, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    g = pin.computeGeneralizedGravity(pm, data, q)
    n, k = model.n, len(J)
    K = np.block([[M, J.T], [J, np.zeros((k, k))]])
    sol = np.linalg.lstsq(K, np.concatenate([-g, np.zeros(k)]), rcond=None)[0]
    lam = -sol[n:].reshape(-1, 3)
    right = np.array([c.foot == "r" for c in model.contacts])
    assert res.fz_right[grav] == pytest.approx(lam[right, 2].sum(), rel=1e-6)
    assert res.fz_total[grav] == pytest.approx(lam[:, 2].sum(), rel=1e-6)
    assert 0.5 * BW < res.fz_total[grav] < BW
    # everything together is the measured body weight
    assert res.fz_total.sum() == pytest.approx(BW, rel=1e-9)


def test_mtp_ligament_supports_the_body_when_only_the_toe_is_down(model, standing):
    """From metatarsal-off to toe-off only the toe point of the foot is loaded; the seed finds the
    mtp ligaments generating all of that foot's support. Through the engine: with the right toe
    (0.2 BW) and the left foot down, the ligaments' vertical force on the right foot is small with
    the mtp neutral and grows to a sizeable share of the body weight as the mtp extends, while
    gravity gives that foot next to nothing (the leg pivots about the toe). (With the mtp neutral
    the soft ligament's 1.5 N m still presses the toe: ~0.02 BW.)"""
    BW = model.body_weight
    names = ["toe_r"] + [c.name for c in model.contacts if c.foot == "l"]
    pts = [next(c for c in model.contacts if c.name == n) for n in names]
    F = np.zeros((len(names), 3))
    F[0, 2] = 0.2 * BW
    F[1:, 2] = 0.8 * BW / (len(names) - 1)
    dec = Decomposer(model)
    lig, grav = dec.layout.index("ligaments"), dec.layout.index("gravity")
    support = {}
    for mtp in (0, 20, 30):
        q = pose(model, standing, mtp_angle_r=mtp, ankle_angle_r=-10)
        pos = world_points(model, q, [(c.body, c.location) for c in pts])
        st = GaitState(time=0.0, coordinate_names=model.coordinates, q=q, qd=np.zeros(model.n),
                       qdd=np.zeros(model.n), contact_names=tuple(names), contact_positions=pos,
                       contact_forces=F)
        res = dec.decompose(st)
        assert res.enforced_points[0] == "toe_r"
        support[mtp] = res.fz_right[lig]
        assert abs(res.fz_right[grav]) < 0.02 * BW
    assert abs(support[0]) < 0.03 * BW
    assert support[0] < support[20] < support[30]
    assert support[30] > 0.15 * BW
