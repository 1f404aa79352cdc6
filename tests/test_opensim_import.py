"""The OpenSim import (gait_support.opensim_model / opensim_data) against OpenSim 4.6 itself.

At random poses of gait2354_simbody.osim and subject01_simbody(_adjusted).osim: the mass matrix
(OpenSim's calcM in mobility order, mapped to coordinates by their generalized speeds; ours the
CoordinateMap projection Tᵀ M T of gait_support.decomposition), gravity generalized forces
(InverseDynamicsSolver, u = u̇ = 0, forces removed), whole-body COM (calcMassCenterPosition, rotated
to z-up), muscle lengths (Muscle.getLength) and moment arms (Muscle.computeMomentArm; ours
R = −∂l/∂q from gait_support.decomposition.MusclePaths projected with T). A synthetic model written
here covers the joint types, offset frames, functions and path points gait2354 does not use.
Then the data readers with known values of the shared files, and their error messages.

Shared data: ../shared/data/opensim_gait2354 from the project root (read in place, never copied).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from gait_support.decomposition import Decomposer, MusclePaths
from gait_support.model import ContactPoint, ModelError
from gait_support.opensim_data import (DataError, read_actuation, read_external_loads,
                                       read_kinematics, read_storage, smoothing_lambda)
from gait_support.opensim_model import (GROUND_ROTATION, MUSCLE_GROUPS, GCVSplineFunction,
                                        OsimModel, SimmSpline, load_osim, with_contacts)
from gait_support.state import GaitState

DATA = Path(__file__).resolve().parents[1].parent / "shared/data/opensim_gait2354"
needs_data = pytest.mark.skipif(not (DATA / "gait2354_simbody.osim").exists(),
                                reason=f"shared OpenSim data not found at {DATA}")

try:
    import opensim as osim
    osim.Logger.setLevelString("error")
except Exception:  # pragma: no cover - the wheel is in requirements.in
    osim = None
needs_opensim = pytest.mark.skipif(osim is None, reason="the opensim Python package is not installed")

MODELS = ("gait2354_simbody.osim", "subject01_simbody.osim", "subject01_simbody_adjusted.osim")
REPORT: dict = {}  # worst errors, printed at the end of the module (pytest -s)


# --------------------------------------------------------------------------------------------
# A synthetic OpenSim 4 model: the joint types, frames, functions and path points gait2354 lacks
# --------------------------------------------------------------------------------------------
def _coord(name, default=0.0, rng="-3 3", extra=""):
    return (f'<Coordinate name="{name}"><default_value>{default}</default_value>'
            f'<range>{rng}</range>{extra}</Coordinate>')


def _frame(name, parent, t, o):
    return (f'<PhysicalOffsetFrame name="{name}"><socket_parent>{parent}</socket_parent>'
            f'<translation>{t}</translation><orientation>{o}</orientation></PhysicalOffsetFrame>')


def _ta(name, coords, axis, fn):
    return (f'<TransformAxis name="{name}"><coordinates>{coords}</coordinates><axis>{axis}</axis>'
            f'{fn}</TransformAxis>')


def _lin(a, b):
    return f'<LinearFunction name="function"><coefficients>{a} {b}</coefficients></LinearFunction>'


def _const(v):
    return f'<Constant name="function"><value>{v}</value></Constant>'


def _body(name, m, c, inertia, extra=""):
    return (f'<Body name="{name}"><mass>{m}</mass><mass_center>{c}</mass_center>'
            f'<inertia>{inertia}</inertia>{extra}</Body>')


def synthetic_osim(middle_rotation: float = 0.0, lock: bool = True) -> str:
    """Six bodies: a 5-DOF CustomJoint to ground (rotations z, [constant x], oblique axis; a
    translation with an intercept), a PinJoint with rotated offset frames, a knee-like CustomJoint
    (SimmSpline and Multiplier(GCVSpline) translations, a coupled rotation 0.2·c + 0.05, a
    constant translation), a UniversalJoint, a SliderJoint and a WeldJoint. Muscles with a path
    point in a joint's offset frame, a conditional point, a moving point in an offset frame, a
    point on ground and a (never touching) wrap object; a CoordinateActuator."""
    bodies = "".join([
        _body("base", 6, "0.01 0.02 -0.03", "0.12 0.2 0.15 0.01 -0.02 0.005"),
        _body("link1", 3, "0 -0.15 0.01", "0.05 0.01 0.045 0.002 0 -0.001",
              '<WrapObjectSet name="wrapobjectset"><objects><WrapSphere name="far_sphere">'
              '<xyz_body_rotation>0 0 0</xyz_body_rotation><translation>5 5 5</translation>'
              '<radius>0.01</radius></WrapSphere></objects></WrapObjectSet>'),
        _body("link2", 2, "0.01 -0.18 0", "0.03 0.005 0.031 0 0.001 0"),
        _body("link3", 1, "0.05 0 0.01", "0.002 0.004 0.003 0 0 0.0002"),
        _body("slider", 0.5, "0.02 0 0", "0.001 0.001 0.001 0 0 0"),
        _body("tip", 0.3, "0.01 0.01 0", "0.0005 0.0004 0.0003 0 0 0"),
    ])
    lock_xml = "<locked>true</locked>" if lock else ""
    gcv = ('<MultiplierFunction name="function"><function><GCVSpline><half_order>3</half_order>'
           '<error_variance>0</error_variance><x>-2.1 -1.4 -0.9 -0.5 -0.2 0 0.3</x>'
           '<y>-0.42 -0.408 -0.4 -0.398 -0.397 -0.396 -0.395</y></GCVSpline></function>'
           '<scale>1.1</scale></MultiplierFunction>')
    simm = ('<SimmSpline name="function"><x>-2.1 -1.5 -1 -0.5 0 0.3</x>'
            '<y>-0.003 0.002 0.004 0.001 -0.003 -0.005</y></SimmSpline>')
    joints = f"""
