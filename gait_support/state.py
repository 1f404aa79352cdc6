"""Gait states: one instant of a trial, as the GaitState message carries it (pure Python)."""
from __future__ import annotations

from dataclasses import dataclass, field

import math
import warnings

import numpy as np

from .errors import InputError


# no quantity of a gait state in SI units comes near this (angles, m, m/s, N, N·m); a value above
# it is a corrupt field, and the decomposition of such values could overflow
MAX_ABS = 1e12
# x·x of values near the float range's end overflows to inf, which the check below wants: quietly
warnings.filterwarnings("ignore", "overflow encountered in matmul", RuntimeWarning, __name__)
_UNIQUE_NAMES: set = set()  # name tuples already checked for repeats
_LAST_NAMES: list = [None]  # the last checked ones (a stream's states share their name tuples)


class StateError(InputError):
    """A gait state is malformed; the message names the field."""


def _vec(x, n=None) -> np.ndarray:
    a = np.asarray(x, dtype=float).reshape(-1)
    return a


def _mat3(x) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    return a.reshape(-1, 3) if a.size else np.zeros((0, 3))


@dataclass
class GaitState:
    """Kinematics, muscle and actuator forces and foot-ground contact at one instant. SI units, z up.

    Contact is either per point (simulation: ``contact_*``) or per foot (recording: ``foot_*``).
    """
    time: float
    coordinate_names: tuple[str, ...]
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    muscle_names: tuple[str, ...] = ()
    muscle_forces: np.ndarray = field(default_factory=lambda: np.zeros(0))
    actuator_names: tuple[str, ...] = ()
    actuator_forces: np.ndarray = field(default_factory=lambda: np.zeros(0))
    contact_names: tuple[str, ...] = ()
    contact_feet: tuple[str, ...] = ()
    contact_positions: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    contact_forces: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    foot_names: tuple[str, ...] = ()  # "r" / "l"
    foot_bodies: tuple[str, ...] = ()
    foot_forces: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    foot_cops: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    foot_torques: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    model: str = "default"
    body_weight: float = float("nan")
    stamp_ns: int | None = None  # header stamp, when it came from a message

    def __post_init__(self):
        self.coordinate_names = tuple(self.coordinate_names)
        self.muscle_names = tuple(self.muscle_names)
        self.actuator_names = tuple(self.actuator_names)
        self.contact_names = tuple(self.contact_names)
        self.contact_feet = tuple(self.contact_feet)
        self.foot_names = tuple(self.foot_names)
        self.foot_bodies = tuple(self.foot_bodies)
        self.q, self.qd, self.qdd = _vec(self.q), _vec(self.qd), _vec(self.qdd)
        self.muscle_forces = _vec(self.muscle_forces)
        self.actuator_forces = _vec(self.actuator_forces)
        self.contact_positions = _mat3(self.contact_positions)
        self.contact_forces = _mat3(self.contact_forces)
        self.foot_forces = _mat3(self.foot_forces)
        self.foot_cops = _mat3(self.foot_cops)
        self.foot_torques = _mat3(self.foot_torques)

    def validate(self, max_len: int = 10_000) -> "GaitState":
        """Raise StateError naming the field if lengths disagree or values are not finite."""
        if not math.isfinite(self.time):
            raise StateError("time: not finite")
        n = len(self.coordinate_names)
        checks = (
            ("q", self.q, n, "coordinate_names"), ("qd", self.qd, n, "coordinate_names"),
            ("qdd", self.qdd, n, "coordinate_names"),
            ("muscle_forces", self.muscle_forces, len(self.muscle_names), "muscle_names"),
            ("actuator_forces", self.actuator_forces, len(self.actuator_names), "actuator_names"),
            ("contact_positions", self.contact_positions, len(self.contact_names), "contact_names"),
            ("contact_forces", self.contact_forces, len(self.contact_names), "contact_names"),
            ("foot_forces", self.foot_forces, len(self.foot_names), "foot_names"),
            ("foot_cops", self.foot_cops, len(self.foot_names), "foot_names"),
            ("foot_torques", self.foot_torques, len(self.foot_names), "foot_names"),
        )
        for name, arr, want, names in checks:
            if len(arr) != want:
                raise StateError(f"{name}: {len(arr)} values for {want} {names}")
            if want > max_len:
                raise StateError(f"{name}: {len(arr)} values, more than {max_len}")
        # one pass over every value: x·x ≤ MAX_ABS² holds only if every x is finite and within
        # ±MAX_ABS (a NaN makes the comparison false); if not, the per-field check says which
        x = np.concatenate((self.q, self.qd, self.qdd, self.muscle_forces, self.actuator_forces,
                            self.contact_positions, self.contact_forces, self.foot_forces,
                            self.foot_cops, self.foot_torques), axis=None)
        if not x @ x <= MAX_ABS * MAX_ABS:
            for name, arr, _, _ in checks:
                if not np.all(np.isfinite(arr)):
                    raise StateError(f"{name}: not finite (NaN or inf)")
            for name, arr, _, _ in checks:
                if arr.size and np.abs(arr).max() > MAX_ABS:
                    raise StateError(f"{name}: a value of magnitude {np.abs(arr).max():.3g}, "
                                     f"above {MAX_ABS:.0e} (SI units)")
        if self.contact_feet and len(self.contact_feet) != len(self.contact_names):
            raise StateError(f"contact_feet: {len(self.contact_feet)} values for "
                             f"{len(self.contact_names)} contact_names")
        if self.foot_bodies and len(self.foot_bodies) != len(self.foot_names):
            raise StateError(f"foot_bodies: {len(self.foot_bodies)} values for "
                             f"{len(self.foot_names)} foot_names")
        last = _LAST_NAMES[0]
        if not (last is not None and self.coordinate_names is last[0]
                and self.muscle_names is last[1] and self.actuator_names is last[2]
                and self.contact_names is last[3]):  # (the same tuples as the last state: checked)
            self._check_unique_names()
        bw = float(self.body_weight)
        if not (math.isfinite(bw) or math.isnan(bw)) or bw < 0:
            raise StateError("body_weight: negative or infinite")
        return self

    def _check_unique_names(self):
        key = (self.coordinate_names, self.muscle_names, self.actuator_names, self.contact_names)
        if key not in _UNIQUE_NAMES:
            for names, what in zip(key, ("coordinate_names", "muscle_names", "actuator_names",
                                         "contact_names")):
                if len(set(names)) != len(names):
                    raise StateError(f"{what}: names repeated")
            if len(_UNIQUE_NAMES) > 256:
                _UNIQUE_NAMES.clear()
            _UNIQUE_NAMES.add(key)
        _LAST_NAMES[0] = key
