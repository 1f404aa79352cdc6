"""The embedded default model: 10 segments, 23 DOF, 54 muscles, 10 contact points (seed §2.1).

The model is read from ``gait_support/data/default_model.json`` (this project's own format, see
:func:`model_from_dict`); its numbers come from published anthropometric and muscle-geometry
tables, cited in the file's ``sources`` field, and are given in this model's own segment frames.
Nothing in it is taken from OpenSim model files.

Frames and conventions (REP 103: x forward, y left, z up). Every body frame coincides with its
joint frame at q = 0 and is parallel to the ground frame there; its origin is the joint centre
(pelvis: midpoint of the hip centres; torso: the lumbar joint near L3/L4; femur: hip centre;
tibia: knee centre; calcn: a point on the subtalar axis; toes: the metatarsophalangeal centre).
Signs follow the OpenSim gait models so that their motion files map by name: positive pelvis_tilt
is a posterior tilt (front up), pelvis_list raises the left side, pelvis_rotation turns left;
positive lumbar_extension extends, lumbar_bending bends to the right, lumbar_rotation turns left;
hip flexion, adduction and internal rotation are positive; knee flexion is NEGATIVE (knee_angle
is 0 at full extension and about -1 rad at 60° of flexion); ankle dorsiflexion, subtalar inversion
and mtp extension (toes up) are positive. Left joints mirror the right ones (y → -y; a rotation
axis (a, b, c) becomes (-a, b, -c)) so that a positive angle is the same anatomical motion on both
sides. The pelvis translations pelvis_tx, pelvis_ty, pelvis_tz are along ground x, y, z, so
pelvis_tz is the height (unlike OpenSim's Y-up pelvis_ty).

Ankle and subtalar form one universal pair (a Pinocchio composite of two unaligned revolute DOFs
with the subtalar axis offset from the ankle axis), so the 10 segments are exactly the model's
10 bodies.
"""
from __future__ import annotations

import functools
import json
import math
from pathlib import Path

import numpy as np
import pinocchio as pin

from .model import (Body, ContactPoint, CoordinateActuator, CoordinateMap, Dof, Ligament, Model,
                    ModelError, Muscle, PathPoint, SkeletonBuilder)

DATA_FILE = Path(__file__).with_name("data") / "default_model.json"

#: The seed's 10 segments.
SEGMENTS = ("pelvis", "torso", "femur_r", "tibia_r", "calcn_r", "toes_r",
            "femur_l", "tibia_l", "calcn_l", "toes_l")
PELVIS_COORDINATES = ("pelvis_tx", "pelvis_ty", "pelvis_tz",
                      "pelvis_tilt", "pelvis_list", "pelvis_rotation")


@functools.lru_cache(maxsize=1)
def build_default_model() -> Model:
    """The embedded default model (built once and cached: treat it as read-only)."""
    return load_model_file(DATA_FILE, source="embedded")


def load_model_file(path, source: str | None = None) -> Model:
    """A model from a file in this project's JSON model format."""
    path = Path(path)
    try:
        spec = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise ModelError(f"{path}: cannot read model file: {e}") from e
    return model_from_dict(spec, where=str(path), source=source or str(path))


def standing_pose(model: Model) -> np.ndarray:
    """Neutral standing: every coordinate 0 except the pelvis height pelvis_tz, set so that the
    model's contact points sit at z = 0 on average (the soles are flat, so all of them do)."""
    q = np.zeros(model.n)
    pm = model.pin_model
    data = pm.createData()
    qf, _, _, _ = model.coordinate_map.full(q, np.zeros(model.n))
    pin.forwardKinematics(pm, data, qf)
    z = [data.oMi[model.bodies[c.body].joint_id].act(
        model.bodies[c.body].placement.act(np.asarray(c.location, float)))[2]
        for c in model.contacts]
    q[model.coordinate_index["pelvis_tz"]] = -float(np.mean(z))
    return q


