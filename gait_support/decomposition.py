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
from scipy.linalg.lapack import dpotrf as _dpotrf, dpstrf as _dpstrf, dtrtri as _dtrtri
from scipy.sparse import csr_array

from .model import (ACTUATOR, CONTACT, GRAVITY_KIND, INERTIAL, LIGAMENT, MUSCLE, VELOCITY,
                    LigamentTorques, Model)
from .state import GaitState, StateError

EVENTS = ("HS", "FF", "HO", "MO", "TO")
CONTACT_MODELS = ("points", "rolling", "weld")
#: the contact points' positions in a state are compared with the model's on every n-th frame
#: (FrameResult.contact_offset): a mismatch is a property of a trial, not of a frame
CONTACT_CHECK_EVERY = 20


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
    # m, the largest distance between a loaded contact point's position in the state and the
    # model's point at q (NaN: the state gives no positions), and that point: a state made with
    # other contact points than the model's (another contacts file) shows here
    # (checked on every CONTACT_CHECK_EVERY-th frame of a Decomposer, the first included; NaN
    # on the others)
    contact_offset: float = float("nan")
    contact_offset_point: str = ""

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


_C1, _C2 = np.array([1, 2, 0]), np.array([2, 0, 1])  # (a × b) = a[_C1] b[_C2] − a[_C2] b[_C1]
# x̃ (the cross-product matrix of x), row-major flat, is x @ _SKEW
_SKEW = np.zeros((3, 9))
_SKEW[2, 1] = _SKEW[1, 6] = _SKEW[0, 5] = -1.0
_SKEW[1, 2] = _SKEW[2, 3] = _SKEW[0, 7] = 1.0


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
    """A frame's joint placements, gathered once (one product then places any points), and the
    classical accelerations of material points from the joints' data.v, data.a (q̈_full = 0: the
    drift J̇q̇; a coordinate coupling's Ṫq̇ is added by the caller as J·Ṫq̇).

    Pinocchio keeps data.oMi, data.v and data.a as contiguous arrays of fixed-size records (SE3:
    a column-major rotation then the translation; Motion: linear then angular), and its Python
    accessors return views into them: when that layout is confirmed for a data (pointers and
    values), the placements and motions are read through one strided view each instead of one
    Python call per joint."""

    def __init__(self, njoints: int):
        self.njoints = njoints
        self.data = None
        self._bound = None  # the data whose memory the views below read
        self._H = np.zeros((njoints, 4, 4))  # every joint's [R t; 0 1], refilled by update()
        self._H[:, 3, 3] = 1.0
        self.rot, self.trans = self._H[:, :3, :3], self._H[:, :3, 3]
        self.H44T = self._H.reshape(-1, 4).T  # (4, 4·njoints)
        self._views = None

    def _bind(self, data):
        """Strided views of data.oMi (rotation, translation), data.v and data.a, or None if the
        layout is not the one expected."""
        self._bound, self._views = data, None
        nj = self.njoints
        try:
            r0, v0, a0 = data.oMi[0].rotation, data.v[0].vector, data.a[0].vector
        except (AttributeError, IndexError):
            return
        ast = np.lib.stride_tricks.as_strided
        ptr = lambda x: x.__array_interface__["data"][0]  # noqa: E731
        if r0.strides != (8, 24) or v0.strides != (8,) or a0.strides != (8,):
            return
        R = ast(r0, shape=(nj, 3, 3), strides=(96, 8, 24), writeable=False)
        t = ast(data.oMi[0].translation, shape=(nj, 3), strides=(96, 8), writeable=False)
        V = ast(v0, shape=(nj, 6), strides=(48, 8), writeable=False)
        A = ast(a0, shape=(nj, 6), strides=(48, 8), writeable=False)
        for j in range(nj):
            M, v, a = data.oMi[j], data.v[j].vector, data.a[j].vector
            if (ptr(M.rotation) != ptr(r0) + 96 * j or ptr(M.translation) != ptr(t) + 96 * j
                    or ptr(v) != ptr(v0) + 48 * j or ptr(a) != ptr(a0) + 48 * j
                    or not (np.array_equal(R[j], M.rotation) and np.array_equal(t[j], M.translation)
                            and np.array_equal(V[j], v) and np.array_equal(A[j], a))):
                return
        self._views = (R, t, V, A)

    def update(self, data):
        if data is not self._bound:
            self._bind(data)
        if self._views is not None:
            R, t, _, _ = self._views
            self._H[:, :3, :3] = R
            self._H[:, :3, 3] = t
        else:
            self._H[:] = [M.homogeneous for M in data.oMi.tolist()]
        self.data = data
        return self

    def world(self, joints, local):
        return np.einsum("nij,nj->ni", self.rot[joints], local) + self.trans[joints]

    def drift(self, rows: "_Rows") -> np.ndarray:
        """World classical accelerations (n, 3) of the material points of ``rows`` (with q̈ = 0:
        their drift J̇q̇). In a joint's frame
        a_p = a + α × l + ω × (v + ω × l) = (a + ω × v) + (α̃ + ωωᵀ − |ω|²1) l: per joint one
        3 × 4 field R[K | c], then every point in one product."""
        Q = self._fields(rows.joints_unique)
        return (rows.local_h @ Q.reshape(-1, 4).T).take(rows.flat_unique)

    def classical_acc(self, joints, local):
        """World linear and angular classical accelerations of material points (joints (n,), local
        (n, 3) in their joint frames), with q̈ = 0 (see :meth:`drift`; here one field per point)."""
        Q, al = self._fields(joints, angular=True)
        return np.einsum("nij,nj->ni", Q[:, :, :3], local) + Q[:, :, 3], al

    def _fields(self, joints: list, angular: bool = False):
        """Per joint of ``joints``: the world acceleration field R[K | c] of :meth:`drift` (and,
        if ``angular``, the world angular acceleration R α). [K | c] is linear in the joint's
        (a, α) and in the products of its (v, ω): products with :data:`_FIELD`."""
        if self._views is not None:
            U, Aj = self._views[2].take(joints, axis=0), self._views[3].take(joints, axis=0)
        else:
            v, a = self.data.v.tolist(), self.data.a.tolist()
            U = np.array([v[j].vector for j in joints]).reshape(-1, 6)
            Aj = np.array([a[j].vector for j in joints]).reshape(-1, 6)
        nu = len(U)
        uu = (U[:, :, None] * U[:, None, :]).reshape(nu, 36)
        R = self._H.take(joints, axis=0)[:, :3, :3]
        Q = R @ (uu @ _FIELD_UU + Aj @ _FIELD_A).reshape(nu, 3, 4)
        if angular:
            return Q, (R @ Aj[:, 3:, None])[:, :, 0]
        return Q


