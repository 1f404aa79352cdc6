"""Message schemas and conversions between the core types and gait_support_msgs (no rclpy import).

* :func:`schema_text` gives the ``ros2msg`` schema of a message type with all its dependent
  definitions, as rosbag2 writes it into MCAP (the .msg text, then for each dependency a line of 80
  ``=``, ``MSG: pkg/Type`` and its .msg text). The .msg files are read from ``msg_defs/msg`` next to
  the package (a checkout), else from the installed ``share/gait_support_msgs/msg``.
* ``*_to_fields`` turn core objects into plain dicts (field name -> value, nested messages as dicts,
  ``float64[]`` as ``array.array('d')``) that mcap_ros2 encodes and :func:`fill_ros_msg` copies into an
  rclpy message.
* ``*_from_msg`` read either an rclpy message or an mcap_ros2-decoded object (attribute access; a
  plain dict of fields works too).

Stamps: a header stamp is ``sec``/``nanosec``; in the core types it is ``stamp_ns`` (int ns, None when
unknown; None is written as 0).
"""
from __future__ import annotations

import array
import json
import math
import os
import re
import struct
import sys
import warnings
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from types import SimpleNamespace
from typing import TYPE_CHECKING

import numpy as np

from .state import GaitState

if TYPE_CHECKING:  # decomposition imports Pinocchio and SciPy (~0.3 s): only when a Layout is built
    from .decomposition import FrameResult, Layout

MSG_PACKAGE = "gait_support_msgs"
FRAME_ID = "ground"
SEPARATOR = "=" * 80

PRIMITIVES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
    "uint32", "int64", "uint64", "string", "wstring",
})

# The two standard definitions every stamped message depends on, used when no installed copy is
# found (their text is fixed by ROS; comments dropped).
_BUILTIN_TEXT = {
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id\n",
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec\n",
}


class MessageDefinitionError(LookupError):
    """A message definition (.msg file) could not be found or parsed."""


# --------------------------------------------------------------------------------------------
# Names and definition files
# --------------------------------------------------------------------------------------------
def normalize_type(msgtype: str) -> str:
    """``pkg/Type`` or ``pkg/msg/Type`` -> ``pkg/msg/Type``."""
    parts = msgtype.strip().split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    if len(parts) == 3 and parts[1] == "msg":
        return msgtype.strip()
    raise MessageDefinitionError(f"not a message type name: {msgtype!r}")


def short_type(msgtype: str) -> str:
    """``pkg/msg/Type`` or ``pkg/Type`` -> ``pkg/Type`` (the form of ``MSG:`` lines)."""
    pkg, _, name = normalize_type(msgtype).split("/")
    return f"{pkg}/{name}"


