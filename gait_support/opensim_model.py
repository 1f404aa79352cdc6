"""Read an OpenSim model (``.osim``, OpenSim 4 document format) into a :class:`~.model.Model`.

Standard-library XML (expat) only; no ``opensim`` import. What is read:

- Bodies: ``mass``, ``mass_center``, ``inertia`` (Ixx Iyy Izz Ixy Ixz Iyz about the mass centre).
- Joints: ``CustomJoint`` (``SpatialTransform``: rotation1..3 then translation1..3), ``PinJoint``
  (rotation about the joint frames' z), ``SliderJoint`` (translation along x), ``UniversalJoint``
  (x then y), ``WeldJoint``. Parent/child ``PhysicalOffsetFrame`` (translation + body-fixed x-y-z
  orientation) at any depth. Joints whose generalized speeds are not q̇ in Simbody (Ball, Free,
  Gimbal, Ellipsoid, Planar) are refused with a ModelError.
- SpatialTransform semantics (Simbody's FunctionBased mobilizer): X_FM = [R1(f1) R2(f2) R3(f3),
  Σ f_i axis_i], rotations body-fixed, in order, translations along the parent (F) frame's axes.
  Mapped to one Pinocchio composite joint: prismatic DOFs (axes in F) first, then revolute DOFs.
  A constant rotation is moved past the later rotations (R_c·Rot(a, θ) = Rot(R_c a, θ)·R_c) into the
  body's placement; a constant translation shifts the joint placement. (OpenSim 4.6 itself is not
  self-consistent for a non-zero constant rotation *between* two coordinate rotations: its
  positions include it, its angular velocity leaves it out. Positions agree with OpenSim here;
  velocities are the positions' derivatives. gait2354's constant rotations are all zero.)
- Functions: ``LinearFunction``, ``Constant``, ``SimmSpline`` and ``NaturalCubicSpline`` (OpenSim reads
  the latter as a SimmSpline: the Forsythe-Malcolm-Moler cubic spline with end conditions from the
  cubics through the first and last four points, linear extrapolation with the end slopes —
  reproduced exactly, not with scipy's CubicSpline whose end conditions differ), ``GCVSpline``
  (see :class:`GCVSplineFunction`), ``MultiplierFunction``, ``PiecewiseLinearFunction``,
  ``PolynomialFunction``.
- Coordinates: the model's coordinates are the OpenSim coordinates, in file order. A transform axis
  whose function is the identity of one coordinate is that coordinate; any other function of a
  coordinate (the gait2354 knee translations: splines of the knee angle) is a dependent full
  coordinate through :class:`~.model.CoordinateMap`. Locked / prescribed coordinates are treated as
  free (listed in ``OsimModel.locked`` / ``notes``).
- Y-up → z-up: OpenSim's ground is x forward, y up, z right; the model's world is REP 103 (x forward,
  y left, z up). Only the ground frame is re-oriented (``GROUND_ROTATION``, +90° about x): body frames,
  inertias and path-point locations stay in their body frames as in the file. Gravity is rotated
  (−z for the usual ``0 -9.80665 0``).
- Muscles (any force with a ``GeometryPath`` and ``max_isometric_force``; Thelen2003Muscle etc.):
  ``PathPoint``, ``ConditionalPathPoint`` (coordinate, range), ``MovingPathPoint`` (x/y/z_location
  functions of one coordinate, evaluated — as OpenSim does — at the coordinate clamped to its
  range). Wrapping (``PathWrap``) is not supported: the straight-line path
  through the points is used and the muscle is listed in ``OsimModel.wrapping``.
  Groups (seed §2.1) from :data:`MUSCLE_GROUPS`, sides from the ``_r`` / ``_l`` suffix.
- Actuators: ``CoordinateActuator`` in the file, and a CMC actuator set given to :func:`load_osim`
  (an actuator XML, an ``Actuation_force.sto`` or a list of names) — see :func:`actuators_from_names`
  and :func:`actuators_from_xml` for how each maps to a :class:`~.model.CoordinateActuator`.
- Contact points: none (OpenSim's ExternalLoads give per-foot forces); add them with
  :func:`with_contacts`.

Errors: a malformed file raises a one-line :class:`~.model.ModelError`
``<file>:<line>: <element path>: <problem>``.
"""
from __future__ import annotations

import bisect

import dataclasses
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence
from xml.parsers import expat

import numpy as np
import pinocchio as pin
from scipy.interpolate import make_interp_spline

from .model import (GRAVITY, ContactPoint, CoordinateActuator, CoordinateMap, Dof, Model,
                    ModelError, Muscle, PathPoint, SkeletonBuilder)

#: OpenSim ground (x forward, y up, z right) → model world (x forward, y left, z up): v_w = R v_osim.
GROUND_ROTATION = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])

#: gait2354/2392 muscle stems → seed group (Anderson & Pandy 2003, Figs. 3-5). Stems not listed get
#: their stem in capitals as group (with a note). glut_med2 (middle portion) is its own group
#: GMEDM: add it to GMEDA or GMEDP (or split it) when comparing with the seed's two portions.
MUSCLE_GROUPS: dict[str, str] = {
    # ankle dorsiflexors
    "tib_ant": "DF", "ext_dig": "DF", "ext_hal": "DF", "per_tert": "DF",
    # gluteus maximus (medial and lateral portions)
    "glut_max1": "GMAX", "glut_max2": "GMAX", "glut_max3": "GMAX",
    # vasti
    "vas_int": "VAS", "vas_med": "VAS", "vas_lat": "VAS",
    # gluteus medius / minimus: anterior, middle, posterior
    "glut_med1": "GMEDA", "glut_min1": "GMEDA",
    "glut_med2": "GMEDM", "glut_min2": "GMEDM",
    "glut_med3": "GMEDP", "glut_min3": "GMEDP",
    # plantarflexors
    "soleus": "SOL", "med_gas": "GAS", "lat_gas": "GAS",
    "tib_post": "OPF", "flex_dig": "OPF", "flex_hal": "OPF", "per_brev": "OPF", "per_long": "OPF",
    # biarticular thigh muscles
    "bifemlh": "HAMS", "semimem": "HAMS", "semiten": "HAMS", "bifemsh": "BFSH",
    "rect_fem": "RF",
    # adductors, hip flexors, others at the hip
    "add_mag1": "ADM", "add_mag2": "ADM", "add_mag3": "ADM", "add_long": "ADL", "add_brev": "ADB",
    "iliacus": "ILPSO", "psoas": "ILPSO",
    "sar": "SAR", "tfl": "TFL", "pect": "PECT", "grac": "GRAC",
    "quad_fem": "QFEM", "gem": "GEM", "peri": "PERI",
    # trunk
    "ercspn": "ERCSPN", "intobl": "INTOBL", "extobl": "EXTOBL",
}

_SUPPORTED_JOINTS = ("CustomJoint", "PinJoint", "SliderJoint", "UniversalJoint", "WeldJoint")
_REFUSED_JOINTS = ("BallJoint", "FreeJoint", "GimbalJoint", "EllipsoidJoint", "PlanarJoint",
                   "ScapulothoracicJoint")
_FUNCTIONS = ("LinearFunction", "Constant", "SimmSpline", "NaturalCubicSpline", "GCVSpline",
              "MultiplierFunction", "PiecewiseLinearFunction", "PolynomialFunction")


# --------------------------------------------------------------------------------------------
# Functions f(x, nu): value (nu = 0) or nu-th derivative, scalar or array x
# --------------------------------------------------------------------------------------------
def _out(x, v):
    return float(v) if np.ndim(x) == 0 else v


class Constant:
    def __init__(self, value: float):
        self.value = float(value)

    def __call__(self, x, nu: int = 0):
        if isinstance(x, (float, int)):
            return self.value if nu == 0 else 0.0
        x = np.asarray(x, float)
        return _out(x, np.full(x.shape, self.value if nu == 0 else 0.0))

    def __repr__(self):
        return f"Constant({self.value})"