def _field_map() -> np.ndarray:
    """(42, 12): [vec(u uᵀ), a, α] → [K | c] (3 × 4, row-major) of a joint with local velocity
    u = (v, ω) and spatial acceleration (a, α): K = α̃ + ωωᵀ − |ω|²1, c = a + ω × v."""
    F = np.zeros((42, 3, 4))
    uu = lambda i, j: 6 * i + j  # noqa: E731  (u_i u_j; v = u[0:3], ω = u[3:6])
    for i in range(3):
        for j in range(3):
            F[uu(3 + i, 3 + j), i, j] += 1.0  # ωωᵀ
            F[uu(3 + j, 3 + j), i, i] -= 1.0  # −|ω|²1
        F[36 + i, i, 3] = 1.0  # a
        j, k = (i + 1) % 3, (i + 2) % 3
        F[uu(3 + j, k), i, 3] += 1.0  # (ω × v)_i = ω_j v_k − ω_k v_j
        F[uu(3 + k, j), i, 3] -= 1.0
        F[39 + k, i, j] -= 1.0  # α̃: row i has −α_k at column j, +α_j at column k
        F[39 + j, i, k] += 1.0
    return F.reshape(42, 12)


_FIELD = _field_map()
_FIELD_UU, _FIELD_A = np.ascontiguousarray(_FIELD[:36]), np.ascontiguousarray(_FIELD[36:])


_TRANSFER_OF = np.array([2, 1, 2, 0, 1, 0])  # −p̃ at (0,4) (0,5) (1,3) (1,5) (2,3) (2,4)
_TRANSFER_AT = np.array([4, 5, 9, 11, 15, 16])  # those entries in a flat (3, 6) block
_TRANSFER_SIGN = np.array([1.0, -1.0, -1.0, 1.0, 1.0, -1.0])


class _Rows:
    """Local homogeneous coordinates (n, 4) of points (w = 1) or directions (w = 0) in the frames
    of their joints, with the flat indices that pick each row's world x, y, z from a
    (n, 4·njoints) product with every joint's placement (:attr:`_JointKinematics.H44T`)."""

    def __init__(self, joints, local, w, njoints: int):
        joints = np.asarray(joints, dtype=int)
        n = len(joints)
        self.local_h = np.column_stack([np.asarray(local, float).reshape(n, 3),
                                        np.broadcast_to(np.asarray(w, float), (n,))])
        self.flat = (np.arange(n)[:, None] * 4 * njoints + 4 * joints[:, None]
                     + np.arange(3)[None, :])
        # the same for a product with the rows' own joints only (:meth:`_JointKinematics.drift`)
        self.joints_unique, pos = np.unique(joints, return_inverse=True)
        nu = len(self.joints_unique)
        self.flat_unique = (np.arange(n)[:, None] * 3 * nu + 3 * pos.reshape(-1)[:, None]
                            + np.arange(3)[None, :])


# --------------------------------------------------------------------------------------------
# Points attached to bodies: positions and Jacobians, vectorized
# --------------------------------------------------------------------------------------------
class _PointSet:
    """Points fixed in bodies: their joints, coordinates in the joint frames, and which
    coordinates move them (support[i, c]: c is in the kinematic chain of point i's joint)."""

    def __init__(self, model: Model, bodies, locations):
        self.joint = np.array([model.bodies[b].joint_id for b in bodies], dtype=int)
        self.local = np.array([model.bodies[b].placement.act(np.asarray(p, float))
                               for b, p in zip(bodies, locations)]).reshape(-1, 3)
        self.support = support_matrix(model)[self.joint].astype(bool)


# --------------------------------------------------------------------------------------------
# Muscle paths: lengths and moment arms R(q) = −∂l/∂q from the points' Jacobians
# --------------------------------------------------------------------------------------------
def _stack_key(f):
    """Functions with the same ``stack`` implementation are evaluated together."""
    st = getattr(type(f), "stack", None)
    return getattr(st, "__func__", st) if st is not None else type(f)


class _FunctionBatch:
    """Values and first derivatives of many scalar functions f_i at points x_i, at once.

    Functions of a class with a ``stack(functions)`` classmethod are evaluated together (it returns
    g with g(x, order) → (values, derivatives, …), or None when it cannot); others one by one
    through f(x, nu)."""

    def __init__(self, functions):
        self.n = len(functions)
        by_key: dict = {}
        for i, f in enumerate(functions):
            by_key.setdefault(_stack_key(f), []).append(i)
        self.groups = []
        for idx in by_key.values():
            fs = [functions[i] for i in idx]
            stack = getattr(type(fs[0]), "stack", None)
            stacked = stack(fs) if stack is not None else None
            self.groups.append((np.array(idx, dtype=int), stacked, fs))

    def __call__(self, x: np.ndarray):
        if len(self.groups) == 1 and self.groups[0][1] is not None:
            return self.groups[0][1](x, 1)  # one stack, the functions in their order
        val, der = np.empty(self.n), np.empty(self.n)
        for idx, stacked, fs in self.groups:
            if stacked is not None:
                val[idx], der[idx] = stacked(x[idx], 1)
            else:
                for i, f in zip(idx, fs):
                    val[i], der[i] = float(f(x[i], 0)), float(f(x[i], 1))
        return val, der


