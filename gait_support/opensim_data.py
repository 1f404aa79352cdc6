"""Read OpenSim data files: .mot/.sto storages, kinematics, CMC actuation, external loads (GRF).

Everything returned is SI and z-up (REP 103: x forward, y left, z up), in the model's coordinate
names: angles in radians, translations in metres, forces in N, torques in N m.

- :func:`read_storage`: any .mot/.sto. Header up to ``endheader`` (version 1: ``nRows``/``nColumns``;
  version 2: OpenSim 4 ``key=value`` lines; the older SIMM ``datarows``/``datacolumns``/``range``
  form), a tab-separated label line beginning with ``time``, then rows of numbers. Rejected with a
  one-line :class:`DataError` ``<file>:<line>:<column>: <problem>``: non-numbers, NaN/inf, a row
  with too few or too many values (truncated file), fewer or more rows than ``nRows``, time not
  strictly increasing, no rows.
- :func:`read_kinematics`: coordinates (IK ``.mot``, RRA/CMC ``Kinematics_q.sto``) → q, q̇, q̈.
  Degrees → radians for the model's rotational coordinates only, when the header says
  ``inDegrees=yes``. Derivatives by a smoothing spline (default: a 6 Hz equivalent cut-off, see
  :func:`smoothing_lambda`), or exactly from files that hold q̇ (and q̈).
- :func:`read_actuation`: CMC ``Actuation_force.sto`` → muscle forces by muscle name and
  actuator forces by the model's CoordinateActuator names (residuals FX..MZ and reserves; see
  :func:`gait_support.opensim_model.actuators_from_names` for the mapping).
- :func:`read_external_loads`: an ExternalLoads ``.xml`` and its GRF ``.mot`` → per ExternalForce:
  force, point (COP) and torque columns named by its identifiers, applied to its body, expressed in
  ground, rotated to z-up.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
from scipy.interpolate import make_interp_spline, make_smoothing_spline

from .errors import InputError
from .model import Model
from .opensim_model import GROUND_ROTATION, _Doc, rotational_coordinates, side_of

#: default smoothing of coordinates before differentiation (Hz; the usual IK filter in OpenSim)
DEFAULT_CUTOFF_HZ = 6.0


class DataError(InputError):
    """A data file is malformed; the message names the file, line and column."""


# --------------------------------------------------------------------------------------------
# Storage files
# --------------------------------------------------------------------------------------------
@dataclass
class Storage:
    """The contents of one .mot/.sto file."""
    path: str
    name: str
    header: dict
    version: int
    in_degrees: bool | None  # None: the header does not say
    times: np.ndarray  # (n,) s
    columns: tuple[str, ...]  # labels after "time"
    data: np.ndarray  # (n, len(columns))
    label_line: int = 0  # line number of the labels (1-based)

    def index(self, name: str) -> int:
        try:
            return self.columns.index(name)
        except ValueError:
            raise DataError(f"{self.path}:{self.label_line}: no column {name!r}") from None

    def column(self, name: str) -> np.ndarray:
        return self.data[:, self.index(name)]

    def select(self, names: Sequence[str]) -> np.ndarray:
        missing = [n for n in names if n not in self.columns]
        if missing:
            raise DataError(f"{self.path}:{self.label_line}: missing columns {missing[:6]}"
                            + (f" (+{len(missing) - 6} more)" if len(missing) > 6 else ""))
        return self.data[:, [self.columns.index(n) for n in names]]

    @property
    def rate(self) -> float:
        """Mean sample rate, Hz."""
        return (len(self.times) - 1) / (self.times[-1] - self.times[0]) if len(self.times) > 1 \
            else float("nan")


def _bool(text: str):
    t = text.strip().lower()
    if t in ("yes", "true", "1"):
        return True
    if t in ("no", "false", "0"):
        return False
    return None


def read_storage(path) -> Storage:
    """Read a .mot/.sto file (see the module docstring for what is accepted and rejected)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8", errors="strict")
    except UnicodeDecodeError as e:
        raise DataError(f"{p}: not UTF-8 text (byte {e.start})") from None
    except OSError as e:
        raise DataError(f"{p}: cannot read: {e.strerror}") from None
    lines = text.splitlines()
    end = next((i for i, ln in enumerate(lines) if ln.strip().lower() == "endheader"), None)
    if end is None:
        raise DataError(f"{p}:{len(lines)}: no 'endheader' line (not a .mot/.sto file, or truncated)")
    header: dict[str, str] = {}
    name = ""
    for i, ln in enumerate(lines[:end]):
        s = ln.strip()
        if not s:
            continue
        if "=" in s:
            k, v = s.split("=", 1)
            header[k.strip()] = v.strip()
        else:
            parts = s.split(None, 1)
            if parts[0] in ("datarows", "datacolumns", "range", "name") and len(parts) == 2:
                header[parts[0]] = parts[1].strip()
            elif i == 0:
                name = s
    name = header.get("name", name)

    def hint(key, *alts):
        for k in (key,) + alts:
            if k in header:
                v = header[k]
                try:
                    return int(v)
                except ValueError:
                    ln = next(i for i, x in enumerate(lines[:end]) if x.strip().startswith(k)) + 1
                    raise DataError(f"{p}:{ln}: {k}={v!r} is not an integer") from None
        return None

    version = hint("version") or 1
    n_rows, n_cols = hint("nRows", "datarows"), hint("nColumns", "datacolumns")
    dtype = header.get("DataType", "double")
    if dtype.lower() != "double":
        raise DataError(f"{p}: DataType={dtype}: only scalar (double) tables are supported")
    in_deg = _bool(header["inDegrees"]) if "inDegrees" in header else None

    # labels
    k = end + 1
    while k < len(lines) and not lines[k].strip():
        k += 1
    if k >= len(lines):
        raise DataError(f"{p}:{end + 1}: no column labels after endheader")
    raw = lines[k]
    labels = [x.strip() for x in (raw.split("\t") if "\t" in raw else raw.split())]
    while labels and not labels[-1]:
        labels.pop()
    label_line = k + 1
    if not labels or labels[0].lower() != "time":
        raise DataError(f"{p}:{label_line}:1: first column is {labels[0] if labels else ''!r}, "
                        "expected 'time'")
    if any(not x for x in labels):
        col = labels.index("") + 1
        raise DataError(f"{p}:{label_line}: empty label in column {col}")
    dup = sorted({x for x in labels if labels.count(x) > 1})
    if dup:
        raise DataError(f"{p}:{label_line}: repeated column labels {dup[:5]}")
    if n_cols is not None and n_cols != len(labels):
        raise DataError(f"{p}:{label_line}: {len(labels)} labels but nColumns={n_cols}")
    ncol = len(labels)

    rows, first_line = [], k + 2
    for li in range(k + 1, len(lines)):
        ln = lines[li]
        if not ln.strip():
            continue
        toks = ln.split()
        if len(toks) != ncol:
            what = "truncated row?" if len(toks) < ncol else "extra values"
            raise DataError(f"{p}:{li + 1}: {len(toks)} values, expected {ncol} ({what})")
        try:
            rows.append([float(t) for t in toks])
        except ValueError:
            for ci, t in enumerate(toks):
                try:
                    float(t)
                except ValueError:
                    col = _col_of(ln, ci)
                    raise DataError(f"{p}:{li + 1}:{col}: not a number {t[:20]!r} "
                                    f"(column {labels[ci]!r})") from None
        vals = rows[-1]
        if not all(math.isfinite(v) for v in vals):
            ci = next(j for j, v in enumerate(vals) if not math.isfinite(v))
            raise DataError(f"{p}:{li + 1}:{_col_of(ln, ci)}: {toks[ci]} in column "
                            f"{labels[ci]!r} (NaN or inf not allowed)")
        if len(rows) > 1 and not vals[0] > rows[-2][0]:
            raise DataError(f"{p}:{li + 1}:{_col_of(ln, 0)}: time {vals[0]!r} does not increase "
                            f"(previous {rows[-2][0]!r})")
    if not rows:
        raise DataError(f"{p}:{first_line}: no data rows")
    if n_rows is not None and n_rows != len(rows):
        raise DataError(f"{p}:{len(lines)}: {len(rows)} data rows but nRows={n_rows}"
                        + (" (truncated file)" if len(rows) < n_rows else ""))
    a = np.array(rows, dtype=float)
    return Storage(path=str(p), name=name, header=header, version=version, in_degrees=in_deg,
                   times=a[:, 0].copy(), columns=tuple(labels[1:]), data=a[:, 1:].copy(),
                   label_line=label_line)


