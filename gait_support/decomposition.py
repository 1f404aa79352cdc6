"""Decomposition of the ground-reaction force into the contributions of each action force.

Anderson & Pandy 2003, §2.3, Eqs. 1–7. Per frame, with q at its value:

  Eq. 1   I(q) q̈ = C(q, q̇²) + G(q) + Γ(q, q̇) + R(q) f_M + S(q) f_S
  Eq. 4   p̈_S^α = J I⁻¹ (A f_α + Jᵀ f_S^α) + J̇q̇ [velocity only]        (J = ∂p_S/∂q, S = Jᵀ)
  Eq. 6   min Σ |p̈_S^α|² + ε |f_S^α|²   over the enforced points' forces f_S^α
  Eq. 7   min Σ |p̈_S^I − p̈_S|² + ε |f_S^I|²  (the inertial component)

With the Delassus matrix A = J I⁻¹ Jᵀ and r_α = J I⁻¹ τ_α (+ J̇q̇), Eq. 6 gives
f_S^α = −(A² + εI)⁻¹ A r_α. All contributors share A: one factorization per frame, all right-hand
sides at once. ε is set relative to A's own scale (ε = δ·λ_max(A)²) so that units do not decide the
answer; δ = 0 (the default) is the limit ε → 0⁺, the Moore–Penrose solution −A⁺ r_α: exact
zero acceleration where it is attainable and the least-norm split of the force among a foot's
points where more than three points on one body make it redundant. Per-foot resultants do not
depend on δ; the split among a foot's points does.

Superposition: Σ_α f_S^α + f_S^I = A⁺A f_S, the input contact force up to internal forces that no
generalized force feels, so each foot's resultant closes to round-off when the state obeys Eq. 1.
"""
from __future__ import annotations

import zlib
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from scipy.linalg.lapack import dpotrf as _dpotrf, dpotrs as _dpotrs, dpstrf as _dpstrf

from .model import (ACTUATOR, CONTACT, GRAVITY_KIND, INERTIAL, LIGAMENT, MUSCLE, VELOCITY,
                    LigamentTorques, Model)
from .state import GaitState, StateError

EVENTS = ("HS", "FF", "HO", "MO", "TO")
CONTACT_MODELS = ("points", "rolling", "weld")


# --------------------------------------------------------------------------------------------
# Results
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Layout:
    """The contributors of a stream, in the order of every per-frame array."""
    model: str
    body_weight: float
    names: tuple[str, ...]
    kinds: tuple[str, ...]
    groups: tuple[str, ...]
    sides: tuple[str, ...]

    @property
    def layout_id(self) -> int:
        text = "\n".join(["|".join(x) for x in (self.names, self.kinds, self.groups, self.sides)])
        return zlib.crc32(text.encode())

    def index(self, name: str) -> int:
        return self.names.index(name)

    def sums_by_group(self, values, side: str | None = None) -> dict:
        """Sum per-contributor ``values`` by group, optionally for one side only."""
        out: dict[str, float] = {}
        for x, g, s in zip(values, self.groups, self.sides):
            if side is None or s == side:
                out[g] = out.get(g, 0.0) + float(x)
        return out

    def mask(self, *, kind=None, group=None, side=None) -> np.ndarray:
        """Boolean mask of contributors matching every given attribute (each a str or a set)."""
        def ok(val, want):
            return True if want is None else (val in want if isinstance(want, (set, tuple, list))
                                              else val == want)
        return np.array([ok(k, kind) and ok(g, group) and ok(s, side)
                         for k, g, s in zip(self.kinds, self.groups, self.sides)], dtype=bool)