# --------------------------------------------------------------------------------------------
# The file format
# --------------------------------------------------------------------------------------------
class Arc:
    """One coordinate of a point moving on a circular arc in a body's x–z plane, as a function of
    a model coordinate q: p = centre + radius·(cos φ, ·, sin φ), φ = φ0 + ratio·q.

    Called as f(q, nu) it gives the value (nu = 0) or the nu-th derivative (the signature
    PathPoint.functions expects). ``component`` is 0 (x), 1 (y, constant) or 2 (z).
    """

    def __init__(self, centre, radius: float, angle0: float, ratio: float, component: int):
        self.centre = tuple(float(c) for c in centre)
        self.radius, self.angle0, self.ratio = float(radius), float(angle0), float(ratio)
        self.component = int(component)

    def __call__(self, x, nu: int = 0):
        c, r, k = self.centre[self.component], self.radius, self.ratio
        if self.component == 1:
            return c if nu == 0 else 0.0
        phi = self.angle0 + k * float(x)
        # x: c + r cos φ; z: c + r sin φ; derivatives by the chain rule (dφ/dq = k)
        if self.component == 0:
            val = (c + r * math.cos(phi), -r * k * math.sin(phi), -r * k * k * math.cos(phi))
        else:
            val = (c + r * math.sin(phi), r * k * math.cos(phi), -r * k * k * math.sin(phi))
        if nu > 2:
            raise ValueError("Arc: derivatives above the second are not provided")
        return val[nu]

    @classmethod
    def stack(cls, arcs):
        """g(x, order) → values and derivatives up to ``order`` (≤ 2) of many arcs at their x."""
        c = np.array([a.centre[a.component] for a in arcs])
        r = np.array([a.radius for a in arcs])
        k = np.array([a.ratio for a in arcs])
        phi0 = np.array([a.angle0 for a in arcs])
        comp = np.array([a.component for a in arcs])
        wc, ws = (comp == 0).astype(float), (comp == 2).astype(float)  # y (1): constant
        # with e = exp(iφ): r(wc cos φ + ws sin φ) = Re(a0 e), its derivatives Re(a1 e), Re(a2 e)
        a0 = r * (wc - 1j * ws)
        a = np.array([a0, a0 * 1j * k, -a0 * k * k])
        c0 = np.array([c, np.zeros_like(c), np.zeros_like(c)])

        def g(x, order: int = 1):
            """(order + 1, n): the values, then each derivative."""
            e = np.exp(1j * (phi0 + k * x))
            return (a[:order + 1] * e).real + c0[:order + 1]
        return g

    def __repr__(self):
        return (f"Arc(centre={self.centre}, radius={self.radius}, angle0={self.angle0}, "
                f"ratio={self.ratio}, component={self.component})")


def _mirror_name(name: str, suffix_from: str, suffix_to: str) -> str:
    return name[: -len(suffix_from)] + suffix_to if name.endswith(suffix_from) else name


def _mirror_point(p):
    return [p[0], -p[1], p[2]]


def _mirror(spec: dict, kind: str, mf: str, mt: str) -> dict:
    """The left-side twin of a right-side entry of section ``kind`` (y → -y, names _r → _l)."""
    m = json.loads(json.dumps(spec))  # deep copy
    nm = lambda s: _mirror_name(s, mf, mt)  # noqa: E731
    m["name"] = nm(m["name"])
    if kind == "bodies":
        m["parent"] = nm(m["parent"])
        if "joint" in m:
            m["joint"] = nm(m["joint"])
        m["location"] = _mirror_point(m["location"])
        dofs = []
        for d in m.get("dofs", []):
            kind_, axis, coord = d[0], d[1], d[2]
            # a rotation axis is a pseudo-vector: (a, b, c) → (-a, b, -c) keeps the anatomical
            # meaning of a positive angle; a translation axis is a vector: (a, -b, c)
            axis = [-axis[0], axis[1], -axis[2]] if kind_ == "revolute" else _mirror_point(axis)
            nd = [kind_, axis, nm(coord)]
            if len(d) > 3:
                nd.append(_mirror_point(d[3]))
            dofs.append(nd)
        m["dofs"] = dofs
        m["com"] = _mirror_point(m["com"])
        I = m["inertia"]  # Ixx Iyy Izz Ixy Ixz Iyz
        m["inertia"] = [I[0], I[1], I[2], -I[3], I[4], -I[5]]
    elif kind == "muscles":
        if m.get("side") == mf.strip("_"):
            m["side"] = mt.strip("_")
        path = []
        for p in m["path"]:
            if isinstance(p, dict):
                p = dict(p)
                p["body"] = nm(p["body"])
                arc = dict(p["arc"])
                arc["centre"] = _mirror_point(arc["centre"])
                arc["coordinate"] = nm(arc["coordinate"])
                p["arc"] = arc
                path.append(p)
            else:
                path.append([nm(p[0]), _mirror_point(p[1])])
        m["path"] = path
    elif kind == "ligaments":
        m["coordinate"] = nm(m["coordinate"])
        if m.get("side") == mf.strip("_"):
            m["side"] = mt.strip("_")
    elif kind == "contacts":
        m["body"] = nm(m["body"])
        m["foot"] = mt.strip("_")
        m["location"] = _mirror_point(m["location"])
    return m


