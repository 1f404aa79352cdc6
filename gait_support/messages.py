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
import sys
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
