"""The optimized walk's kinematics: one Fourier series per coordinate over the gait cycle.

``gait_support/data/optimized_walk.json`` holds them; ``benchmarks/optimized_walk.py
--walk-out`` writes it (the optimization and its targets are described there and in
:mod:`gait_support.simulate`). Per coordinate j, with ω_k = 2πk/T,

    q_j(t) = a_j0 + Σ_k (a_jk cos ω_k t + b_jk sin ω_k t) + r_j t

(r_j: the pelvis' forward speed for pelvis_tx, else 0), so q̇ and q̈ are exact derivatives.
No ROS import.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .errors import InputError

DATA_FILE = Path(__file__).with_name("data") / "optimized_walk.json"


class WalkSeriesError(InputError):
    """A walk-series file that cannot be used (the message names the file and the field)."""


class FourierWalk:
    """q(t), q̇(t), q̈(t) of every model coordinate from the series' coefficients."""

    def __init__(self, coordinates, period: float, cos, sin, mean, rate, parameters=None):
        self.coordinates = list(coordinates)
        self.T = float(period)
        self.A = np.asarray(cos, float)  # (n, H)
        self.B = np.asarray(sin, float)  # (n, H)
        self.a0 = np.asarray(mean, float)  # (n,)
        self.r = np.asarray(rate, float)  # (n,)
        self.H = self.A.shape[1]
        self.w = 2 * np.pi * np.arange(1, self.H + 1) / self.T
        # the WalkParameters (other than the defaults) whose schedule the series were made for
        self.parameters = dict(parameters or {})

    @classmethod
    def load(cls, path=DATA_FILE, coordinates=None) -> "FourierWalk":
        """Read a series file; ``coordinates`` (the model's, in order) must all be in it."""
        path = Path(path)
        try:
            spec = json.loads(path.read_text())
        except (OSError, ValueError) as e:
            raise WalkSeriesError(f"{path}: cannot read the walk series: {e}") from e
        try:
            T = float(spec["period"])
            H = int(spec["harmonics"])
            rows = spec["coordinates"]
            params = dict(spec.get("walk_parameters", {}))
        except (KeyError, TypeError, ValueError) as e:
            raise WalkSeriesError(f"{path}: field {e} missing or not a number") from e
        names = list(rows) if coordinates is None else list(coordinates)
        missing = [c for c in names if c not in rows]
        if missing:
            raise WalkSeriesError(f"{path}: field 'coordinates' lacks {', '.join(missing)}")
        A, B, a0, r = [], [], [], []
        for c in names:
            row = rows[c]
            try:
                ca, sa = np.asarray(row["cos"], float), np.asarray(row["sin"], float)
                m, rt = float(row["mean"]), float(row.get("rate", 0.0))
            except (KeyError, TypeError, ValueError) as e:
                raise WalkSeriesError(f"{path}: field 'coordinates.{c}': {e}") from e
            if ca.shape != (H,) or sa.shape != (H,) or not np.all(np.isfinite([*ca, *sa, m, rt])):
                raise WalkSeriesError(f"{path}: field 'coordinates.{c}': cos and sin must be "
                                      f"{H} finite numbers ('harmonics')")
            A.append(ca)
            B.append(sa)
            a0.append(m)
            r.append(rt)
        if not T > 0:
            raise WalkSeriesError(f"{path}: field 'period' must be > 0, not {T}")
        return cls(names, T, A, B, a0, r, params)

    def to_dict(self, made_by: str = "") -> dict:
        return {"made_by": made_by, "period": self.T, "harmonics": self.H,
                "walk_parameters": self.parameters,
                "coordinates": {c: {"mean": float(self.a0[j]), "rate": float(self.r[j]),
                                    "cos": self.A[j].tolist(), "sin": self.B[j].tolist()}
                                for j, c in enumerate(self.coordinates)}}

    def evaluate(self, t):
        """q, q̇, q̈ (each len(t) × n) at times t (s)."""
        t = np.atleast_1d(np.asarray(t, float))
        arg = np.outer(t, self.w)
        C, S = np.cos(arg), np.sin(arg)
        w = self.w
        q = C @ self.A.T + S @ self.B.T + self.a0 + np.outer(t, self.r)
        qd = (S * -w) @ self.A.T + (C * w) @ self.B.T + self.r
        qdd = (C * -w ** 2) @ self.A.T + (S * -w ** 2) @ self.B.T
        return q, qd, qdd
