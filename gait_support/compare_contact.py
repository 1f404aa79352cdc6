"""The three contact models side by side on one trial (issue 9): ``gait-support compare-contact``.

Each frame is decomposed three times — contact model (a) "points" (the seed's: every loaded
spring point held still), (b) "rolling" (OpenSim IAA's: per loaded foot the hindfoot's material
point at the COP of its loaded points held still and no spin about the vertical; a loaded point
on the toes held as in (a)), (c) "weld" (a foot in foot-flat has its hindfoot welded at the COP;
other feet as (a)) — and per seed group and stance phase the
contributions to the reference foot's vertical GRF are compared: mean and peak per model, and the
RMS difference of (b) and (c) from (a).

Phases (seed Fig. 3), per frame from which of the reference foot's points carry load (and
whether the other foot does): early = double support with the heel down (HS→CTO), mid = single
support with the heel down (CTO→HO), late = the heel up (HO→TO, including CHS→TO).

Inputs: an MCAP of GaitStates with per-point contact (e.g. the simulated ``bags/normal_walk.mcap``
on the default model), or the OpenSim trial (``opensim`` or its data folder): subject01's CMC
window with the measured GRF split over five points per foot (see :func:`gait2354_contacts` and
:func:`split_foot_load`) so that "points" and "weld" have points to hold.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .summary import MAJOR, leg_muscles

MODELS = ("points", "rolling", "weld")
PHASES = ("early", "mid", "late")
OTHER_GROUPS = ("CONTRA", "GRAVITY", "VELOCITY", "LIG", "INERTIAL", "CONTACT", "ACTUATORS",
                "SUM")


# --------------------------------------------------------------------------------------------
# The OpenSim trial with contact points
# --------------------------------------------------------------------------------------------
def gait2354_contacts(model, trial) -> list:
    """Five contact points per foot for the OpenSim trial, from its IK window (0.4–1.6 s) and
    force plates (:func:`place_contacts`)."""
    from .opensim_data import read_external_loads, read_kinematics
    ik = Path(trial.grf_xml).parent / "subject01_walk1_ik.mot"
    kin = read_kinematics(ik, model)
    loads = read_external_loads(trial.grf_xml).at(kin.times)
    f = loads.foot("r")
    return place_contacts(model, kin.times, kin.q, kin.qd, f.force, f.point)


def plate_contacts(model, states, source: str = "the trial") -> list:
    """Five contact points per foot (:func:`place_contacts`) from recorded states with one load
    per foot (force plates: ``foot_forces``, ``foot_cops``), placed from the right foot's COP."""
    from .errors import InputError
    t, q, qd, F, P = [], [], [], [], []
    qmaps = {}
    for st in states:
        if "r" not in st.foot_names:
            raise InputError(f"{source}: foot_names: no right-foot load at t = {st.time:g} s "
                             f"(the contact points are placed from the right foot's COP)")
        k = st.foot_names.index("r")
        qmap = qmaps.get(st.coordinate_names)
        if qmap is None:
            qmap = qmaps[st.coordinate_names] = [st.coordinate_names.index(c)
                                                 for c in model.coordinates]
        t.append(st.time)
        q.append(np.asarray(st.q)[qmap])
        qd.append(np.asarray(st.qd)[qmap])
        F.append(st.foot_forces[k])
        P.append(st.foot_cops[k])
    return place_contacts(model, np.array(t), np.array(q), np.array(qd), np.array(F), np.array(P),
                          source)