def _expand(spec: dict) -> dict:
    """Each section with its mirrored left-side entries added after the right-side ones."""
    mir = spec.get("mirror")
    out = dict(spec)
    if not mir:
        return out
    mf, mt = mir["from"], mir["to"]
    for kind in ("bodies", "muscles", "ligaments", "contacts"):
        items = spec.get(kind, [])
        right = [i for i, x in enumerate(items) if x["name"].endswith(mf)]
        if not right:
            continue
        # the left twins follow the last right-side entry (right block, left block, the rest)
        last = right[-1] + 1
        out[kind] = (list(items[:last]) + [_mirror(items[i], kind, mf, mt) for i in right]
                     + list(items[last:]))
    return out


def _inertia(I, where):
    if len(I) != 6:
        raise ModelError(f"{where}: inertia must be [Ixx, Iyy, Izz, Ixy, Ixz, Iyz]")
    ixx, iyy, izz, ixy, ixz, iyz = (float(v) for v in I)
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def _add_body(b: SkeletonBuilder, spec: dict, where: str):
    name = spec["name"]
    dofs_spec = spec.get("dofs", [])
    dofs, offsets = [], []
    for d in dofs_spec:
        if len(d) not in (3, 4):
            raise ModelError(f"{where}: body {name}: dof must be [kind, axis, coordinate(, offset)]")
        dofs.append(Dof(d[0], tuple(float(v) for v in d[1]), d[2]))
        offsets.append(np.asarray(d[3], float) if len(d) == 4 else np.zeros(3))
    placement = pin.SE3(np.eye(3), np.asarray(spec["location"], float))
    mass = float(spec["mass"])
    com = np.asarray(spec["com"], float)
    inertia = _inertia(spec["inertia"], f"{where}: body {name}")
    joint_name = spec.get("joint")
    if not any(np.any(o) for o in offsets):
        b.add_body(name, spec["parent"], placement, dofs, mass, com, inertia,
                   joint_name=joint_name)
        return
    # A composite whose DOFs sit at offsets from each other (ankle + subtalar). The Dof list of
    # SkeletonBuilder.add_body has no offsets, so the joint is assembled here the same way.
    if name in b.bodies:
        raise ModelError(f"{where}: body {name!r} defined twice")
    if spec["parent"] not in b.bodies:
        raise ModelError(f"{where}: body {name!r}: unknown parent {spec['parent']!r}")
    for d in dofs:
        if d.kind not in ("revolute", "prismatic") or not np.linalg.norm(d.axis) > 0:
            raise ModelError(f"{where}: body {name}: dof {d.coordinate}: kind must be revolute or "
                             f"prismatic with a non-zero axis")
    comp = pin.JointModelComposite()
    for d, o in zip(dofs, offsets):
        ax = np.asarray(d.axis, float)
        ax /= np.linalg.norm(ax)
        jm = (pin.JointModelRevoluteUnaligned(ax) if d.kind == "revolute"
              else pin.JointModelPrismaticUnaligned(ax))
        comp.addJoint(jm, pin.SE3(np.eye(3), o))
    p = b.bodies[spec["parent"]]
    jid = b.model.addJoint(p.joint_id, comp, p.placement * placement, joint_name or f"{name}_joint")
    b.model.appendBodyToJoint(jid, pin.Inertia(mass, com, inertia), pin.SE3.Identity())
    b.full_coordinates.extend(d.coordinate for d in dofs)
    b.model.addFrame(pin.Frame(name, jid, pin.SE3.Identity(), pin.FrameType.BODY))
    b.bodies[name] = Body(name, jid, pin.SE3.Identity(), mass)