def _msg_dirs(package: str) -> list[Path]:
    dirs = []
    if package == MSG_PACKAGE:
        dirs.append(Path(__file__).resolve().parent.parent / "msg_defs" / "msg")
    prefixes = [Path(sys.prefix)]
    prefixes += [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    dirs += [p / "share" / package / "msg" for p in prefixes]
    return dirs


@lru_cache(maxsize=None)
def msg_file(msgtype: str) -> Path | None:
    """The .msg file of a type, or None."""
    pkg, _, name = normalize_type(msgtype).split("/")
    for d in _msg_dirs(pkg):
        f = d / f"{name}.msg"
        if f.is_file():
            return f
    return None


@lru_cache(maxsize=None)
def msg_text(msgtype: str) -> str:
    """The text of a type's .msg file (std_msgs/Header and builtin_interfaces/Time built in)."""
    f = msg_file(msgtype)
    if f is not None:
        return f.read_text()
    short = short_type(msgtype)
    if short in _BUILTIN_TEXT:
        return _BUILTIN_TEXT[short]
    pkg = short.split("/")[0]
    raise MessageDefinitionError(
        f"definition of {msgtype} not found; looked in: "
        + ", ".join(str(d) for d in _msg_dirs(pkg)))


_FIELD = re.compile(r"^\s*([A-Za-z][\w/]*(?:<=\d+)?)(\[[^\]]*\])?\s+([A-Za-z]\w*)(\s*=.*|\s+.*)?$")


def field_types(text: str, package: str) -> list[str]:
    """The complex (non-primitive) field types of a .msg text, as ``pkg/Type``, in order."""
    out = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        m = _FIELD.match(line)
        if not m:
            raise MessageDefinitionError(f"cannot parse message field line {line!r}")
        base = m.group(1)
        base = re.sub(r"<=\d+$", "", base)  # bounded strings: string<=10
        if base in PRIMITIVES:
            continue
        if base == "Header":
            base = "std_msgs/Header"
        if "/" not in base:
            base = f"{package}/{base}"
        out.append(short_type(base))
    return out


@lru_cache(maxsize=None)
def dependencies(msgtype: str) -> tuple[str, ...]:
    """All types a type depends on (``pkg/Type``), depth first in order of first use."""
    seen: list[str] = []

    def visit(t: str):
        pkg = t.split("/")[0]
        for dep in field_types(msg_text(t), pkg):
            if dep not in seen:
                seen.append(dep)
                visit(dep)

    visit(short_type(msgtype))
    return tuple(seen)


@lru_cache(maxsize=None)
def schema_text(msgtype: str) -> str:
    """The ros2msg schema of ``msgtype`` with its dependent definitions (rosbag2's MCAP layout)."""
    parts = [msg_text(msgtype).rstrip("\n")]
    for dep in dependencies(msgtype):
        parts.append(f"{SEPARATOR}\nMSG: {dep}\n{msg_text(dep).rstrip(chr(10))}")
    return "\n".join(parts) + "\n"


@lru_cache(maxsize=None)
def type_hash(msgtype: str) -> str | None:
    """The RIHS01 type hash from the installed type description (.json), or None if not built."""
    pkg, _, name = normalize_type(msgtype).split("/")
    prefixes = [Path(sys.prefix)]
    prefixes += [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    for p in prefixes:
        f = p / "share" / pkg / "msg" / f"{name}.json"
        if f.is_file():
            try:
                for h in json.loads(f.read_text()).get("type_hashes", []):
                    if h.get("type_name") == normalize_type(msgtype):
                        return h.get("hash_string")
            except (ValueError, OSError):
                return None
    return None


# --------------------------------------------------------------------------------------------
# Small helpers
# --------------------------------------------------------------------------------------------
def _darr(x) -> array.array:
    """float64[] field value: array.array('d') (accepted by rclpy without a per-element check)."""
    a = np.ascontiguousarray(x, dtype=np.float64).reshape(-1)
    out = array.array("d")
    out.frombytes(a.tobytes())
    return out


def _vec3(x) -> list:
    return [float(v) for v in np.asarray(x, dtype=float).reshape(3)]


def stamp_fields(stamp_ns: int | None) -> dict:
    ns = int(stamp_ns or 0)
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def header_fields(stamp_ns: int | None, frame_id: str = FRAME_ID) -> dict:
    return {"stamp": stamp_fields(stamp_ns), "frame_id": frame_id}


def _wrap(msg):
    """Attribute access for a dict of fields (nested dicts too); other objects unchanged."""
    if isinstance(msg, dict):
        return SimpleNamespace(**{k: _wrap(v) for k, v in msg.items()})
    if isinstance(msg, list) and msg and isinstance(msg[0], dict):
        return [_wrap(v) for v in msg]
    return msg


def stamp_ns_of(msg) -> int:
    """ns of a message's ``header.stamp``."""
    st = _wrap(msg).header.stamp
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


def _f64(x) -> np.ndarray:
    if isinstance(x, array.array) and x.typecode == "d":
        return np.frombuffer(x, dtype=np.float64).copy()
    return np.asarray(x, dtype=np.float64).reshape(-1)


def _strs(x) -> tuple[str, ...]:
    return tuple(str(s) for s in x)


# --------------------------------------------------------------------------------------------
# GaitState
# --------------------------------------------------------------------------------------------
def state_to_fields(st: GaitState, stamp_ns: int | None = None) -> dict:
    """Fields of a gait_support_msgs/GaitState from a GaitState (stamp: argument, else st.stamp_ns)."""
    nc = len(st.contact_names)
    feet = st.contact_feet if st.contact_feet else ("",) * nc
    cp = np.asarray(st.contact_positions, dtype=float).reshape(-1, 3)
    cf = np.asarray(st.contact_forces, dtype=float).reshape(-1, 3)
    contacts = [{"name": st.contact_names[i], "foot": feet[i],
                 "position": cp[i].tolist(), "force": cf[i].tolist()} for i in range(nc)]
    nf = len(st.foot_names)
    bodies = st.foot_bodies if st.foot_bodies else ("",) * nf
    ff = np.asarray(st.foot_forces, dtype=float).reshape(-1, 3)
    fc = np.asarray(st.foot_cops, dtype=float).reshape(-1, 3)
    ft = np.asarray(st.foot_torques, dtype=float).reshape(-1, 3)
    loads = [{"foot": st.foot_names[i], "body": bodies[i], "force": ff[i].tolist(),
              "center_of_pressure": fc[i].tolist(), "free_torque": ft[i].tolist()}
             for i in range(nf)]
    return {
        "header": header_fields(st.stamp_ns if stamp_ns is None else stamp_ns),
        "trial_time": float(st.time),
        "model": str(st.model),
        "body_weight": float(st.body_weight),
        "coordinate_names": list(st.coordinate_names),
        "q": _darr(st.q),
        "qd": _darr(st.qd),
        "qdd": _darr(st.qdd),
        "muscle_names": list(st.muscle_names),
        "muscle_forces": _darr(st.muscle_forces),
        "actuator_names": list(st.actuator_names),
        "actuator_forces": _darr(st.actuator_forces),
        "contact_points": contacts,
        "foot_loads": loads,
    }


def _rows3(items, attr) -> np.ndarray:
    if not items:
        return np.zeros((0, 3))
    return np.array([np.asarray(getattr(it, attr), dtype=float).reshape(3) for it in items])


def state_from_msg(msg) -> GaitState:
    """A GaitState from a GaitState message (rclpy, mcap_ros2-decoded or a dict of fields)."""
    m = _wrap(msg)
    cps = list(m.contact_points)
    fls = list(m.foot_loads)
    feet = tuple(str(c.foot) for c in cps)
    bodies = tuple(str(f.body) for f in fls)
    return GaitState(
        time=float(m.trial_time),
        coordinate_names=_strs(m.coordinate_names),
        q=_f64(m.q), qd=_f64(m.qd), qdd=_f64(m.qdd),
        muscle_names=_strs(m.muscle_names), muscle_forces=_f64(m.muscle_forces),
        actuator_names=_strs(m.actuator_names), actuator_forces=_f64(m.actuator_forces),
        contact_names=tuple(str(c.name) for c in cps),
        contact_feet=feet if any(feet) else (),
        contact_positions=_rows3(cps, "position"),
        contact_forces=_rows3(cps, "force"),
        foot_names=tuple(str(f.foot) for f in fls),
        foot_bodies=bodies if any(bodies) else (),
        foot_forces=_rows3(fls, "force"),
        foot_cops=_rows3(fls, "center_of_pressure"),
        foot_torques=_rows3(fls, "free_torque"),
        model=str(m.model),
        body_weight=float(m.body_weight),
        stamp_ns=stamp_ns_of(m),
    )


# --------------------------------------------------------------------------------------------
# SupportLayout
# --------------------------------------------------------------------------------------------
def layout_to_fields(layout: Layout, stamp_ns: int | None = None) -> dict:
    """Fields of a gait_support_msgs/SupportLayout."""
    return {
        "header": header_fields(stamp_ns),
        "layout_id": int(layout.layout_id),
        "model": str(layout.model),
        "body_weight": float(layout.body_weight),
        "names": list(layout.names),
        "kinds": list(layout.kinds),
        "groups": list(layout.groups),
        "sides": list(layout.sides),
    }


class LayoutMismatch(ValueError):
    """A SupportLayout message's layout_id does not match its names, kinds, groups and sides."""


def layout_from_msg(msg, check: bool = True) -> Layout:
    """A Layout from a SupportLayout message; ``check``: raise LayoutMismatch if the id disagrees."""
    from .decomposition import Layout

    m = _wrap(msg)
    lay = Layout(model=str(m.model), body_weight=float(m.body_weight), names=_strs(m.names),
                 kinds=_strs(m.kinds), groups=_strs(m.groups), sides=_strs(m.sides))
    if check and int(m.layout_id) != lay.layout_id:
        raise LayoutMismatch(f"SupportLayout layout_id {int(m.layout_id)} does not match its "
                             f"contents (CRC-32 {lay.layout_id})")
    return lay


# --------------------------------------------------------------------------------------------
# SupportContributions
# --------------------------------------------------------------------------------------------
def contributions_to_fields(res: FrameResult, stamp_ns: int | None = None) -> dict:
    """Fields of a gait_support_msgs/SupportContributions (stamp: argument, else res.stamp_ns)."""
    total = res.total
    measured = res.measured
    bw = res.layout.body_weight
    err = float(np.max(np.abs(total - measured)))
    return {
        "header": header_fields(res.stamp_ns if stamp_ns is None else stamp_ns),
        "trial_time": float(res.time),
        "layout_id": int(res.layout.layout_id),
        "fz_right": _darr(res.fz_right),
        "fz_left": _darr(res.fz_left),
        "fz_total": _darr(res.fz_total),
        "com_az": _darr(res.com_az),
        "fz_per_newton": _darr(res.fz_per_newton),
        "total_fz_right": float(total[0]),
        "total_fz_left": float(total[1]),
        "total_fz_total": float(total[2]),
        "measured_fz_right": float(measured[0]),
        "measured_fz_left": float(measured[1]),
        "measured_fz_total": float(measured[2]),
        "closure_error": err,
        "closure_error_bw": err / bw if bw and math.isfinite(bw) else float("nan"),
        "enforced_points": list(res.enforced_points),
        "events": list(res.events),
        "status": int(res.status),
    }


@dataclass
class SupportFrame:
    """A decoded SupportContributions: the message's fields (same names), arrays as numpy.

    ``layout`` is the Layout with ``layout_id`` when it is known (see bag.read_support).
    """
    stamp_ns: int
    trial_time: float
    layout_id: int
    fz_right: np.ndarray
    fz_left: np.ndarray
    fz_total: np.ndarray
    com_az: np.ndarray
    fz_per_newton: np.ndarray
    total_fz_right: float
    total_fz_left: float
    total_fz_total: float
    measured_fz_right: float
    measured_fz_left: float
    measured_fz_total: float
    closure_error: float
    closure_error_bw: float
    enforced_points: tuple[str, ...] = ()
    events: tuple[str, ...] = ()
    status: int = 0
    layout: Layout | None = field(default=None, repr=False)

    @property
    def time(self) -> float:
        return self.trial_time

    def by_group(self, values: np.ndarray | None = None, side: str | None = None) -> dict:
        """Sum ``values`` (default fz_total) by the layout's groups, optionally one side only."""
        if self.layout is None:
            raise ValueError("SupportFrame.by_group needs its layout")
        return self.layout.sums_by_group(self.fz_total if values is None else values, side)


def contributions_from_msg(msg, layout: Layout | None = None) -> SupportFrame:
    """A SupportFrame from a SupportContributions message; checks array lengths against ``layout``."""
    m = _wrap(msg)
    fr = SupportFrame(
        stamp_ns=stamp_ns_of(m), trial_time=float(m.trial_time), layout_id=int(m.layout_id),
        fz_right=_f64(m.fz_right), fz_left=_f64(m.fz_left), fz_total=_f64(m.fz_total),
        com_az=_f64(m.com_az), fz_per_newton=_f64(m.fz_per_newton),
        total_fz_right=float(m.total_fz_right), total_fz_left=float(m.total_fz_left),
        total_fz_total=float(m.total_fz_total),
        measured_fz_right=float(m.measured_fz_right), measured_fz_left=float(m.measured_fz_left),
        measured_fz_total=float(m.measured_fz_total),
        closure_error=float(m.closure_error), closure_error_bw=float(m.closure_error_bw),
        enforced_points=_strs(m.enforced_points), events=_strs(m.events), status=int(m.status),
        layout=layout,
    )
    if layout is not None:
        if fr.layout_id != layout.layout_id:
            raise LayoutMismatch(f"SupportContributions uses layout {fr.layout_id}, "
                                 f"given layout is {layout.layout_id}")
        k = len(layout.names)
        for name in ("fz_right", "fz_left", "fz_total", "com_az", "fz_per_newton"):
            if len(getattr(fr, name)) != k:
                raise LayoutMismatch(f"SupportContributions.{name}: {len(getattr(fr, name))} "
                                     f"values for {k} contributors")
    return fr


# --------------------------------------------------------------------------------------------
# rclpy messages
# --------------------------------------------------------------------------------------------
def fill_ros_msg(msg, fields: dict):
    """Set an rclpy message from a dict of fields (nested messages from nested dicts); returns msg.

    ``float64[]`` fields take ``array.array('d')`` (numpy or lists are converted), fixed
    ``float64[N]`` take numpy arrays; lists of dicts become lists of the field's message class.
    """
    plan = _fill_plan(type(msg))
    for name, value in fields.items():
        step = plan.get(name)
        if step is None:
            raise AttributeError(f"{type(msg).__name__} has no field {name!r}")
        kind, cls = step
        if kind == _PLAIN:
            setattr(msg, name, value)
        elif kind == _DSEQ:
            setattr(msg, name, value if isinstance(value, array.array) else _darr(value))
        elif kind == _MSGSEQ:
            setattr(msg, name, [fill_ros_msg(cls(), v) for v in value])
        elif kind == _DARR:
            setattr(msg, name, value if isinstance(value, np.ndarray)
                    else np.asarray(value, dtype=np.float64))
        else:  # _MSG
            if isinstance(value, dict):
                fill_ros_msg(getattr(msg, name), value)
            else:
                setattr(msg, name, value)
    return msg


_PLAIN, _DSEQ, _MSGSEQ, _DARR, _MSG = range(5)


@lru_cache(maxsize=None)
def _fill_plan(cls) -> dict:
    """field name -> (kind, nested class) for an rclpy message class."""
    plan = {}
    for name, ftype in cls.get_fields_and_field_types().items():
        if ftype.startswith("sequence<"):
            inner = ftype[len("sequence<"):-1].split(",")[0]
            if "/" in inner:
                plan[name] = (_MSGSEQ, _ros_class(inner))
            elif inner == "double":
                plan[name] = (_DSEQ, None)
            else:
                plan[name] = (_PLAIN, None)
        elif ftype.startswith("double["):
            plan[name] = (_DARR, None)
        elif "/" in ftype and "[" not in ftype:
            plan[name] = (_MSG, None)
        else:
            plan[name] = (_PLAIN, None)
    return plan


@lru_cache(maxsize=None)
def _ros_class(type_name: str):
    """rclpy message class from ``pkg/Type`` (as get_fields_and_field_types names it)."""
    import importlib

    pkg, name = type_name.split("/")[0], type_name.split("/")[-1]
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def ros_class(msgtype: str):
    """The rclpy message class of ``pkg/msg/Type`` (imports the generated package, not rclpy)."""
    return _ros_class(short_type(msgtype))


# --------------------------------------------------------------------------------------------
# CDR fast paths for the nodes (little-endian CDR as Fast DDS writes it for ROS 2)
# --------------------------------------------------------------------------------------------
# A node at 1 kHz cannot afford rclpy's message objects: turning a GaitState's CDR bytes into
# Python objects (10 ContactPoint messages, ~110 strings) and back into a GaitState costs more
# than a third of a frame. The states of one stream differ only in their numbers, so the bytes of
# every other field (names, lengths, strings: the "skeleton") are the same from state to state.
# GaitStateCdr parses a stream's first state once, remembers its skeleton and where each float64
# is, and decodes the next states of that layout with one gather; SupportCdr writes a
# SupportContributions from a FrameResult into a pre-built buffer. Both are checked against the
# full decoder (the caller's ``verify``) before they are trusted, and give way to it (None) on
# anything they do not recognize.

CDR_LE = b"\x00\x01"  # encapsulation kind: plain CDR, little endian
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
# the fast decoder's v·v of values near the float range's end overflows to inf, which its check
# wants (then per value): quietly
warnings.filterwarnings("ignore", "overflow encountered in matmul", RuntimeWarning, __name__)
_F64S = struct.Struct("<d")
_TOTALS = struct.Struct("<8d")


class _CdrWalk:
    """A forward reader of little-endian CDR (offsets from the end of the 4-byte encapsulation
    header) that notes which byte ranges are skeleton (lengths, string bytes) and where every
    float64 is."""

    def __init__(self, data):
        self.mv = memoryview(data)[4:]
        self.o = 0
        self.skel: list[tuple[int, int]] = []
        self.dbl: list[int] = []  # offsets of float64 values, in field order

    def _align(self, n):
        self.o += (-self.o) % n

    def u32(self, skel=True) -> int:
        self._align(4)
        if self.o + 4 > len(self.mv):
            raise ValueError("CDR: truncated")
        v = _U32.unpack_from(self.mv, self.o)[0]
        if skel:
            self.skel.append((self.o, 4))
        self.o += 4
        return v

    def string(self) -> str:
        n = self.u32()
        if n == 0 or self.o + n > len(self.mv):
            raise ValueError("CDR: bad string")
        s = bytes(self.mv[self.o:self.o + n - 1]).decode("utf-8")
        self.skel.append((self.o, n))
        self.o += n
        return s

    def strings(self) -> tuple[str, ...]:
        n = self.u32()
        if n > len(self.mv):
            raise ValueError("CDR: bad sequence length")
        return tuple(self.string() for _ in range(n))

    def doubles(self, n: int) -> list[int]:
        """Offsets of n float64 values (a fixed array, or a sequence's elements)."""
        if n:
            self._align(8)
        if self.o + 8 * n > len(self.mv):
            raise ValueError("CDR: truncated")
        out = list(range(self.o, self.o + 8 * n, 8))
        self.o += 8 * n
        self.dbl += out
        return out

    def dseq(self) -> int:
        n = self.u32()
        self.doubles(n)
        return n


class _StateTemplate:
    """The skeleton and float64 positions of one layout of GaitState messages."""

    def __init__(self, data: bytes):
        w = _CdrWalk(data)
        w.o = 8  # stamp (not skeleton)
        w.string()  # frame_id
        w.doubles(1)  # trial_time
        self.model = w.string()
        w.doubles(1)  # body_weight
        self.coordinate_names = w.strings()
        self.n_q = [w.dseq() for _ in range(3)]
        self.muscle_names = w.strings()
        self.n_m = w.dseq()
        self.actuator_names = w.strings()
        self.n_a = w.dseq()
        nc = w.u32()
        if nc > len(data):
            raise ValueError("CDR: bad sequence length")
        names, feet, pos, frc = [], [], [], []
        for _ in range(nc):
            names.append(w.string())
            feet.append(w.string())
            pos += w.doubles(3)
            frc += w.doubles(3)
        nf = w.u32()
        if nf > len(data):
            raise ValueError("CDR: bad sequence length")
        fnames, bodies, ff, fc, ft = [], [], [], [], []
        for _ in range(nf):
            fnames.append(w.string())
            bodies.append(w.string())
            ff += w.doubles(3)
            fc += w.doubles(3)
            ft += w.doubles(3)
        if w.o != len(w.mv):
            raise ValueError("CDR: trailing bytes")
        self.length = len(data)
        self.contact_names = tuple(names)
        self.contact_feet = tuple(feet) if any(feet) else ()
        self.foot_names = tuple(fnames)
        self.foot_bodies = tuple(bodies) if any(bodies) else ()
        self.nc, self.nf = nc, nf
        # skeleton: encapsulation header + every length and string byte
        # (padding is not: rclpy leaves whatever was in memory there). Compared a word at a
        # time straight from the message's bytes, (data ^ template) & mask == 0: in words of 8
        # bytes, or of 4 when the length is not a multiple of 8 (a GaitState ends with a length
        # or a float64, 4-aligned: with foot loads at 8k + 4 bytes)
        ln = len(data)
        if ln % 4:
            raise ValueError("CDR: length not a multiple of 4")
        ws = 8 if ln % 8 == 0 else 4
        wt = np.uint64 if ws == 8 else np.uint32
        mask = np.zeros(ln, np.uint8)
        mask[0:4] = 0xFF
        for a, n in w.skel:
            mask[4 + a:4 + a + n] = 0xFF
        self._wtype = wt
        self._n_words = ln // ws
        self._mask = mask.view(wt)
        self._tmpl = np.frombuffer(data, wt) & self._mask
        self._scratch = np.empty(self._n_words, wt)
        # the float64 view starts at byte 4: every float64 is 8-aligned from there
        self.n_f64 = (len(data) - 4) // 8
        # gather order: time, body_weight, q, qd, qdd, muscle, actuator, then the contact
        # positions and forces, then the foot forces, cops and torques (each block contiguous)
        order = w.dbl[:2]
        rest = w.dbl[2:]
        nq = sum(self.n_q) + self.n_m + self.n_a
        order += rest[:nq]
        order += pos + frc + ff + fc + ft
        self.gather = np.array([o // 8 for o in order], dtype=np.intp)
        # slices of the gathered vector
        s, k = {}, 2
        for name, n in (("q", self.n_q[0]), ("qd", self.n_q[1]), ("qdd", self.n_q[2]),
                        ("muscle_forces", self.n_m), ("actuator_forces", self.n_a),
                        ("contact_positions", 3 * nc), ("contact_forces", 3 * nc),
                        ("foot_forces", 3 * nf), ("foot_cops", 3 * nf), ("foot_torques", 3 * nf)):
            s[name] = (k, k + n)
            k += n
        self.slices = s
        # a state is assembled from what every state of the layout shares (names, model) and
        # the gathered vector's slices; straight into the instance's __dict__ when those are
        # exactly GaitState's fields (its __post_init__ would only re-wrap arrays that are float64
        # already: ~10 numpy calls a state), else by the constructor
        self._shared = {"coordinate_names": self.coordinate_names,
                        "muscle_names": self.muscle_names, "actuator_names": self.actuator_names,
                        "contact_names": self.contact_names, "contact_feet": self.contact_feet,
                        "foot_names": self.foot_names, "foot_bodies": self.foot_bodies,
                        "model": self.model}
        self._parts = tuple((name, slice(a, b), name in _ROWS3) for name, (a, b) in s.items())
        self._direct = _direct_fields() == (set(self._shared) | set(s)
                                            | {"time", "body_weight", "stamp_ns"})
        self.fast = False  # set once a decoded state has matched the full decoder and validated

    def matches(self, data) -> bool:
        if len(data) != self.length:
            return False
        x = self._scratch
        np.bitwise_xor(np.frombuffer(data, self._wtype, count=self._n_words), self._tmpl, out=x)
        x &= self._mask
        return not x.any()

    def decode(self, data) -> GaitState | None:
        """The state, or None when a number is NaN or inf (body_weight may be NaN: unknown) or
        the body weight is negative (the full decoder then says why); what else validate refuses
        (a value beyond ±MAX_ABS) it refuses when the state is used."""
        v = np.frombuffer(data, "<f8", count=self.n_f64, offset=4).take(self.gather)
        t, bw = v[:2].tolist()
        if not math.isfinite(v @ v):  # (finite unless a value is NaN or inf, or it overflows)
            fin = np.isfinite(v)
            if not fin.all() and not (math.isnan(bw) and int(fin.sum()) == len(v) - 1):
                return None  # NaN or inf (body_weight alone may be NaN: unknown)
        if bw < 0:
            return None
        sec, nsec = _STAMP.unpack_from(data, 4)
        d = self._shared.copy()
        d["time"] = t
        d["body_weight"] = bw
        d["stamp_ns"] = sec * 1_000_000_000 + nsec
        for name, sl, rows in self._parts:
            d[name] = v[sl].reshape(-1, 3) if rows else v[sl]
        if self._direct:
            st = _new_state(GaitState)
            st.__dict__ = d
            return st
        return GaitState(**d)


_ROWS3 = frozenset({"contact_positions", "contact_forces", "foot_forces", "foot_cops",
                    "foot_torques"})
_new_state = object.__new__


def _direct_fields() -> set | None:
    """GaitState's field names if an instance may be made by filling its __dict__ (a plain
    dataclass without slots whose __post_init__ only normalizes types), else None."""
    import dataclasses

    if not dataclasses.is_dataclass(GaitState) or hasattr(GaitState, "__slots__"):
        return None
    return {f.name for f in dataclasses.fields(GaitState)}


def _states_equal(a: GaitState, b: GaitState) -> bool:
    names = ("coordinate_names", "muscle_names", "actuator_names", "contact_names",
             "contact_feet", "foot_names", "foot_bodies", "model", "stamp_ns")
    arrays = ("q", "qd", "qdd", "muscle_forces", "actuator_forces", "contact_positions",
              "contact_forces", "foot_forces", "foot_cops", "foot_torques")
    if any(getattr(a, n) != getattr(b, n) for n in names):
        return False
    if not (a.time == b.time and (a.body_weight == b.body_weight
                                  or (math.isnan(a.body_weight) and math.isnan(b.body_weight)))):
        return False
    return all(np.array_equal(np.asarray(getattr(a, n), float).reshape(-1),
                              np.asarray(getattr(b, n), float).reshape(-1)) for n in arrays)


class GaitStateCdr:
    """GaitState from the CDR bytes of a gait_support_msgs/GaitState, fast for a stream's states.

    ``decode(data)`` returns a GaitState that passes ``GaitState.validate`` (its arrays are views
    of one new array, its name tuples shared by every state of the layout), or None: then the
    caller decodes the message in full (``verify(data)``: the rclpy / mcap decoder and
    :func:`state_from_msg`) and gets the exact error. A new layout is parsed once and used only
    after its first state decoded equal to ``verify``'s and validated.
    """

    def __init__(self, verify, max_layouts: int = 4):
        self.verify = verify
        self.max_layouts = max_layouts
        self._templates: list[_StateTemplate] = []
        self._bad_lengths: dict[int, int] = {}  # lengths whose template did not verify
        self.fast = self.slow = 0

    def decode(self, data) -> GaitState | None:
        if len(data) < 12 or data[:2] != CDR_LE:
            self.slow += 1
            return None
        for i, t in enumerate(self._templates):
            if t.matches(data):
                if i:  # the latest layout first
                    self._templates.insert(0, self._templates.pop(i))
                if not t.fast:
                    self.slow += 1
                    return None
                st = t.decode(data)
                if st is None:
                    self.slow += 1
                else:
                    self.fast += 1
                return st
        self.slow += 1
        self._learn(data)
        return None

    def _learn(self, data) -> None:
        """A template for this layout, trusted only if it decodes this state as ``verify`` does."""
        n = len(data)
        if self._bad_lengths.get(n, 0) >= 3:
            return
        try:
            t = _StateTemplate(data)
            ref = self.verify(data)
            mine = t.decode(data)
            # (and holds the attributes the constructor makes: a __post_init__ that derives
            # more than it is given would be skipped by the direct assembly)
            ok = (mine is not None and _states_equal(mine, ref)
                  and vars(mine).keys() == vars(ref).keys())
            if ok:
                ref.validate()
        except Exception:  # noqa: BLE001 - not a layout this decoder can take: the full decoder
            ok = False
        if not ok:
            self._bad_lengths[n] = self._bad_lengths.get(n, 0) + 1
            if len(self._bad_lengths) > 64:
                self._bad_lengths.clear()
            return
        t.fast = True
        self._templates.insert(0, t)
        del self._templates[self.max_layouts:]


class SupportCdr:
    """The CDR bytes of a gait_support_msgs/SupportContributions for the frames of one layout.

    The fixed part (header, trial_time, layout_id, the five arrays, the totals) lives in one
    buffer whose float64 slots are numpy views, refilled per frame; the variable tail
    (enforced_points, events, status) is cached per distinct value.
    """

    def __init__(self, layout: Layout, frame_id: str = FRAME_ID):
        self.k = k = len(layout.names)
        self.layout_id = int(layout.layout_id)
        self.body_weight = float(layout.body_weight)
        fid = frame_id.encode() + b"\x00"
        o = 8 + 4 + len(fid)  # stamp, frame_id
        o += (-o) % 8
        self._t_off = o  # trial_time
        o += 8
        self._lid_off = o
        o += 4
        arr = []
        for _ in range(5):
            o += (-o) % 4
            arr.append((o, None))
            o += 4
            if k:
                o += (-o) % 8
                arr[-1] = (arr[-1][0], o)
                o += 8 * k
        o += (-o) % 8
        self._tot_off = o
        o += 8 * 8
        self._tail_off = o
        buf = bytearray(4 + o)
        buf[0:4] = b"\x00\x01\x00\x00"
        _U32.pack_into(buf, 4 + 8, len(fid))
        buf[4 + 12:4 + 12 + len(fid)] = fid
        _U32.pack_into(buf, 4 + self._lid_off, self.layout_id)
        for len_off, _ in arr:
            _U32.pack_into(buf, 4 + len_off, k)
        self._buf = buf
        f = np.frombuffer(buf, np.float64, count=o // 8, offset=4)  # float64 slots, a view
        self._arrays = [f[d // 8:d // 8 + k] if d is not None else f[0:0] for _, d in arr]
        self._tails: dict = {}

    def _tail(self, enforced, events, status) -> bytes:
        key = (enforced, events, status)
        t = self._tails.get(key)
        if t is None:
            out = bytearray()
            o = self._tail_off  # 8-aligned: each length and string starts 4-aligned after it

            def put_u32(v):
                nonlocal o
                pad = (-o) % 4
                out.extend(b"\x00" * pad)
                out.extend(_U32.pack(v))
                o += pad + 4

            for seq in (enforced, events):
                put_u32(len(seq))
                for s in seq:
                    b = str(s).encode() + b"\x00"
                    put_u32(len(b))
                    out.extend(b)
                    o += len(b)
            out.append(int(status) & 0xFF)
            t = bytes(out)
            if len(self._tails) > 1024:
                self._tails.clear()
            self._tails[key] = t
        return t

    def encode(self, res: FrameResult, stamp_ns: int | None = None) -> bytes:
        ns = int((res.stamp_ns if stamp_ns is None else stamp_ns) or 0)
        buf = self._buf
        _STAMP.pack_into(buf, 4, ns // 1_000_000_000, ns % 1_000_000_000)
        _F64S.pack_into(buf, 4 + self._t_off, float(res.time))
        a = self._arrays
        a[0][:] = fr = res.fz_right
        a[1][:] = fl = res.fz_left
        a[2][:] = ft = res.fz_total
        a[3][:] = res.com_az
        a[4][:] = res.fz_per_newton
        # the totals as contributions_to_fields has them (FrameResult.total and .measured,
        # |total - measured| at most, NaN if any is), in Python floats: ~10 numpy calls fewer
        t0, t1, t2 = float(fr.sum()), float(fl.sum()), float(ft.sum())
        m0, m1 = float(res.measured_right[2]), float(res.measured_left[2])
        m2 = m0 + m1
        d0, d1, d2 = abs(t0 - m0), abs(t1 - m1), abs(t2 - m2)
        err = max(d0, d1, d2) if d0 == d0 and d1 == d1 and d2 == d2 else math.nan
        bw = self.body_weight
        _TOTALS.pack_into(buf, 4 + self._tot_off, t0, t1, t2, m0, m1, m2, err,
                          err / bw if bw and math.isfinite(bw) else math.nan)
        return b"".join((buf, self._tail(tuple(res.enforced_points), tuple(res.events),
                                         res.status)))
