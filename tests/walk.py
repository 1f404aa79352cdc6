"""A synthetic walk for viewer and report tests: kinematics that look like walking (hip, knee and
ankle patterns over a gait cycle, the stance foot put on the ground) and foot-ground forces with a
double-humped vertical profile moving from heel to toe, so the decomposition sees heel-strike,
foot-flat, heel-off, metatarsal-off and toe-off on both feet.

Not dynamics: the states do not obey Eq. 1 (closure errors are large); only shapes, names, events
and kinematics matter here. Works for any model with the usual coordinate names (the embedded
default model, tests/biped.py).
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from gait_support.state import GaitState

CYCLE_S = 1.1
STANCE = 0.62  # fraction of the cycle
# contact roles loaded over the stance fraction s in [0, 1)
ROLE_WINDOWS = {"heel": (0.0, 0.50), "met": (0.10, 0.90), "toe": (0.35, 1.0)}


def _coord(model, *names):
    for n in names:
        if n in model.coordinate_index:
            return model.coordinate_index[n]
    return None


def _patterns(phi):
    """Hip flexion, knee flexion, ankle dorsiflexion (rad) at cycle phase phi (0 = heel-strike)."""
    hip = 0.32 * np.cos(2 * np.pi * phi) + 0.05
    knee = 0.25 * np.exp(-((phi - 0.15) / 0.07) ** 2) + 1.05 * np.exp(-((phi - 0.73) / 0.11) ** 2)
    ankle = (0.12 * np.exp(-((phi - 0.45) / 0.12) ** 2) - 0.30 * np.exp(-((phi - 0.64) / 0.06) ** 2)
             + 0.05 * np.exp(-((phi - 0.85) / 0.1) ** 2))
    return hip, knee, ankle


def _signs(model, data):
    """+1/−1 per side so that positive knee flexion bends the knee backwards and positive ankle
    dorsiflexion lifts the toes, whatever the model's axis conventions."""
    pm = model.pin_model
    out = {}
    for s in ("r", "l"):
        ki = _coord(model, f"knee_angle_{s}", f"knee_{s}")
        ai = _coord(model, f"ankle_angle_{s}", f"ankle_{s}")
        calcn, toes = model.bodies[f"calcn_{s}"].joint_id, model.bodies[f"toes_{s}"].joint_id
        res = []
        for idx, jid, axis in ((ki, calcn, 0), (ai, toes, 2)):
            q = np.zeros(model.n)
            q = _full(model, q)
            pin.forwardKinematics(pm, data, q)
            a0 = data.oMi[jid].translation[axis]
            q2 = np.zeros(model.n)
            q2[idx] = 0.3
            pin.forwardKinematics(pm, data, _full(model, q2))
            a1 = data.oMi[jid].translation[axis]
            # knee: flexion moves the ankle backwards (x down); ankle: dorsiflexion lifts toes (z up)
            res.append((-1.0 if a1 > a0 else 1.0) if axis == 0 else (1.0 if a1 > a0 else -1.0))
        out[s] = (ki, ai, res[0], res[1])
    return out


def _full(model, q):
    qf, _, _, _ = model.coordinate_map.full(np.asarray(q, float), np.zeros(model.n))
    return qf