class LinearFunction:
    def __init__(self, slope: float, intercept: float = 0.0):
        self.slope, self.intercept = float(slope), float(intercept)

    @property
    def is_identity(self) -> bool:
        return self.slope == 1.0 and self.intercept == 0.0

    def __call__(self, x, nu: int = 0):
        if isinstance(x, (float, int)):
            return self.slope * x + self.intercept if nu == 0 else (self.slope if nu == 1 else 0.0)
        x = np.asarray(x, float)
        if nu == 0:
            v = self.slope * x + self.intercept
        else:
            v = np.full(x.shape, self.slope if nu == 1 else 0.0)
        return _out(x, v)

    def __repr__(self):
        return f"LinearFunction({self.slope}, {self.intercept})"


class SimmSpline:
    """OpenSim's SimmSpline (and NaturalCubicSpline): the Forsythe-Malcolm-Moler interpolating cubic.

    End conditions: the third derivative at each end equals that of the cubic through the first
    (last) four points (n > 3); n = 3: zero third derivative; n = 2: a line. Outside [x0, xn] the
    value is extrapolated linearly with the end slope (second derivative 0), as OpenSim does.
    """

    def __init__(self, x: Sequence[float], y: Sequence[float]):
        x = np.asarray(x, float)
        y = np.asarray(y, float)
        if x.ndim != 1 or x.shape != y.shape or len(x) < 2:
            raise ValueError(f"needs x and y of equal length >= 2 (got {x.size} and {y.size})")
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
            raise ValueError("x or y not finite")
        if np.any(np.diff(x) <= 0):
            raise ValueError("x not strictly increasing")
        self.x, self.y = x, y
        self.b, self.c, self.d = _fmm_coefficients(x, y)
        # plain lists for the scalar path (per-frame evaluation: numpy on one value costs ~20×)
        self._lx, self._ly = x.tolist(), y.tolist()
        self._lb, self._lc, self._ld = self.b.tolist(), self.c.tolist(), self.d.tolist()

    def _scalar(self, t: float, nu: int) -> float:
        X = self._lx
        n = len(X)
        if t < X[0] or t > X[-1]:  # linear extrapolation with the end slope
            i = 0 if t < X[0] else n - 1
            if nu == 0:
                return self._ly[i] + (t - X[i]) * self._lb[i]
            return self._lb[i] if nu == 1 else 0.0
        k = min(max(bisect.bisect_right(X, t) - 1, 0), n - 2)
        dx = t - X[k]
        b, c, d = self._lb[k], self._lc[k], self._ld[k]
        if nu == 0:
            return self._ly[k] + dx * (b + dx * (c + dx * d))
        if nu == 1:
            return b + dx * (2.0 * c + 3.0 * dx * d)
        if nu == 2:
            return 2.0 * c + 6.0 * dx * d
        return 6.0 * d if nu == 3 else 0.0

    def __call__(self, x, nu: int = 0):
        if isinstance(x, (float, int)):
            return self._scalar(float(x), nu)
        xa = np.asarray(x, float)
        t = np.atleast_1d(xa)
        X, Y, b, c, d = self.x, self.y, self.b, self.c, self.d
        n = len(X)
        k = np.clip(np.searchsorted(X, t, side="right") - 1, 0, n - 2)
        dx = t - X[k]
        if nu == 0:
            v = Y[k] + dx * (b[k] + dx * (c[k] + dx * d[k]))
        elif nu == 1:
            v = b[k] + dx * (2.0 * c[k] + 3.0 * dx * d[k])
        elif nu == 2:
            v = 2.0 * c[k] + 6.0 * dx * d[k]
        elif nu == 3:
            v = 6.0 * d[k]
        else:
            v = np.zeros_like(t)
        lo, hi = t < X[0], t > X[-1]
        if lo.any() or hi.any():
            if nu == 0:
                v = np.where(lo, Y[0] + (t - X[0]) * b[0], v)
                v = np.where(hi, Y[-1] + (t - X[-1]) * b[-1], v)
            elif nu == 1:
                v = np.where(lo, b[0], np.where(hi, b[-1], v))
            else:
                v = np.where(lo | hi, 0.0, v)
        return _out(xa, v.reshape(xa.shape) if xa.ndim else v[0])

    def __repr__(self):
        return f"SimmSpline({len(self.x)} points)"


def _fmm_coefficients(x: np.ndarray, y: np.ndarray):
    """Coefficients b, c, d of s(x) = y_i + b_i dx + c_i dx² + d_i dx³ (Forsythe, Malcolm & Moler,
    Computer Methods for Mathematical Computations, 1977, routine SPLINE)."""
    n = len(x)
    b, c, d = np.zeros(n), np.zeros(n), np.zeros(n)
    if n < 3:
        b[:] = (y[1] - y[0]) / (x[1] - x[0])
        return b, c, d
    m = n - 1
    d[0] = x[1] - x[0]
    c[1] = (y[1] - y[0]) / d[0]
    for i in range(1, m):
        d[i] = x[i + 1] - x[i]
        b[i] = 2.0 * (d[i - 1] + d[i])
        c[i + 1] = (y[i + 1] - y[i]) / d[i]
        c[i] = c[i + 1] - c[i]
    b[0], b[m] = -d[0], -d[n - 2]
    c[0] = c[m] = 0.0
    if n > 3:
        c[0] = c[2] / (x[3] - x[1]) - c[1] / (x[2] - x[0])
        c[m] = c[n - 2] / (x[m] - x[n - 3]) - c[n - 3] / (x[n - 2] - x[n - 4])
        c[0] = c[0] * d[0] * d[0] / (x[3] - x[0])
        c[m] = -c[m] * d[n - 2] * d[n - 2] / (x[m] - x[n - 4])
    for i in range(1, n):
        t = d[i - 1] / b[i - 1]
        b[i] -= t * d[i - 1]
        c[i] -= t * c[i - 1]
    c[m] /= b[m]
    for i in range(n - 2, -1, -1):
        c[i] = (c[i] - d[i] * c[i + 1]) / b[i]
    b[m] = (y[m] - y[n - 2]) / d[n - 2] + d[n - 2] * (c[n - 2] + 2.0 * c[m])
    for i in range(m):
        b[i] = (y[i + 1] - y[i]) / d[i] - d[i] * (c[i + 1] + 2.0 * c[i])
        d[i] = (c[i + 1] - c[i]) / d[i]
        c[i] *= 3.0
    c[m] *= 3.0
    d[m] = d[n - 2]
    return b, c, d


class GCVSplineFunction:
    """OpenSim's GCVSpline (Woltring's GCVSPL natural spline of degree 2m-1, m = half_order).

    With ``error_variance`` = 0 (how OpenSim writes spline functions in models) the GCV spline is the
    natural interpolating spline: derivatives m..2m-2 vanish at both ends. It is built here with
    scipy's ``make_interp_spline(k=2m-1)`` with those end conditions and extrapolated beyond the ends
    with the degree m-1 Taylor polynomial (the natural extension GCVSPL evaluates) — agreement with
    OpenSim to round-off. What differs: a positive ``error_variance`` (smoothing rather than
    interpolation) is not reproduced — the spline interpolates the given y (``smoothing_ignored``).
    """

    def __init__(self, x, y, half_order: int = 3, error_variance: float = 0.0):
        x = np.asarray(x, float)
        y = np.asarray(y, float)
        m = int(half_order)
        if m < 1 or m > 4:
            raise ValueError(f"half_order {m} not in 1..4")
        if x.ndim != 1 or x.shape != y.shape or len(x) < 2 * m:
            raise ValueError(f"needs x and y of equal length >= {2 * m}")
        if np.any(np.diff(x) <= 0):
            raise ValueError("x not strictly increasing")
        self.x, self.y, self.m = x, y, m
        self.smoothing_ignored = float(error_variance) > 0.0
        k = 2 * m - 1
        if m == 1:
            self._s = make_interp_spline(x, y, k=1)
        else:
            bc = [(j, 0.0) for j in range(m, 2 * m - 1)]
            self._s = make_interp_spline(x, y, k=k, bc_type=(bc, bc))
        self._ends = [(x[0], [float(self._s(x[0], j)) for j in range(m)]),
                      (x[-1], [float(self._s(x[-1], j)) for j in range(m)])]

    def __call__(self, x, nu: int = 0):
        xa = np.asarray(x, float)
        t = np.atleast_1d(xa)
        v = np.asarray(self._s(np.clip(t, self.x[0], self.x[-1]), nu), float) if nu <= 2 * self.m - 1 \
            else np.zeros_like(t)
        for (x0, der), mask in ((self._ends[0], t < self.x[0]), (self._ends[1], t >= self.x[-1])):
            if mask.any():
                h = t[mask] - x0
                tay = np.zeros_like(h)
                for j in range(nu, self.m):  # d^nu/dx^nu of Σ_j der_j h^j / j!
                    tay += der[j] * h ** (j - nu) / math.factorial(j - nu)
                v[mask] = tay
        return _out(xa, v.reshape(xa.shape) if xa.ndim else v[0])