<CustomJoint name="base_joint"><socket_parent_frame>ground_offset</socket_parent_frame>
 <socket_child_frame>base_offset</socket_child_frame>
 <coordinates>{_coord("a_rot1")}{_coord("a_rot3", extra=lock_xml)}{_coord("a_tx")}{_coord("a_ty")}
  {_coord("a_tz")}</coordinates>
 <frames>{_frame("ground_offset", "/ground", "0.1 0.9 -0.05", "0.1 -0.2 0.3")}
  {_frame("base_offset", "/bodyset/base", "0.02 -0.01 0.03", "0.05 0.1 -0.15")}</frames>
 <SpatialTransform>{_ta("rotation1", "a_rot1", "0 0 1", _lin(1, 0))}
  {_ta("rotation2", "", "1 0 0", _const(middle_rotation))}
  {_ta("rotation3", "a_rot3", "0.6 0.8 0", _lin(1, 0))}
  {_ta("translation1", "a_tx", "1 0 0", _lin(1, 0))}{_ta("translation2", "a_ty", "0 1 0", _lin(1, 0))}
  {_ta("translation3", "a_tz", "0 0 1", _lin(1, 0.2))}</SpatialTransform></CustomJoint>
<PinJoint name="pin1"><socket_parent_frame>base_offset</socket_parent_frame>
 <socket_child_frame>link1_offset</socket_child_frame>
 <coordinates>{_coord("b", 0.1, "-2 2")}</coordinates>
 <frames>{_frame("base_offset", "/bodyset/base", "0.05 -0.1 0.08", "0.4 0.2 -0.1")}
  {_frame("link1_offset", "/bodyset/link1", "0 0.02 0", "0 0 0.2")}</frames></PinJoint>
<CustomJoint name="knee"><socket_parent_frame>link1_offset</socket_parent_frame>
 <socket_child_frame>link2_offset</socket_child_frame>
 <coordinates>{_coord("c", -0.5, "-2 0.2")}</coordinates>
 <frames>{_frame("link1_offset", "/bodyset/link1", "0 -0.3 0", "0 0 0")}
  {_frame("link2_offset", "/bodyset/link2", "0.01 0 0", "0 0.1 0")}</frames>
 <SpatialTransform>{_ta("rotation1", "c", "0 0 1", _lin(1, 0))}
  {_ta("rotation2", "c", "1 0 0", _lin(0.2, 0.05))}{_ta("rotation3", "", "0 1 0", _const(0))}
  {_ta("translation1", "c", "1 0 0", simm)}{_ta("translation2", "c", "0 1 0", gcv)}
  {_ta("translation3", "", "0 0 1", _const(0.01))}</SpatialTransform></CustomJoint>
<UniversalJoint name="univ"><socket_parent_frame>link2_offset</socket_parent_frame>
 <socket_child_frame>link3_offset</socket_child_frame>
 <coordinates>{_coord("d1")}{_coord("d2")}</coordinates>
 <frames>{_frame("link2_offset", "/bodyset/link2", "0 -0.4 0.01", "0.3 0 0.1")}
  {_frame("link3_offset", "/bodyset/link3", "0 0 0", "0 0 0")}</frames></UniversalJoint>
<SliderJoint name="slide"><socket_parent_frame>link3_offset</socket_parent_frame>
 <socket_child_frame>slider_offset</socket_child_frame>
 <coordinates>{_coord("e")}</coordinates>
 <frames>{_frame("link3_offset", "/bodyset/link3", "0.1 0 0", "0 0.5 0")}
  {_frame("slider_offset", "/bodyset/slider", "0 0 0", "0 0 0")}</frames></SliderJoint>
<WeldJoint name="weld"><socket_parent_frame>link3_offset</socket_parent_frame>
 <socket_child_frame>tip_offset</socket_child_frame>
 <frames>{_frame("link3_offset", "/bodyset/link3", "0.15 0.02 0", "0.2 0.1 0.3")}
  {_frame("tip_offset", "/bodyset/tip", "-0.01 0 0", "0 0 -0.4")}</frames></WeldJoint>"""

    def pp(name, frame, loc):
        return (f'<PathPoint name="{name}"><socket_parent_frame>{frame}</socket_parent_frame>'
                f'<location>{loc}</location></PathPoint>')

    def muscle(name, points, f0, wraps=""):
        return (f'<Thelen2003Muscle name="{name}"><GeometryPath name="geometrypath">'
                f'<PathPointSet><objects>{points}</objects></PathPointSet>'
                f'<PathWrapSet><objects>{wraps}</objects></PathWrapSet></GeometryPath>'
                f'<max_isometric_force>{f0}</max_isometric_force>'
                '<optimal_fiber_length>0.09</optimal_fiber_length>'
                '<tendon_slack_length>0.2</tendon_slack_length>'
                '<pennation_angle_at_optimal>0.05</pennation_angle_at_optimal></Thelen2003Muscle>')

    moving = ('<MovingPathPoint name="p4"><socket_parent_frame>/jointset/univ/link2_offset'
              '</socket_parent_frame>'
              + "".join(f"<socket_{a}_coordinate>/jointset/knee/c</socket_{a}_coordinate>"
                        for a in "xyz")
              + '<x_location><SimmSpline><x>-2.1 -1 0 0.3</x><y>0.02 0.04 0.06 0.07</y></SimmSpline>'
              '</x_location><y_location><LinearFunction><coefficients>0.01 0.3</coefficients>'
              '</LinearFunction></y_location><z_location><Constant><value>0.004</value></Constant>'
              '</z_location></MovingPathPoint>')
    cond = ('<ConditionalPathPoint name="p3"><socket_parent_frame>/bodyset/link1'
            '</socket_parent_frame><location>0.04 -0.28 0</location>'
            '<socket_coordinate>/jointset/knee/c</socket_coordinate><range>-2.5 -0.8</range>'
            '</ConditionalPathPoint>')
    forces = (
        muscle("vas_int_r", pp("p1", "/bodyset/base", "0.05 -0.05 0.1")
               + pp("p2", "/jointset/knee/link1_offset", "0.03 0.05 0.01") + cond + moving, 3000)
        + muscle("soleus_l", pp("p1", "/bodyset/link2", "-0.02 -0.1 0")
                 + pp("p2", "/bodyset/slider", "0.01 0.02 0") + pp("p3", "/bodyset/tip", "0.03 0 0.01"),
                 4000)
        + muscle("odd_muscle", pp("p1", "/ground", "0.3 0.1 0.2")
                 + pp("p2", "/bodyset/link1", "0.01 -0.1 0.02"), 500,
                 '<PathWrap name="pw"><wrap_object>far_sphere</wrap_object><method>hybrid</method>'
                 '<range>-1 -1</range></PathWrap>')
        + '<CoordinateActuator name="b_reserve"><coordinate>b</coordinate>'
          '<optimal_force>10</optimal_force></CoordinateActuator>')
    return f"""<?xml version="1.0" encoding="UTF-8" ?>
