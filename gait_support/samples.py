"""Synthetic GaitStates and FrameResults of realistic size, for tests and benchmarks.

No model and no physics: random but deterministic values (``seed``) with the shapes of a full-body
gait model (default 23 coordinates, 54 muscles, 6 actuators, 6 contact points per foot, two force
plates). Not for checking the decomposition, only for transport, files and speed.
"""
from __future__ import annotations

import numpy as np

from .state import GaitState


def gait_state(i: int = 0, seed: int = 0, n_coords: int = 23, n_muscles: int = 54,
               n_actuators: int = 6, n_contacts_per_foot: int = 6, force_plates: bool = True,
               dt: float = 1e-3, t0_ns: int = 1_700_000_000_000_000_000) -> GaitState:
    """The i-th state of a synthetic trial (time i*dt, stamp t0 + i*dt)."""
    rng = np.random.default_rng((seed, i))
    coords = tuple(f"coord_{k:02d}" for k in range(n_coords))
    muscles = tuple(f"{m}_{s}" for s in "rl" for m in
                    (f"muscle{k:02d}" for k in range(n_muscles // 2)))[:n_muscles]
    acts = tuple(f"reserve_{k}" for k in range(n_actuators))
    contacts = tuple(f"{p}_{s}" for s in "rl" for p in
                     (f"spring{k}" for k in range(n_contacts_per_foot)))
    feet = tuple(c[-1] for c in contacts)
    nc = len(contacts)
    kw = {}
    if force_plates:
        kw = dict(foot_names=("r", "l"), foot_bodies=("calcn_r", "calcn_l"),
                  foot_forces=rng.normal(0, 300, (2, 3)), foot_cops=rng.normal(0, 0.1, (2, 3)),
                  foot_torques=rng.normal(0, 2, (2, 3)))
    return GaitState(
        time=i * dt,
        coordinate_names=coords,
        q=rng.normal(0, 0.5, n_coords), qd=rng.normal(0, 2, n_coords),
        qdd=rng.normal(0, 20, n_coords),
        muscle_names=muscles, muscle_forces=rng.uniform(0, 1500, len(muscles)),
        actuator_names=acts, actuator_forces=rng.normal(0, 5, n_actuators),
        contact_names=contacts, contact_feet=feet,
        contact_positions=rng.normal(0, 0.1, (nc, 3)), contact_forces=rng.normal(0, 100, (nc, 3)),
        model="default", body_weight=735.0, stamp_ns=t0_ns + int(round(i * dt * 1e9)),
        **kw,
    )


def layout(n_muscles: int = 54, n_actuators: int = 6):
    """A Layout like the decomposer's: muscles, actuators, then gravity ... inertial."""
    from .decomposition import Layout

    groups = ("SOL", "GAS", "VAS", "GMAX", "GMED", "HAMS", "RF", "TA", "ILPSO")
    names, kinds, grps, sides = [], [], [], []
    for s in "rl":
        for k in range(n_muscles // 2):
            names.append(f"muscle{k:02d}_{s}")
            kinds.append("muscle")
            grps.append(groups[k % len(groups)])
            sides.append(s)
    for k in range(n_actuators):
        names.append(f"reserve_{k}")
        kinds.append("actuator")
        grps.append("actuator")
        sides.append("")
    for n in ("gravity", "velocity", "ligaments", "contact_unenforced", "inertial"):
        names.append(n)
        kinds.append({"ligaments": "ligament", "contact_unenforced": "contact"}.get(n, n))
        grps.append(kinds[-1])
        sides.append("")
    return Layout(model="default", body_weight=735.0, names=tuple(names), kinds=tuple(kinds),
                  groups=tuple(grps), sides=tuple(sides))


def frame_result(i: int = 0, lay=None, seed: int = 0, dt: float = 1e-3,
                 t0_ns: int = 1_700_000_000_000_000_000, n_enforced: int = 6):
    """The i-th FrameResult of a synthetic stream with layout ``lay`` (default :func:`layout`)."""
    from .decomposition import FrameResult

    lay = layout() if lay is None else lay
    k = len(lay.names)
    rng = np.random.default_rng((seed, i, 1))
    fr, fl = rng.normal(0, 50, k), rng.normal(0, 50, k)
    fpn = np.where(np.array(lay.kinds) == "muscle", rng.normal(0, 0.5, k), np.nan)
    fright = np.zeros((k, 3))
    fright[:, 2] = fr
    fleft = np.zeros((k, 3))
    fleft[:, 2] = fl
    return FrameResult(
        time=i * dt, layout=lay, fz_right=fr, fz_left=fl, fz_total=fr + fl,
        com_az=rng.normal(0, 1, k), fz_per_newton=fpn, force_right=fright, force_left=fleft,
        point_forces=rng.normal(0, 10, (k, n_enforced, 3)),
        enforced_points=tuple(f"spring{j}_r" for j in range(n_enforced)),
        measured_right=np.array([0.0, 0.0, fr.sum() + 0.01]),
        measured_left=np.array([0.0, 0.0, fl.sum() - 0.02]),
        events=("HS_r",) if i % 1000 == 0 else (), status=1 if i == 7 else 0,
        stamp_ns=t0_ns + int(round(i * dt * 1e9)),
    )