class MultiplierFunction:
    def __init__(self, function: Callable, scale: float):
        self.function, self.scale = function, float(scale)

    def __call__(self, x, nu: int = 0):
        return self.scale * self.function(x, nu)

    def __repr__(self):
        return f"MultiplierFunction({self.function!r}, {self.scale})"


class PiecewiseLinearFunction:
    """Linear interpolation; beyond the ends, the end segments extended (as OpenSim)."""

    def __init__(self, x, y):
        x = np.asarray(x, float)
        y = np.asarray(y, float)
        if x.ndim != 1 or x.shape != y.shape or len(x) < 2 or np.any(np.diff(x) <= 0):
            raise ValueError("needs strictly increasing x and y of equal length >= 2")
        self.x, self.y = x, y
        self.slope = np.diff(y) / np.diff(x)

    def __call__(self, x, nu: int = 0):
        xa = np.asarray(x, float)
        t = np.atleast_1d(xa)
        k = np.clip(np.searchsorted(self.x, t, side="right") - 1, 0, len(self.x) - 2)
        if nu == 0:
            v = self.y[k] + self.slope[k] * (t - self.x[k])
        elif nu == 1:
            v = self.slope[k]
        else:
            v = np.zeros_like(t)
        return _out(xa, v.reshape(xa.shape) if xa.ndim else v[0])


class PolynomialFunction:
    """Σ c_i x^(N-i), coefficients highest order first (OpenSim's PolynomialFunction)."""

    def __init__(self, coefficients):
        self.p = np.poly1d(np.asarray(coefficients, float))

    def __call__(self, x, nu: int = 0):
        xa = np.asarray(x, float)
        return _out(xa, np.asarray(self.p.deriv(nu)(xa) if nu else self.p(xa), float))


_POWERS = np.arange(4.0)


def _spline_pieces(x, y, b, c, d):
    """Pieces (starts, origins, (n, 3, 4) coefficients) of a SimmSpline-form cubic: the line
    before x_0, the segments, the line after x_n (from just beyond x_n, as SimmSpline)."""
    m = len(x)
    starts = np.concatenate([[-np.inf], x[:-1], [np.nextafter(x[-1], np.inf)]])
    origins = np.concatenate([[x[0]], x[:-1], [x[-1]]])
    P = np.zeros((m + 1, 3, 4))
    P[0, 0, :2], P[0, 1, 0] = (y[0], b[0]), b[0]  # the lines
    P[m, 0, :2], P[m, 1, 0] = (y[-1], b[-1]), b[-1]
    seg = slice(1, m)  # the cubics y + b dx + c dx² + d dx³ of segments 0 … m − 2
    P[seg, 0] = np.column_stack([y[:-1], b[:-1], c[:-1], d[:-1]])
    P[seg, 1, :3] = np.column_stack([b[:-1], 2 * c[:-1], 3 * d[:-1]])
    P[seg, 2, :2] = np.column_stack([2 * c[:-1], 6 * d[:-1]])
    return starts, origins, P


def _clamped_pieces(starts, origins, P, lo, hi, scale):
    """The pieces of scale·s(clamp(x, lo, hi)): s's pieces within [lo, hi], constant beyond
    (derivatives 0 outside, the ends included in the range, as _Clamped)."""
    def value(t):
        j = np.searchsorted(starts, t, side="right") - 1
        return P[j, 0] @ (t - origins[j]) ** _POWERS
    keep = (starts < hi) if np.isfinite(hi) else np.ones(len(starts), bool)
    if np.isfinite(lo):
        first = np.searchsorted(starts, lo, side="right") - 1  # the piece that holds lo
        keep[:first] = False
    idx = np.nonzero(keep)[0]
    st, orig, Q = starts[idx].copy(), origins[idx].copy(), P[idx].copy()
    if np.isfinite(lo):
        st[0] = lo
        const = np.zeros((1, 3, 4))
        const[0, 0, 0] = value(lo)
        st, orig, Q = (np.concatenate([[-np.inf], st]), np.concatenate([[lo], orig]),
                       np.concatenate([const, Q]))
    if np.isfinite(hi):
        const = np.zeros((1, 3, 4))
        const[0, 0, 0] = value(hi)
        st, orig, Q = (np.concatenate([st, [np.nextafter(hi, np.inf)]]),
                       np.concatenate([orig, [hi]]), np.concatenate([Q, const]))
    return st, orig, scale * Q


class _CubicStack:
    """Many functions, each scale·s(clamp(x)) with s a piecewise cubic (SimmSpline, or a line for
    LinearFunction / Constant), evaluated at once: g(x, order) → value and derivatives up to
    ``order`` (≤ 2) of each function at its own x. Beyond a spline's knots: the end line (as
    SimmSpline); outside a clamp range (OpenSim MovingPathPoint): constant, derivatives 0 (as
    _Clamped).

    Each function is a list of pieces: piece j covers [start_j, start_{j+1}) and is a cubic in
    x − origin_j whose value and two derivatives are one product of a (3 × 4) coefficient matrix
    with (1, dx, dx², dx³): the spline's end lines and cubic segments, cut to the clamp range with
    a constant piece on each side."""

    def __init__(self, parts):
        pieces = [_clamped_pieces(*_spline_pieces(*sp), lo, hi, scale)
                  for scale, lo, hi, sp in parts]
        F, n = len(pieces), max(len(p[0]) for p in pieces)
        self.start = np.full((F, n - 1), np.inf)  # piece j ≥ 1 starts at start[:, j - 1]
        self.origin = np.zeros((F, n))
        self.coef = np.zeros((F, n, 3, 4))  # rows: value, d/dx, d²/dx²; columns: dx powers
        for i, (st, orig, P) in enumerate(pieces):
            m = len(st)
            self.start[i, :m - 1], self.origin[i, :m], self.coef[i, :m] = st[1:], orig, P
        self.coef = self.coef.reshape(F * n, 3, 4)
        self.origin = self.origin.reshape(-1)
        self.rows = np.arange(F) * n

    def __call__(self, x, order: int = 1):
        """(order + 1, F): the values, then each derivative, of every function."""
        x = np.asarray(x, float)
        at = self.rows + np.add.reduce(self.start <= x[:, None], axis=1)  # each function's piece
        dx = x - self.origin[at]
        return np.einsum("fij,fj->if", self.coef[at, :order + 1], dx[:, None] ** _POWERS)

    @classmethod
    def of(cls, functions):
        """The stack of ``functions``, or None when one is not of that form."""
        parts = []
        for f in functions:
            scale, lo, hi = 1.0, -np.inf, np.inf
            while True:
                if isinstance(f, MultiplierFunction):
                    scale, f = scale * f.scale, f.function
                elif isinstance(f, _Clamped) and not (np.isfinite(lo) or np.isfinite(hi)):
                    lo, hi, f = f.lo, f.hi, f.f
                else:
                    break
            if isinstance(f, SimmSpline):
                cubic = (f.x, f.y, f.b, f.c, f.d)
            elif isinstance(f, (LinearFunction, Constant)):
                a, b = (f.slope, f.intercept) if isinstance(f, LinearFunction) else (0.0, f.value)
                cubic = (np.array([0.0, 1.0]), np.array([b, a + b]), np.array([a, a]),
                         np.zeros(2), np.zeros(2))
            else:
                return None
            parts.append((scale, lo, hi, cubic))
        return cls(parts) if parts else None