<OpenSimDocument Version="40000">
<Model name="synthetic">
<Ground name="ground"/>
<gravity>0 -9.80665 0</gravity>
<BodySet name="bodyset"><objects>{bodies}</objects></BodySet>
<JointSet name="jointset"><objects>{joints}
</objects></JointSet>
<ForceSet name="forceset"><objects>{forces}</objects></ForceSet>
</Model>
</OpenSimDocument>
"""


# --------------------------------------------------------------------------------------------
# Both sides at a pose
# --------------------------------------------------------------------------------------------
class OpenSimSide:
    """OpenSim's answers at a pose, in the model's coordinate order."""

    def __init__(self, path: Path):
        self.geo = osim.Model(str(path))
        self.s = self.geo.initSystem()
        self.dyn = osim.Model(str(path))
        self.dyn.updForceSet().clearAndDestroy()  # no muscle forces in inverse dynamics
        self.sd = self.dyn.initSystem()
        self.cs, self.csd = self.geo.getCoordinateSet(), self.dyn.getCoordinateSet()
        self.names = [self.cs.get(i).getName() for i in range(self.cs.getSize())]
        for n in self.names:  # locked coordinates are free in our model: unlock to compare
            self.cs.get(n).setLocked(self.s, False)
            self.csd.get(n).setLocked(self.sd, False)
        # mobility (u) index of each coordinate: set its speed alone, see which u moves
        self.uidx = []
        for n in self.names:
            self.sd.updU().setToZero()
            self.csd.get(n).setSpeedValue(self.sd, 1.0)
            self.uidx.append(int(np.argmax(np.abs(self.sd.getU().to_numpy()))))
        self.sd.updU().setToZero()
        self.uidx = np.array(self.uidx)

    def set(self, q):
        for n, v in zip(self.names, q):
            self.cs.get(n).setValue(self.s, float(v), False)
            self.csd.get(n).setValue(self.sd, float(v), False)
        self.geo.realizePosition(self.s)
        self.dyn.realizeDynamics(self.sd)

    def dynamics(self):
        M = osim.Matrix()
        self.dyn.getMatterSubsystem().calcM(self.sd, M)
        M = M.to_numpy()[np.ix_(self.uidx, self.uidx)]
        g = osim.InverseDynamicsSolver(self.dyn).solve(
            self.sd, osim.Vector(self.sd.getNU(), 0.0)).to_numpy()[self.uidx]
        com = GROUND_ROTATION @ self.dyn.calcMassCenterPosition(self.sd).to_numpy()
        return M, g, com

    def geometry(self, muscles):
        ms = self.geo.getMuscles()
        L = np.array([ms.get(m).getLength(self.s) for m in muscles])
        R = np.array([[ms.get(m).computeMomentArm(self.s, self.cs.get(c)) for m in muscles]
                      for c in self.names])
        return L, R


class OurSide:
    def __init__(self, model):
        self.model = model
        self.data = model.pin_model.createData()
        self.paths = MusclePaths(model)

    def set(self, q):
        m, pm, data = self.model, self.model.pin_model, self.data
        self.q = np.asarray(q, float)
        self.qf, _, _, self.T = m.coordinate_map.full(self.q, np.zeros(m.n))
        pin.forwardKinematics(pm, data, self.qf)
        pin.computeJointJacobians(pm, data, self.qf)

    def dynamics(self):
        pm, data, T = self.model.pin_model, self.data, self.T
        M = T.T @ pin.crba(pm, data, self.qf) @ T  # as gait_support.decomposition projects
        g = T.T @ pin.computeGeneralizedGravity(pm, data, self.qf)
        com = pin.centerOfMass(pm, data, self.qf).copy()
        pin.forwardKinematics(pm, data, self.qf)
        pin.computeJointJacobians(pm, data, self.qf)
        return M, g, com

    def geometry(self):
        pm, data = self.model.pin_model, self.data
        rot = np.array([data.oMi[j].rotation for j in range(pm.njoints)])
        trans = np.array([data.oMi[j].translation for j in range(pm.njoints)])
        return self.paths.moment_arms(data, rot, trans, data.J, self.q, self.T)  # (n, m)


def random_poses(model, n=10, seed=0):
    """n poses within the coordinate ranges (angles clipped to ±1.2 rad, knees over their whole
    range so that the conditional path points switch); the pelvis near standing height."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        q = np.zeros(model.n)
        for i, c in enumerate(model.coordinates):
            lo, hi = model.ranges[c]
            if model.motion_types[c] == "translational":
                q[i] = rng.uniform(-0.5, 0.5) + (1.0 if c == "pelvis_ty" else 0.0)
            elif c.startswith("knee_angle"):
                q[i] = rng.uniform(lo, hi)
            else:
                q[i] = rng.uniform(max(lo, -1.2), min(hi, 1.2))
        if k == 0:
            q[[i for i, c in enumerate(model.coordinates) if c.startswith("knee_angle")]] = -1.8
        out.append(q)
    return out


def _record(key, value):
    REPORT[key] = max(REPORT.get(key, 0.0), float(value))


@pytest.fixture(scope="module", autouse=True)
def _print_report():
    yield
    # the engine caches support rows by id(pin_model) (see the xfail test below): this module
    # builds and drops many models, so leave no entries that a later model could inherit
    import gait_support.decomposition as dec
    getattr(dec, "_SUPPORT_CACHE", {}).clear()
    if REPORT:
        print("\nOpenSim import agreement (worst over poses):")
        for k in sorted(REPORT):
            print(f"  {k}: {REPORT[k]:.3g}")


# --------------------------------------------------------------------------------------------
# Functions against OpenSim's
# --------------------------------------------------------------------------------------------
def _osim_eval(f, x, nu):
    if nu == 0:
        return f.calcValue(osim.Vector(1, float(x)))
    d = osim.StdVectorInt()
    for _ in range(nu):
        d.push_back(0)
    return f.calcDerivative(d, osim.Vector(1, float(x)))