class MusclePaths:
    """Lengths and moment arms of all muscles of a model, vectorized over every path point.

    Fixed points move with their body. Moving points (OpenSim MovingPathPoint) are re-placed each
    frame and add their own ∂p/∂q_c. Conditional points (OpenSim ConditionalPathPoint) take part
    only while their coordinate is in range: the segments are then rebuilt each frame between
    consecutive active points of each muscle.

    ∂l/∂q of a segment from a (on body A) to b (on body B) with unit vector u: each coordinate's
    column (v, ω) of the world Jacobian moves b by v + ω × b, a by v + ω × a, so
    ∂|b − a|/∂q_c = (u·v + (a × u)·ω)·([c moves B] − [c moves A]), since (b − a) × u = 0: one
    reciprocal product of the segment's line (u, a × u) with the column's twist per coordinate.
    a × u = (a × b)/|b − a|. Every point is placed by one product with all joints' [R t; 0 1]
    (:class:`_Rows`) and every line is made from one take of it: the segments', and with
    ``contacts`` each contact point's axis lines (e_k, p × e_k), whose products with J are the
    point's Jacobian rows. A moving point's own motion enters as one more twist (∂p/∂q_c, 0)
    beside J's columns.
    """

    def __init__(self, model: Model, contacts: "_PointSet | None" = None):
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
        # moving points: index, model coordinate, body placement in its joint; functions batched
        mv = [(k, p) for k, p in enumerate(pts) if p.is_moving]
        self.mv_idx = np.array([k for k, _ in mv], dtype=int)
        self.mv_coord = np.array([model.coordinate_index[p.coordinate] for _, p in mv], dtype=int)
        self.mv_rot = np.array([model.bodies[p.body].placement.rotation for _, p in mv]
                               ).reshape(-1, 3, 3)
        self.mv_trans = np.array([model.bodies[p.body].placement.translation for _, p in mv]
                                 ).reshape(-1, 3)
        self.mv_fun = _FunctionBatch([f for _, p in mv for f in p.functions])
        # body → joint frame of every moving point at once: (values of all points) @ this
        self._mv_rot_bd = np.zeros((3 * len(mv), 3 * len(mv)))
        for i, R in enumerate(self.mv_rot):
            self._mv_rot_bd[3 * i:3 * i + 3, 3 * i:3 * i + 3] = R.T
        self.mv_x = np.repeat(self.mv_coord, 3)  # the coordinate of each function
        # conditional points: index, coordinate, range
        cond = [(k, model.coordinate_index[p.coordinate], p.range)
                for k, p in enumerate(pts) if p.is_conditional]
        self.cond_idx = np.array([c[0] for c in cond], dtype=int)
        self.cond_coord = np.array([c[1] for c in cond], dtype=int)
        self.cond_lo = np.array([c[2][0] for c in cond], float)
        self.cond_hi = np.array([c[2][1] for c in cond], float)
        self.nm = len(model.muscles)
        self.npts = len(pts)
        # rows placed each frame: every path point, each moving point's ∂p/∂q_c direction, the
        # contact points (if given), then two constant rows whose products give 0 and 1
        nj = model.pin_model.njoints
        nc = 0 if contacts is None else len(contacts.joint)
        cj = np.zeros(0, int) if contacts is None else contacts.joint
        cl = np.zeros((0, 3)) if contacts is None else contacts.local
        self.rows = _Rows(np.concatenate([self.points.joint, self.points.joint[self.mv_idx], cj,
                                          [0, 0]]),
                          np.concatenate([self.points.local, np.zeros((len(mv), 3)), cl,
                                          np.zeros((2, 3))]),
                          np.concatenate([np.ones(len(pts)), np.zeros(len(mv)), np.ones(nc),
                                          [0.0, 1.0]]), nj)
        nrow = len(self.rows.local_h)
        self._zero = (nrow - 2) * 4 * nj  # flat index of a 0 in the product (w = 0 row)
        self._one = (nrow - 1) * 4 * nj + 3  # and of a 1 (the w = 1 row's own w)
        self._dir = slice(self.npts, self.npts + len(mv))  # the moving points' direction rows
        # each contact point's world x, y, z as lines (e_k, p × e_k) through it: their products
        # with J's columns are the point's linear Jacobian rows (see _axis_line_take)
        self.nc = nc
        fc = self.rows.flat[self.npts + len(mv):self.npts + len(mv) + nc]
        self._contact_take = np.array([self._axis_line_take(fc[i], k)
                                       for i in range(nc) for k in range(3)], dtype=int
                                      ).reshape(3 * nc, 24)
        self._contact_sup = (np.repeat(contacts.support, 3, axis=0).astype(float) if nc
                             else np.zeros((0, model.pin_model.nv)))
        self._no_own = np.zeros((self.nm, model.n))
        # J and the moving points' own twists (see _segments), and those twists' coordinates
        nv = model.pin_model.nv
        self._Jx = np.zeros((6, nv + len(mv)))
        self._own_map = np.zeros((len(mv), model.n))
        self._own_map[np.arange(len(mv)), self.mv_coord] = 1.0
        self._segments(np.ones(len(pts), dtype=bool))  # the fixed structure (all points active)
        # segments per pattern of active conditional points (the key: which are in range)
        self._cond_key = np.ones(len(self.cond_idx), dtype=bool).tobytes()
        self._seg_cache = {self._cond_key: {k: getattr(self, k) for k in self._SEG_ATTRS}}
        self.support = support_matrix(model)

    # what _segments builds for one pattern of active points (cached per pattern)
    _SEG_ATTRS = ("seg_b", "seg_a", "seg_m", "incidence", "_incidence", "_seg_first", "_sup_ba",
                  "_seg_take", "_active", "_nseg")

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
        self._incidence = csr_array(self.incidence)  # (one entry per column: sparse is faster)
        # segments are in muscle order: a muscle's sum is a reduceat from its first segment
        # (None when a muscle has no segment: then the incidence product)
        counts = np.bincount(self.seg_m, minlength=self.nm)
        self._seg_first = (np.concatenate([[0], np.cumsum(counts)[:-1]])
                           if self.nm and counts.all() and np.all(np.diff(self.seg_m) >= 0)
                           else None)
        sup = self.points.support.astype(float)
        # the moving points' own motion as extra twists (∂p/∂q_c, 0) after J's columns: +1 for
        # the segments a moving point ends, −1 for those it starts
        nmv, S = len(self.mv_idx), len(self.seg_b)
        own = np.zeros((S, nmv))
        for j, k in enumerate(self.mv_idx):
            own[self.seg_b == k, j] = 1.0
            own[self.seg_a == k, j] = -1.0
        self._sup_ba = np.block([[sup[self.seg_b] - sup[self.seg_a], own],
                                 [self._contact_sup, np.zeros((len(self._contact_sup), nmv))]])
        fa, fb = self.rows.flat[self.seg_a], self.rows.flat[self.seg_b]  # (S, 3) each
        one = np.full_like(fa, self._one)
        # (b, a[_C1], a, a[_C2]) · (1, b[_C2], 1, b[_C1]), halves subtracted: (b − a, a × b);
        # laid out (factor, half, row, 6) so that both steps work on contiguous blocks
        take = np.concatenate([
            np.concatenate([fb, fa[:, _C1], fa, fa[:, _C2], one, fb[:, _C2], one, fb[:, _C1]],
                           axis=1), self._contact_take])
        self._seg_take = np.ascontiguousarray(take.reshape(-1, 2, 2, 6).transpose(1, 2, 0, 3))
        self._nseg = len(self.seg_b)
        self._active = active

    def _axis_line_take(self, fp, k: int) -> list:
        """The 24 flat indices whose products, halves subtracted, give the line (e_k, p × e_k)
        through point p (flat indices fp of its x, y, z): (p × e_k) has p_(k+2) at (k+1) and
        −p_(k+1) at (k+2), indices mod 3."""
        z, o = self._zero, self._one
        t = [z] * 24
        t[k] = o  # e_k (· 1)
        t[12:15] = [o] * 3
        t[3 + (k + 1) % 3] = fp[(k + 2) % 3]
        t[15:18] = [o] * 3
        t[9 + (k + 2) % 3] = fp[(k + 1) % 3]
        t[21:24] = [o] * 3
        return t

    def geometry(self, data, rot, trans, J, q: np.ndarray, H44T: np.ndarray | None = None):
        """Lengths (m,), ∂l/∂q_full (m × nv_full) of the points' motion with the skeleton, and
        ∂l/∂q (m × n, model coordinates) of the moving points' own motion along their coordinate.
        H44T: every joint's [R t; 0 1] as :attr:`_JointKinematics.H44T` holds them (else from rot,
        trans). With contact points, also sets ``contact_J`` (3·nc × nv_full): their world x, y,
        z rows of the Jacobian, from the same product."""
        if len(self.cond_idx):
            x = q[self.cond_coord]
            on = (x >= self.cond_lo) & (x <= self.cond_hi)
            key = on.tobytes()
            if key != self._cond_key:
                seg = self._seg_cache.get(key)
                if seg is None:
                    active = np.ones(len(self.owner), dtype=bool)
                    active[self.cond_idx] = on
                    self._segments(active)
                    seg = self._seg_cache[key] = {k: getattr(self, k) for k in self._SEG_ATTRS}
                else:
                    self.__dict__.update(seg)
                self._cond_key = key
        if H44T is None:
            H = np.zeros((len(rot), 4, 4))
            H[:, :3, :3], H[:, :3, 3], H[:, 3, 3] = rot, trans, 1.0
            H44T = H.reshape(-1, 4).T
        local_h = self.rows.local_h
        nmv = len(self.mv_idx)
        if nmv:
            # moving points: their place in the joint frame, and ∂p/∂q_c as a direction (w = 0)
            vd = np.asarray(self.mv_fun(q[self.mv_x])).reshape(2, 3 * nmv) @ self._mv_rot_bd
            local_h = local_h.copy()
            local_h[self.mv_idx, :3] = vd[0].reshape(nmv, 3) + self.mv_trans
            local_h[self._dir, :3] = vd[1].reshape(nmv, 3)
        prod = local_h @ H44T
        # the segments' lines (u, a × u) = (b − a, a × b)/L (and the contact points' axis lines)
        # from one take, one product and one difference; then against the twists of J's columns
        Z = prod.take(self._seg_take)
        X = Z[0] * Z[1]
        line = X[0] - X[1]
        L = np.sqrt(np.vecdot(line[:, :3], line[:, :3]))
        line /= L[:, None]
        nv = J.shape[1]
        if nmv:  # the moving points' own motion ∂p/∂q_c as twists (∂p/∂q_c, 0) after J's
            Jx = self._Jx
            Jx[:, :nv] = J
            Jx[:3, nv:] = prod.take(self.rows.flat[self._dir].T)
        else:
            Jx = J
        dseg = (line @ Jx) * self._sup_ba
        S = self._nseg
        if self.nc:
            self.contact_J = dseg[S:, :nv]
        dldq = self._incidence @ dseg[:S]  # each muscle's sum over its segments
        lengths = (np.add.reduceat(L[:S], self._seg_first) if self._seg_first is not None
                   else self.incidence @ L[:S])
        if not nmv:
            return lengths, dldq, self._no_own
        return lengths, dldq[:, :nv], dldq[:, nv:] @ self._own_map

    def moment_arms(self, data, rot, trans, J, q: np.ndarray, T: np.ndarray | None = None,
                    H44T: np.ndarray | None = None):
        """Lengths (m,) and R(q) = −∂l/∂q (n × m, model coordinates; T = ∂q_full/∂q)."""
        lengths, dldq, own = self.geometry(data, rot, trans, J, q, H44T)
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
        self.reset()

    def reset(self):
        self.prev = {"r": frozenset(), "l": frozenset()}

    @property
    def prev(self) -> dict:
        """Each foot's loaded roles at the last frame (settable, to resume a stream)."""
        return self._prev

    @prev.setter
    def prev(self, value: dict):
        self._prev = value
        self._last = None

    def update(self, roles: dict[str, set]) -> tuple[str, ...]:
        if roles is self._last:  # the same (cached, unchanged) contact pattern: no event
            return ()
        self._last = roles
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
            self._prev[foot] = now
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
    sum_rl: np.ndarray  # (nr, 6): [sum_r | sum_l]
    fz_rows: np.ndarray  # (nr,): row forces → minus the total vertical force (−(columns 2 + 5))
    point_rows: np.ndarray | None  # (nr, 3·nc): row forces → each constraint's linear force
    # (None: the rows are the constraints' x, y, z forces in order)
    names: tuple
    measured_r: np.ndarray  # (3,) N on each foot (all its points, enforced or not)
    measured_l: np.ndarray
    unenforced_tau: np.ndarray | None  # generalized force of the forces not enforced
    unenforced_r: np.ndarray
    unenforced_l: np.ndarray
    roles: dict