def _col_of(line: str, index: int) -> int:
    """1-based character column of the index-th whitespace-separated token of line."""
    m = list(re.finditer(r"\S+", line))
    return m[index].start() + 1 if index < len(m) else len(line) + 1


# --------------------------------------------------------------------------------------------
# Coordinates: q, q̇, q̈
# --------------------------------------------------------------------------------------------
def coordinate_column(label: str, coordinates) -> tuple[str, str] | None:
    """(coordinate, 'value'|'speed') for a column label: ``hip_flexion_r``, ``hip_flexion_r_u``
    (3.x states), ``/jointset/hip_r/hip_flexion_r/value`` or ``.../speed`` (4.x states)."""
    cs = set(coordinates)
    if label in cs:
        return label, "value"
    if label.startswith("/"):
        parts = label.strip("/").split("/")
        if len(parts) >= 2 and parts[-2] in cs and parts[-1] in ("value", "speed"):
            return parts[-2], parts[-1]
    if label.endswith("_u") and label[:-2] in cs:
        return label[:-2], "speed"
    return None


def smoothing_lambda(times: np.ndarray, cutoff_hz: float) -> float:
    """λ of scipy's ``make_smoothing_spline`` equivalent to a cut-off frequency.

    The spline minimizes Σ (y_i − f(t_i))² + λ ∫ f''² dt; for samples h apart its transfer function
    is H(ω) = 1 / (1 + λ h ω⁴) (zero phase), which is ½ at ω_c = 2π f_c for λ = 1 / (h ω_c⁴):
    the magnitude of a zero-lag (forward-backward) 2nd-order Butterworth filter at the same cut-off.
    """
    h = float(np.median(np.diff(times)))
    wc = 2.0 * math.pi * float(cutoff_hz)
    return 1.0 / (h * wc ** 4)