def place_contacts(model, times, q, qd, force_r, cop_r, source: str = "the trial") -> list:
    """Five contact points per foot on an OpenSim-type model (bodies calcn_r/l, toes_r/l; Y up in
    the body frames), placed from the right foot's longest stance (vertical load > 15 N) in the
    frames given (times, q, q̇ per frame; the right foot's force and COP in the world, z up):

    with the COP expressed in the calcaneus frame, the sole plane y_s (median COP height over the
    frames above 0.5 BW), the heel (the mean COP of the stance's first 45 ms, moved 1 cm
    forward), the metatarsal heads at 0.9 × the mtp joint's x (medial 1 cm ahead and 3 cm medial
    of the COP line there, lateral 3 cm behind and 3 cm lateral), the toe 6 cm ahead of the mtp
    joint on the toes' sole. Heel points ±2 cm about the COP line. The stance must begin with a
    heel strike within the frames. The left foot mirrors the right (z → −z; OpenSim's z is
    to the right)."""
    import pinocchio as pin
    from .errors import InputError
    from .model import ContactPoint
    for b in ("calcn_r", "toes_r", "calcn_l", "toes_l"):
        if b not in model.bodies:
            raise InputError(f"{model.name}: bodies: no {b} (five contact points per foot need "
                             f"calcn_r/l and toes_r/l)")
    pm, data = model.pin_model, model.pin_model.createData()
    cal, toe = model.bodies["calcn_r"], model.bodies["toes_r"]
    on = np.nonzero(force_r[:, 2] > 15.0)[0]
    if len(on) < 3:
        raise InputError(f"{source}: foot_forces: the right foot is loaded (> 15 N) in "
                         f"{len(on)} frames; its stance places the contact points")
    segs = [s for s in np.split(on, np.nonzero(np.diff(on) > 1)[0] + 1) if len(s)]
    segs = [s for s in segs if s[0] > 0] or segs  # (a stance whose heel strike is in the frames)
    stance = max(segs, key=len)
    if stance[0] == 0:
        raise InputError(f"{source}: the right foot is loaded from the first frame (t = "
                         f"{float(times[0]):g} s): the heel points are placed from its heel "
                         f"strike, which is not in the trial; import a window that holds one")
    cops, x_mtp = [], None
    for i in stance:
        qf, _, _, _ = model.coordinate_map.full(q[i], qd[i])
        pin.forwardKinematics(pm, data, qf)
        Xc = data.oMi[cal.joint_id] * cal.placement
        Xt = data.oMi[toe.joint_id] * toe.placement
        cops.append(Xc.inverse().act(cop_r[i]))
        x_mtp = (Xc.inverse() * Xt).translation
    cops = np.array(cops)
    fz = force_r[stance, 2]
    heavy = fz > 0.5 * model.body_weight
    y_s = float(np.median(cops[heavy if heavy.any() else slice(None), 1]))
    ts = np.asarray(times, float)[stance]
    heel = cops[ts < ts[0] + 0.045].mean(axis=0)  # (60 Hz: the first 3 frames)
    xm = 0.9 * float(x_mtp[0])
    zm = float(cops[np.argmin(np.abs(cops[:, 0] - xm)), 2])
    pts_r = [("heel_med", "calcn", "heel", (heel[0] + 0.01, y_s, heel[2] - 0.02)),
             ("heel_lat", "calcn", "heel", (heel[0] + 0.01, y_s, heel[2] + 0.02)),
             ("met_med", "calcn", "met", (xm + 0.01, y_s, zm - 0.03)),
             ("met_lat", "calcn", "met", (xm - 0.03, y_s, zm + 0.03)),
             ("toe", "toes", "toe", (0.06, y_s - float(x_mtp[1]), zm))]
    out = []
    for side, sz in (("r", 1.0), ("l", -1.0)):
        for name, body, role, (x, y, z) in pts_r:
            out.append(ContactPoint(f"{name}_{side}", side, f"{body}_{side}",
                                    (float(x), float(y), float(sz * z)), role))
    return out


def split_foot_load(points_world: np.ndarray, force: np.ndarray, cop: np.ndarray,
                    contact_height: float = 0.02, smooth: float = 1e-3) -> np.ndarray:
    """A foot's measured force split over its contact points (n × 3), reproducing the COP.

    Candidates: points within ``contact_height`` of the foot's lowest point. Weights w ≥ 0 with
    Σw = 1 and Σ w·p_xy = COP_xy (least squares, non-negative, with a small least-norm term so
    that the split is unique); each point gets w·F (all three components). A COP outside the
    candidates' hull gets the nearest attainable one."""
    from scipy.optimize import nnls
    n = len(points_world)
    out = np.zeros((n, 3))
    if force[2] <= 0.0 or n == 0:
        return out
    z = points_world[:, 2]
    cand = np.nonzero(z <= z.min() + contact_height)[0]
    P = points_world[cand, :2]
    k = len(cand)
    scale = 10.0  # 1 m of COP error weighs as 10 on the unit-sum row
    A = np.vstack([scale * P.T, np.ones((1, k)) * scale * 10.0, math.sqrt(smooth) * np.eye(k)])
    b = np.concatenate([scale * cop[:2], [scale * 10.0], np.zeros(k)])
    w, _ = nnls(A, b)
    if w.sum() <= 0:
        w = np.zeros(k)
        w[np.argmin(np.linalg.norm(P - cop[:2], axis=1))] = 1.0
    w = w / w.sum()
    out[cand] = w[:, None] * force[None, :]
    return out