def _stack(cls, functions):
    return _CubicStack.of(functions)


def _is_constant(f) -> bool:
    if isinstance(f, Constant):
        return True
    if isinstance(f, MultiplierFunction):
        return _is_constant(f.function)
    return False


def _is_identity(f) -> bool:
    return isinstance(f, LinearFunction) and f.is_identity


# --------------------------------------------------------------------------------------------
# XML with line numbers (expat); errors name file, line and element path
# --------------------------------------------------------------------------------------------
class _Node:
    __slots__ = ("tag", "attrib", "children", "parent", "line", "_text")

    def __init__(self, tag, attrib, parent, line):
        self.tag, self.attrib, self.parent, self.line = tag, attrib, parent, line
        self.children: list[_Node] = []
        self._text: list[str] = []

    @property
    def name(self) -> str | None:
        return self.attrib.get("name")

    @property
    def text(self) -> str:
        return "".join(self._text).strip()

    def find(self, tag: str) -> "_Node | None":
        for c in self.children:
            if c.tag == tag:
                return c
        return None

    def findall(self, tag: str) -> list["_Node"]:
        return [c for c in self.children if c.tag == tag]

    def iter(self, tag: str | None = None):
        if tag is None or self.tag == tag:
            yield self
        for c in self.children:
            yield from c.iter(tag)

    def label(self) -> str:
        return f"{self.tag}[{self.name}]" if self.name else self.tag

    def where(self) -> str:
        chain, n = [], self
        while n is not None and n.tag not in ("OpenSimDocument",):
            if n.tag != "objects":
                chain.append(n.label())
            n = n.parent
        return "/".join(reversed(chain[:5])) if len(chain) <= 5 else \
            ".../" + "/".join(reversed(chain[:5]))


class _Doc:
    def __init__(self, path: Path, error_class=ModelError):
        self.path = path
        self.error_class = error_class
        self.notes: list[str] = []  # approximations met while reading functions
        p = expat.ParserCreate()
        root_holder: list[_Node] = []
        stack: list[_Node] = []

        def start(tag, attrs):
            node = _Node(tag, attrs, stack[-1] if stack else None, p.CurrentLineNumber)
            if stack:
                stack[-1].children.append(node)
            else:
                root_holder.append(node)
            stack.append(node)

        def end(tag):
            stack.pop()

        def chars(data):
            if stack:
                stack[-1]._text.append(data)

        p.StartElementHandler, p.EndElementHandler, p.CharacterDataHandler = start, end, chars
        try:
            with open(path, "rb") as fh:
                p.ParseFile(fh)
        except expat.ExpatError as e:
            raise error_class(f"{path}:{e.lineno}:{e.offset + 1}: not well-formed XML: "
                              f"{expat.ErrorString(e.code)}") from None
        except (LookupError, UnicodeError, ValueError) as e:  # e.g. an unknown encoding
            raise error_class(f"{path}: cannot parse: {e}") from None
        except OSError as e:
            raise error_class(f"{path}: cannot read: {e.strerror}") from None
        if not root_holder:
            raise error_class(f"{path}: empty document")
        self.root = root_holder[0]

    def error(self, node: _Node | None, msg: str) -> ModelError:
        if node is None:
            return self.error_class(f"{self.path}: {msg}")
        return self.error_class(f"{self.path}:{node.line}: {node.where()}: {msg}")

    # ---- typed fields ---------------------------------------------------------------------
    def child(self, node: _Node, tag: str, required: bool = True) -> _Node | None:
        c = node.find(tag)
        if c is None and required:
            raise self.error(node, f"missing <{tag}>")
        return c

    def floats(self, node: _Node, tag: str | None = None, n: int | None = None,
               default=None) -> np.ndarray:
        el = node if tag is None else node.find(tag)
        if el is None:
            if default is not None:
                return np.asarray(default, float)
            raise self.error(node, f"missing <{tag}>")
        parts = el.text.split()
        try:
            vals = np.array([float(s) for s in parts], float)
        except ValueError:
            raise self.error(el, f"not a number in {el.text[:40]!r}") from None
        if n is not None and len(vals) != n:
            raise self.error(el, f"{len(vals)} values, expected {n}")
        if not np.all(np.isfinite(vals)):
            raise self.error(el, "not finite (NaN or inf)")
        return vals

    def number(self, node: _Node, tag: str, default: float | None = None) -> float:
        el = node.find(tag)
        if el is None or not el.text:
            if default is not None:
                return float(default)
            raise self.error(node, f"missing <{tag}>")
        return float(self.floats(el, n=1)[0])

    def flag(self, node: _Node, tag: str, default: bool = False) -> bool:
        el = node.find(tag)
        if el is None or not el.text:
            return default
        t = el.text.lower()
        if t in ("true", "1"):
            return True
        if t in ("false", "0"):
            return False
        raise self.error(el, f"not a boolean: {el.text!r}")

    def function(self, holder: _Node) -> Callable:
        """The function element held by ``holder`` (TransformAxis, x_location, <function>, ...)."""
        el = next((c for c in holder.children if c.tag in _FUNCTIONS), None)
        if el is None:
            other = [c.tag for c in holder.children if c.tag not in ("coordinates", "axis")]
            raise self.error(holder, f"no supported function (found {other or 'none'}; supported: "
                                     f"{', '.join(_FUNCTIONS)})")
        try:
            if el.tag == "Constant":
                return Constant(self.number(el, "value"))
            if el.tag == "LinearFunction":
                c = self.floats(el, "coefficients", n=2)
                return LinearFunction(c[0], c[1])
            if el.tag in ("SimmSpline", "NaturalCubicSpline"):
                return SimmSpline(self.floats(el, "x"), self.floats(el, "y"))
            if el.tag == "GCVSpline":
                f = GCVSplineFunction(self.floats(el, "x"), self.floats(el, "y"),
                                      int(self.number(el, "half_order", 3)),
                                      self.number(el, "error_variance", 0.0))
                if f.smoothing_ignored:
                    self.notes.append(f"{self.path}:{el.line}: GCVSpline error_variance > 0: "
                                      "interpolated, not smoothed")
                return f
            if el.tag == "PiecewiseLinearFunction":
                return PiecewiseLinearFunction(self.floats(el, "x"), self.floats(el, "y"))
            if el.tag == "PolynomialFunction":
                return PolynomialFunction(self.floats(el, "coefficients"))
            if el.tag == "MultiplierFunction":
                inner = self.child(el, "function")
                return MultiplierFunction(self.function(inner), self.number(el, "scale", 1.0))
        except ValueError as e:
            if isinstance(e, ModelError):
                raise
            raise self.error(el, str(e)) from None
        raise self.error(el, "unsupported function")  # pragma: no cover


# --------------------------------------------------------------------------------------------
# Geometry helpers
# --------------------------------------------------------------------------------------------
def _rot(axis, angle: float) -> np.ndarray:
    a = np.asarray(axis, float)
    a = a / np.linalg.norm(a)
    return pin.AngleAxis(float(angle), a).toRotationMatrix()


def body_fixed_xyz(angles) -> np.ndarray:
    """OpenSim's frame orientation: body-fixed x-y-z rotations, R = Rx(a)·Ry(b)·Rz(c)."""
    a, b, c = (float(v) for v in angles)
    return _rot((1, 0, 0), a) @ _rot((0, 1, 0), b) @ _rot((0, 0, 1), c)


def _se3(R=None, p=None) -> pin.SE3:
    return pin.SE3(np.eye(3) if R is None else np.asarray(R, float),
                   np.zeros(3) if p is None else np.asarray(p, float))


def _norm_path(path: str) -> str:
    out: list[str] = []
    for part in path.split("/"):
        if part in ("", "."):
            continue
        if part == "..":
            if out:
                out.pop()
            continue
        out.append(part)
    return "/" + "/".join(out)


def _component_path(node: _Node) -> str:
    parts, n = [], node
    while n is not None and n.tag not in ("Model", "OpenSimDocument"):
        if n.name is not None:
            parts.append(n.name)
        n = n.parent
    return "/" + "/".join(reversed(parts))