@dataclass
class Kinematics:
    """q, q̇, q̈ (n × ncoord) in the model's coordinate order, radians / metres, s⁻¹, s⁻²."""
    times: np.ndarray
    names: tuple[str, ...]
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    source: str = ""
    method: str = ""  # how q̇, q̈ were obtained
    q_raw: np.ndarray | None = None  # the file's values (radians), before smoothing
    _splines: list = field(default_factory=list, repr=False)  # per coordinate: (f, fd, fdd)

    def at(self, times) -> "Kinematics":
        """The same kinematics at other times (within the file's range), from the splines."""
        t = np.atleast_1d(np.asarray(times, float))
        lo, hi = self.times[0], self.times[-1]
        bad = (t < lo - 1e-9) | (t > hi + 1e-9)
        if bad.any():
            raise DataError(f"{self.source}: time {t[bad][0]:.6g} outside {lo:.6g}..{hi:.6g}")
        q = np.column_stack([s[0](t) for s in self._splines])
        qd = np.column_stack([s[1](t) for s in self._splines])
        qdd = np.column_stack([s[2](t) for s in self._splines])
        return Kinematics(t, self.names, q, qd, qdd, self.source, self.method, None, self._splines)

    def index(self, name: str) -> int:
        return self.names.index(name)


def _model_columns(st: Storage, model: Model, want: str = "value"):
    found: dict[str, int] = {}
    for j, lab in enumerate(st.columns):
        cc = coordinate_column(lab, model.coordinates)
        if cc is not None and cc[1] == want and cc[0] not in found:
            found[cc[0]] = j
    missing = [c for c in model.coordinates if c not in found]
    if missing:
        raise DataError(f"{st.path}:{st.label_line}: missing coordinate columns {missing[:6]}"
                        + (f" (+{len(missing) - 6} more)" if len(missing) > 6 else ""))
    a = st.data[:, [found[c] for c in model.coordinates]].copy()
    if st.in_degrees:
        rot = set(rotational_coordinates(model))
        for i, c in enumerate(model.coordinates):
            if c in rot:
                a[:, i] *= math.pi / 180.0
    return a