def opensim_trial(trial=None, kinematics: str = "cmc"):
    """(model with contact points, GaitStates with per-point contact) for the OpenSim trial."""
    from .compare_opensim import load_model, trial_states
    from .opensim_iaa import Trial
    from .opensim_model import with_contacts
    trial = trial or Trial.subject01()
    base = load_model(trial)
    model = with_contacts(base, gait2354_contacts(base, trial))
    _, fstates, _ = trial_states(trial, base, kinematics=kinematics)
    return model, split_states(model, fstates)


def split_states(model, states) -> list:
    """States with one load per foot (force plates) → the same states with per-point contact on
    ``model``'s contact points: each foot's load split over them by :func:`split_foot_load`."""
    import pinocchio as pin
    from .state import GaitState
    pm, data = model.pin_model, model.pin_model.createData()
    joints = np.array([model.bodies[c.body].joint_id for c in model.contacts])
    local = [model.bodies[c.body].placement.act(np.asarray(c.location, float))
             for c in model.contacts]
    feet = np.array([c.foot for c in model.contacts])
    qmaps = {}
    out = []
    for st in states:
        qmap = qmaps.get(st.coordinate_names)
        if qmap is None:
            qmap = qmaps[st.coordinate_names] = [st.coordinate_names.index(c)
                                                 for c in model.coordinates]
        qf, _, _, _ = model.coordinate_map.full(np.asarray(st.q)[qmap], np.asarray(st.qd)[qmap])
        pin.forwardKinematics(pm, data, qf)
        P = np.array([data.oMi[int(j)].act(p) for j, p in zip(joints, local)])
        F = np.zeros((len(P), 3))
        for k, foot in enumerate(st.foot_names):
            sel = np.nonzero(feet == foot)[0]
            F[sel] = split_foot_load(P[sel], st.foot_forces[k], st.foot_cops[k])
        out.append(GaitState(
            time=st.time, coordinate_names=st.coordinate_names, q=st.q, qd=st.qd, qdd=st.qdd,
            muscle_names=st.muscle_names, muscle_forces=st.muscle_forces,
            actuator_names=st.actuator_names, actuator_forces=st.actuator_forces,
            contact_names=model.contact_names, contact_feet=tuple(feet),
            contact_positions=P, contact_forces=F, model=model.name,
            body_weight=model.body_weight, stamp_ns=st.stamp_ns))
    return out


# --------------------------------------------------------------------------------------------
# Decomposing with each contact model, phases, comparison
# --------------------------------------------------------------------------------------------
def decompose_all(model, states, threshold_bw: float = 0.01, models=MODELS) -> dict:
    """{contact model: [FrameResult]} (states that fail are skipped with their index noted)."""
    from .decomposition import Decomposer
    from .state import StateError
    out, first = {}, None
    for cm in models:
        dec = Decomposer(model, threshold_bw=threshold_bw, contact_model=cm)
        res = []
        for st in states:
            try:
                res.append(dec.decompose(st))
            except StateError as e:
                res.append(None)
                first = first or e
        out[cm] = res
    ok = [all(out[cm][i] is not None for cm in models) for i in range(len(states))]
    if states and not any(ok):
        raise StateError(f"no state could be decomposed; the first: {first}")
    return {cm: [r for r, k in zip(out[cm], ok) if k] for cm in models}, \
        [s for s, k in zip(states, ok) if k]


def phase_labels(model, states, foot: str = "r", threshold_bw: float = 0.01) -> list:
    """Per frame "early" | "mid" | "late" | None (the foot unloaded), from the contact points'
    vertical forces (see the module docstring)."""
    thr = threshold_bw * model.body_weight
    role = {c.name: (c.foot, c.role) for c in model.contacts}
    out = []
    for st in states:
        roles, other = set(), False
        for n, f in zip(st.contact_names, st.contact_forces):
            ft, r = role[n]
            if f[2] > thr:
                if ft == foot:
                    roles.add(r)
                else:
                    other = True
        if not roles:
            out.append(None)
        elif "heel" in roles:
            out.append("early" if other else "mid")
        else:
            out.append("late")
    return out


def group_series(results, foot: str = "r") -> dict:
    """{group: (n,) N} of the foot's vertical GRF: ipsilateral muscle groups (seed), CONTRA (the
    contralateral leg's muscles), GRAVITY, VELOCITY, LIG, INERTIAL, CONTACT (forces not enforced),
    ACTUATORS (residuals and reserves), SUM (everything) and MEASURED."""
    lay = results[0].layout
    fz = np.array([r.fz_right if foot == "r" else r.fz_left for r in results])
    kinds, groups, sides = np.array(lay.kinds), np.array(lay.groups), np.array(lay.sides)
    out = {}
    mus = kinds == "muscle"
    for g in MAJOR:
        out[g] = fz[:, mus & (groups == g) & (sides == foot)].sum(axis=1)
    other = "l" if foot == "r" else "r"
    out["CONTRA"] = fz[:, leg_muscles(lay, other)].sum(axis=1)
    for g, k in (("GRAVITY", "gravity"), ("VELOCITY", "velocity"), ("LIG", "ligament"),
                 ("INERTIAL", "inertial"), ("CONTACT", "contact"), ("ACTUATORS", "actuator")):
        out[g] = fz[:, kinds == k].sum(axis=1)
    out["SUM"] = fz.sum(axis=1)
    out["MEASURED"] = np.array([r.measured[0 if foot == "r" else 1] for r in results])
    return out