def walk_states(model, duration: float = 2.4, rate: float = 200.0, speed: float = 1.2,
                t0: float = 0.0, seed: int = 0, t_hs_r: float = 0.08,
                stamp0_ns: int = 1_800_000_000_000_000_000) -> list[GaitState]:
    """States of a synthetic walk: right heel-strike at ``t_hs_r``, left half a cycle later."""
    pm = model.pin_model
    data = pm.createData()
    rng = np.random.default_rng(seed)
    n = int(round(duration * rate))
    t = t0 + np.arange(n) / rate
    signs = _signs(model, data)
    ci = model.coordinate_index
    Q = np.zeros((n, model.n))
    Q[:, ci["pelvis_tx"]] = speed * (t - t0)
    tilt = _coord(model, "pelvis_tilt")
    for s, off in (("r", 0.0), ("l", 0.5)):
        phi = ((t - t_hs_r) / CYCLE_S - off) % 1.0
        hip, knee, ankle = _patterns(phi)
        ki, ai, ks, as_ = signs[s]
        Q[:, ci[f"hip_flexion_{s}"]] = hip
        Q[:, ki] = ks * knee
        Q[:, ai] = as_ * ankle
    if tilt is not None:
        Q[:, tilt] = 0.03 * np.sin(4 * np.pi * (t - t_hs_r) / CYCLE_S)
    # put the lowest loaded contact point on the ground: pelvis height per frame
    cj = np.array([model.bodies[c.body].joint_id for c in model.contacts])
    cl = np.array([model.bodies[c.body].placement.act(np.asarray(c.location, float))
                   for c in model.contacts])
    feet = np.array([c.foot for c in model.contacts])
    roles = [c.role for c in model.contacts]
    tz = ci["pelvis_tz"]
    pos = np.zeros((n, len(model.contacts), 3))
    for i in range(n):
        pin.forwardKinematics(pm, data, _full(model, Q[i]))
        pos[i] = [data.oMi[int(j)].act(p) for j, p in zip(cj, cl)]
    lowest = pos[:, :, 2].min(axis=1)
    Q[:, tz] -= lowest  # the lowest point touches z = 0
    pos[:, :, 2] -= lowest[:, None]
    # smooth the pelvis height (the foot switch would make it jump) and recompute positions
    k = max(1, int(rate * 0.03))
    Q[:, tz] = np.convolve(np.pad(Q[:, tz], k, mode="edge"), np.ones(2 * k + 1) / (2 * k + 1),
                           mode="valid")
    for i in range(n):
        pin.forwardKinematics(pm, data, _full(model, Q[i]))
        pos[i] = [data.oMi[int(j)].act(p) for j, p in zip(cj, cl)]
    Qd = np.gradient(Q, t, axis=0)
    Qdd = np.gradient(Qd, t, axis=0)

    bw = model.body_weight
    F = np.zeros((n, len(model.contacts), 3))
    for s, off in (("r", 0.0), ("l", 0.5)):
        phi = ((t - t_hs_r) / CYCLE_S - off) % 1.0
        sfrac = phi / STANCE
        on = sfrac < 1.0
        fz = bw * (1.05 * np.exp(-((sfrac - 0.22) / 0.14) ** 2)
                   + 1.05 * np.exp(-((sfrac - 0.78) / 0.14) ** 2) + 0.2) * np.sin(
            np.pi * np.clip(sfrac, 0, 1)) ** 0.3 * on
        fx = -0.18 * bw * np.sin(2 * np.pi * np.clip(sfrac, 0, 1)) * on
        w = np.zeros((n, len(model.contacts)))
        for c, (foot, role) in enumerate(zip(feet, roles)):
            if foot != s:
                continue
            a, b = ROLE_WINDOWS[role]
            w[:, c] = ((sfrac >= a) & (sfrac < b) & on).astype(float)
        tot = w.sum(axis=1, keepdims=True)
        w = np.divide(w, tot, out=np.zeros_like(w), where=tot > 0)
        F[:, :, 2] += w * fz[:, None]
        F[:, :, 0] += w * fx[:, None]
    mus = model.muscle_names
    phase = rng.uniform(0, 1, len(mus))
    amp = np.array([min(m.max_isometric_force, 1500.0) * 0.3 for m in model.muscles])
    states = []
    for i in range(n):
        mf = amp * (0.5 + 0.5 * np.sin(2 * np.pi * ((t[i] - t_hs_r) / CYCLE_S + phase)))
        states.append(GaitState(
            time=float(t[i]), coordinate_names=model.coordinates, q=Q[i], qd=Qd[i], qdd=Qdd[i],
            muscle_names=mus, muscle_forces=mf,
            actuator_names=model.actuator_names, actuator_forces=np.zeros(len(model.actuators)),
            contact_names=model.contact_names, contact_feet=tuple(feet),
            contact_positions=pos[i], contact_forces=F[i], model=model.name, body_weight=bw,
            stamp_ns=stamp0_ns + int(round(float(t[i]) * 1e9))))
    return states