def read_kinematics(path, model: Model, speeds=None, accelerations=None,
                    cutoff_hz: float | None = DEFAULT_CUTOFF_HZ, lam: float | None = None
                    ) -> Kinematics:
    """q, q̇, q̈ of the model's coordinates from a coordinates file (and optional speed /
    acceleration files with the same times, e.g. CMC ``Kinematics_u`` / ``Kinematics_dudt``).

    Without ``speeds``: each coordinate is fitted with a cubic smoothing spline
    (``scipy.interpolate.make_smoothing_spline``) of penalty ``lam``, by default the one that
    matches a ``cutoff_hz`` low-pass (6 Hz; :func:`smoothing_lambda`); ``cutoff_hz=None`` and
    ``lam=None`` picks λ by generalized cross-validation per coordinate. q, q̇, q̈ are the spline
    and its derivatives (q is smoothed too, so that the three agree); ``q_raw`` keeps the file's.
    With ``speeds``: q and q̇ are the files' values; q̈ is the exact derivative of the interpolating
    cubic spline through q̇ (or ``accelerations``' values when given). The header's
    ``inDegrees=yes`` converts rotational coordinates (and their speeds/accelerations) to radians;
    a header that does not say is read as radians (OpenSim's default).
    """
    st = read_storage(path)
    t = st.times
    q_raw = _model_columns(st, model, "value")
    if len(t) < 5:
        raise DataError(f"{st.path}: {len(t)} rows; at least 5 are needed to differentiate")
    splines = []
    if speeds is None:
        if lam is None and cutoff_hz is not None:
            lam = smoothing_lambda(t, cutoff_hz)
        q = np.empty_like(q_raw)
        qd = np.empty_like(q_raw)
        qdd = np.empty_like(q_raw)
        for i in range(q_raw.shape[1]):
            s = make_smoothing_spline(t, q_raw[:, i], lam=lam)
            d1, d2 = s.derivative(1), s.derivative(2)
            q[:, i], qd[:, i], qdd[:, i] = s(t), d1(t), d2(t)
            splines.append((s, d1, d2))
        method = (f"smoothing spline, lambda={lam:.3g}" + (f" (~{cutoff_hz:g} Hz)" if cutoff_hz
                                                            and lam is not None else "")
                  if lam is not None else "smoothing spline, GCV")
        return Kinematics(t, model.coordinates, q, qd, qdd, st.path, method, q_raw, splines)
    su = read_storage(speeds)
    _same_times(st, su)
    has_speed = any((cc := coordinate_column(lab, model.coordinates)) is not None
                    and cc[1] == "speed" for lab in su.columns)
    qd = _model_columns(su, model, "speed" if has_speed else "value")
    if accelerations is not None:
        sa = read_storage(accelerations)
        _same_times(st, sa)
        qdd = _model_columns(sa, model, "value")
        method = "from files (q, u, udot)"
    else:
        qdd = np.empty_like(qd)
        method = "from files (q, u); udot = derivative of the cubic spline through u"
    for i in range(q_raw.shape[1]):
        sq = make_interp_spline(t, q_raw[:, i], k=3)
        su_ = make_interp_spline(t, qd[:, i], k=3)
        sdd = su_.derivative(1)
        if accelerations is None:
            qdd[:, i] = sdd(t)
        else:
            sdd = make_interp_spline(t, qdd[:, i], k=3)
        splines.append((sq, su_, sdd))
    return Kinematics(t, model.coordinates, q_raw.copy(), qd, qdd, st.path, method, q_raw, splines)