# --------------------------------------------------------------------------------------------
# The model type with OpenSim extras
# --------------------------------------------------------------------------------------------
@dataclass
class OsimModel(Model):
    """A :class:`~.model.Model` read from an .osim file, with what the file says beyond it."""
    # coordinate → "rotational" | "translational" | "coupled" (OpenSim's rule: the first axis it drives)
    motion_types: dict = field(default_factory=dict)
    default_values: dict = field(default_factory=dict)  # coordinate → default value (rad or m)
    ranges: dict = field(default_factory=dict)  # coordinate → (lo, hi)
    locked: tuple = ()  # coordinates locked in the file (treated as free here)
    wrapping: dict = field(default_factory=dict)  # muscle → wrap objects it wraps over (ignored here)
    root_coordinates: tuple = ()  # coordinates of the joint(s) to ground
    notes: tuple = ()  # what was approximated or ignored, one line each
    document_version: int = 0
    ground_rotation: np.ndarray = field(default_factory=lambda: GROUND_ROTATION.copy())

    @property
    def rotational_coordinates(self) -> tuple[str, ...]:
        return tuple(c for c in self.coordinates if self.motion_types.get(c) == "rotational")


def rotational_coordinates(model: Model) -> tuple[str, ...]:
    """Coordinates whose values are angles (converted from degrees in .mot/.sto files).

    From the file for an :class:`OsimModel`; for another model, every coordinate but *_tx/_ty/_tz.
    """
    if isinstance(model, OsimModel):
        return model.rotational_coordinates
    return tuple(n for n in model.coordinates if not re.search(r"_t[xyz]$", n))


def with_contacts(model: Model, contacts: Sequence[ContactPoint]) -> Model:
    """A copy of ``model`` with ``contacts`` (validated again; bodies must exist: calcn_r, toes_r...)."""
    return dataclasses.replace(model, contacts=list(contacts))


def side_of(name: str) -> str:
    return "r" if name.endswith("_r") else ("l" if name.endswith("_l") else "")


def group_of(name: str) -> str | None:
    """Seed group of a muscle by its gait2354/2392 name, or None when the stem is not in the table."""
    stem = name[:-2] if side_of(name) else name
    return MUSCLE_GROUPS.get(stem)


# --------------------------------------------------------------------------------------------
# Loader
# --------------------------------------------------------------------------------------------
@dataclass
class _Axis:
    kind: str  # revolute | prismatic
    axis: np.ndarray
    coordinate: str | None
    function: Callable
    name: str
    node: _Node


@dataclass
class _Joint:
    name: str
    tag: str
    node: _Node
    parent: str  # body
    child: str
    X_parent: pin.SE3  # joint frame F in the parent body
    X_child: pin.SE3  # joint frame M in the child body
    coordinates: list  # (name, node)
    axes: list = field(default_factory=list)