@dataclass
class Row:
    phase: str
    group: str
    mean: dict  # model -> N
    peak: dict  # model -> N (largest |value|, signed)
    rms_vs_points: dict  # model -> N


def compare(results: dict, labels: list, foot: str = "r") -> list:
    """Rows per phase ("all" first) and group: means, peaks, RMS difference from "points"."""
    series = {cm: group_series(r, foot) for cm, r in results.items()}
    lab = np.array([x if x is not None else "" for x in labels])
    rows = []
    for ph in ("all",) + PHASES:
        sel = lab != "" if ph == "all" else lab == ph
        if not sel.any():
            continue
        for g in MAJOR + OTHER_GROUPS:
            mean, peak, rms = {}, {}, {}
            for cm, s in series.items():
                y = s[g][sel]
                mean[cm] = float(y.mean())
                peak[cm] = float(y[np.argmax(np.abs(y))])
                d = y - series["points"][g][sel] if "points" in series else np.zeros_like(y)
                rms[cm] = float(np.sqrt(np.mean(d ** 2)))
            rows.append(Row(ph, g, mean, peak, rms))
    return rows


def format_table(rows, body_weight: float, counts: dict) -> str:
    models = list(rows[0].mean) if rows else list(MODELS)
    head = (f"{'phase':6s} {'group':9s} " + " ".join(f"{'mean ' + m:>13s}" for m in models)
            + " " + " ".join(f"{'RMS ' + m + '-pts':>16s}" for m in models if m != "points"))
    lines = [f"Vertical GRF contributions on the reference foot, % BW (BW = {body_weight:.1f} N); "
             "frames per phase: " + ", ".join(f"{k} {v}" for k, v in counts.items()), head]
    last = None
    for r in rows:
        if r.phase != last and last is not None:
            lines.append("")
        last = r.phase
        if r.group not in ("SUM", "MEASURED") and all(abs(v) < 0.0005 * body_weight
                                                      for v in r.peak.values()):
            continue  # nothing there (e.g. ligaments of a model without them)
        lines.append(f"{r.phase:6s} {r.group:9s} "
                     + " ".join(f"{100 * r.mean[m] / body_weight:13.2f}" for m in models) + " "
                     + " ".join(f"{100 * r.rms_vs_points[m] / body_weight:16.2f}"
                                for m in models if m != "points"))
    return "\n".join(lines)


def write_csv(rows, path: Path, body_weight: float) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["phase", "group", "contact_model", "mean_N", "peak_N", "rms_vs_points_N",
                    "mean_bw", "rms_vs_points_bw"])
        for r in rows:
            for m in r.mean:
                w.writerow([r.phase, r.group, m, f"{r.mean[m]:.6g}", f"{r.peak[m]:.6g}",
                            f"{r.rms_vs_points[m]:.6g}", f"{r.mean[m] / body_weight:.6g}",
                            f"{r.rms_vs_points[m] / body_weight:.6g}"])
    return path


def plot(results: dict, labels: list, path: Path, foot: str = "r", title: str = "") -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    series = {cm: group_series(r, foot) for cm, r in results.items()}
    any_r = next(iter(results.values()))
    t = np.array([r.time for r in any_r])
    bw = any_r[0].layout.body_weight
    gs = [g for g in MAJOR + ("CONTRA", "GRAVITY", "VELOCITY", "INERTIAL", "SUM")
          if any(np.abs(s[g]).max() > 0.002 * bw for s in series.values()) or g == "SUM"]
    ncol = 4
    nrow = math.ceil(len(gs) / ncol)
    fig, axs = plt.subplots(nrow, ncol, figsize=(4 * ncol, 2.5 * nrow), sharex=True, squeeze=False)
    colors = {"points": "0.55", "rolling": "C3", "weld": "C0"}
    widths = {"points": 2.6, "rolling": 1.1, "weld": 1.1}
    shade = {"early": "#f3e6d0", "mid": "#e2f0d9", "late": "#dde6f3"}
    lab = list(labels)
    for ax, g in zip(axs.flat, gs):
        i = 0
        while i < len(lab):
            j = i
            while j + 1 < len(lab) and lab[j + 1] == lab[i]:
                j += 1
            if lab[i] in shade:
                ax.axvspan(t[i], t[j], color=shade[lab[i]], lw=0)
            i = j + 1
        for cm, s in series.items():
            ax.plot(t, s[g] / bw, color=colors.get(cm, None), lw=widths.get(cm, 1.1), label=cm)
        if g == "SUM":
            ax.plot(t, series["points"]["MEASURED"] / bw if "points" in series else t * 0,
                    "g:", lw=1.0, label="measured")
        ax.set_title(g, fontsize=9)
        ax.grid(alpha=0.3)
    for ax in list(axs.flat)[len(gs):]:
        ax.axis("off")
    axs.flat[0].legend(fontsize=7)
    fig.supylabel(f"vertical GRF on the {'right' if foot == 'r' else 'left'} foot (BW)")
    fig.supxlabel("time (s); shading: early / mid / late stance")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