def _same_times(a: Storage, b: Storage):
    if len(a.times) != len(b.times) or np.max(np.abs(a.times - b.times)) > 1e-9:
        raise DataError(f"{b.path}: times differ from {a.path} ({len(b.times)} vs {len(a.times)} "
                        "rows)")


# --------------------------------------------------------------------------------------------
# CMC actuation
# --------------------------------------------------------------------------------------------
@dataclass
class Actuation:
    """Muscle and actuator forces over time (N, or N m for torque actuators)."""
    times: np.ndarray
    muscle_names: tuple[str, ...]
    muscle_forces: np.ndarray  # (n, len(muscle_names))
    actuator_names: tuple[str, ...]
    actuator_forces: np.ndarray  # (n, len(actuator_names))
    source: str = ""

    def at(self, times) -> "Actuation":
        """Linear interpolation to other times (within the file's range)."""
        t = np.atleast_1d(np.asarray(times, float))
        lo, hi = self.times[0], self.times[-1]
        bad = (t < lo - 1e-9) | (t > hi + 1e-9)
        if bad.any():
            raise DataError(f"{self.source}: time {t[bad][0]:.6g} outside {lo:.6g}..{hi:.6g}")

        def interp(a):
            return np.column_stack([np.interp(t, self.times, a[:, j]) for j in range(a.shape[1])]) \
                if a.shape[1] else np.zeros((len(t), 0))
        return Actuation(t, self.muscle_names, interp(self.muscle_forces), self.actuator_names,
                         interp(self.actuator_forces), self.source)


def read_actuation(path, model: Model) -> Actuation:
    """Forces from a CMC ``Actuation_force.sto``: columns named as the model's muscles, and as its
    actuators (load the model with ``load_osim(osim, actuators=<this file>)`` to have one
    CoordinateActuator per residual/reserve column). Any other column raises a DataError."""
    st = read_storage(path)
    mi, ai = set(model.muscle_names), set(model.actuator_names)
    unknown = [c for c in st.columns if c not in mi and c not in ai]
    if unknown:
        raise DataError(f"{st.path}:{st.label_line}: columns that are neither muscles nor actuators "
                        f"of model {model.name}: {unknown[:6]}"
                        + (f" (+{len(unknown) - 6} more)" if len(unknown) > 6 else "")
                        + " (load the model with actuators=this file)")
    mus = tuple(c for c in st.columns if c in mi)
    act = tuple(c for c in st.columns if c in ai)
    return Actuation(st.times, mus, st.select(mus), act, st.select(act), st.path)


# --------------------------------------------------------------------------------------------
# External loads (ground reaction forces)
# --------------------------------------------------------------------------------------------
@dataclass
class ExternalForceData:
    """One ExternalForce over time, z-up ground frame: force (N), point of application (m),
    torque (N m)."""
    name: str
    body: str
    foot: str  # "r" | "l" | "" from the body's suffix
    force: np.ndarray  # (n, 3)
    point: np.ndarray  # (n, 3)
    torque: np.ndarray  # (n, 3)
    columns: tuple[str, ...] = ()  # the file's columns used: force xyz, point xyz, torque xyz

    def events(self, times: np.ndarray, threshold: float = 15.0) -> list[tuple[float, str]]:
        """Contact on/off: ("HS", t) where the vertical force rises through ``threshold`` (N),
        ("TO", t) where it falls through it; t interpolated linearly between samples."""
        fz = self.force[:, 2]
        above = fz > threshold
        out = []
        for i in np.nonzero(above[1:] != above[:-1])[0]:
            t0, t1, f0, f1 = times[i], times[i + 1], fz[i], fz[i + 1]
            t = t0 + (threshold - f0) * (t1 - t0) / (f1 - f0)
            out.append((float(t), "HS" if above[i + 1] else "TO"))
        return out