class _Loader:
    def __init__(self, path: Path):
        self.path = Path(path)
        self.doc = _Doc(self.path)
        self.notes: list[str] = []
        root = self.doc.root
        if root.tag != "OpenSimDocument":
            raise self.doc.error(root, "not an OpenSim document (root is not <OpenSimDocument>)")
        try:
            self.version = int(root.attrib.get("Version", "0"))
        except ValueError:
            raise self.doc.error(root, f"Version {root.attrib.get('Version')!r} not an integer") \
                from None
        self.model_node = self.doc.child(root, "Model")
        if self.version < 40000:
            raise self.doc.error(root, f"document Version {self.version}: OpenSim 3.x format is not "
                                       "supported (open and save it with OpenSim 4 to convert)")

    # ---- frames -------------------------------------------------------------------------------
    def _collect_frames(self):
        """Every physical frame: component path → (body, SE3 of the frame in the body)."""
        doc, m = self.doc, self.model_node
        self.body_nodes: dict[str, _Node] = {}
        bodyset = m.find("BodySet")
        if bodyset is None or bodyset.find("objects") is None:
            raise doc.error(m, "missing <BodySet><objects>")
        raw: dict[str, tuple[_Node, str | None]] = {}
        self.frames: dict[str, tuple[str, pin.SE3]] = {"/ground": ("ground", _se3())}
        g = m.find("Ground")
        if g is not None:
            self.frames[_component_path(g)] = ("ground", _se3())
        for b in bodyset.find("objects").children:
            if b.tag != "Body":
                raise doc.error(b, f"unsupported body type <{b.tag}>")
            if not b.name:
                raise doc.error(b, "body without a name")
            if b.name in self.body_nodes or b.name == "ground":
                raise doc.error(b, f"body name {b.name!r} repeated")
            self.body_nodes[b.name] = b
            self.frames[_component_path(b)] = (b.name, _se3())
        for f in m.iter("PhysicalOffsetFrame"):
            parent = f.find("socket_parent")
            if parent is None or not parent.text:
                raise doc.error(f, "missing <socket_parent>")
            raw[_component_path(f)] = (f, parent.text)
        # resolve offset frames (they may stack)
        pending = dict(raw)
        while pending:
            progress = False
            known = set(self.frames) | set(pending)
            for path, (f, ref) in list(pending.items()):
                target, hits = self._resolve(path, ref, known)
                if target is None:
                    raise doc.error(f.find("socket_parent"), f"frame {ref!r} not found" if not hits
                                    else f"frame {ref!r} ambiguous: {hits}")
                if target not in self.frames:
                    continue
                body, X = self.frames[target]
                R = body_fixed_xyz(doc.floats(f, "orientation", 3, default=(0, 0, 0)))
                p = doc.floats(f, "translation", 3, default=(0, 0, 0))
                self.frames[path] = (body, X * _se3(R, p))
                del pending[path]
                progress = True
            if not progress:
                path, (f, ref) = next(iter(pending.items()))
                raise doc.error(f.find("socket_parent"), f"frame {ref!r} not found (or a cycle)")

    def _resolve(self, owner: str, ref: str, known) -> tuple[str | None, list[str]]:
        """Path of the frame ``ref`` seen from component ``owner`` among ``known`` paths:
        absolute, relative to the owner (or its parent), else OpenSim's last resort, a unique
        frame of that name. Returns (path or None, ambiguous hits)."""
        ref = ref.strip()
        cands = [_norm_path(ref)] if ref.startswith("/") else [
            _norm_path(owner + "/" + ref), _norm_path(owner + "/../" + ref)]
        for c in cands:
            if c in known:
                return c, []
        last = ref.rstrip("/").split("/")[-1]
        hits = [k for k in known if k.split("/")[-1] == last]
        return (hits[0], []) if len(hits) == 1 else (None, hits)

    def _lookup(self, owner: str, ref: str, node: _Node) -> str:
        path, hits = self._resolve(owner, ref, self.frames)
        if path is None:
            raise self.doc.error(node, f"frame {ref!r} not found" if not hits else
                                 f"frame {ref!r} ambiguous: {hits}")
        return path

    def frame(self, owner_node: _Node, socket: str) -> tuple[str, pin.SE3]:
        el = owner_node.find(socket)
        if el is None or not el.text:
            raise self.doc.error(owner_node, f"missing <{socket}>")
        return self.frames[self._lookup(_component_path(owner_node), el.text, el)]

    # ---- joints -------------------------------------------------------------------------------
    def _joints(self) -> list[_Joint]:
        doc, m = self.doc, self.model_node
        js = m.find("JointSet")
        objs = js.find("objects") if js is not None else None
        if objs is None:
            raise doc.error(m, "missing <JointSet><objects>")
        joints = []
        for j in objs.children:
            if j.tag in _REFUSED_JOINTS:
                raise doc.error(j, f"{j.tag} is not supported (its generalized speeds are not q̇); "
                                   "use a CustomJoint")
            if j.tag not in _SUPPORTED_JOINTS:
                raise doc.error(j, f"unsupported joint type <{j.tag}>")
            if not j.name:
                raise doc.error(j, "joint without a name")
            pb, Xp = self.frame(j, "socket_parent_frame")
            cb, Xc = self.frame(j, "socket_child_frame")
            if cb == "ground":
                raise doc.error(j, "child frame on ground (reversed joints are not supported)")
            coords = []
            ce = j.find("coordinates")
            for c in (ce.children if ce is not None else []):
                if c.tag != "Coordinate" or not c.name:
                    raise doc.error(c, "expected <Coordinate name=...>")
                coords.append((c.name, c))
            jt = _Joint(j.name, j.tag, j, pb, cb, Xp, Xc, coords)
            self._joint_axes(jt)
            joints.append(jt)
        return joints

    def _joint_axes(self, jt: _Joint):
        doc, j = self.doc, jt.node
        names = [c for c, _ in jt.coordinates]

        def need(n):
            if len(names) != n:
                raise doc.error(j, f"{jt.tag} needs {n} coordinate(s), has {len(names)}")

        ident = LinearFunction(1.0, 0.0)
        if jt.tag == "WeldJoint":
            need(0)
        elif jt.tag == "PinJoint":
            need(1)
            jt.axes.append(_Axis("revolute", np.array([0, 0, 1.0]), names[0], ident, "rz", j))
        elif jt.tag == "SliderJoint":
            need(1)
            jt.axes.append(_Axis("prismatic", np.array([1.0, 0, 0]), names[0], ident, "tx", j))
        elif jt.tag == "UniversalJoint":
            need(2)
            jt.axes.append(_Axis("revolute", np.array([1.0, 0, 0]), names[0], ident, "rx", j))
            jt.axes.append(_Axis("revolute", np.array([0, 1.0, 0]), names[1], ident, "ry", j))
        else:  # CustomJoint
            st = doc.child(j, "SpatialTransform")
            by_name = {ta.name: ta for ta in st.findall("TransformAxis")}
            for an in ("rotation1", "rotation2", "rotation3",
                       "translation1", "translation2", "translation3"):
                ta = by_name.get(an)
                if ta is None:
                    raise doc.error(st, f"missing <TransformAxis name=\"{an}\">")
                ce = ta.find("coordinates")
                cn = ce.text.split() if ce is not None and ce.text else []
                if len(cn) > 1:
                    raise doc.error(ce, f"{len(cn)} coordinates: functions of more than one "
                                        "coordinate are not supported")
                for c in cn:
                    if c not in names:
                        raise doc.error(ce, f"coordinate {c!r} is not one of joint {jt.name}'s "
                                            f"coordinates {names}")
                axis = doc.floats(ta, "axis", 3)
                nrm = np.linalg.norm(axis)
                if nrm < 1e-12:
                    raise doc.error(ta.find("axis"), "zero axis")
                if abs(nrm - 1.0) > 1e-9:
                    axis = axis / nrm
                f = doc.function(ta)
                kind = "revolute" if an.startswith("rotation") else "prismatic"
                if not cn and not _is_constant(f):
                    # a function of no coordinate: OpenSim evaluates it at 0
                    f = Constant(float(f(0.0)))
                jt.axes.append(_Axis(kind, axis, cn[0] if cn else None, f, an, ta))

    # ---- build --------------------------------------------------------------------------------
    def build(self, actuators=None) -> OsimModel:
        doc, m = self.doc, self.model_node
        self._collect_frames()
        joints = self._joints()
        cs = m.find("ConstraintSet")
        if cs is not None and cs.find("objects") is not None:
            for c in cs.find("objects").children:
                if not doc.flag(c, "isEnforced", True) or doc.flag(c, "isDisabled", False):
                    self.notes.append(f"constraint {c.name} ({c.tag}) is disabled: ignored")
                    continue
                raise doc.error(c, f"kinematic constraints ({c.tag}) are not supported")

        # coordinates in file order
        coords, cnodes = [], {}
        for jt in joints:
            for cn, cnode in jt.coordinates:
                if cn in cnodes:
                    raise doc.error(cnode, f"coordinate {cn!r} repeated")
                coords.append(cn)
                cnodes[cn] = cnode
        default_values, ranges, locked, motion = {}, {}, [], {}
        for cn in coords:
            c = cnodes[cn]
            default_values[cn] = doc.number(c, "default_value", 0.0)
            rg = doc.floats(c, "range", 2, default=(-math.inf, math.inf))
            ranges[cn] = (float(rg[0]), float(rg[1]))
            if doc.flag(c, "locked"):
                locked.append(cn)
            if doc.flag(c, "prescribed") and c.find("prescribed_function") is not None \
                    and c.find("prescribed_function").children:
                self.notes.append(f"coordinate {cn} is prescribed in the file: treated as free")
        self.default_values, self.ranges = default_values, ranges
        if locked:
            self.notes.append(f"locked coordinates treated as free: {', '.join(locked)}")
        for jt in joints:
            for cn, _ in jt.coordinates:
                first = next((a for a in jt.axes if a.coordinate == cn), None)
                if first is None:
                    motion[cn] = "translational" if jt.tag == "SliderJoint" else "rotational"
                    self.notes.append(f"coordinate {cn} drives no transform axis of {jt.name}")
                elif first.kind == "revolute" and isinstance(first.function, LinearFunction):
                    motion[cn] = "rotational"
                elif first.kind == "prismatic" and isinstance(first.function, LinearFunction):
                    motion[cn] = "translational"
                else:
                    motion[cn] = "coupled"

        # skeleton, parents first
        gravity = doc.floats(m, "gravity", 3, default=(0.0, -GRAVITY, 0.0))
        sb = SkeletonBuilder(m.name or self.path.stem, gravity=GRAVITY)
        sb.bodies["ground"] = dataclasses.replace(sb.bodies["ground"],
                                                  placement=_se3(GROUND_ROTATION))
        sb.model.gravity = pin.Motion(GROUND_ROTATION @ gravity, np.zeros(3))
        dependent: dict[str, tuple[str, Callable]] = {}
        identity_used: set[str] = set()
        by_child: dict[str, _Joint] = {}
        for jt in joints:
            if jt.child in by_child:
                raise doc.error(jt.node, f"body {jt.child} is the child of two joints "
                                         f"({by_child[jt.child].name}, {jt.name}): closed loops "
                                         "are not supported")
            by_child[jt.child] = jt
        missing = [b for b in self.body_nodes if b not in by_child]
        if missing:
            raise doc.error(self.model_node.find("BodySet"),
                            f"bodies without a joint: {', '.join(missing)}")
        done = {"ground"}
        order: list[_Joint] = []
        while len(order) < len(joints):  # file order, each joint after its parent's
            jt = next((j for j in joints if j not in order and j.parent in done), None)
            if jt is None:
                bad = [j.name for j in joints if j not in order]
                raise doc.error(joints[0].node.parent, f"joints not connected to ground: {bad}")
            order.append(jt)
            done.add(jt.child)
        root_coords = []
        for jt in order:
            dofs, R_acc, p_const = [], np.eye(3), np.zeros(3)
            trans = [a for a in jt.axes if a.kind == "prismatic"]
            rots = [a for a in jt.axes if a.kind == "revolute"]
            for a in trans + rots:
                if a.coordinate is None or _is_constant(a.function):
                    val = float(a.function(0.0))
                    if a.kind == "prismatic":
                        p_const += val * a.axis
                    elif val != 0.0:
                        R_acc = R_acc @ _rot(a.axis, val)
                    continue
                if _is_identity(a.function) and a.coordinate not in identity_used:
                    full = a.coordinate
                    identity_used.add(full)
                else:
                    full = f"{jt.name}_{a.name}"
                    dependent[full] = (a.coordinate, a.function)
                ax = a.axis if a.kind == "prismatic" else R_acc @ a.axis
                dofs.append(Dof(a.kind, tuple(float(v) for v in ax), full))
            b = self.body_nodes[jt.child]
            mass = doc.number(b, "mass", 0.0)
            if mass < 0:
                raise doc.error(b.find("mass"), f"negative mass {mass}")
            com = doc.floats(b, "mass_center", 3, default=(0, 0, 0))
            I6 = doc.floats(b, "inertia", 6, default=(0, 0, 0, 0, 0, 0))
            xx, yy, zz, xy, xz, yz = I6
            inertia = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
            if np.linalg.eigvalsh(inertia).min() < -1e-9 * max(1.0, abs(I6).max()):
                raise doc.error(b.find("inertia"), "inertia not positive semi-definite")
            placement = jt.X_parent * _se3(None, p_const)
            body_in_joint = _se3(R_acc) * jt.X_child.inverse()
            sb.add_body(jt.child, jt.parent, placement, dofs, mass, com, inertia,
                        body_in_joint=body_in_joint, joint_name=jt.name)
            if jt.parent == "ground":
                root_coords += [cn for cn, _ in jt.coordinates]

        unused = [c for c in coords if c not in identity_used
                  and not any(src == c for src, _ in dependent.values())]
        for c in unused:
            self.notes.append(f"coordinate {c} moves nothing")
        cmap = CoordinateMap(sb.full_coordinates, coords, dependent)
        self.coordinates = coords
        self.root_coordinates = tuple(root_coords)
        self.root_joint = next((jt for jt in order if jt.parent == "ground"), None)

        muscles, wrapping, acts = self._forces(coords)
        if actuators is not None:
            extra = load_actuators(actuators, self, coords)
            names = {a.name for a in acts}
            acts += [a for a in extra if a.name not in names]
        self.notes.extend(doc.notes)
        return OsimModel(
            name=m.name or self.path.stem, pin_model=sb.model, bodies=sb.bodies,
            coordinate_map=cmap, muscles=muscles, actuators=acts, source=str(self.path),
            motion_types=motion, default_values=default_values, ranges=ranges,
            locked=tuple(locked), wrapping=wrapping, root_coordinates=self.root_coordinates,
            notes=tuple(self.notes), document_version=self.version)

    # ---- forces -------------------------------------------------------------------------------
    def _forces(self, coords):
        doc, m = self.doc, self.model_node
        fs = m.find("ForceSet")
        objs = fs.find("objects") if fs is not None else None
        muscles, wrapping, acts = [], {}, []
        for f in (objs.children if objs is not None else []):
            gp = f.find("GeometryPath")
            if gp is None and f.tag in ("CoordinateActuator", "PointActuator", "TorqueActuator"):
                acts.append(self.actuator(f, coords))
                continue
            if gp is None:
                self.notes.append(f"force {f.name} ({f.tag}) ignored")
                continue
            if f.find("max_isometric_force") is None:
                self.notes.append(f"path force {f.name} ({f.tag}) ignored (not a muscle)")
                continue
            if not doc.flag(f, "appliesForce", True) or doc.flag(f, "isDisabled", False):
                self.notes.append(f"muscle {f.name} is disabled: left out")
                continue
            if not f.name:
                raise doc.error(f, "muscle without a name")
            pts = []
            pps = doc.child(gp, "PathPointSet")
            po = pps.find("objects")
            for p in (po.children if po is not None else []):
                pts.append(self._path_point(p, coords))
            if len(pts) < 2:
                raise doc.error(pps, f"muscle {f.name}: {len(pts)} path points, needs 2")
            pws = gp.find("PathWrapSet")
            wraps = []
            if pws is not None and pws.find("objects") is not None:
                for w in pws.find("objects").children:
                    wo = w.find("wrap_object")
                    wraps.append(wo.text if wo is not None and wo.text else (w.name or w.tag))
            if wraps:
                wrapping[f.name] = tuple(wraps)
            group = group_of(f.name)
            if group is None:
                stem = f.name[:-2] if side_of(f.name) else f.name
                group = stem.upper()
                self.notes.append(f"muscle {f.name}: no seed group for {stem!r}, group {group}")
            muscles.append(Muscle(
                name=f.name, group=group, side=side_of(f.name),
                max_isometric_force=doc.number(f, "max_isometric_force"), points=tuple(pts),
                optimal_fiber_length=doc.number(f, "optimal_fiber_length", math.nan),
                tendon_slack_length=doc.number(f, "tendon_slack_length", math.nan),
                pennation_angle=doc.number(f, "pennation_angle_at_optimal", 0.0)))
        if wrapping:
            self.notes.append("wrapping ignored (straight lines between path points): "
                              + ", ".join(sorted(wrapping)))
        return muscles, wrapping, acts

    def _coord_socket(self, p: _Node, tag: str, coords) -> str | None:
        el = p.find(tag)
        if el is None or not el.text:
            return None
        name = el.text.strip().rstrip("/").split("/")[-1]
        if name not in coords:
            raise self.doc.error(el, f"unknown coordinate {name!r}")
        return name

    def _path_point(self, p: _Node, coords) -> PathPoint:
        doc = self.doc
        body, X = self.frame(p, "socket_parent_frame")
        if p.tag == "PathPoint":
            loc = X.act(doc.floats(p, "location", 3))
            return PathPoint(body, tuple(loc))
        if p.tag == "ConditionalPathPoint":
            loc = X.act(doc.floats(p, "location", 3))
            c = self._coord_socket(p, "socket_coordinate", coords)
            if c is None:
                raise doc.error(p, "missing <socket_coordinate>")
            rg = doc.floats(p, "range", 2)
            if rg[0] > rg[1]:
                raise doc.error(p.find("range"), f"range {rg[0]} > {rg[1]}")
            return PathPoint(body, tuple(loc), coordinate=c, range=(float(rg[0]), float(rg[1])))
        if p.tag == "MovingPathPoint":
            fns, used = [], set()
            for ax in "xyz":
                holder = p.find(f"{ax}_location")
                if holder is None:
                    raise doc.error(p, f"missing <{ax}_location>")
                f = doc.function(holder)
                c = self._coord_socket(p, f"socket_{ax}_coordinate", coords)
                if not _is_constant(f):
                    if c is None:
                        raise doc.error(holder, f"missing <socket_{ax}_coordinate>")
                    used.add(c)
                fns.append(f)
            if len(used) > 1:
                raise doc.error(p, f"x/y/z functions of different coordinates {sorted(used)}: "
                                   "not supported")
            if not used:
                loc = X.act(np.array([f(0.0) for f in fns]))
                return PathPoint(body, tuple(loc))
            c = used.pop()
            lo, hi = self.ranges.get(c, (-math.inf, math.inf))
            fns = [f if _is_constant(f) else _Clamped(f, lo, hi) for f in fns]
            if not (np.allclose(X.rotation, np.eye(3)) and np.allclose(X.translation, 0)):
                fns = [_FrameMapped(X, fns, i) for i in range(3)]
            x0 = self._default(c)
            loc = tuple(float(f(x0, 0)) for f in fns)
            return PathPoint(body, loc, coordinate=c, functions=tuple(fns))
        raise doc.error(p, f"unsupported path point type <{p.tag}>")

    def _default(self, c):
        return self.default_values.get(c, 0.0)

    # ---- actuators ----------------------------------------------------------------------------
    def actuator(self, f: _Node, coords) -> CoordinateActuator:
        doc = self.doc
        if not f.name:
            raise doc.error(f, "actuator without a name")
        opt = doc.number(f, "optimal_force", 1.0)
        if f.tag == "CoordinateActuator":
            el = f.find("coordinate")
            if el is None or not el.text:
                raise doc.error(f, "missing <coordinate>")
            c = el.text.strip().split("/")[-1]
            if c not in coords:
                raise doc.error(el, f"unknown coordinate {c!r}")
            return CoordinateActuator(f.name, c, self._kind(c), opt)
        if f.tag == "PointActuator":
            body = (f.find("body").text if f.find("body") is not None else "").split("/")[-1]
            d = doc.floats(f, "direction", 3)
            if not doc.flag(f, "force_is_global", False):
                raise doc.error(f, "PointActuator with a body-fixed direction: not supported")
            c = self._root_axis(body, "prismatic", d, f)
            return CoordinateActuator(f.name, c, "residual", opt)
        if f.tag == "TorqueActuator":
            el = f.find("bodyA")
            body = (el.text if el is not None else "").split("/")[-1]
            el = f.find("bodyB")
            other = (el.text if el is not None and el.text else "ground").split("/")[-1]
            if other != "ground":
                raise doc.error(f, f"TorqueActuator between {body} and {other}: only body-ground "
                                   "torques are supported")
            if not doc.flag(f, "torque_is_global", True):
                raise doc.error(f, "TorqueActuator with a body-fixed axis: not supported")
            c = self._root_axis(body, "revolute", doc.floats(f, "axis", 3), f)
            return CoordinateActuator(f.name, c, "residual", opt)
        raise doc.error(f, f"unsupported actuator <{f.tag}>")  # pragma: no cover

    def _kind(self, c: str) -> str:
        return "residual" if c in self.root_coordinates else "reserve"

    def _root_axis(self, body: str, kind: str, direction, node: _Node | None) -> str:
        """The root-joint coordinate whose transform axis (in OpenSim ground, at the zero pose) is
        parallel to ``direction`` (OpenSim ground axes)."""
        jt = self.root_joint
        if jt is None or jt.child != body:
            raise self.doc.error(node, f"residual actuator on {body!r}: only the body jointed to "
                                       "ground is supported")
        d = np.asarray(direction, float)
        d = d / np.linalg.norm(d)
        R_F = jt.X_parent.rotation  # joint frame F in OpenSim ground
        R_acc = np.eye(3)  # constant rotations met so far (zero pose: variable ones are identity)
        for a in jt.axes:
            if a.kind == "revolute" and (a.coordinate is None or _is_constant(a.function)):
                R_acc = R_acc @ _rot(a.axis, float(a.function(0.0)))
                continue
            if a.kind != kind or a.coordinate is None:
                continue
            ax = R_F @ (R_acc @ a.axis if kind == "revolute" else a.axis)
            if abs(abs(ax @ d) - 1.0) < 1e-6:
                return a.coordinate
        raise self.doc.error(node, f"no {kind} coordinate of {jt.name} along {d.tolist()}")