@dataclass
class FrameResult:
    """Support contributions of one frame. Per-contributor arrays follow ``layout``."""
    time: float
    layout: Layout
    fz_right: np.ndarray  # N, vertical GRF on the right foot due to each contributor
    fz_left: np.ndarray
    fz_total: np.ndarray
    com_az: np.ndarray  # m/s², vertical COM acceleration due to each contributor
    fz_per_newton: np.ndarray  # N/N for muscles (seed Fig. 5), NaN for the rest
    force_right: np.ndarray  # (k, 3) N, each contributor's resultant on the right foot
    force_left: np.ndarray
    point_forces: np.ndarray  # (k, n_enforced, 3) N; the split depends on the regularization
    enforced_points: tuple[str, ...]
    measured_right: np.ndarray  # (3,) N, the input contact force on each foot
    measured_left: np.ndarray
    events: tuple[str, ...] = ()
    status: int = 0
    stamp_ns: int | None = None
    mass: float = float("nan")  # kg, of the model
    g: float = 9.80665  # m/s², of the model

    @property
    def total(self) -> np.ndarray:
        """Σ of all contributions: fz right, left, total (N)."""
        return np.array([self.fz_right.sum(), self.fz_left.sum(), self.fz_total.sum()])

    @property
    def measured(self) -> np.ndarray:
        return np.array([self.measured_right[2], self.measured_left[2],
                         self.measured_right[2] + self.measured_left[2]])

    @property
    def closure_error(self) -> float:
        """N, largest |Σ contributions − input| over right, left and total vertical GRF."""
        return float(np.max(np.abs(self.total - self.measured)))

    @property
    def closure_error_bw(self) -> float:
        return self.closure_error / self.layout.body_weight

    def by_group(self, values: np.ndarray | None = None, side: str | None = None) -> dict:
        """Sum ``values`` (default fz_total) by group, optionally for one side only."""
        return self.layout.sums_by_group(self.fz_total if values is None else values, side)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b along the last axis (numpy's cross is ~20× slower on small arrays)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _point_jacobians(J: np.ndarray, pos: np.ndarray, support: np.ndarray) -> np.ndarray:
    """(n, 3, nv) linear Jacobians of points at world positions pos (n, 3): v_p = v_O + ω × p,
    from the WORLD-frame joint Jacobian J (6 × nv); support masks the coordinates that move them."""
    Jv, Jw = J[:3], J[3:]
    px, py, pz = pos[:, 0:1], pos[:, 1:2], pos[:, 2:3]
    Jp = np.empty((len(pos), 3, J.shape[1]))
    Jp[:, 0] = Jv[0] + Jw[1] * pz - Jw[2] * py
    Jp[:, 1] = Jv[1] + Jw[2] * px - Jw[0] * pz
    Jp[:, 2] = Jv[2] + Jw[0] * py - Jw[1] * px
    Jp *= support[:, None, :]
    return Jp


class _JointKinematics:
    """Joint placements of a frame, gathered once; joint velocities and accelerations on demand
    (only the joints of enforced contacts need them)."""

    def __init__(self, njoints: int):
        self.njoints = njoints
        self.rot = np.zeros((njoints, 3, 3))
        self.trans = np.zeros((njoints, 3))
        self.data = None

    def update(self, data):
        H = np.array([M.homogeneous for M in data.oMi])
        self.rot = H[:, :3, :3]
        self.trans = H[:, :3, 3]
        self.data = data
        return self

    def world(self, joints, local):
        return np.einsum("nij,nj->ni", self.rot[joints], local) + self.trans[joints]

    def classical_acc(self, joints, local):
        """World linear and angular classical accelerations of material points (data.v, data.a
        of the forward pass; with q̈ = Ṫq̇ these are the drift terms J̇q̇)."""
        va = np.zeros((self.njoints, 12))
        v, a = self.data.v, self.data.a
        for j in set(joints.tolist()):
            va[j, :6] = v[j].vector
            va[j, 6:] = a[j].vector
        g = va[joints]
        w = g[:, 3:6]
        vp = g[:, 0:3] + _cross(w, local)
        ap = g[:, 6:9] + _cross(g[:, 9:12], local) + _cross(w, vp)
        R = self.rot[joints]
        return np.einsum("nij,nj->ni", R, ap), np.einsum("nij,nj->ni", R, g[:, 9:12])


# --------------------------------------------------------------------------------------------
# Points attached to bodies: positions and Jacobians, vectorized
# --------------------------------------------------------------------------------------------
class _PointSet:
    """Points fixed in bodies. Positions and world-aligned linear Jacobians from data.J."""

    def __init__(self, model: Model, bodies, locations):
        pm = model.pin_model
        self.joint = np.array([model.bodies[b].joint_id for b in bodies], dtype=int)
        self.local = np.array([model.bodies[b].placement.act(np.asarray(p, float))
                               for b, p in zip(bodies, locations)]).reshape(-1, 3)
        # support[i, c]: coordinate c moves point i (c in the kinematic chain of its joint)
        nv = pm.nv
        sup = np.zeros((pm.njoints, nv), dtype=bool)
        for j in range(1, pm.njoints):
            for a in pm.supports[j]:
                if a > 0:
                    sup[j, pm.idx_vs[a]:pm.idx_vs[a] + pm.nvs[a]] = True
        self.support = sup[self.joint]
        self.joints_used = np.unique(self.joint)

    def positions(self, data, rot: np.ndarray, trans: np.ndarray) -> np.ndarray:
        return np.einsum("nij,nj->ni", rot[self.joint], self.local) + trans[self.joint]

    def jacobians(self, J: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """(n, 3, nv): v_p = v_O + ω × p, from the WORLD-frame joint Jacobian J (6 × nv)."""
        return _point_jacobians(J, pos, self.support)


# --------------------------------------------------------------------------------------------
# Muscle paths: lengths and moment arms R(q) = −∂l/∂q from the points' Jacobians
# --------------------------------------------------------------------------------------------
class MusclePaths:
    """Lengths and moment arms of all muscles of a model, vectorized over every path point.

    Fixed points move with their body. Moving points (OpenSim MovingPathPoint) are re-placed each
    frame and add their own ∂p/∂q_c. Conditional points (OpenSim ConditionalPathPoint) take part
    only while their coordinate is in range: the segments are then rebuilt each frame between
    consecutive active points of each muscle.
    """

    def __init__(self, model: Model):
        self.model = model
        pts, owner, first = [], [], []
        for i, m in enumerate(model.muscles):
            first.append(len(pts))
            pts.extend(m.points)
            owner.extend([i] * len(m.points))
        self.owner = np.array(owner, dtype=int)  # muscle of each point
        self.start = np.array(first, dtype=int)[self.owner]  # index of its muscle's first point
        self.points = _PointSet(model, [p.body for p in pts],
                                [(0.0, 0.0, 0.0) if p.is_moving else p.location for p in pts])
        # moving points: (index, model coordinate, functions, body placement)
        self.moving = [(k, model.coordinate_index[p.coordinate], p.functions,
                        model.bodies[p.body].placement)
                       for k, p in enumerate(pts) if p.is_moving]
        # conditional points: index, coordinate, range
        cond = [(k, model.coordinate_index[p.coordinate], p.range)
                for k, p in enumerate(pts) if p.is_conditional]
        self.cond_idx = np.array([c[0] for c in cond], dtype=int)
        self.cond_coord = np.array([c[1] for c in cond], dtype=int)
        self.cond_lo = np.array([c[2][0] for c in cond], float)
        self.cond_hi = np.array([c[2][1] for c in cond], float)
        self.nm = len(model.muscles)
        self._segments(np.ones(len(pts), dtype=bool))  # the fixed structure (all points active)
        self.joints_used = self.points.joints_used
        self.support = support_matrix(model)

    def _segments(self, active: np.ndarray):
        """Segments between consecutive active points of each muscle, and the incidence matrix."""
        idx = np.arange(len(active))
        marked = np.where(active, idx, -1)
        prev = np.maximum.accumulate(np.concatenate([[-1], marked[:-1]]))  # last active before k
        ok = active & (prev >= self.start)
        self.seg_b = idx[ok]
        self.seg_a = prev[ok]
        self.seg_m = self.owner[self.seg_b]
        self.incidence = np.zeros((self.nm, len(self.seg_b)))
        self.incidence[self.seg_m, np.arange(len(self.seg_b))] = 1.0
        sup = self.points.support.astype(float)
        self._sup_a = sup[self.seg_a]
        self._sup_b = sup[self.seg_b]
        self._sup_ba = self._sup_b - self._sup_a
        self._active = active
        # per moving point: the segments it ends (+1) and starts (−1)
        self._moving_segs = [(np.nonzero(self.seg_b == k)[0], np.nonzero(self.seg_a == k)[0])
                             for k, *_ in self.moving]

    def geometry(self, data, rot, trans, J, q: np.ndarray):
        """Lengths (m,), ∂l/∂q_full (m × nv_full) of the points' motion with the skeleton, and
        ∂l/∂q (m × n, model coordinates) of the moving points' own motion along their coordinate."""
        ps = self.points
        if len(self.cond_idx):
            active = np.ones(len(self.owner), dtype=bool)
            x = q[self.cond_coord]
            active[self.cond_idx] = (x >= self.cond_lo) & (x <= self.cond_hi)
            if not np.array_equal(active, self._active):
                self._segments(active)
        local = ps.local
        dp = {}
        if self.moving:
            local = local.copy()
            for k, ic, fs, pl in self.moving:
                x = q[ic]
                local[k] = pl.act(np.array([f(x, 0) for f in fs], dtype=float))
                # ∂p/∂q_c of the point itself: R_joint · R_body · ∂loc/∂q_c
                dp[k] = (ic, rot[ps.joint[k]] @ (pl.rotation @ np.array([f(x, 1) for f in fs],
                                                                         dtype=float)))
        pos = np.einsum("nij,nj->ni", rot[ps.joint], local) + trans[ps.joint]
        a, b = self.seg_a, self.seg_b
        Pa, Pb = pos[a], pos[b]
        d = Pb - Pa
        L = np.sqrt(np.einsum("si,si->s", d, d))
        u = d / L[:, None]
        # u·(J_b − J_a) with J_p = Jv + ω × p per point: u·(ω × p) = ω·(p × u), so each segment
        # needs three (S × 3)(3 × nv) products, not the points' (n × 3 × nv) Jacobians
        Jv, Jw = J[:3], J[3:]
        dseg = ((u @ Jv) * self._sup_ba + (_cross(Pb, u) @ Jw) * self._sup_b
                - (_cross(Pa, u) @ Jw) * self._sup_a)
        lengths = self.incidence @ L
        dldq = self.incidence @ dseg
        own = np.zeros((self.nm, self.model.n))
        for (k, ic, _, _), (ends, starts) in zip(self.moving, self._moving_segs):
            e = dp[k][1]
            for sgn, segs in ((1.0, ends), (-1.0, starts)):
                for sg in segs:
                    own[self.seg_m[sg], ic] += sgn * (u[sg] @ e)
        return lengths, dldq, own

    def moment_arms(self, data, rot, trans, J, q: np.ndarray, T: np.ndarray | None = None):
        """Lengths (m,) and R(q) = −∂l/∂q (n × m, model coordinates; T = ∂q_full/∂q)."""
        lengths, dldq, own = self.geometry(data, rot, trans, J, q)
        return lengths, -((dldq if T is None else dldq @ T) + own).T

    def evaluate(self, data, rot, trans, J, q: np.ndarray):
        """Lengths and ∂l/∂q_full (m × nv_full), the moving points' own terms put on their
        coordinate's full column (exact where that coordinate is a full coordinate itself; use
        :meth:`moment_arms` for R in model coordinates in every case)."""
        lengths, dldq, own = self.geometry(data, rot, trans, J, q)
        cm = self.model.coordinate_map
        for f, k in zip(cm.identity_full, cm.identity_model):
            dldq[:, f] += own[:, k]
        return lengths, dldq


def support_matrix(model: Model) -> np.ndarray:
    """(njoints × nv): row j marks the coordinates that move joint j (its kinematic chain)."""
    pm = model.pin_model
    sup = np.zeros((pm.njoints, pm.nv))
    for j in range(1, pm.njoints):
        for a in pm.supports[j]:
            if a > 0:
                sup[j, pm.idx_vs[a]:pm.idx_vs[a] + pm.nvs[a]] = 1.0
    return sup


# --------------------------------------------------------------------------------------------
# Gait events from the contact state
# --------------------------------------------------------------------------------------------
class GaitEvents:
    """HS, FF, HO, MO, TO per foot from which contact points carry load (seed Fig. 1).

    HS: the foot touches down; FF: hindfoot heel and forefoot (met or toe) both down; HO: the heel
    lifts while the forefoot stays; MO: the front of the hindfoot lifts, only the toe is down;
    TO: the foot leaves the ground. A foot's CTO/CHS are the other foot's TO/HS.
    """

    def __init__(self):
        self.prev: dict[str, frozenset] = {"r": frozenset(), "l": frozenset()}

    def reset(self):
        self.prev = {"r": frozenset(), "l": frozenset()}

    def update(self, roles: dict[str, set]) -> tuple[str, ...]:
        out = []
        for foot in ("r", "l"):
            now, before = frozenset(roles.get(foot, ())), self.prev[foot]
            if now and not before:
                out.append(f"HS_{foot}")
            if _flat(now) and not _flat(before):
                out.append(f"FF_{foot}")
            if "heel" in before and "heel" not in now and now:
                out.append(f"HO_{foot}")
            if "met" in before and now and now <= {"toe"}:
                out.append(f"MO_{foot}")
            if before and not now:
                out.append(f"TO_{foot}")
            self.prev[foot] = now
        return tuple(out)


def _flat(roles) -> bool:
    return "heel" in roles and ("met" in roles or "toe" in roles)


# --------------------------------------------------------------------------------------------
# Contact constraints as rows of the constraint Jacobian
# --------------------------------------------------------------------------------------------
@dataclass
class _Constraints:
    J: np.ndarray  # (nr, nv_full)
    drift: np.ndarray  # (nr,) J̇q̇: the rows' acceleration with q̈ = 0
    sum_r: np.ndarray  # (nr, 3): row forces → the right foot's resultant force
    sum_l: np.ndarray
    point_rows: np.ndarray | None  # (nr, 3·nc): row forces → each constraint's linear force
    # (None: the rows are the constraints' x, y, z forces in order)
    names: tuple
    measured_r: np.ndarray  # (3,) N on each foot (all its points, enforced or not)
    measured_l: np.ndarray
    unenforced_tau: np.ndarray | None  # generalized force of the forces not enforced
    unenforced_r: np.ndarray
    unenforced_l: np.ndarray
    roles: dict


class _ConstraintBuilder:
    """Rows: 0–2 force along world x, y, z at the constraint point; 3–5 moment about world x, y, z.
    Constraints come in batches of material points (one row block each), vectorized."""

    def __init__(self, model: Model, J, kin: _JointKinematics, support: np.ndarray):
        self.m, self.Jw, self.kin, self.support = model, J, kin, support
        self.blocks = []  # (J rows, drift, foot per row, axis per row, constraint index per row)
        self.names: list[str] = []
        self.meas = {"r": np.zeros(3), "l": np.zeros(3)}
        self.un_tau = None
        self.un = {"r": np.zeros(3), "l": np.zeros(3)}
        self.roles = {"r": set(), "l": set()}

    def points(self, names, feet, joints, local, forces, axes=()):
        """Material points (joints (n,), local (n, 3) in their joint frames) held still: 3 force
        rows each, plus a moment row per world axis in ``axes`` (3, 4, 5 for x, y, z).
        feet: the foot ("r"/"l") of each point."""
        joints = np.asarray(joints, dtype=int)
        n = len(joints)
        if n == 0:
            return
        feet = np.asarray(feet)
        P = self.kin.world(joints, local)
        sup = self.support[joints]
        Jl = _point_jacobians(self.Jw, P, sup)
        al, aa = self.kin.classical_acc(joints, local)
        rows, drift, axis = [Jl.reshape(3 * n, -1)], [al.reshape(-1)], [np.tile([0, 1, 2], n)]
        cidx = [np.repeat(np.arange(len(self.names), len(self.names) + n), 3)]
        for ax in axes:
            rows.append(self.Jw[ax][None, :] * sup)
            drift.append(aa[:, ax - 3])
            axis.append(np.full(n, ax))
            cidx.append(np.arange(len(self.names), len(self.names) + n))
        rowfeet = [np.repeat(feet, 3)] + [feet] * len(axes)
        self.blocks.append((np.vstack(rows) if axes else rows[0], np.concatenate(drift),
                            np.concatenate(rowfeet), np.concatenate(axis), np.concatenate(cidx)))
        self.names.extend(names)
        forces = np.asarray(forces, float).reshape(-1, 3)
        for foot in ("r", "l"):
            sel = feet == foot
            if sel.any():
                self.meas[foot] = self.meas[foot] + forces[sel].sum(axis=0)

    def at_world_point(self, name, foot, body, P, force, axes):
        jid = self.m.bodies[body].joint_id
        local = self.kin.rot[jid].T @ (np.asarray(P, float) - self.kin.trans[jid])
        self.points([name], [foot], [jid], local[None, :], np.asarray(force)[None, :], axes)

    def unenforced(self, foot, jid, local, force, moment):
        P = self.kin.world(np.array([jid]), np.asarray(local)[None, :])
        sup = self.support[[jid]]
        Jl = _point_jacobians(self.Jw, P, sup)[0]
        t = Jl.T @ force + (self.Jw[3:] * sup).T @ moment
        self.un_tau = t if self.un_tau is None else self.un_tau + t
        self.un[foot] = self.un[foot] + force
        self.meas[foot] = self.meas[foot] + np.asarray(force, float)

    def done(self) -> _Constraints:
        nv = self.m.pin_model.nv
        if self.blocks:
            J = np.vstack([b[0] for b in self.blocks])
            drift = np.concatenate([b[1] for b in self.blocks])
            foot = np.concatenate([b[2] for b in self.blocks])
            axis = np.concatenate([b[3] for b in self.blocks])
            ci = np.concatenate([b[4] for b in self.blocks])
        else:
            J, drift = np.zeros((0, nv)), np.zeros(0)
            foot, axis, ci = np.zeros(0, dtype="<U1"), np.zeros(0, int), np.zeros(0, int)
        nr, nc = len(drift), len(self.names)
        lin = axis < 3
        sum_r, sum_l = np.zeros((nr, 3)), np.zeros((nr, 3))
        r_, l_ = lin & (foot == "r"), lin & (foot == "l")
        sum_r[r_, axis[r_]] = 1.0
        sum_l[l_, axis[l_]] = 1.0
        pr = np.zeros((nr, 3 * nc))
        pr[np.nonzero(lin)[0], 3 * ci[lin] + axis[lin]] = 1.0
        return _Constraints(J, drift, sum_r, sum_l, pr, tuple(self.names), self.meas["r"],
                            self.meas["l"], self.un_tau, self.un["r"], self.un["l"], self.roles)


# --------------------------------------------------------------------------------------------
# The engine
# --------------------------------------------------------------------------------------------
@dataclass
class _Columns:
    """Index ranges of the contributor columns."""
    muscles: slice
    actuators: slice
    gravity: int
    velocity: int
    ligaments: int
    contact: int
    inertial: int


class Decomposer:
    """Decomposes gait states of one model, frame by frame (Eqs. 1–7).

    threshold_bw: a contact point is enforced (held at zero acceleration) when its vertical force
    exceeds this fraction of body weight (seed: 1 %). regularization: δ of ε = δ·λ_max(A)² in
    Eq. 6 (0: the ε → 0⁺ limit). rcond: eigenvalues of A below rcond·λ_max(A) count as zero.
    """

    def __init__(self, model: Model, threshold_bw: float = 0.01, regularization: float = 0.0,
                 rcond: float = 1e-9, contact_model: str = "points"):
        if contact_model not in CONTACT_MODELS:
            raise ValueError(f"contact_model: {contact_model!r} is not one of {CONTACT_MODELS}")
        self.contact_model = contact_model
        self.model = model
        self.threshold_bw = float(threshold_bw)
        self.regularization = float(regularization)
        self.rcond = float(rcond)
        self.data = model.pin_model.createData()
        self.paths = MusclePaths(model)
        self.contacts = _PointSet(model, [c.body for c in model.contacts],
                                  [c.location for c in model.contacts])
        self.contact_index = {c.name: i for i, c in enumerate(model.contacts)}
        self.contact_foot = np.array([c.foot for c in model.contacts])
        self.contact_role = [c.role for c in model.contacts]
        self.contact_names_ = [c.name for c in model.contacts]
        self.events = GaitEvents()
        self._maps: dict = {}
        pm = model.pin_model
        self._kin = _JointKinematics(pm.njoints)
        self._support = self.paths.support
        feet = []
        for foot in ("r", "l"):
            idx = np.nonzero(self.contact_foot == foot)[0]
            if len(idx):
                hb = model.contacts[idx[0]].body  # the hindfoot: the body of the foot's first point
                feet.append((foot, idx, np.array([i for i in idx if model.contacts[i].body == hb])))
        self._feet = feet
        self._foot_idx = {f: np.nonzero(self.contact_foot == f)[0] for f in ("r", "l")}
        nm, na = len(model.muscles), len(model.actuators)
        self.cols = _Columns(slice(0, nm), slice(nm, nm + na), nm + na, nm + na + 1, nm + na + 2,
                             nm + na + 3, nm + na + 4)
        self.k = nm + na + 5
        self.layout = Layout(
            model.name, model.body_weight,
            names=model.muscle_names + model.actuator_names
            + ("gravity", "velocity", "ligaments", "contact_unenforced", "inertial"),
            kinds=(MUSCLE,) * nm + (ACTUATOR,) * na
            + (GRAVITY_KIND, VELOCITY, LIGAMENT, CONTACT, INERTIAL),
            groups=tuple(m.group for m in model.muscles) + tuple(a.kind.upper() for a in model.actuators)
            + ("GRAVITY", "VELOCITY", "LIG", "CONTACT", "INERTIAL"),
            sides=tuple(m.side for m in model.muscles) + ("",) * na + ("",) * 5,
        )
        # ligaments: vectorized parameters
        self._ligament_torque = LigamentTorques(model.ligaments, model.coordinate_index, model.n)
        self._act_idx = np.array([model.coordinate_index[a.coordinate] for a in model.actuators],
                                 dtype=int)

    # ---- state → model order -----------------------------------------------------------------
    def _index_maps(self, st: GaitState):
        key = (st.coordinate_names, st.muscle_names, st.actuator_names, st.contact_names)
        maps = self._maps.get(key)
        if maps is not None:
            return maps
        m = self.model
        ci = m.coordinate_index
        unknown = [n for n in st.coordinate_names if n not in ci]
        if unknown:
            raise StateError(f"coordinate_names: unknown to model {m.name}: {unknown[:5]}")
        missing = [n for n in m.coordinates if n not in set(st.coordinate_names)]
        if missing:
            raise StateError(f"coordinate_names: missing coordinates of model {m.name}: {missing[:5]}")
        qmap = np.array([st.coordinate_names.index(n) for n in m.coordinates], dtype=int)
        mi = {n: i for i, n in enumerate(m.muscle_names)}
        unknown = [n for n in st.muscle_names if n not in mi]
        if unknown:
            raise StateError(f"muscle_names: unknown to model {m.name}: {unknown[:5]}")
        fmap = np.array([mi[n] for n in st.muscle_names], dtype=int)
        ai = {n: i for i, n in enumerate(m.actuator_names)}
        unknown = [n for n in st.actuator_names if n not in ai]
        if unknown:
            raise StateError(f"actuator_names: unknown to model {m.name}: {unknown[:5]}")
        amap = np.array([ai[n] for n in st.actuator_names], dtype=int)
        unknown = [n for n in st.contact_names if n not in self.contact_index]
        if unknown:
            raise StateError(f"contact_points: unknown to model {m.name}: {unknown[:5]}")
        cmap = np.array([self.contact_index[n] for n in st.contact_names], dtype=int)
        maps = (qmap, fmap, amap, cmap)
        if len(self._maps) > 64:
            self._maps.clear()
        self._maps[key] = maps
        return maps

    # ---- one frame ------------------------------------------------------------------------------
    def decompose(self, st: GaitState, status: int = 0) -> FrameResult:
        st.validate()
        m, pm, data = self.model, self.model.pin_model, self.data
        qmap, fmap, amap, cmap = self._index_maps(st)
        q, qd, qdd = st.q[qmap], st.qd[qmap], st.qdd[qmap]
        F = np.zeros(len(m.muscles))
        F[fmap] = st.muscle_forces
        Fa = np.zeros(len(m.actuators))
        Fa[amap] = st.actuator_forces

        # full (Pinocchio) coordinates
        cmapc = m.coordinate_map
        qf, vf, af, T = cmapc.full(q, qd)
        ident = cmapc.is_identity

        # kinematics with q̈_full = Ṫq̇: positions, Jacobians, and the drift J̇q̇ of each point
        pin.forwardKinematics(pm, data, qf, vf, af)
        pin.computeJointJacobians(pm, data)
        J = data.J.copy()
        kin = self._kin.update(data)
        rot, trans = kin.rot, kin.trans

        # the enforced contact constraints (rows of J) and the forces measured on them
        con = self._constraints(st, cmap, J, kin)
        Je, drift, ne = con.J, con.drift, len(con.drift)

        # dynamics, Eq. 1: I(q), gravity G, velocity C(q, q̇²)
        M = pin.crba(pm, data, qf)
        h = pin.nonLinearEffects(pm, data, qf, vf)
        g = pin.computeGeneralizedGravity(pm, data, qf)
        tau_G = -g
        tau_C = -(h - g)
        if not ident:
            tau_C = tau_C - M @ af  # the coupling's own Ṫq̇ acceleration
            M = T.T @ M @ T
            tau_G, tau_C = T.T @ tau_G, T.T @ tau_C
            Je = Je @ T

        # muscle moment arms R = −∂l/∂q (unit force columns)
        _, R = self.paths.moment_arms(data, rot, trans, J, q, None if ident else T)  # (n, m)

        n = m.n
        tau = np.zeros((n, self.k))
        c = self.cols
        tau[:, c.muscles] = R
        if len(m.actuators):
            tau[self._act_idx, np.arange(c.actuators.start, c.actuators.stop)] = 1.0
        tau[:, c.gravity] = tau_G
        tau[:, c.velocity] = tau_C
        tau[:, c.ligaments] = self._ligament_torque(q, qd)
        if con.unenforced_tau is not None:
            tau[:, c.contact] = con.unenforced_tau if ident else T.T @ con.unenforced_tau
        # inertial column is handled apart (Eq. 7)

        # one factorization: I⁻¹ [Jᵀ | τ]
        U, info = _dpotrf(M, lower=0)
        if info != 0:
            raise StateError("q: the mass matrix is not positive definite at this pose")
        X, info = _dpotrs(U, np.hstack([Je.T, tau]))
        A = Je @ X[:, :ne]  # Delassus matrix J I⁻¹ Jᵀ (kg⁻¹)
        r = Je @ X[:, ne:]  # accelerations of the enforced points due to each action (Eq. 4)
        r[:, c.velocity] += drift
        p_dd = Je @ qdd + drift  # actual accelerations of the enforced points

        # Eq. 6 for all actions and Eq. 7 at once, one factorization of A
        r[:, c.inertial] = -p_dd
        lam = -self._solve(A, r)  # (rows, k): f_S^α, and f_S^I = A⁺ p̈_S (Eq. 7)
        # per-contributor forces on each foot: the sum of its constraints' force rows
        force_r = lam.T @ con.sum_r  # (k, 3)
        force_l = lam.T @ con.sum_l
        force_r[c.contact] += con.unenforced_r
        force_l[c.contact] += con.unenforced_l
        pf = (lam.T if con.point_rows is None else lam.T @ con.point_rows).reshape(self.k, -1, 3)
        fz_r, fz_l = force_r[:, 2].copy(), force_l[:, 2].copy()
        fz = fz_r + fz_l
        # unit-force columns → contributions
        scale = np.ones(self.k)
        scale[c.muscles] = F
        scale[c.actuators] = Fa
        per_newton = np.full(self.k, np.nan)
        per_newton[c.muscles] = fz[c.muscles]
        fz_r, fz_l, fz = fz_r * scale, fz_l * scale, fz * scale
        force_r *= scale[:, None]
        force_l *= scale[:, None]
        pf *= scale[:, None, None]
        com_az = fz / m.mass
        com_az[c.gravity] -= m.g

        events = self.events.update(con.roles)
        return FrameResult(
            time=float(st.time), layout=self.layout, fz_right=fz_r, fz_left=fz_l, fz_total=fz,
            com_az=com_az, fz_per_newton=per_newton, force_right=force_r, force_left=force_l,
            point_forces=pf, enforced_points=con.names,
            measured_right=con.measured_r, measured_left=con.measured_l, events=events,
            status=status,
            stamp_ns=st.stamp_ns, mass=m.mass, g=m.g)

    def _solve(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        """A⁺B (δ = 0) or (A² + εI)⁻¹AB with ε = δ·λ_max(A)² (Eq. 6), for all columns of B.

        δ = 0: A = G Gᵀ by pivoted Cholesky (LAPACK dpstrf), G of full column rank r (pivots
        below rcond·max diag(A) are the redundant rows), and A⁺ = G (GᵀG)⁻² Gᵀ.
        """
        if A.size == 0:
            return np.zeros_like(B)
        if self.regularization > 0.0:
            s, V = np.linalg.eigh(0.5 * (A + A.T))
            smax = max(abs(s).max(), 1e-300)
            w = s / (s * s + self.regularization * smax * smax)
            return (V * w) @ (V.T @ B)
        c, piv, rank, info = _dpstrf(A, tol=self.rcond * A.diagonal().max(), lower=1)
        if rank == 0:
            return np.zeros_like(B)
        G = np.tril(c)[:, :rank][np.argsort(piv)]
        U, info = _dpotrf(G.T @ G, lower=0)
        Z, info = _dpotrs(U, G.T @ B)
        Z, info = _dpotrs(U, Z)
        return G @ Z

    # ---- contact constraints --------------------------------------------------------------------
    def _constraints(self, st: GaitState, cmap, J, kin: _JointKinematics) -> _Constraints:
        """The enforced constraints of this frame under the contact model, as rows of J.

        points (seed, model a): each contact point whose fz exceeds the threshold, 3 rows.
        rolling (OpenSim IAA, model b): per loaded foot, the hindfoot's material point at the
          centre of pressure held still (3 rows) and its spin about the vertical (1 row).
        weld (model c): a foot in foot-flat (heel and front of the hindfoot loaded) has its
          hindfoot welded (6 rows at the centre of pressure); other loaded points as in (a).
        States with force-plate loads only (recordings) use the rolling contact.
        Forces below the threshold are applied as they are (contributor contact_unenforced).
        """
        m = self.model
        thresh = self.threshold_bw * m.body_weight
        b = _ConstraintBuilder(m, J, kin, self._support)
        cj, cl = self.contacts.joint, self.contacts.local
        if len(st.contact_names):
            f_all = np.zeros((len(m.contacts), 3))
            f_all[cmap] = st.contact_forces
            loaded = f_all[:, 2] > thresh
            covered = np.zeros(len(m.contacts), dtype=bool)
            if self.contact_model == "points":  # the seed's: every loaded point, 3 rows each
                return self._point_constraints(f_all, loaded, J, kin)
            for foot, idx, hind in (() if self.contact_model == "points" else self._feet):
                li = idx[loaded[idx]]
                if not len(li):
                    continue
                roles = {self.contact_role[i] for i in li}
                b.roles[foot] = roles
                mode = self.contact_model
                if mode == "weld" and not _flat(roles):
                    mode = "points"
                if mode != "points":
                    pts = (hind if mode == "weld" else idx)
                    pts = pts[f_all[pts, 2] != 0.0]
                    fh = f_all[pts]
                    pos = kin.world(cj[pts], cl[pts])
                    cop = (pos * fh[:, 2:3]).sum(axis=0) / fh[:, 2].sum()
                    axes = (5,) if mode == "rolling" else (3, 4, 5)
                    b.at_world_point(f"{mode}_{foot}", foot, m.contacts[hind[0]].body, cop,
                                     fh.sum(axis=0), axes)
                    covered[pts] = True
                    li = li[~covered[li]]  # a loaded toe point of a welded foot
                if len(li):
                    b.points([m.contacts[i].name for i in li], self.contact_foot[li], cj[li],
                             cl[li], f_all[li])
                    covered[li] = True
            for i in np.nonzero(~covered & np.any(f_all != 0.0, axis=1))[0]:
                b.unenforced(self.contact_foot[i], cj[i], cl[i], f_all[i], np.zeros(3))
        elif len(st.foot_names):
            bodies = st.foot_bodies or tuple(self._foot_body(f) for f in st.foot_names)
            for foot, body, F, cop, T in zip(st.foot_names, bodies, st.foot_forces,
                                             st.foot_cops, st.foot_torques):
                if foot not in ("r", "l"):
                    raise StateError(f"foot_loads: foot {foot!r} is not 'r' or 'l'")
                if body not in m.bodies:
                    raise StateError(f"foot_loads: body {body!r} unknown to model {m.name}")
                if F[2] > thresh:
                    b.roles[foot] = {"heel"}
                    b.at_world_point(f"rolling_{foot}", foot, body, cop, F, (5,))
                elif F.any() or T.any():
                    jid = m.bodies[body].joint_id
                    local = kin.rot[jid].T @ (cop - kin.trans[jid])
                    b.unenforced(foot, jid, local, F, T)
        else:
            raise StateError("contact_points and foot_loads: both empty; a state needs its "
                             "foot-ground contact")
        return b.done()

    def _point_constraints(self, f_all, loaded, J, kin) -> _Constraints:
        """The seed's contact model, vectorized: each loaded point held at zero acceleration."""
        li = np.nonzero(loaded)[0]
        n = len(li)
        joints, local = self.contacts.joint[li], self.contacts.local[li]
        P = kin.world(joints, local)
        Jl = _point_jacobians(J, P, self._support[joints]).reshape(3 * n, J.shape[1])
        drift = kin.classical_acc(joints, local)[0].reshape(-1) if n else np.zeros(0)
        feet = self.contact_foot[li]
        eye = np.eye(3)
        sum_r = (np.where(feet == "r", 1.0, 0.0)[:, None, None] * eye).reshape(3 * n, 3)
        sum_l = (np.where(feet == "l", 1.0, 0.0)[:, None, None] * eye).reshape(3 * n, 3)
        roles = {"r": set(), "l": set()}
        for i in li:
            roles[self.contact_foot[i]].add(self.contact_role[i])
        un = np.nonzero(~loaded & np.any(f_all != 0.0, axis=1))[0]
        un_tau, un_r, un_l = None, np.zeros(3), np.zeros(3)
        if len(un):
            Pu = kin.world(self.contacts.joint[un], self.contacts.local[un])
            Ju = _point_jacobians(J, Pu, self._support[self.contacts.joint[un]])
            un_tau = np.einsum("nik,ni->k", Ju, f_all[un])
            fu = self.contact_foot[un]
            un_r, un_l = f_all[un][fu == "r"].sum(axis=0), f_all[un][fu == "l"].sum(axis=0)
        return _Constraints(Jl, drift, sum_r, sum_l, None,
                            tuple(self.contact_names_[i] for i in li),
                            f_all[self._foot_idx["r"]].sum(axis=0),
                            f_all[self._foot_idx["l"]].sum(axis=0), un_tau, un_r, un_l, roles)

    def _foot_body(self, foot: str) -> str:
        for c in self.model.contacts:
            if c.foot == foot:
                return c.body
        return f"calcn_{foot}"