def _minus_fz(sum_r: np.ndarray, sum_l: np.ndarray) -> np.ndarray:
    """(nr,): row forces → minus the total vertical force (the feet's z columns)."""
    return -(sum_r[:, 2] + sum_l[:, 2])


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
        return _Constraints(J, drift, sum_r, sum_l, np.hstack([sum_r, sum_l]),
                            _minus_fz(sum_r, sum_l), pr, tuple(self.names), self.meas["r"],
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
        self.contacts = _PointSet(model, [c.body for c in model.contacts],
                                  [c.location for c in model.contacts])
        # the seed's contact model takes the contact points' Jacobian rows from the muscle paths'
        # product (one placement, one product with J for both)
        self.paths = MusclePaths(model, self.contacts if contact_model == "points"
                                 and len(model.contacts) else None)
        self.contact_index = {c.name: i for i, c in enumerate(model.contacts)}
        self.contact_foot = np.array([c.foot for c in model.contacts])
        self.contact_role = [c.role for c in model.contacts]
        self.contact_names_ = [c.name for c in model.contacts]
        self.events = GaitEvents()
        self._maps: dict = {}
        self._frames = 0  # frames decomposed (the contact-position check's cadence)
        pm = model.pin_model
        self._support = self.paths.support
        self._kin = _JointKinematics(pm.njoints)
        feet = []
        for foot in ("r", "l"):
            idx = np.nonzero(self.contact_foot == foot)[0]
            if len(idx):
                hb = model.contacts[idx[0]].body  # the hindfoot: the body of the foot's first point
                feet.append((foot, idx, np.array([i for i in idx if model.contacts[i].body == hb])))
        self._feet = feet
        self._foot_sum = np.array([self.contact_foot == f for f in ("r", "l")], float).reshape(
            2, len(model.contacts))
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
        # per-frame work arrays: the contributors' generalized forces (actuator columns fixed),
        # their force scales, and Fig. 5's per-newton values (NaN but for muscles)
        self._tau = np.zeros((model.n, self.k))
        self._tau[self._act_idx, np.arange(self.cols.actuators.start, self.cols.actuators.stop)] = 1.0
        self._scale = -np.ones(self.k)
        self._scale[self.cols.inertial] = 1.0
        self._fpos = np.arange(self.cols.muscles.start, self.cols.muscles.stop)
        self._apos = np.arange(self.cols.actuators.start, self.cols.actuators.stop)
        self._point_cache: dict = {}
        self._last_names = (None,) * 5
        self._qmap_identity = np.arange(model.n)
        self._upper = np.triu(np.ones((model.pin_model.nv,) * 2, dtype=bool))
        self._foot_cache: dict = {}
        self._tril = None
        self._full_rank: dict = {}  # Delassus matrix size → of full rank last time
        self._all_contacts = tuple(self.contact_names_)

    # ---- state → model order -----------------------------------------------------------------
    def _index_maps(self, st: GaitState):
        last = self._last_names
        if (st.coordinate_names is last[0] and st.muscle_names is last[1]
                and st.actuator_names is last[2] and st.contact_names is last[3]):
            return last[4]  # the same name tuples as the last state (a stream's usual case)
        key = (st.coordinate_names, st.muscle_names, st.actuator_names, st.contact_names)
        maps = self._maps.get(key)
        if maps is not None:
            self._last_names = key + (maps,)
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
        if np.array_equal(qmap, self._qmap_identity):
            qmap = self._qmap_identity  # (the state's q is in the model's order)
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
        # a state that lists every muscle (actuator) in the model's order needs no reordering
        # (None); one that lists some has the others' forces zero
        fmap = None if np.array_equal(fmap, np.arange(len(m.muscles))) else fmap
        amap = None if np.array_equal(amap, np.arange(len(m.actuators))) else amap
        maps = (qmap, fmap, amap, cmap)
        if len(self._maps) > 64:
            self._maps.clear()
        self._maps[key] = maps
        self._last_names = key + (maps,)
        return maps

    # ---- one frame ------------------------------------------------------------------------------
    def decompose(self, st: GaitState, status: int = 0) -> FrameResult:
        st.validate()
        m, pm, data = self.model, self.model.pin_model, self.data
        qmap, fmap, amap, cmap = self._index_maps(st)
        if qmap is self._qmap_identity:
            q, qd, qdd = st.q, st.qd, st.qdd
        else:
            q, qd, qdd = st.q[qmap], st.qd[qmap], st.qdd[qmap]
        c = self.cols

        # full (Pinocchio) coordinates
        cmapc = m.coordinate_map
        ident = cmapc.is_identity
        if ident:
            qf, vf, af, T = q, qd, None, None
        else:
            qf, vf, af, T = cmapc.full(q, qd)

        # one pass of Pinocchio (computeAllTerms): Eq. 1's I(q) (upper triangle), gravity G and
        # velocity terms C(q, q̇²) (data.g, data.nle = −G − C), the placements, the world Jacobian
        # J, and the joints' velocities and accelerations with q̈_full = 0 for the drift J̇q̇
        pin.computeAllTerms(pm, data, qf, vf)
        M, h, g, J = data.M, data.nle, data.g, data.J
        kin = self._kin.update(data)

        # muscle moment arms R = −∂l/∂q (unit force columns)
        _, R = self.paths.moment_arms(data, kin.rot, kin.trans, J, q, T, kin.H44T)  # (n, m)

        # the enforced contact constraints (rows of J), their drift J̇q̇, the measured forces
        con = self._constraints(st, cmap, J, kin)
        Je, drift = con.J, con.drift
        if af is not None:
            drift = drift + Je @ af  # the coupling's q̈_full = Ṫq̇ moves the points too

        tau_U = con.unenforced_tau
        if not ident:
            M = np.where(self._upper, M, M.T)  # (data.M holds the upper triangle)
            tau_C = T.T @ (g - h - M @ af)  # C, with the coupling's own Ṫq̇ acceleration
            tau_G = T.T @ -g
            tau_U = None if tau_U is None else T.T @ tau_U
            M = T.T @ M @ T
            Je = Je @ T

        # generalized forces of every contributor, one column each (the inertial one apart: Eq. 7)
        tau = self._tau
        tau[:, c.muscles] = R
        if ident:
            np.negative(g, out=tau[:, c.gravity])  # G = −g
            np.subtract(g, h, out=tau[:, c.velocity])  # C = −(nle − g)
        else:
            tau[:, c.gravity] = tau_G
            tau[:, c.velocity] = tau_C
        tau[:, c.ligaments] = self._ligament_torque(q, qd)
        tau[:, c.contact] = 0.0 if tau_U is None else tau_U

        # one factorization, I = UᵀU: with Y = J U⁻¹, A = J I⁻¹ Jᵀ = Y Yᵀ (the Delassus matrix)
        U, info = _dpotrf(M, lower=0, clean=1)
        if info != 0:
            raise StateError("q: the mass matrix is not positive definite at this pose")
        Ui, info = _dtrtri(U, lower=0)
        Y = Je @ Ui
        Ap = self._pinv(Y @ Y.T)  # A⁺ (or Eq. 6's regularized inverse)
        # Eqs. 4–6 for every action at once: f_S^α = −A⁺ J I⁻¹ τ_α (the velocity action also
        # −A⁺ J̇q̇), with W = A⁺ J I⁻¹ = (A⁺ Y) U⁻ᵀ
        W = (Ap @ Y) @ Ui.T
        lam = W @ tau  # (rows, k): minus the forces of unit actions (signs are in `scale`)
        lam[:, c.velocity] += Ap @ drift
        lam[:, c.inertial] = Ap @ (Je @ qdd + drift)  # Eq. 7: f_S^I = A⁺ p̈_S, the actual accelerations
        # unit-force columns → contributions: times −(the state's forces), −1, or +1 (inertial)
        scale = self._scale
        if fmap is None:
            np.negative(st.muscle_forces, out=scale[c.muscles])
        else:  # muscles the state does not list have no force
            scale[c.muscles] = 0.0
            scale[self._fpos[fmap]] = -st.muscle_forces
        if amap is None:
            np.negative(st.actuator_forces, out=scale[c.actuators])
        else:
            scale[c.actuators] = 0.0
            scale[self._apos[amap]] = -st.actuator_forces
        lamT = lam.T
        pf = lamT * scale[:, None]  # each contributor's force at each row
        per_newton = con.fz_rows @ lam  # (Fig. 5: the vertical GRF per newton; muscles only)
        per_newton[c.muscles.stop:] = np.nan
        # per-contributor forces on each foot (k, 6: right xyz, left xyz): the sum of the rows
        F6 = pf @ con.sum_rl
        if tau_U is not None:
            F6[c.contact, :3] += con.unenforced_r
            F6[c.contact, 3:] += con.unenforced_l
        pf = (pf if con.point_rows is None else pf @ con.point_rows).reshape(self.k, -1, 3)
        fz_r, fz_l = F6[:, 2], F6[:, 5]
        fz = fz_r + fz_l
        com_az = fz / m.mass
        com_az[c.gravity] -= m.g
        force_r, force_l = F6[:, :3], F6[:, 3:]

        events = self.events.update(con.roles)
        # the contact positions checked on every CONTACT_CHECK_EVERY-th frame, the first included
        off, off_name = (self._contact_offset(st, cmap, kin)
                         if self._frames % CONTACT_CHECK_EVERY == 0 else (float("nan"), ""))
        self._frames += 1
        return FrameResult(
            time=float(st.time), layout=self.layout, fz_right=fz_r, fz_left=fz_l, fz_total=fz,
            com_az=com_az, fz_per_newton=per_newton, force_right=force_r, force_left=force_l,
            point_forces=pf, enforced_points=con.names,
            measured_right=con.measured_r, measured_left=con.measured_l, events=events,
            status=status,
            stamp_ns=st.stamp_ns, mass=m.mass, g=m.g, contact_offset=off,
            contact_offset_point=off_name)

    def _contact_offset(self, st: GaitState, cmap, kin) -> tuple[float, str]:
        """(m, name): the loaded contact whose position in the state lies farthest from the
        model's point at q (NaN, "" when the state gives no positions or no point is loaded)."""
        P, F = st.contact_positions, st.contact_forces
        if not len(P) or not P.any():
            return float("nan"), ""
        live = np.nonzero(F[:, 2] != 0.0)[0]
        if not len(live):
            return float("nan"), ""
        i = cmap[live]
        jt = self.contacts.joint[i]
        d = (kin.rot[jt] @ self.contacts.local[i][:, :, None])[:, :, 0] + kin.trans[jt] - P[live]
        d2 = (d * d).sum(axis=1)
        j = int(np.argmax(d2))
        return float(np.sqrt(d2[j])), st.contact_names[live[j]]

    def _pinv(self, A: np.ndarray) -> np.ndarray:
        """A⁺ (δ = 0) or (A² + εI)⁻¹A with ε = δ·λ_max(A)² (Eq. 6), the operator that takes the
        enforced points' accelerations to minus their constraint forces.

        δ = 0: A = G Gᵀ by pivoted Cholesky (LAPACK dpstrf), G of full column rank r (pivots
        below rcond·max diag(A) are the redundant rows), and A⁺ = G (GᵀG)⁻² Gᵀ = H Hᵀ with
        H = G (GᵀG)⁻¹ = G V⁻¹V⁻ᵀ, GᵀG = VᵀV; A⁻¹ from the factor itself when r is A's size,
        or from a plain Cholesky factor when every pivot is 1000× above the threshold."""
        if A.size == 0:
            return np.zeros_like(A)
        if self.regularization > 0.0:
            s, V = np.linalg.eigh(0.5 * (A + A.T))
            smax = max(abs(s).max(), 1e-300)
            w = s / (s * s + self.regularization * smax * smax)
            return (V * w) @ V.T
        tol = self.rcond * A.diagonal().max()
        nr = len(A)
        if self._full_rank.get(nr, True):  # (this size was of full rank last time)
            # plain Cholesky A = UᵀU, kept only with every pivot far above the rank threshold
            U, info = _dpotrf(A, lower=0, clean=1)
            full = bool(info == 0 and U.diagonal().min() ** 2 > 1e3 * tol)
            self._full_rank[nr] = full
            if full:
                Ui, info = _dtrtri(U, lower=0)
                return Ui @ Ui.T
        c, piv, rank, info = _dpstrf(A, tol=tol, lower=1)
        if rank == 0:
            return np.zeros_like(A)
        if self._tril is None or len(self._tril) < nr:
            self._tril = np.tri(max(nr, 64))
        if rank == nr:  # full rank: A⁻¹ = XᵀX, X = L⁻¹P (PAPᵀ = LLᵀ)
            Li, info = _dtrtri(c, lower=1)
            X = (Li * self._tril[:nr, :nr]).take(piv.argsort(), axis=1)
            return X.T @ X
        G = (c[:, :rank] * self._tril[:nr, :rank]).take(piv.argsort(), axis=0)
        V, info = _dpotrf(G.T @ G, lower=0, clean=1)
        Vi, info = _dtrtri(V, lower=0)
        H = G @ (Vi @ Vi.T)
        return H @ H.T

    # ---- contact constraints --------------------------------------------------------------------
    def _constraints(self, st: GaitState, cmap, J, kin: _JointKinematics) -> _Constraints:
        """The enforced constraints of this frame under the contact model, as rows of J.

        points (seed, model a): each contact point whose fz exceeds the threshold, 3 rows.
        rolling (OpenSim IAA, model b): per loaded foot, the hindfoot's material point at the
          centre of pressure of its hindfoot points held still (3 rows) and its spin about the
          vertical (1 row); a loaded point on another body (the toes) as in (a).
        weld (model c): a foot in foot-flat (heel and front of the hindfoot loaded) has its
          hindfoot welded (6 rows at the centre of pressure); other loaded points as in (a).
        States with force-plate loads only (recordings) use the rolling contact.
        Forces below the threshold are applied as they are (contributor contact_unenforced).
        """
        m = self.model
        thresh = self.threshold_bw * m.body_weight
        cj, cl = self.contacts.joint, self.contacts.local
        if len(st.contact_names):
            if self._all_contacts is not None and self._all_contacts == st.contact_names:
                f_all = st.contact_forces  # in the model's order already
            else:
                f_all = np.zeros((len(m.contacts), 3))
                f_all[cmap] = st.contact_forces
            loaded = f_all[:, 2] > thresh
            if self.contact_model == "points":  # the seed's: every loaded point, 3 rows each
                return self._point_constraints(f_all, loaded, J, kin)
        elif len(st.foot_names):  # recordings: rolling at each loaded foot's centre of pressure
            return self._foot_load_constraints(st, J, kin, thresh)
        b = _ConstraintBuilder(m, J, kin, self._support)
        if len(st.contact_names):
            covered = np.zeros(len(m.contacts), dtype=bool)
            for foot, idx, hind in (() if self.contact_model == "points" else self._feet):
                li = idx[loaded[idx]]
                if not len(li):
                    continue
                roles = {self.contact_role[i] for i in li}
                b.roles[foot] = roles
                mode = self.contact_model
                if mode == "weld" and not _flat(roles):
                    mode = "points"
                # rolling and weld hold the hindfoot; a loaded point on another body (the toes,
                # across a free MTP joint) is held as a point: its load is not the hindfoot's
                if mode != "points" and loaded[hind].any():
                    pts = hind[f_all[hind, 2] != 0.0]
                    fh = f_all[pts]
                    pos = kin.world(cj[pts], cl[pts])
                    cop = (pos * fh[:, 2:3]).sum(axis=0) / fh[:, 2].sum()
                    axes = (5,) if mode == "rolling" else (3, 4, 5)
                    b.at_world_point(f"{mode}_{foot}", foot, m.contacts[hind[0]].body, cop,
                                     fh.sum(axis=0), axes)
                    covered[pts] = True
                    li = li[~covered[li]]  # a loaded toe point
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

    def _foot_load_constraints(self, st: GaitState, J, kin, thresh) -> _Constraints:
        """Force-plate loads: each foot loaded above the threshold rolls without slipping at its
        centre of pressure (the hindfoot's material point there held still, 3 rows, and its spin
        about the vertical, 1 row); lighter loads are applied as they are."""
        bodies = st.foot_bodies or tuple(self._foot_body(f) for f in st.foot_names)
        F, cop = st.foot_forces, st.foot_cops
        loaded = F[:, 2] > thresh
        key = (st.foot_names, bodies, loaded.tobytes())
        plan = self._foot_cache.get(key)
        if plan is None:
            plan = self._foot_plan(st.foot_names, bodies, loaded)
            if len(self._foot_cache) > 256:
                self._foot_cache.clear()
            self._foot_cache[key] = plan
        li, jl, sup4, tp, tp_at, sum_r, sum_l, sum_rl, fz_rows, point_rows, names, roles, un, \
            ri = plan
        nv = J.shape[1]
        if len(li):
            P = cop[li]
            Tp = tp.copy()  # [1 | −p̃] of each point, then e_z's spin row: the rows are Tp J
            Tp.reshape(-1)[tp_at] = P[:, _TRANSFER_OF] * _TRANSFER_SIGN
            Je = (Tp @ J) * sup4
            # the material points at the centres of pressure: R[K | c] (Rᵀ(P − t), 1)
            Q, aa = kin._fields(jl, angular=True)
            local = ((P - kin.trans[jl])[:, None, :] @ kin.rot[jl])[:, 0]  # Rᵀ(P − t)
            drift = np.concatenate([((Q[:, :, :3] @ local[:, :, None])[:, :, 0]
                                     + Q[:, :, 3]).reshape(-1), aa[:, 2]])
        else:
            Je, drift = np.zeros((0, nv)), np.zeros(0)
        un_tau, un_r, un_l = None, np.zeros(3), np.zeros(3)
        for i, foot, jid in un:  # loads below the threshold: applied forces and free moments
            if not (np.count_nonzero(F[i]) or np.count_nonzero(st.foot_torques[i])):
                continue
            s_ = self._support[[jid]]
            Jp = _point_jacobians(J, cop[i][None, :], s_)[0]
            t = Jp.T @ F[i] + (J[3:] * s_).T @ st.foot_torques[i]
            un_tau = t if un_tau is None else un_tau + t
            if foot == "r":
                un_r = un_r + F[i]
            else:
                un_l = un_l + F[i]
        fr, fl = ri @ F  # each foot's measured force
        return _Constraints(Je, drift, sum_r, sum_l, sum_rl, fz_rows, point_rows, names, fr, fl, un_tau,
                            un_r, un_l, roles)

    def _foot_plan(self, feet, bodies, loaded):
        m = self.model
        for foot, body in zip(feet, bodies):
            if foot not in ("r", "l"):
                raise StateError(f"foot_loads: foot {foot!r} is not 'r' or 'l'")
            if body not in m.bodies:
                raise StateError(f"foot_loads: body {body!r} unknown to model {m.name}")
        li = np.nonzero(loaded)[0]
        n = len(li)
        jl = np.array([m.bodies[bodies[i]].joint_id for i in li], dtype=int)
        lf = [feet[i] for i in li]
        # rows: x, y, z of each rolling point, then each one's spin row
        sum_r, sum_l = np.zeros((4 * n, 3)), np.zeros((4 * n, 3))
        point_rows = np.zeros((4 * n, 3 * n))
        for k, foot in enumerate(lf):
            (sum_r if foot == "r" else sum_l)[3 * k:3 * k + 3] = np.eye(3)
            point_rows[3 * k:3 * k + 3, 3 * k:3 * k + 3] = np.eye(3)
        roles = {"r": set(), "l": set()}
        for foot in lf:
            roles[foot] = {"heel"}
        un = [(i, feet[i], m.bodies[bodies[i]].joint_id) for i in np.nonzero(~loaded)[0]]
        ri = np.array([[f == "r" for f in feet], [f == "l" for f in feet]], float)
        # the rows' twists: x, y, z at each point ([1 | −p̃], −p̃ filled in per frame), then each
        # point's spin about the vertical; and the supports of their joints
        tp = np.zeros((4 * n, 6))
        tp[np.arange(3 * n), np.tile(np.arange(3), n)] = 1.0
        tp[3 * n + np.arange(n), 5] = 1.0
        tp_at = 18 * np.arange(n)[:, None] + _TRANSFER_AT[None, :]
        sup = self._support[jl]
        sup4 = np.concatenate([np.repeat(sup, 3, axis=0), sup])
        return (li, jl, sup4, tp, tp_at, sum_r, sum_l, np.hstack([sum_r, sum_l]),
                _minus_fz(sum_r, sum_l), point_rows,
                tuple(f"rolling_{f}" for f in lf), roles, un, ri)

    def _point_constraints(self, f_all, loaded, J, kin) -> _Constraints:
        """The seed's contact model, vectorized: each loaded point held at zero acceleration."""
        nonzero = f_all.any(axis=1)
        key = (loaded.tobytes(), nonzero.tobytes())
        plan = self._point_cache.get(key)
        if plan is None:
            plan = self._point_plan(loaded, nonzero & ~loaded)  # (loads below the threshold)
            if len(self._point_cache) > 256:
                self._point_cache.clear()
            self._point_cache[key] = plan
        li, rows, take, sum_r, sum_l, sum_rl, fz_rows, names, roles, un = plan
        n = len(li)
        if n:
            cJ = self.paths.contact_J  # every contact point's x, y, z rows (MusclePaths.geometry)
            Jl = cJ if take is None else cJ[take]
            drift = kin.drift(rows).reshape(-1)
        else:
            Jl, drift = np.zeros((0, J.shape[1])), np.zeros(0)
        un_tau, un_r, un_l = None, np.zeros(3), np.zeros(3)
        if un is not None:
            ui, uj, ul, us, ur, ul_ = un
            Ju = _point_jacobians(J, kin.world(uj, ul), us)
            fu = f_all[ui]
            un_tau = np.einsum("nik,ni->k", Ju, fu)
            un_r, un_l = fu[ur].sum(axis=0), fu[ul_].sum(axis=0)
        fr, fl = self._foot_sum @ f_all  # each foot's measured force (all its points)
        return _Constraints(Jl, drift, sum_r, sum_l, sum_rl, fz_rows, None, names, fr, fl, un_tau, un_r,
                            un_l, roles)

    def _point_plan(self, loaded, applied):
        """What depends only on which points are enforced and which carry a load below it."""
        li = np.nonzero(loaded)[0]
        n = len(li)
        joints, local = self.contacts.joint[li], self.contacts.local[li]
        feet = self.contact_foot[li]
        eye = np.eye(3)
        sum_r = (np.where(feet == "r", 1.0, 0.0)[:, None, None] * eye).reshape(3 * n, 3)
        sum_l = (np.where(feet == "l", 1.0, 0.0)[:, None, None] * eye).reshape(3 * n, 3)
        roles = {"r": set(), "l": set()}
        for i in li:
            roles[self.contact_foot[i]].add(self.contact_role[i])
        ui = np.nonzero(applied)[0]
        un = None
        if len(ui):
            uj = self.contacts.joint[ui]
            fu = self.contact_foot[ui]
            un = (ui, uj, self.contacts.local[ui], self._support[uj], fu == "r", fu == "l")
        rows = _Rows(joints, local, 1.0, self.model.pin_model.njoints)
        take = (3 * li[:, None] + np.arange(3)).reshape(-1)  # the rows of paths.contact_J
        if np.array_equal(take, np.arange(3 * len(self.contact_names_))):
            take = None  # all of them, in order
        return (li, rows, take, sum_r, sum_l, np.hstack([sum_r, sum_l]), _minus_fz(sum_r, sum_l),
                tuple(self.contact_names_[i] for i in li), roles, un)

    def _foot_body(self, foot: str) -> str:
        for c in self.model.contacts:
            if c.foot == foot:
                return c.body
        return f"calcn_{foot}"