# --------------------------------------------------------------------------------------------
# The command
# --------------------------------------------------------------------------------------------
def is_opensim_spec(spec: str) -> bool:
    return spec == "opensim" or (Path(spec).is_dir() and (Path(spec) / "reference_cmc").is_dir())


def run(trial: str, output: Path | None = None, model_spec: str = "default", foot: str = "r",
        threshold_bw: float = 0.01, max_frames: int | None = None, quiet: bool = False,
        actuators: str | None = None, contacts: str | None = None) -> dict:
    """Decompose ``trial`` (an MCAP of GaitStates, or "opensim" / the OpenSim data folder) with
    the three contact models; print the table, write ``<stem>_contact.csv`` and ``.png``.
    ``actuators`` / ``contacts``: as for ``decompose`` (a recording imported with contact points
    is compared on the points it was imported with)."""
    from .errors import InputError
    if is_opensim_spec(trial):
        from .opensim_iaa import Trial, data_dir
        t = Trial.subject01(None if trial == "opensim" else Path(trial))
        miss = t.missing()
        if miss:
            raise InputError(f"OpenSim trial files missing: {', '.join(miss[:3])} "
                             f"(data folder {data_dir() if trial == 'opensim' else trial})")
        model, states = opensim_trial(t)
        stem = t.name
    else:
        p = Path(trial)
        if not p.exists():
            hint = (" (the bundled simulated walk: make it with `gait-support simulate --output "
                    "bags/normal_walk.mcap`, or compare the OpenSim trial: `gait-support "
                    "compare-contact opensim`)") if p.name == "normal_walk.mcap" else ""
            raise FileNotFoundError(f"{trial}: no such file{hint}")
        from . import bag
        from .model import load_model
        model = load_model(model_spec, actuators, contacts)
        states = list(bag.read_states(p))
        if not states:
            raise InputError(f"{trial}: no /gait_support/state messages")
        if not states[0].contact_names:
            raise InputError(f"{trial}: the states carry per-foot loads only; the point and weld "
                             "contact models need per-point contact forces")
        stem = p.stem
    if max_frames:
        states = states[:max_frames]
    from .state import StateError
    try:
        results, states = decompose_all(model, states, threshold_bw)
    except StateError as e:
        hint = ("" if contacts else " (states made with other contact points than the model's, "
                "e.g. imported with --contact points: give their contacts file, --contacts)")
        raise InputError(f"{trial}: {e}{hint}") from None
    labels = phase_labels(model, states, foot, threshold_bw)
    rows = compare(results, labels, foot)
    bw = model.body_weight
    counts = {ph: labels.count(ph) for ph in PHASES}
    output = Path(output) if output else Path("out/compare_contact")
    output.mkdir(parents=True, exist_ok=True)
    csv_path = write_csv(rows, output / f"{stem}_contact.csv", bw)
    png = plot(results, labels, output / f"{stem}_contact.png", foot,
               f"{stem}: contact models points / rolling / weld, threshold {threshold_bw:g} BW")
    table = format_table(rows, bw, counts)
    closure = {cm: float(max(r.closure_error for r in res)) for cm, res in results.items()}
    if not quiet:
        print(f"{trial}: {len(states)} frames, model {model.name}, foot {foot}")
        print(table)
        print("largest closure error (N): " + ", ".join(f"{k} {v:.3g}" for k, v in closure.items()))
        print(f"{csv_path}, {png} written")
    return {"rows": rows, "counts": counts, "closure_max_n": closure, "csv": str(csv_path),
            "png": str(png), "frames": len(states), "body_weight": bw, "results": results,
            "labels": labels}