class _Clamped:
    """f(clamp(x, lo, hi)): OpenSim's MovingPathPoint evaluates its functions at the coordinate
    clamped to the coordinate's range. The derivative here is that of the clamped function (0 out
    of range); OpenSim's own getdPointdQ / computeMomentArm use f'(x) unclamped there, which is not
    the derivative of its own path length."""

    def __init__(self, f: Callable, lo: float, hi: float):
        self.f, self.lo, self.hi = f, float(lo), float(hi)

    def __call__(self, x, nu: int = 0):
        if isinstance(x, (float, int)):
            x = float(x)
            if nu == 0:
                return self.f(min(max(x, self.lo), self.hi), 0)
            return self.f(x, nu) if self.lo <= x <= self.hi else 0.0
        xa = np.asarray(x, float)
        xc = np.clip(xa, self.lo, self.hi)
        if nu == 0:
            return self.f(float(xc) if xa.ndim == 0 else xc, 0)
        inside = (xa >= self.lo) & (xa <= self.hi)
        v = np.where(inside, self.f(float(xc) if xa.ndim == 0 else xc, nu), 0.0)
        return _out(xa, v)


class _FrameMapped:
    """Component i of X·(fx(q), fy(q), fz(q)): a moving point defined in an offset frame."""

    def __init__(self, X: pin.SE3, fns, i: int):
        self.R, self.t, self.fns, self.i = X.rotation, X.translation, fns, i

    def __call__(self, x, nu: int = 0):
        v = sum(self.R[self.i, k] * self.fns[k](x, nu) for k in range(3))
        return v + (self.t[self.i] if nu == 0 else 0.0)


