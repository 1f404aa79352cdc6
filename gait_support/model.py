"""A musculoskeletal model: a Pinocchio skeleton, muscle paths, ligaments, actuators, contact points.

Seed §2.1 (Anderson & Pandy 2003). Pure Python: numpy, scipy, Pinocchio; no ROS.

Coordinates. The model's generalized coordinates ``q`` (``Model.coordinates``) are what states carry.
The Pinocchio model may have more joint coordinates ("full" coordinates): a full coordinate is either
one of ``q`` or a function of one of them (OpenSim's knee translations are splines of the knee angle),
described by a :class:`CoordinateMap`. Every Pinocchio joint here has nq == nv (revolute/prismatic
DOFs, composed), so q̇ is dq/dt for every coordinate.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
import pinocchio as pin

from .errors import InputError

GRAVITY = 9.80665  # m/s^2, standard gravity; models may set their own through pin_model.gravity

MUSCLE, GRAVITY_KIND, VELOCITY, LIGAMENT, ACTUATOR, CONTACT, INERTIAL = (
    "muscle", "gravity", "velocity", "ligament", "actuator", "contact", "inertial")


class ModelError(InputError):
    """A model file or definition is wrong; the message names the file and the field."""


# --------------------------------------------------------------------------------------------
# Building blocks
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Dof:
    """One degree of freedom of a joint: rotation about or translation along ``axis``.

    ``axis`` is expressed in the joint frame after the DOFs before it in the same joint.
    ``coordinate`` is the name of the Pinocchio (full) coordinate it adds.
    """
    kind: str  # "revolute" | "prismatic"
    axis: tuple[float, float, float]
    coordinate: str


@dataclass(frozen=True)
class PathPoint:
    """A muscle path point fixed in a body (or moving with, or active within, a coordinate).

    - fixed: ``location`` in the body frame, m.
    - conditional (OpenSim ConditionalPathPoint): active only when ``lo <= q[coordinate] <= hi``.
    - moving (OpenSim MovingPathPoint): ``functions`` give x, y, z in the body frame as functions of
      ``q[coordinate]``; each is a callable f(x, nu=0) returning the value or its nu-th derivative
      (scipy splines have this signature through ``__call__(x, nu)``).
    """
    body: str
    location: tuple[float, float, float]
    coordinate: str | None = None
    range: tuple[float, float] | None = None
    functions: tuple[Callable, Callable, Callable] | None = None

    @property
    def is_conditional(self) -> bool:
        return self.range is not None

    @property
    def is_moving(self) -> bool:
        return self.functions is not None


@dataclass(frozen=True)
class Muscle:
    """A muscle-tendon actuator as a path of points (origin, via points, insertion)."""
    name: str
    group: str  # seed group: DF, GMAX, VAS, GMEDA, GMEDP, SOL, GAS, HAMS, RF, ADM, ILPSO, ERCSPN, ...
    side: str  # "r", "l" or "" (trunk)
    max_isometric_force: float  # N
    points: tuple[PathPoint, ...]
    optimal_fiber_length: float = float("nan")  # m
    tendon_slack_length: float = float("nan")  # m
    pennation_angle: float = 0.0  # rad, at optimal fiber length


@dataclass(frozen=True)
class Ligament:
    """Passive joint-limit torque on one coordinate, exponential beyond the limits (seed §2.1, [21]).

    torque = k_lower·exp(-b_lower·(q - lower)) - k_upper·exp(b_upper·(q - upper)) - damping·q̇
    """
    name: str
    coordinate: str
    side: str
    lower: float
    upper: float
    k_lower: float  # N m at the lower limit
    b_lower: float  # 1/rad
    k_upper: float
    b_upper: float
    damping: float = 0.0  # N m s/rad


# a ligament torque above this (N·m; ligaments give at most some hundreds) means a pose far
# beyond the ligament's limit (a corrupt or unwrapped angle): refused, not decomposed
MAX_LIGAMENT_TORQUE = 1e6
# far past a limit the exponential overflows to inf, which the check refuses: quietly
for _w in ("overflow encountered in exp", "invalid value encountered in matmul",
           "overflow encountered in matmul"):
    warnings.filterwarnings("ignore", _w, RuntimeWarning, __name__)


class LigamentTorques:
    """Γ(q, q̇) of Eq. 1 for all of a model's ligaments at once (the :class:`Ligament` law)."""

    def __init__(self, ligaments: Sequence[Ligament], coordinate_index: dict, n: int):
        self.n = n
        self.names = {i: c for c, i in coordinate_index.items()}
        self.idx = np.array([coordinate_index[x.coordinate] for x in ligaments], dtype=int)
        self.par = np.array([[x.lower, x.upper, x.k_lower, x.b_lower, x.k_upper, x.b_upper,
                              x.damping] for x in ligaments], float).reshape(-1, 7)
        lo, hi, kl, bl, ku, bu, c = (np.ascontiguousarray(col) for col in self.par.T)
        nl = len(self.idx)
        self._idx2 = np.concatenate([self.idx, self.idx])
        self._rate = np.concatenate([-bl, bu])
        self._at = np.concatenate([lo, hi])
        # the exponentials' stiffnesses onto their coordinates (2·nl × n), and the damping per
        # coordinate (summed where several ligaments share one)
        self._k = np.zeros((2 * nl, n))
        self._k[np.arange(2 * nl), self._idx2] = np.concatenate([kl, -ku])
        self._c = np.bincount(self.idx, weights=c, minlength=n) if nl else np.zeros(n)

    def __call__(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        if not len(self.idx):
            return np.zeros(self.n)
        # both exponentials in one call: exp(−b_lower(q − lower)) and exp(b_upper(q − upper))
        e = np.exp(self._rate * (q[self._idx2] - self._at))
        t = e @ self._k - self._c * qd
        if not t @ t <= MAX_LIGAMENT_TORQUE ** 2:  # (an overflow of exp makes it inf or NaN)
            self._refuse(q, qd, t)
        return t

    def _refuse(self, q, qd, t):
        """A torque that is not physical: a pose far beyond a ligament's limit (its exponential
        law; it may overflow), or a speed far beyond any joint's (its damping)."""
        from .state import StateError
        with np.errstate(over="ignore", invalid="ignore"):
            arg = self._rate * (q[self._idx2] - self._at)
            elastic = np.exp(arg) * self._k[np.arange(len(arg)), self._idx2]  # signed, N·m
        i = int(np.argmax(np.where(np.isnan(elastic), np.inf, np.abs(elastic))))
        if abs(elastic[i]) > MAX_LIGAMENT_TORQUE or not np.isfinite(elastic[i]):
            j = int(self._idx2[i])
            k = i % len(self.idx)
            lo, hi = self.par[k, 0], self.par[k, 1]
            past = q[j] - hi if q[j] > hi else lo - q[j]
            size = f"{elastic[i]:.3g} N·m" if np.isfinite(elastic[i]) else "overflowing"
            raise StateError(f"q: coordinate {self.names[j]} = {q[j]:.4g} rad is {past:.3g} rad "
                             f"beyond its ligament limits [{lo:.3g}, {hi:.3g}]: the ligament "
                             f"torque ({size}) is not physical (above "
                             f"{MAX_LIGAMENT_TORQUE:.0e} N·m)")
        d = self._c * qd
        j = int(np.argmax(np.abs(d)))
        raise StateError(f"qd: coordinate {self.names[j]} moves at {qd[j]:.4g} rad/s: the ligament "
                         f"torque ({-d[j]:.3g} N·m) is not physical (above "
                         f"{MAX_LIGAMENT_TORQUE:.0e} N·m)")


@dataclass(frozen=True)
class ContactPoint:
    """A foot-ground contact point (one of the seed's 5 spring-damper units per foot)."""
    name: str
    foot: str  # "r" | "l"
    body: str
    location: tuple[float, float, float]  # m, body frame
    role: str  # "heel" | "met" (front of the hindfoot) | "toe"


@dataclass(frozen=True)
class CoordinateActuator:
    """A generalized force along one coordinate (residual or reserve actuator)."""
    name: str
    coordinate: str
    kind: str = "reserve"  # "residual" | "reserve"
    optimal_force: float = 1.0  # N or N m per unit control


@dataclass(frozen=True)
class SpringDamper:
    """Foot-ground spring-damper law of a contact point (after Anderson & Pandy 1999).

    Vertical: fz = max(0, a·exp(-b·z)·(1 - c·ż)), an exponential spring with damping that rises
    steeply as the point sinks below z = 0; horizontal: viscous friction limited to mu·fz.
    """
    a: float = 1.0  # N
    b: float = 500.0  # 1/m
    c: float = 1.0  # s/m
    mu: float = 0.8
    viscosity: float = 2000.0  # N s/m, horizontal

    def force(self, position: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        """Force (n, 3) of the ground on points at ``position`` (n, 3) moving at ``velocity`` (n, 3)."""
        z, zd = position[:, 2], velocity[:, 2]
        fz = np.maximum(0.0, self.a * np.exp(-self.b * z) * (1.0 - self.c * zd))
        ft = -self.viscosity * velocity[:, :2]
        lim = self.mu * fz
        norm = np.linalg.norm(ft, axis=1)
        scale = np.where(norm > lim, lim / np.maximum(norm, 1e-300), 1.0)
        return np.column_stack([ft * scale[:, None], fz])


# --------------------------------------------------------------------------------------------
# Coordinates: model coordinates q and Pinocchio's full coordinates
# --------------------------------------------------------------------------------------------
class CoordinateMap:
    """q_full = φ(q): full coordinates equal a model coordinate, or are a function of one.

    ``dependent`` maps a full coordinate name to (model coordinate name, f) where f(x, nu) gives
    the value or the nu-th derivative (a scipy spline, or any callable with that signature).
    """

    def __init__(self, full_names: Sequence[str], names: Sequence[str],
                 dependent: dict[str, tuple[str, Callable]] | None = None):
        self.full_names = tuple(full_names)
        self.names = tuple(names)
        dependent = dict(dependent or {})
        idx = {n: i for i, n in enumerate(self.names)}
        self.identity_full = []
        self.identity_model = []
        self.dependent = []  # (full index, model index, f)
        for j, fn in enumerate(self.full_names):
            if fn in dependent:
                src, f = dependent[fn]
                if src not in idx:
                    raise ModelError(f"coordinate map: {fn} depends on unknown coordinate {src!r}")
                self.dependent.append((j, idx[src], f))
            elif fn in idx:
                self.identity_full.append(j)
                self.identity_model.append(idx[fn])
            else:
                raise ModelError(f"coordinate map: full coordinate {fn!r} is neither a model "
                                 "coordinate nor a function of one")
        self.identity_full = np.array(self.identity_full, dtype=int)
        self.identity_model = np.array(self.identity_model, dtype=int)
        self.is_identity = (not self.dependent and len(self.full_names) == len(self.names)
                            and np.array_equal(self.identity_full, self.identity_model))
        self.n_full, self.n = len(self.full_names), len(self.names)
        # the dependent coordinates' functions evaluated at once when they share a stack
        self._dep_full = np.array([d[0] for d in self.dependent], dtype=int)
        self._dep_model = np.array([d[1] for d in self.dependent], dtype=int)
        fs = [d[2] for d in self.dependent]
        st = getattr(type(fs[0]), "stack", None) if fs else None
        same = st is not None and all(getattr(type(f), "stack", None) == st for f in fs)
        self._dep_stack = st(fs) if same else None
        # the identity part as a product: q_full = P q (+ the dependent coordinates)
        self._P = np.zeros((self.n_full, self.n))
        self._P[self.identity_full, self.identity_model] = 1.0

    def full(self, q: np.ndarray, qd: np.ndarray):
        """Full coordinates, speeds, the drift Ṫq̇ and T = ∂q_full/∂q (n_full × n)."""
        nf = self.n_full
        if self._dep_stack is not None:
            j, k = self._dep_full, self._dep_model
            f0, f1, f2 = self._dep_stack(q[k], 2)
            xd = qd[k]
            qf, vf, T, af = self._P @ q, self._P @ qd, self._P.copy(), np.zeros(nf)
            qf[j], vf[j], af[j], T[j, k] = f0, f1 * xd, f2 * xd * xd, f1
            return qf, vf, af, T
        qf = np.zeros(nf)
        vf = np.zeros(nf)
        af = np.zeros(nf)
        T = np.zeros((nf, self.n))
        qf[self.identity_full] = q[self.identity_model]
        vf[self.identity_full] = qd[self.identity_model]
        T[self.identity_full, self.identity_model] = 1.0
        for j, k, f in self.dependent:
            x, xd = q[k], qd[k]
            d1 = float(f(x, 1))
            qf[j] = float(f(x, 0))
            vf[j] = d1 * xd
            af[j] = float(f(x, 2)) * xd * xd
            T[j, k] = d1
        return qf, vf, af, T


# --------------------------------------------------------------------------------------------
# The skeleton builder
# --------------------------------------------------------------------------------------------
@dataclass
class Body:
    name: str
    joint_id: int  # Pinocchio joint the body moves with
    placement: pin.SE3  # body frame in that joint's frame
    mass: float


class SkeletonBuilder:
    """Builds the Pinocchio model body by body, each joint a composite of revolute/prismatic DOFs."""

    def __init__(self, name: str = "skeleton", gravity: float = GRAVITY):
        self.model = pin.Model()
        self.model.name = name
        self.model.gravity = pin.Motion(np.array([0.0, 0.0, -gravity]), np.zeros(3))
        self.bodies: dict[str, Body] = {"ground": Body("ground", 0, pin.SE3.Identity(), 0.0)}
        self.full_coordinates: list[str] = []

    def add_body(self, name: str, parent: str, joint_placement: pin.SE3, dofs: Sequence[Dof],
                 mass: float, com: Sequence[float], inertia: np.ndarray,
                 body_in_joint: pin.SE3 | None = None, joint_name: str | None = None) -> Body:
        """Add ``name`` to ``parent`` through a joint made of ``dofs`` (none: welded).

        joint_placement: the joint frame in the parent body frame. body_in_joint: the body frame in
        the joint frame after the DOFs (identity by default). com in the body frame, inertia (3×3)
        about the com in body axes.
        """
        if name in self.bodies:
            raise ModelError(f"body {name!r} defined twice")
        if parent not in self.bodies:
            raise ModelError(f"body {name!r}: unknown parent {parent!r}")
        p = self.bodies[parent]
        placement_in_parent_joint = p.placement * joint_placement
        body_in_joint = body_in_joint or pin.SE3.Identity()
        inertia = np.asarray(inertia, float)
        Y = pin.Inertia(float(mass), np.asarray(com, float), inertia)
        if not dofs:
            jid = p.joint_id
            placement = placement_in_parent_joint * body_in_joint
            self.model.appendBodyToJoint(jid, Y, placement)
        else:
            joint = _composite(dofs)
            jid = self.model.addJoint(p.joint_id, joint, placement_in_parent_joint,
                                      joint_name or f"{name}_joint")
            self.model.appendBodyToJoint(jid, body_in_joint.act(Y), pin.SE3.Identity())
            placement = body_in_joint
            self.full_coordinates.extend(d.coordinate for d in dofs)
        self.model.addFrame(pin.Frame(name, jid, placement, pin.FrameType.BODY))
        b = Body(name, jid, placement, float(mass))
        self.bodies[name] = b
        return b


def _composite(dofs: Sequence[Dof]):
    joints = []
    for d in dofs:
        axis = np.asarray(d.axis, float)
        norm = float(np.linalg.norm(axis)) if axis.shape == (3,) else 0.0
        if not (np.isfinite(norm) and norm > 1e-12):
            raise ModelError(f"dof {d.coordinate}: axis {tuple(d.axis)} is not a direction")
        axis = axis / norm
        if d.kind == "revolute":
            joints.append(pin.JointModelRevoluteUnaligned(axis))
        elif d.kind == "prismatic":
            joints.append(pin.JointModelPrismaticUnaligned(axis))
        else:
            raise ModelError(f"dof {d.coordinate}: kind must be revolute or prismatic, not {d.kind!r}")
    if len(joints) == 1:
        return joints[0]
    comp = pin.JointModelComposite(joints[0])
    for j in joints[1:]:
        comp.addJoint(j)
    return comp


# --------------------------------------------------------------------------------------------
# The model
# --------------------------------------------------------------------------------------------
@dataclass
class Model:
    """Skeleton (Pinocchio) + muscles + ligaments + actuators + contact points."""
    name: str
    pin_model: pin.Model
    bodies: dict[str, Body]
    coordinate_map: CoordinateMap
    muscles: list[Muscle] = field(default_factory=list)
    ligaments: list[Ligament] = field(default_factory=list)
    actuators: list[CoordinateActuator] = field(default_factory=list)
    contacts: list[ContactPoint] = field(default_factory=list)
    spring: SpringDamper = field(default_factory=SpringDamper)
    source: str = ""  # file it was read from, or "embedded"

    def __post_init__(self):
        self.coordinates = self.coordinate_map.names
        self.coordinate_index = {n: i for i, n in enumerate(self.coordinates)}
        if self.pin_model.nq != self.pin_model.nv:
            raise ModelError(f"{self.name}: joints must have nq == nv")
        if self.pin_model.nv != self.coordinate_map.n_full:
            raise ModelError(f"{self.name}: coordinate map has {self.coordinate_map.n_full} full "
                             f"coordinates, the skeleton {self.pin_model.nv}")
        for seq, what in ((self.muscles, "muscle"), (self.ligaments, "ligament"),
                          (self.actuators, "actuator"), (self.contacts, "contact point")):
            names = [x.name for x in seq]
            dup = {n for n in names if names.count(n) > 1}
            if dup:
                raise ModelError(f"{self.name}: {what} names repeated: {sorted(dup)}")
        for m in self.muscles:
            if len(m.points) < 2:
                raise ModelError(f"{self.name}: muscle {m.name} has fewer than 2 path points")
            for p in m.points:
                if p.body not in self.bodies:
                    raise ModelError(f"{self.name}: muscle {m.name}: unknown body {p.body!r}")
                if p.coordinate is not None and p.coordinate not in self.coordinate_index:
                    raise ModelError(f"{self.name}: muscle {m.name}: unknown coordinate {p.coordinate!r}")
        for c in self.contacts:
            if c.body not in self.bodies:
                raise ModelError(f"{self.name}: contact {c.name}: unknown body {c.body!r}")
        for x in list(self.ligaments) + list(self.actuators):
            if x.coordinate not in self.coordinate_index:
                raise ModelError(f"{self.name}: {x.name}: unknown coordinate {x.coordinate!r}")
        self.muscle_names = tuple(m.name for m in self.muscles)
        self.actuator_names = tuple(a.name for a in self.actuators)
        self.contact_names = tuple(c.name for c in self.contacts)
        self.mass = float(sum(Y.mass for Y in self.pin_model.inertias))
        self.g = float(-self.pin_model.gravity.linear[2])
        self.body_weight = self.mass * self.g

    @property
    def n(self) -> int:
        return len(self.coordinates)

    def neutral(self) -> np.ndarray:
        return np.zeros(self.n)


def load_model(spec: str = "default", actuators=None, contacts=None) -> Model:
    """The embedded default model (``"default"``) or an OpenSim model file (``*.osim``), with the
    residual and reserve actuators of a CMC actuator set or ``Actuation_force.sto`` (``actuators``)
    and, if given, the contact points of a contacts file (``contacts``, :func:`read_contacts`; they
    replace the model's own)."""
    if spec in ("default", "", None):
        from .default_model import build_default_model
        m = build_default_model()
    elif str(spec).endswith(".osim"):
        from .opensim_model import load_osim
        m = load_osim(spec, actuators=actuators or None)
    else:
        raise ModelError(f"{spec}: unknown model (use 'default' or an .osim file)")
    if contacts:
        from .opensim_model import with_contacts
        m = with_contacts(m, read_contacts(contacts, m))
    return m


CONTACTS_FORMAT = "gait_support.contacts/1"


def write_contacts(path, points, note: str = "") -> None:
    """A contacts file: JSON {"format", "note", "contacts": [{name, foot, body, location, role}]}
    (locations in m, body frames), as :func:`read_contacts` reads it."""
    import json
    doc = {"format": CONTACTS_FORMAT, "note": note,
           "contacts": [{"name": c.name, "foot": c.foot, "body": c.body,
                         "location": [float(x) for x in c.location], "role": c.role}
                        for c in points]}
    with open(path, "w") as fh:
        json.dump(doc, fh, indent=1)
        fh.write("\n")


def read_contacts(path, model: "Model | None" = None) -> list:
    """The contact points of a contacts file (:func:`write_contacts`); errors name the file and
    the field. With ``model``, every body must be one of its bodies."""
    import json
    try:
        with open(path) as fh:
            doc = json.load(fh)
    except OSError as e:
        raise ModelError(f"{path}: cannot read the contacts file: {e.strerror or e}") from None
    except ValueError as e:
        raise ModelError(f"{path}: not JSON: {e}") from None
    if not isinstance(doc, dict) or doc.get("format") != CONTACTS_FORMAT:
        raise ModelError(f"{path}: format: not {CONTACTS_FORMAT!r}")
    items = doc.get("contacts")
    if not isinstance(items, list) or not items:
        raise ModelError(f"{path}: contacts: a non-empty list of points is needed")
    out = []
    for i, c in enumerate(items):
        where = f"{path}: contacts[{i}]"
        if not isinstance(c, dict):
            raise ModelError(f"{where}: an object with name, foot, body, location, role is needed")
        for key in ("name", "foot", "body", "location", "role"):
            if key not in c:
                raise ModelError(f"{where}: {key}: missing")
        try:
            loc = tuple(float(x) for x in c["location"])
            pt = ContactPoint(str(c["name"]), str(c["foot"]), str(c["body"]), loc, str(c["role"]))
        except (TypeError, ValueError):
            raise ModelError(f"{where}: location: three numbers (m) are needed") from None
        if len(loc) != 3 or not all(np.isfinite(loc)):
            raise ModelError(f"{where}: location: three finite numbers (m) are needed")
        if pt.foot not in ("r", "l"):
            raise ModelError(f"{where}: foot: {pt.foot!r} is not 'r' or 'l'")
        if pt.role not in ("heel", "met", "toe"):
            raise ModelError(f"{where}: role: {pt.role!r} is not heel, met or toe")
        if model is not None and pt.body not in model.bodies:
            raise ModelError(f"{where}: body: {pt.body!r} is not a body of {model.name}")
        out.append(pt)
    return out