@dataclass
class ExternalLoads:
    times: np.ndarray
    forces: list[ExternalForceData]
    source: str = ""
    data_source: str = ""

    def foot(self, side: str) -> ExternalForceData:
        hits = [f for f in self.forces if f.foot == side]
        if len(hits) != 1:
            raise DataError(f"{self.source}: {len(hits)} external forces on foot {side!r}")
        return hits[0]

    def by_body(self, body: str) -> ExternalForceData:
        hits = [f for f in self.forces if f.body == body]
        if len(hits) != 1:
            raise DataError(f"{self.source}: {len(hits)} external forces on body {body!r}")
        return hits[0]

    def at(self, times) -> "ExternalLoads":
        """Linear interpolation to other times (within the file's range)."""
        t = np.atleast_1d(np.asarray(times, float))
        lo, hi = self.times[0], self.times[-1]
        bad = (t < lo - 1e-9) | (t > hi + 1e-9)
        if bad.any():
            raise DataError(f"{self.data_source}: time {t[bad][0]:.6g} outside {lo:.6g}..{hi:.6g}")

        def ip(a):
            return np.column_stack([np.interp(t, self.times, a[:, j]) for j in range(3)])
        return ExternalLoads(t, [ExternalForceData(f.name, f.body, f.foot, ip(f.force),
                                                   ip(f.point), ip(f.torque), f.columns)
                                 for f in self.forces], self.source, self.data_source)


def read_external_loads(path, data_path=None) -> ExternalLoads:
    """An ExternalLoads ``.xml`` (OpenSim 3.x or 4.x) and the storage it names in ``<datafile>``
    (relative to the xml, or ``data_path``). Each enabled ExternalForce needs ``applied_to_body``,
    ``force_identifier``, and (optional) ``point_identifier`` / ``torque_identifier``: the columns
    are the identifier + x, y, z. Force and point must be expressed in ground (else DataError);
    a missing point is the body origin — refused here, since the body's pose is not known."""
    doc = _Doc(Path(path), error_class=DataError)
    root = doc.root
    el = root if root.tag == "ExternalLoads" else root.find("ExternalLoads")
    if el is None:
        raise doc.error(root, "no <ExternalLoads>")
    objs = el.find("objects")
    if objs is None:
        raise doc.error(el, "missing <objects>")
    if data_path is None:
        df = el.find("datafile")
        if df is None or not df.text:
            raise doc.error(el, "missing <datafile> (or pass data_path)")
        data_path = Path(path).parent / df.text.strip()
    st = read_storage(data_path)
    forces = []
    R = GROUND_ROTATION

    def text(node, tag, required=True, default=""):
        c = node.find(tag)
        if c is None or not c.text:
            if required:
                raise doc.error(node, f"missing <{tag}>")
            return default
        return c.text.strip()

    def cols(node, ident):
        names = [ident + a for a in "xyz"]
        missing = [c for c in names if c not in st.columns]
        if missing:
            raise DataError(f"{st.path}:{st.label_line}: no columns {missing} for "
                            f"{node.tag} {node.name!r} ({doc.path}:{node.line})")
        return names, st.select(names) @ R.T

    for f in objs.children:
        if f.tag != "ExternalForce":
            raise doc.error(f, f"unsupported <{f.tag}> (only ExternalForce)")
        if _bool(text(f, "isDisabled", False, "false")) or \
                _bool(text(f, "appliesForce", False, "true")) is False:
            continue
        body = text(f, "applied_to_body").split("/")[-1]
        for tag in ("force_expressed_in_body", "point_expressed_in_body"):
            frame = text(f, tag, False, "ground").split("/")[-1]
            if frame != "ground":
                raise doc.error(f.find(tag), f"{tag}={frame}: only ground is supported")
        fid = text(f, "force_identifier")
        pid = text(f, "point_identifier", False)
        tid = text(f, "torque_identifier", False)
        fn, F = cols(f, fid)
        if not pid:
            raise doc.error(f, "missing <point_identifier> (forces at the body origin are not "
                               "supported)")
        pn, P = cols(f, pid)
        if tid:
            tn, M = cols(f, tid)
        else:
            tn, M = [], np.zeros_like(F)
        forces.append(ExternalForceData(f.name or body, body, side_of(body), F, P, M,
                                        tuple(fn + pn + tn)))
    if not forces:
        raise doc.error(objs, "no enabled ExternalForce")
    return ExternalLoads(st.times, forces, str(path), st.path)