# --------------------------------------------------------------------------------------------
# CMC actuator sets
# --------------------------------------------------------------------------------------------
#: OpenSim CMC residual names → (kind of pelvis DOF, direction in OpenSim ground).
RESIDUAL_NAMES = {"FX": ("prismatic", (1, 0, 0)), "FY": ("prismatic", (0, 1, 0)),
                  "FZ": ("prismatic", (0, 0, 1)), "MX": ("revolute", (1, 0, 0)),
                  "MY": ("revolute", (0, 1, 0)), "MZ": ("revolute", (0, 0, 1))}


def actuators_from_names(names: Sequence[str], loader, coords=None,
                         skip: Sequence[str] = ()) -> list[CoordinateActuator]:
    """CoordinateActuators for CMC actuator names (e.g. the columns of ``Actuation_force.sto``).

    Mapping: ``<coordinate>_reserve`` or ``<coordinate>`` → that coordinate (kind "reserve", or
    "residual" on the root joint); FX, FY, FZ → the pelvis translation along OpenSim ground x, y, z
    (pelvis_tx, _ty, _tz); MX, MY, MZ → the pelvis rotation whose axis is ground x, y, z at the zero
    pose (pelvis_list, pelvis_rotation, pelvis_tilt). CMC's FX..MZ are a PointActuator at a pelvis
    point and TorqueActuators about ground axes, not coordinate actuators: the mapping keeps each
    residual's own generalized force component but drops its cross terms (the moment of FX..FZ
    about the pelvis origin; MX, MY's components on the other pelvis rotations away from the zero
    pose) — small for CMC's residuals, and reported as approximate. Names in ``skip`` (muscles)
    and "time" are passed over; any other name raises a ModelError. ``loader``: the model being
    read (used through ``load_osim(path, actuators=names)``).
    """
    ld = loader
    coords = list(coords if coords is not None else ld.coordinates)
    out = []
    skip = set(skip) | {"time"}
    for n in names:
        if n in skip:
            continue
        if n.endswith("_reserve") and n[:-8] in coords:
            c = n[:-8]
        elif n in coords:
            c = n
        elif n in RESIDUAL_NAMES:
            kind, d = RESIDUAL_NAMES[n]
            root = ld.root_joint.child if ld.root_joint is not None else "pelvis"
            c = ld._root_axis(root, kind, d, None)
            out.append(CoordinateActuator(n, c, "residual", 1.0))
            continue
        else:
            raise ModelError(f"actuator {n!r}: not a muscle, not <coordinate>_reserve, not a "
                             "coordinate and not one of FX FY FZ MX MY MZ")
        out.append(CoordinateActuator(n, c, ld._kind(c), 1.0))
    return out


def actuators_from_xml(path, loader, coords) -> list[CoordinateActuator]:
    """CoordinateActuators from a CMC actuator file (``<ForceSet>`` of CoordinateActuator,
    PointActuator, TorqueActuator): CoordinateActuator → its coordinate; a global-direction
    PointActuator / global-axis TorqueActuator on the root body → the root coordinate along that
    axis (see :func:`actuators_from_names` for what this approximates)."""
    doc = _Doc(Path(path))
    fs = doc.root if doc.root.tag == "ForceSet" else doc.root.find("ForceSet")
    if fs is None or fs.find("objects") is None:
        raise doc.error(doc.root, "no <ForceSet><objects>")
    saved = loader.doc
    loader.doc = doc
    try:
        return [loader.actuator(f, coords) for f in fs.find("objects").children
                if f.tag in ("CoordinateActuator", "PointActuator", "TorqueActuator")]
    finally:
        loader.doc = saved


def load_actuators(spec, loader, coords) -> list[CoordinateActuator]:
    if isinstance(spec, (str, os.PathLike)):
        p = Path(spec)
        if p.suffix.lower() == ".xml":
            return actuators_from_xml(p, loader, coords)
        if p.suffix.lower() in (".sto", ".mot"):
            from .opensim_data import read_storage
            st = read_storage(p)
            muscles = {f.name for f in loader.model_node.iter() if f.find("GeometryPath") is not None
                       and f.name}
            return actuators_from_names(st.columns, loader, coords, skip=muscles)
        raise ModelError(f"{p}: actuators must be an actuator set .xml or an Actuation_force .sto")
    return actuators_from_names(list(spec), loader, coords)


def load_osim(path, actuators=None) -> OsimModel:
    """Read an OpenSim 4 ``.osim`` file (see the module docstring).

    actuators: optional CMC actuator set — a ``*_CMC_Actuators.xml``, an ``Actuation_force.sto``
    (its non-muscle columns) or a list of actuator names — added as CoordinateActuators.
    """
    return _Loader(Path(path)).build(actuators)


for _cls in (Constant, LinearFunction, SimmSpline, MultiplierFunction, _Clamped):
    _cls.stack = classmethod(_stack)  # batched evaluation (decomposition._FunctionBatch, CoordinateMap)