def _path_point(p, where: str) -> PathPoint:
    if isinstance(p, dict):
        if "arc" not in p:
            raise ModelError(f"{where}: a path point object needs 'arc'")
        a = p["arc"]
        fs = tuple(Arc(a["centre"], a["radius"], math.radians(a["angle0_deg"]), a["ratio"], k)
                   for k in range(3))
        loc = tuple(float(f(0.0)) for f in fs)
        return PathPoint(p["body"], loc, coordinate=a["coordinate"], functions=fs)
    if len(p) != 2 or len(p[1]) != 3:
        raise ModelError(f"{where}: path point must be [body, [x, y, z]]")
    return PathPoint(p[0], tuple(float(v) for v in p[1]))


def model_from_dict(spec: dict, where: str = "<model>", source: str = "") -> Model:
    """A Model from this project's JSON model format (see gait_support/data/default_model.json).

    Sections: ``bodies`` (chain order; each with parent, joint location in the parent frame,
    dofs [kind, axis, coordinate(, offset of this DOF's axis from the previous one)], mass, com,
    inertia [Ixx, Iyy, Izz, Ixy, Ixz, Iyz] about the com), ``muscles`` (path of [body, [x, y, z]]
    points or {"body", "arc"} moving points), ``ligaments`` (limits in degrees), ``contacts``,
    ``actuators``. With ``mirror`` {"from": "_r", "to": "_l"}, every entry named *_r gets a left
    twin (y → -y, rotation axes (a, b, c) → (-a, b, -c)).
    """
    try:
        s = _expand(spec)
        b = SkeletonBuilder(s.get("name", "model"), gravity=float(s.get("gravity", 9.80665)))
        for body in s["bodies"]:
            _add_body(b, body, where)
        coords = list(b.full_coordinates)
        cmap = CoordinateMap(coords, coords)
        muscles = []
        for m in s.get("muscles", []):
            w = f"{where}: muscle {m['name']}"
            muscles.append(Muscle(
                name=m["name"], group=m["group"], side=m.get("side", ""),
                max_isometric_force=float(m["max_isometric_force"]),
                points=tuple(_path_point(p, w) for p in m["path"]),
                optimal_fiber_length=float(m["optimal_fiber_length"]),
                tendon_slack_length=float(m["tendon_slack_length"]),
                pennation_angle=math.radians(float(m.get("pennation_deg", 0.0)))))
        ligs = []
        for x in s.get("ligaments", []):
            ligs.append(Ligament(
                name=x["name"], coordinate=x["coordinate"], side=x.get("side", ""),
                lower=math.radians(x["lower_deg"]), upper=math.radians(x["upper_deg"]),
                k_lower=float(x["k_lower"]), b_lower=float(x["b_lower"]),
                k_upper=float(x["k_upper"]), b_upper=float(x["b_upper"]),
                damping=float(x.get("damping", 0.0))))
        contacts = [ContactPoint(c["name"], c["foot"], c["body"],
                                 tuple(float(v) for v in c["location"]), c["role"])
                    for c in s.get("contacts", [])]
        acts = []
        a = s.get("actuators", {})
        res = a.get("residual", {})
        res_coords = list(res.get("coordinates", []))
        for c in res_coords:
            acts.append(CoordinateActuator(f"{c}_residual", c, "residual",
                                           float(res.get("optimal_force", 1.0))))
        rsv = a.get("reserve", {})
        rsv_coords = rsv.get("coordinates", [])
        if rsv_coords == "others":
            rsv_coords = [c for c in coords if c not in res_coords]
        for c in rsv_coords:
            acts.append(CoordinateActuator(f"{c}_reserve", c, "reserve",
                                           float(rsv.get("optimal_force", 1.0))))
        return Model(s.get("name", "model"), b.model, b.bodies, cmap, muscles=muscles,
                     ligaments=ligs, actuators=acts, contacts=contacts, source=source)
    except ModelError:
        raise
    except (KeyError, TypeError, ValueError, IndexError) as e:
        raise ModelError(f"{where}: bad model definition: {type(e).__name__}: {e}") from e