@needs_opensim
@pytest.mark.parametrize("n", [2, 3, 4, 5, 7, 12, 17])
def test_simmspline_equals_opensim(n):
    rng = np.random.default_rng(n)
    x = np.sort(rng.uniform(-2, 2, n))
    y = rng.normal(size=n)
    ref = osim.SimmSpline()
    for a, b in zip(x, y):
        ref.addPoint(float(a), float(b))
    ours = SimmSpline(x, y)
    ts = np.concatenate([rng.uniform(-3, 3, 40), x])  # knots and extrapolation included
    for nu in (0, 1, 2):
        want = np.array([_osim_eval(ref, t, nu) for t in ts])
        got = ours(ts, nu)
        scale = max(1.0, np.abs(want).max())
        assert np.abs(got - want).max() <= 1e-12 * scale, (n, nu)
        assert ours(float(ts[0]), nu) == pytest.approx(got[0], abs=1e-15)


@needs_opensim
@pytest.mark.parametrize("degree", [1, 3, 5, 7])
def test_gcvspline_equals_opensim_without_smoothing(degree):
    x = np.array([-2, -1.3, -0.6, 0, 0.5, 1.4, 2.0, 2.2, 2.9])
    y = np.sin(x) + 0.1 * x ** 2
    ref = osim.GCVSpline()
    ref.setDegree(degree)
    for a, b in zip(x, y):
        ref.addPoint(float(a), float(b))
    ours = GCVSplineFunction(x, y, half_order=(degree + 1) // 2)
    ts = np.array([-2.5, -2, -0.7, 0.3, 1.7, 2.0, 2.9, 3.6])  # ends and beyond
    for nu in (0, 1, 2):
        want = np.array([_osim_eval(ref, t, nu) for t in ts])
        got = ours(ts, nu)
        assert np.abs(got - want).max() < 1e-9 * max(1.0, np.abs(want).max()), (degree, nu)


# --------------------------------------------------------------------------------------------
# gait2354 models against OpenSim
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module", params=MODELS)
def pair(request):
    path = DATA / request.param
    if not path.exists():
        pytest.skip(f"shared OpenSim data not found at {DATA}")
    if osim is None:
        pytest.skip("the opensim Python package is not installed")
    return request.param, load_osim(path), OpenSimSide(path)


def test_coordinates_masses_and_types(pair):
    name, model, ref = pair
    assert isinstance(model, OsimModel)
    assert model.coordinates == tuple(ref.names)  # file order = OpenSim's coordinate set order
    assert model.n == 23 and len(model.muscles) == 54
    assert model.mass == pytest.approx(ref.dyn.getTotalMass(ref.sd), rel=1e-12)
    assert model.g == pytest.approx(9.80665) and np.allclose(
        model.pin_model.gravity.linear, [0, 0, -9.80665])
    mt = {1: "rotational", 2: "translational", 3: "coupled"}
    for c in model.coordinates:
        assert model.motion_types[c] == mt[int(ref.cs.get(c).getMotionType())], c
    # the knee translations are dependent full coordinates (splines of the knee angle)
    dep = {model.coordinate_map.full_names[j] for j, _, _ in model.coordinate_map.dependent}
    assert dep == {"knee_r_translation1", "knee_r_translation2",
                   "knee_l_translation1", "knee_l_translation2"}
    assert model.pin_model.nq == model.pin_model.nv == 27
    assert model.wrapping == {} and model.locked == ()  # gait2354 has no wrap objects
    assert model.contacts == [] and model.actuators == []


def test_dynamics_equal_opensim(pair):
    """M (Tᵀ M T), gravity generalized forces and COM at 10 random poses, 1e-6 relative asked;
    the measured agreement is round-off (~1e-15)."""
    name, model, ref = pair
    ours = OurSide(model)
    for q in random_poses(model):
        ref.set(q)
        ours.set(q)
        Mo, go, co = ref.dynamics()
        M, g, c = ours.dynamics()
        eM = np.abs(M - Mo).max() / np.abs(Mo).max()
        eg = np.abs(g - go).max() / np.abs(go).max()
        ec = np.abs(c - co).max() / np.linalg.norm(co)
        _record(f"{name} M rel", eM)
        _record(f"{name} g rel", eg)
        _record(f"{name} COM rel", ec)
        assert eM < 1e-9 and eg < 1e-9 and ec < 1e-9, (eM, eg, ec)


def test_muscle_geometry_equals_opensim(pair):
    """Lengths and moment arms (all 54 muscles: none wraps) at 10 random poses; 1 mm asked."""
    name, model, ref = pair
    ours = OurSide(model)
    names = [m.name for m in model.muscles]
    assert not set(names) & set(model.wrapping)
    rf = next(m for m in model.muscles if m.name == "rect_fem_r")
    cond = next(p for p in rf.points if p.is_conditional)
    n_active = 0
    for q in random_poses(model):
        ref.set(q)
        ours.set(q)
        Lo, Ro = ref.geometry(names)
        L, R = ours.geometry()
        eL, eR = np.abs(L - Lo).max(), np.abs(R - Ro).max()
        _record(f"{name} length m", eL)
        _record(f"{name} moment arm m", eR)
        assert eL < 1e-9 and eR < 1e-9, (eL, eR)
        knee = q[model.coordinate_index["knee_angle_r"]]
        n_active += cond.range[0] <= knee <= cond.range[1]
    assert 0 < n_active < 10  # rect_fem_r's conditional via point was both on and off


def test_groups_and_sides(pair):
    name, model, _ = pair
    by = {m.name: (m.group, m.side) for m in model.muscles}
    assert by["tib_ant_r"] == ("DF", "r") and by["soleus_l"] == ("SOL", "l")
    assert by["glut_max2_r"][0] == "GMAX" and by["vas_int_l"][0] == "VAS"
    assert by["glut_med1_r"][0] == "GMEDA" and by["glut_med3_r"][0] == "GMEDP"
    assert by["bifemlh_r"][0] == "HAMS" and by["rect_fem_r"][0] == "RF"
    assert by["add_mag2_r"][0] == "ADM" and by["psoas_r"][0] == "ILPSO"
    assert by["ercspn_r"] == ("ERCSPN", "r") and by["med_gas_r"][0] == "GAS"
    assert all(m.group in set(MUSCLE_GROUPS.values()) for m in model.muscles)
    assert sum(m.side == "r" for m in model.muscles) == 27  # 24 leg + 3 trunk
    m = next(m for m in model.muscles if m.name == "rect_fem_r")
    assert m.max_isometric_force == 1169 and m.pennation_angle == pytest.approx(0.08726646)
    if name == "gait2354_simbody.osim":  # the scaled models scale the lengths
        assert m.optimal_fiber_length == pytest.approx(0.114)
        assert m.tendon_slack_length == pytest.approx(0.31)
    kinds = [("conditional" if p.is_conditional else "moving" if p.is_moving else "fixed")
             for p in m.points]
    assert kinds == ["fixed", "conditional", "moving"]


# --------------------------------------------------------------------------------------------
# The synthetic model against OpenSim
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    if osim is None:
        pytest.skip("the opensim Python package is not installed")
    d = tmp_path_factory.mktemp("osim")
    out = {}
    for key, middle in (("plain", 0.0), ("middle", 0.3)):
        p = d / f"synthetic_{key}.osim"
        p.write_text(synthetic_osim(middle))
        out[key] = (p, load_osim(p), OpenSimSide(p))
    return out


def _synthetic_poses(model, n=10, seed=3, c_range=(-2.0, 0.2)):
    """Random poses, the knee-like coordinate c uniform in c_range (its range: -2..0.2)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        q = rng.uniform(-1.0, 1.0, model.n)
        q[model.coordinate_index["c"]] = rng.uniform(*c_range)
        out.append(q)
    return out


def test_synthetic_model_equals_opensim(synthetic):
    path, model, ref = synthetic["plain"]
    assert model.coordinates == tuple(ref.names)
    assert model.locked == ("a_rot3",) and any("locked" in n for n in model.notes)
    assert model.wrapping == {"odd_muscle": ("far_sphere",)}
    assert [(a.name, a.coordinate, a.kind) for a in model.actuators] == [("b_reserve", "b", "reserve")]
    assert model.mass == pytest.approx(ref.dyn.getTotalMass(ref.sd))
    assert model.motion_types["c"] == "rotational" and model.motion_types["e"] == "translational"
    ours = OurSide(model)
    names = [m.name for m in model.muscles]
    for q in _synthetic_poses(model):
        ref.set(q)
        ours.set(q)
        (Mo, go, co), (M, g, c) = ref.dynamics(), ours.dynamics()
        assert np.abs(M - Mo).max() < 1e-9 * np.abs(Mo).max()
        assert np.abs(g - go).max() < 1e-9 * np.abs(go).max()
        assert np.abs(c - co).max() < 1e-12
        (Lo, Ro), (L, R) = ref.geometry(names), ours.geometry()
        # the wrap sphere is far away: OpenSim's wrapped path is the straight one
        assert np.abs(L - Lo).max() < 1e-12 and np.abs(R - Ro).max() < 1e-9


def test_moving_point_beyond_coordinate_range(synthetic):
    """Out of its coordinate's range a MovingPathPoint stays where it is at the range's end
    (OpenSim clamps the coordinate): lengths equal OpenSim's; moment arms equal the derivative of
    OpenSim's lengths (OpenSim's computeMomentArm uses the unclamped slope there: not compared)."""
    path, model, ref = synthetic["plain"]
    ours = OurSide(model)
    names = [m.name for m in model.muscles]
    ic = model.coordinate_index["c"]
    for q in _synthetic_poses(model, 6, seed=5, c_range=(-3.0, 1.2)):
        q[ic] = q[ic] if not -2.0 <= q[ic] <= 0.2 else q[ic] + 1.5
        ref.set(q)
        ours.set(q)
        (Lo, _), (L, R) = ref.geometry(names), ours.geometry()
        assert np.abs(L - Lo).max() < 1e-12
        h = 1e-6
        dq = np.zeros(model.n)
        dq[ic] = h
        ref.set(q + dq)
        La, _ = ref.geometry(names)
        ref.set(q - dq)
        Lb, _ = ref.geometry(names)
        assert np.abs(-(La - Lb) / (2 * h) - R[ic]).max() < 1e-7


def test_constant_rotation_between_rotations(synthetic):
    """A CustomJoint with a non-zero Constant rotation between two coordinate rotations: positions
    equal OpenSim's; velocities are the derivative of the positions. OpenSim 4.6 itself differs
    here: its angular velocity for the later rotation leaves the constant rotation out (so its M,
    inverse dynamics and moment arms disagree with its own positions' finite differences)."""
    path, model, ref = synthetic["middle"]
    ours = OurSide(model)
    names = [m.name for m in model.muscles]
    pm = model.pin_model
    for q in _synthetic_poses(model, 4):
        ref.set(q)
        ours.set(q)
        _, _, co = ref.dynamics()
        _, _, c = ours.dynamics()
        assert np.abs(c - co).max() < 1e-12
        Lo, _ = ref.geometry(names)
        L, R = ours.geometry()
        assert np.abs(L - Lo).max() < 1e-12
        # our COM Jacobian and moment arms against central differences of our own positions
        Jc = pin.jacobianCenterOfMass(pm, ours.data, ours.qf) @ ours.T
        h = 1e-6
        for i in range(model.n):
            dq = np.zeros(model.n)
            dq[i] = h
            qa, qb = q + dq, q - dq
            ca = pin.centerOfMass(pm, ours.data, model.coordinate_map.full(qa, 0 * q)[0]).copy()
            cb = pin.centerOfMass(pm, ours.data, model.coordinate_map.full(qb, 0 * q)[0]).copy()
            assert np.abs((ca - cb) / (2 * h) - Jc[:, i]).max() < 1e-7
            ours.set(qa)
            La, _ = ours.geometry()
            ours.set(qb)
            Lb, _ = ours.geometry()
            assert np.abs(-(La - Lb) / (2 * h) - R[i]).max() < 1e-7
        ours.set(q)


# --------------------------------------------------------------------------------------------
# Model errors: one line, file and element
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("old,new,expect", [
    ("<mass_center>0.01 0.02 -0.03</mass_center>", "<mass_center>0.01 0.02</mass_center>",
     "mass_center: 2 values, expected 3"),
    ("<mass>6</mass>", "<mass>six</mass>", "not a number"),
    ("<mass>6</mass>", "<mass>-6</mass>", "negative mass"),
    ('<SimmSpline name="function"><x>-2.1 -1.5 -1 -0.5 0 0.3</x><y>-0.003 0.002 0.004 0.001 '
     '-0.003 -0.005</y></SimmSpline>', '<FooSpline name="function"></FooSpline>',
     "no supported function"),
    ("</SimmSpline></TransformAxis>", "</FooSpline></TransformAxis>", "not well-formed"),
    ("/bodyset/slider</socket_parent_frame>", "/bodyset/nobody</socket_parent_frame>",
     "frame '/bodyset/nobody' not found"),
    ("<socket_coordinate>/jointset/knee/c<", "<socket_coordinate>/jointset/knee/zz<",
     "unknown coordinate 'zz'"),
    ("<x>-2.1 -1 0 0.3</x>", "<x>-2.1 -1 0 -0.3</x>", "x not strictly increasing"),
    ("<UniversalJoint name", "<BallJoint name", "BallJoint is not supported"),
    ('Version="40000"', 'Version="30000"', "OpenSim 3.x format"),
])
def test_model_errors_name_file_and_element(tmp_path, old, new, expect):
    text = synthetic_osim()
    assert old in text
    if "BallJoint" in new:
        text = text.replace("</UniversalJoint>", "</BallJoint>")
    p = tmp_path / "bad.osim"
    p.write_text(text.replace(old, new, 1))
    with pytest.raises(ModelError) as e:
        load_osim(p)
    msg = str(e.value)
    assert "\n" not in msg and str(p) in msg and expect in msg, msg
    assert msg.startswith(f"{p}:")


def test_actuator_names_and_notes(tmp_path):
    p = tmp_path / "m.osim"
    p.write_text(synthetic_osim().replace("<error_variance>0</error_variance>",
                                          "<error_variance>0.001</error_variance>"))
    model = load_osim(p, actuators=["b_reserve", "c", "a_tx_reserve", "e_reserve"])
    assert [(a.name, a.coordinate, a.kind) for a in model.actuators] == [
        ("b_reserve", "b", "reserve"), ("c", "c", "reserve"),
        ("a_tx_reserve", "a_tx", "residual"), ("e_reserve", "e", "reserve")]
    assert any("GCVSpline error_variance > 0" in n for n in model.notes)
    with pytest.raises(ModelError, match="actuator 'bogus'"):
        load_osim(p, actuators=["bogus"])


def test_with_contacts_hook(tmp_path):
    p = tmp_path / "m.osim"
    p.write_text(synthetic_osim())
    model = load_osim(p)
    c = [ContactPoint("tip_pt", "r", "tip", (0.0, 0.0, 0.0), "toe")]
    m2 = with_contacts(model, c)
    assert isinstance(m2, OsimModel) and m2.contact_names == ("tip_pt",) and model.contacts == []
    with pytest.raises(ModelError, match="unknown body"):
        with_contacts(model, [ContactPoint("x", "r", "calcn_r", (0, 0, 0), "heel")])


# --------------------------------------------------------------------------------------------
# Data files: known values
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def subject():
    if not (DATA / "subject01_simbody_adjusted.osim").exists():
        pytest.skip(f"shared OpenSim data not found at {DATA}")
    act = DATA / "reference_cmc/subject01_walk1_Actuation_force.sto"
    return load_osim(DATA / "subject01_simbody_adjusted.osim", actuators=act)


@needs_data
def test_ik_mot(subject):
    st = read_storage(DATA / "subject01_walk1_ik.mot")
    assert st.in_degrees is True and st.version == 1 and len(st.columns) == 23
    assert len(st.times) == 73 and st.times[0] == 0.4 and st.times[-1] == 1.6
    assert st.rate == pytest.approx(60.0, rel=1e-5)
    k = read_kinematics(DATA / "subject01_walk1_ik.mot", subject)
    i, t = subject.coordinate_index["knee_angle_r"], subject.coordinate_index["pelvis_ty"]
    assert k.q_raw[0, i] == pytest.approx(math.radians(-55.24623342))
    assert k.q_raw[0, t] == pytest.approx(1.04545552)  # translations stay in metres
    assert "6 Hz" in k.method and k.q.shape == k.qd.shape == k.qdd.shape == (73, 23)
    # smoothing: q stays close to the data, q̇ to central differences
    assert np.abs(k.q - k.q_raw).max() < math.radians(3.0)
    cd = np.gradient(k.q_raw, k.times, axis=0)
    assert np.abs(k.qd - cd)[5:-5].max() < 1.5
    assert k.at([1.0]).q[0] == pytest.approx(k.q[np.argmin(abs(k.times - 1.0))], abs=1e-9)
    assert smoothing_lambda(k.times, 6.0) == pytest.approx(60 / (2 * math.pi * 6) ** 4, rel=1e-6)


@needs_data
def test_grf_and_external_loads():
    e = read_external_loads(DATA / "subject01_walk1_grf.xml")
    st = read_storage(DATA / "subject01_walk1_grf.mot")
    assert len(e.times) == 1501 and e.times[0] == 0 and e.times[-1] == 2.5
    assert st.rate == pytest.approx(600.0)
    r, l = e.foot("r"), e.foot("l")
    assert (r.body, l.body) == ("calcn_r", "calcn_l")
    # z up: the vertical force is OpenSim's y; OpenSim's z (right) is −y
    assert np.array_equal(r.force[:, 2], st.column("ground_force_vy"))
    assert np.array_equal(r.force[:, 1], -st.column("ground_force_vz"))
    assert np.array_equal(l.point[:, 0], st.column("1_ground_force_px"))
    assert np.all(r.point[:, 2] == -0.0075) and r.force[:, 2].max() > 700
    ev_r, ev_l = r.events(e.times, 15.0), l.events(e.times, 15.0)
    hs_r = [t for t, k in ev_r if k == "HS"]
    to_r = [t for t, k in ev_r if k == "TO"]
    assert min(abs(np.array(hs_r) - 0.6167)) < 0.0025
    assert min(abs(np.array(to_r) - 1.4133)) < 0.0025
    assert min(abs(np.array([t for t, k in ev_l if k == "TO"]) - 0.7933)) < 0.0025
    assert min(abs(np.array([t for t, k in ev_l if k == "HS"]) - 1.2433)) < 0.0025


@needs_data
def test_cmc_actuation_and_mapping(subject):
    acts = {a.name: (a.coordinate, a.kind) for a in subject.actuators}
    assert len(acts) == 23
    assert acts["FX"] == ("pelvis_tx", "residual") and acts["FY"] == ("pelvis_ty", "residual")
    assert acts["FZ"] == ("pelvis_tz", "residual") and acts["MX"] == ("pelvis_list", "residual")
    assert acts["MY"] == ("pelvis_rotation", "residual") and acts["MZ"] == ("pelvis_tilt", "residual")
    assert acts["knee_angle_r_reserve"] == ("knee_angle_r", "reserve")
    a = read_actuation(DATA / "reference_cmc/subject01_walk1_Actuation_force.sto", subject)
    assert len(a.muscle_names) == 54 and len(a.actuator_names) == 23 and len(a.times) == 54
    assert a.muscle_forces[0, a.muscle_names.index("soleus_r")] == pytest.approx(294.16872030611489)
    assert a.actuator_forces[0, a.actuator_names.index("FY")] == pytest.approx(7.90614989664754830)
    with pytest.raises(DataError, match="neither muscles nor actuators"):
        read_actuation(DATA / "reference_cmc/subject01_walk1_Actuation_force.sto",
                       load_osim(DATA / "subject01_simbody_adjusted.osim"))


@needs_data
def test_cmc_kinematics_degrees_and_files(subject):
    base = DATA / "reference_cmc/subject01_walk1_Kinematics_"
    k = read_kinematics(f"{base}q.sto", subject, speeds=f"{base}u.sto",
                        accelerations=f"{base}dudt.sto")
    states = read_storage(DATA / "reference_cmc/subject01_walk1_states.sto")
    assert states.in_degrees is False and len(states.columns) == 154
    assert k.times[0] == states.times[0]
    for c in subject.coordinates:  # degrees → radians for angles only, equal to the states' values
        assert k.q[0, subject.coordinate_index[c]] == pytest.approx(states.column(c)[0], abs=1e-12)
        assert k.qd[0, subject.coordinate_index[c]] == pytest.approx(
            states.column(c + "_u")[0], abs=1e-9)
    sp = DATA / "reference_cmc/subject01_walk1_states.sto"
    k2 = read_kinematics(sp, subject, speeds=sp)  # values and *_u speed columns of one file
    assert len(k2.times) == 522
    assert np.allclose(k2.q[0], k.q[0], atol=1e-12) and np.allclose(k2.qd[0], k.qd[0], atol=1e-9)
    rra = read_storage(DATA / "reference_rra/subject01_walk1_RRA_Kinematics_q.sto")
    assert len(rra.times) == 500 and rra.rate == pytest.approx(1000.0, rel=1e-3)
    idr = read_storage(DATA / "inverse_dynamics.sto")
    assert idr.in_degrees is False and len(idr.times) == 73
    assert idr.column("pelvis_ty_force")[0] == pytest.approx(148.91970354)


@needs_data
def test_cmc_data_obey_equations_of_motion(subject):
    """CMC's q, u, u̇, its muscle and actuator forces and the GRF, read by these modules, satisfy
    Eq. 1 (Mr q̈ + hr = R f_M + actuators + Jᵀ GRF) to a few N m per coordinate: units, degree
    conversion, z-up rotation, the residual mapping and the COP/torque columns all agree. The
    decomposition of the same states closes on the measured vertical GRF to ~2 % BW."""
    m = subject
    base = DATA / "reference_cmc/subject01_walk1_"
    k = read_kinematics(f"{base}Kinematics_q.sto", m, speeds=f"{base}Kinematics_u.sto",
                        accelerations=f"{base}Kinematics_dudt.sto")
    a = read_actuation(f"{base}Actuation_force.sto", m)
    e = read_external_loads(DATA / "subject01_walk1_grf.xml").at(k.times)
    pm = m.pin_model
    data = pm.createData()
    paths = MusclePaths(m)
    mi = [a.muscle_names.index(n) for n in m.muscle_names]
    ai = [a.actuator_names.index(x.name) for x in m.actuators]
    aidx = [m.coordinate_index[x.coordinate] for x in m.actuators]
    worst = 0.0
    for i in range(len(k.times)):
        q, qd, qdd = k.q[i], k.qd[i], k.qdd[i]
        qf, vf, af, T = m.coordinate_map.full(q, qd)
        pin.forwardKinematics(pm, data, qf, vf, af)
        pin.computeJointJacobians(pm, data, qf)
        pin.updateFramePlacements(pm, data)
        need = T.T @ (pin.crba(pm, data, qf) @ (T @ qdd + af) + pin.nonLinearEffects(pm, data, qf, vf))
        rot = np.array([data.oMi[j].rotation for j in range(pm.njoints)])
        trans = np.array([data.oMi[j].translation for j in range(pm.njoints)])
        tau = paths.moment_arms(data, rot, trans, data.J, q, T)[1] @ a.muscle_forces[i][mi]
        np.add.at(tau, aidx, a.actuator_forces[i][ai])
        for foot in ("r", "l"):
            f = e.foot(foot)
            fid = pm.getFrameId(f.body)
            X = data.oMf[fid]
            J = pin.getFrameJacobian(pm, data, fid, pin.LOCAL_WORLD_ALIGNED)
            Jp = J[:3] - np.cross(f.point[i] - X.translation, J[3:].T).T
            tau += T.T @ (Jp.T @ f.force[i] + J[3:].T @ f.torque[i])
        worst = max(worst, np.abs(need - tau).max())
    _record("CMC Eq. 1 residual N m", worst)
    assert worst < 5.0
    dec = Decomposer(m)
    for i in range(0, len(k.times), 13):
        r, l = e.foot("r"), e.foot("l")
        st = GaitState(time=k.times[i], coordinate_names=m.coordinates, q=k.q[i], qd=k.qd[i],
                       qdd=k.qdd[i], muscle_names=a.muscle_names, muscle_forces=a.muscle_forces[i],
                       actuator_names=a.actuator_names, actuator_forces=a.actuator_forces[i],
                       foot_names=("r", "l"), foot_bodies=(r.body, l.body),
                       foot_forces=np.array([r.force[i], l.force[i]]),
                       foot_cops=np.array([r.point[i], l.point[i]]),
                       foot_torques=np.array([r.torque[i], l.torque[i]]))
        res = dec.decompose(st)
        _record("CMC decomposition closure BW", res.closure_error_bw)
        assert res.closure_error_bw < 0.03


# --------------------------------------------------------------------------------------------
# Data errors: one line, file, line and column
# --------------------------------------------------------------------------------------------
GOOD = "Coordinates\nversion=1\nnRows=6\nnColumns=3\ninDegrees=yes\nendheader\n" \
       "time\tq1\tq2_tx\n" + "".join(f"{0.1 * i:.2f}\t{i * 2.0}\t{0.01 * i}\n" for i in range(6))


@pytest.mark.parametrize("mutate,expect", [
    (lambda s: s.replace("endheader\n", ""), "no 'endheader'"),
    (lambda s: s.replace("0.30\t6.0", "0.30\tnan"), ":11:6: nan in column 'q1'"),
    (lambda s: s.replace("0.30\t6.0", "0.30\t6.x"), ":11:6: not a number"),
    (lambda s: s.replace("0.30\t", "0.10\t"), ":11:1: time 0.1 does not increase"),
    (lambda s: s.replace("\t0.03\n", "\n"), ":11: 2 values, expected 3 (truncated row?)"),
    (lambda s: s.rsplit("0.50", 1)[0], "5 data rows but nRows=6 (truncated file)"),
    (lambda s: s.replace("time\t", "t\t"), ":7:1: first column is 't'"),
    (lambda s: s.replace("nColumns=3", "nColumns=4"), "3 labels but nColumns=4"),
])
def test_storage_errors(tmp_path, mutate, expect):
    p = tmp_path / "bad.mot"
    p.write_text(mutate(GOOD))
    with pytest.raises(DataError) as e:
        read_storage(p)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(str(p)) and expect in msg, msg


def test_storage_versions(tmp_path):
    p = tmp_path / "good.mot"
    p.write_text(GOOD)
    st = read_storage(p)
    assert st.columns == ("q1", "q2_tx") and st.in_degrees and st.data.shape == (6, 2)
    v2 = tmp_path / "v2.sto"
    v2.write_text("version=2\nOpenSimVersion=4.5\nDataType=double\ninDegrees=no\nendheader\n"
                  "time\t/jointset/j/q1/value\t/jointset/j/q1/speed\n"
                  + "".join(f"{0.1 * i}\t{i}\t1\n" for i in range(5)))
    st = read_storage(v2)
    assert st.version == 2 and st.in_degrees is False and st.columns[0] == "/jointset/j/q1/value"
    old = tmp_path / "old.mot"
    old.write_text("name old\ndatacolumns 3\ndatarows 6\nrange 0 0.5\nendheader\n"
                   + GOOD.split("endheader\n")[1])
    st = read_storage(old)
    assert st.name == "old" and len(st.times) == 6 and st.in_degrees is None


@needs_data
def test_external_loads_errors(tmp_path):
    xml = (DATA / "subject01_walk1_grf.xml").read_text()
    p = tmp_path / "loads.xml"
    p.write_text(xml.replace("1_ground_force_p", "2_ground_force_p"))
    with pytest.raises(DataError, match=r"no columns \['2_ground_force_px'"):
        read_external_loads(p, data_path=DATA / "subject01_walk1_grf.mot")
    p.write_text(xml.replace("<force_expressed_in_body> ground", "<force_expressed_in_body> pelvis", 1))
    with pytest.raises(DataError, match="only ground is supported") as e:
        read_external_loads(p, data_path=DATA / "subject01_walk1_grf.mot")
    assert str(e.value).startswith(f"{p}:")


def test_moving_point_on_coordinate_without_identity_axis(tmp_path):
    """The knee-like joint's rotation made 1·c + 0.1 (so no full coordinate equals c): lengths still
    equal OpenSim's, but the moment arms about c of the muscle with the moving point do not."""
    if osim is None:
        pytest.skip("the opensim Python package is not installed")
    text = synthetic_osim()
    old = ('<coordinates>c</coordinates><axis>0 0 1</axis><LinearFunction name="function">'
           '<coefficients>1 0</coefficients>')
    assert old in text
    p = tmp_path / "shifted.osim"
    p.write_text(text.replace(old, old.replace("1 0<", "1 0.1<")))
    model = load_osim(p)
    assert "c" not in model.coordinate_map.full_names
    ref, ours = OpenSimSide(p), OurSide(model)
    names = [m.name for m in model.muscles]
    for q in _synthetic_poses(model, 3):
        ref.set(q)
        ours.set(q)
        (Lo, Ro), (L, R) = ref.geometry(names), ours.geometry()
        assert np.abs(L - Lo).max() < 1e-12
        assert np.abs(R - Ro).max() < 1e-9


def test_support_rows_belong_to_their_own_model():
    """Each model's support matrix is its own (an id-keyed cache once mixed models up)."""
    from gait_support.decomposition import MusclePaths, support_matrix
    from gait_support.model import CoordinateMap, Dof, Model, SkeletonBuilder

    def chain(n):
        b = SkeletonBuilder("chain")
        parent = "ground"
        for i in range(n):
            b.add_body(f"b{i}", parent, pin.SE3.Identity(), [Dof("revolute", (0, 0, 1), f"q{i}")],
                       1.0, (0.1, 0, 0), np.eye(3) * 0.01)
            parent = f"b{i}"
        return Model("chain", b.model, b.bodies, CoordinateMap(b.full_coordinates,
                                                               b.full_coordinates))

    for _ in range(20):
        a = chain(5)
        assert MusclePaths(a).support.shape == (6, 5)
        del a
        for m in [chain(2) for _ in range(5)]:
            sup = support_matrix(m)
            assert sup.shape == (3, 2) and sup[2].tolist() == [1.0, 1.0]
