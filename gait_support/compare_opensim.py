"""Our decomposition against OpenSim's InducedAccelerations on the same CMC trial (issue 9, 7).

Same inputs on both sides: the model CMC used (subject01_simbody_adjusted.osim), CMC's kinematics
at the times CMC wrote its forces (Actuation_force.sto: 54 frames in 0.83–1.19 s), CMC's muscle and
actuator forces, and the measured GRF per foot. Ours: contact model "rolling" (per loaded foot the
calcaneus' material point at the COP held still + no spin about the vertical: OpenSim's
RollingOnSurfaceConstraint) with the 15 N threshold (threshold_bw = 15 N / BW).

Kinematics (``kinematics=``):
- "cmc" (default): q and q̇ from CMC's Kinematics_q/u (equal to the states OpenSim reads), q̈ from
  Kinematics_dudt — q̈ only enters our inertial term (Eq. 7); OpenSim's IAA does not use it.
- "ik": the IK .mot with a 6 Hz smoothing spline and its derivatives, at the same times (to see
  what smoothing does; not the same kinematics as OpenSim's any more).

Compared per seed group (both legs' muscles summed; vertical GRF of both feet): RMS difference
(N and % BW), Pearson correlation, peaks; and closure of each side's Σ of contributions against the
measured vertical GRF (OpenSim's "total"; ours without and with the inertial term).
"""
from __future__ import annotations

import csv
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .opensim_iaa import IAAResult, Trial

#: seed groups (Anderson & Pandy 2003, Figs. 3–4), then what else is compared
SEED_GROUPS = ("DF", "GMAX", "VAS", "GMEDA", "GMEDP", "SOL", "GAS", "HAMS", "RF", "ADM", "ILPSO",
               "ERCSPN")
EXTRA_GROUPS = ("GMEDM", "GRAVITY", "VELOCITY", "RESIDUAL", "RESERVE", "MUSCLES", "SUM")
#: groups large enough in this trial for a correlation to mean something (|peak| > 5 % BW)
BIG = 0.05


# --------------------------------------------------------------------------------------------
# Our side: the trial as gait states, decomposed
# --------------------------------------------------------------------------------------------
def load_model(trial: Trial):
    from .opensim_model import load_osim
    return load_osim(trial.model, actuators=trial.actuation)


def trial_states(trial: Trial, model=None, kinematics: str = "cmc", ik_path: Path | None = None,
                 cutoff_hz: float = 6.0):
    """(model, GaitStates, how q̇/q̈ were obtained) at Actuation_force.sto's times: q, q̇, q̈ (see
    the module docstring), CMC's muscle and actuator forces, the measured GRF per foot (force,
    COP, free torque; z-up). "cmc" goes through :func:`gait_support.opensim_import.import_trial`
    (the ``import-opensim`` path) with CMC's Kinematics_q/u/dudt, whose rows are the force rows."""
    from .opensim_data import read_actuation, read_external_loads, read_kinematics
    from .state import GaitState
    if kinematics == "cmc":
        from .opensim_import import import_trial
        m2, states = import_trial(trial.model, trial.kinematics_q, forces=trial.actuation,
                                  grf=trial.grf_xml, speeds=trial.kinematics_u,
                                  accelerations=trial.kinematics_dudt, start=trial.t0,
                                  end=trial.t1)
        model = model or m2
        return model, states, "CMC Kinematics_q/u/dudt (files; q̈ = Kinematics_dudt)"
    if kinematics != "ik":
        raise ValueError(f"kinematics: {kinematics!r} is not 'cmc' or 'ik'")
    model = model or load_model(trial)
    act = read_actuation(trial.actuation, model)
    ik = Path(ik_path) if ik_path else Path(trial.grf_xml).parent / "subject01_walk1_ik.mot"
    kin = read_kinematics(ik, model, cutoff_hz=cutoff_hz).at(act.times)
    loads = read_external_loads(trial.grf_xml).at(act.times)
    r, l = loads.foot("r"), loads.foot("l")
    out = []
    for i, t in enumerate(act.times):
        out.append(GaitState(
            time=float(t), coordinate_names=model.coordinates, q=kin.q[i], qd=kin.qd[i],
            qdd=kin.qdd[i], muscle_names=act.muscle_names, muscle_forces=act.muscle_forces[i],
            actuator_names=act.actuator_names, actuator_forces=act.actuator_forces[i],
            foot_names=("r", "l"), foot_bodies=(r.body, l.body),
            foot_forces=np.array([r.force[i], l.force[i]]),
            foot_cops=np.array([r.point[i], l.point[i]]),
            foot_torques=np.array([r.torque[i], l.torque[i]]),
            model=model.name, body_weight=model.body_weight))
    return model, out, f"IK {ik.name}, {kin.method}"


def decompose(model, states, contact_model: str = "rolling", threshold_n: float = 15.0,
              repeat: int = 1):
    """Decompose every state; returns (results, CPU seconds per frame: median over ``repeat``)."""
    from .decomposition import Decomposer
    dec = Decomposer(model, threshold_bw=threshold_n / model.body_weight,
                     contact_model=contact_model)
    results = [dec.decompose(s) for s in states]  # also warms the caches
    per = []
    for _ in range(max(repeat, 1)):
        dec.events.reset()
        c0 = time.process_time()
        for s in states:
            dec.decompose(s)
        per.append((time.process_time() - c0) / len(states))
    return results, float(np.median(per))


# --------------------------------------------------------------------------------------------
# Comparison
# --------------------------------------------------------------------------------------------
@dataclass
class GroupRow:
    group: str
    rms_n: float
    rms_bw: float
    corr: float
    peak_ours_n: float
    peak_osim_n: float
    mean_ours_n: float
    mean_osim_n: float
    big: bool


@dataclass
class Comparison:
    times: np.ndarray
    body_weight: float
    groups: dict  # group -> (ours (n,), opensim (n,)) N, vertical GRF of both feet
    rows: list  # GroupRow
    measured: np.ndarray  # (n,) N, both feet
    closure: dict  # name -> RMS N of Σ − measured
    per_contributor: dict  # contributor -> (rms N, corr)
    spin_on_fraction: float  # of the right foot's enforced frames with OpenSim's no-spin on
    notes: list = field(default_factory=list)

    def row(self, group: str) -> GroupRow:
        return next(r for r in self.rows if r.group == group)


def _corr(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.std() < 1e-12 or b.std() < 1e-12:
        return float("nan")
    return float(np.corrcoef(a, b)[0, 1])


def _osim_at(iaa: IAAResult, times: np.ndarray):
    """Rows of the OpenSim result at ``times`` (exact rows when present, else linear)."""
    idx = [int(np.argmin(np.abs(iaa.times - t))) for t in times]
    if np.max(np.abs(iaa.times[idx] - times)) < 1e-9:
        return (lambda a: np.asarray(a)[idx]), idx
    def interp(a):
        a = np.asarray(a)
        return np.column_stack([np.interp(times, iaa.times, a[:, j]) for j in range(a.shape[1])]) \
            if a.ndim == 2 else np.interp(times, iaa.times, a)
    return interp, None


def compare(results, iaa: IAAResult, model) -> Comparison:
    """Per group and contributor: our rolling decomposition vs OpenSim IAA (vertical GRF, N)."""
    lay = results[0].layout
    times = np.array([r.time for r in results])
    bw = lay.body_weight
    ours = np.array([r.fz_total for r in results])  # (n, k)
    at, _ = _osim_at(iaa, times)
    osim = at(iaa.fz["r"]) + at(iaa.fz["l"])  # (n, k_osim)
    osim_total = at(iaa.total["r"]) + at(iaa.total["l"])
    group_of = dict(zip(lay.names, lay.groups))
    kind_of = dict(zip(lay.names, lay.kinds))
    ocols = {n: j for j, n in enumerate(iaa.contributors)}
    missing = [n for n in lay.names if kind_of[n] in ("muscle", "actuator") and n not in ocols]
    notes = []
    if missing:
        notes.append(f"not in OpenSim's output: {missing[:5]}")
    groups = {}

    def add(g, oi, oo):
        o, s = groups.get(g, (np.zeros(len(times)), np.zeros(len(times))))
        groups[g] = (o + oi, s + oo)

    for j, n in enumerate(lay.names):
        k = kind_of[n]
        if n == "gravity":
            add("GRAVITY", ours[:, j], osim[:, ocols["gravity"]])
        elif n == "velocity":
            add("VELOCITY", ours[:, j], osim[:, ocols["velocity"]])
        elif k in ("muscle", "actuator") and n in ocols:
            add(group_of[n], ours[:, j], osim[:, ocols[n]])
            if k == "muscle":
                add("MUSCLES", ours[:, j], osim[:, ocols[n]])
    noninertial = [j for j, n in enumerate(lay.names) if n != "inertial"]
    groups["SUM"] = (ours[:, noninertial].sum(axis=1), osim_total)
    measured = np.array([r.measured[2] for r in results])
    rows = []
    for g in SEED_GROUPS + EXTRA_GROUPS:
        if g not in groups:
            continue
        o, s = groups[g]
        d = o - s
        rms = float(np.sqrt(np.mean(d ** 2)))
        big = max(np.abs(o).max(), np.abs(s).max()) > BIG * bw
        rows.append(GroupRow(g, rms, rms / bw, _corr(o, s), float(o[np.argmax(np.abs(o))]),
                             float(s[np.argmax(np.abs(s))]), float(o.mean()), float(s.mean()), big))
    total_with_inertial = ours.sum(axis=1)
    closure = {
        "opensim_total": float(np.sqrt(np.mean((osim_total - measured) ** 2))),
        "ours_without_inertial": float(np.sqrt(np.mean((groups["SUM"][0] - measured) ** 2))),
        "ours_with_inertial": float(np.sqrt(np.mean((total_with_inertial - measured) ** 2))),
    }
    per = {}
    for j, n in enumerate(lay.names):
        if n in ocols:
            o, s = ours[:, j], osim[:, ocols[n]]
            per[n] = (float(np.sqrt(np.mean((o - s) ** 2))), _corr(o, s))
    on = at(iaa.enforced["r"]).astype(bool)
    spin = float(np.mean(at(iaa.spin_on["r"])[on])) if on.any() else float("nan")
    if on.any() and not np.all(at(iaa.slip_on["r"])[on]):
        notes.append("OpenSim switched the right foot's no-slip constraint off at "
                     f"{int(np.sum(~at(iaa.slip_on['r'])[on]))} frames")
    return Comparison(times, bw, groups, rows, measured, closure, per, spin, notes)


def format_table(c: Comparison) -> str:
    bw = c.body_weight
    lines = [f"{'group':9s} {'RMS N':>8s} {'RMS %BW':>8s} {'corr':>7s} {'peak ours':>10s} "
             f"{'peak OpenSim':>12s} {'mean ours':>10s} {'mean OpenSim':>12s}"]
    for r in c.rows:
        lines.append(f"{r.group:9s} {r.rms_n:8.2f} {100 * r.rms_bw:8.2f} {r.corr:7.4f} "
                     f"{r.peak_ours_n:10.1f} {r.peak_osim_n:12.1f} {r.mean_ours_n:10.1f} "
                     f"{r.mean_osim_n:12.1f}" + ("" if r.big else "   (small)"))
    lines.append("closure against the measured vertical GRF (RMS over frames):")
    for k, v in c.closure.items():
        lines.append(f"  {k:24s} {v:8.2f} N  {v / bw:7.4f} BW")
    return "\n".join(lines)


def write_csv(c: Comparison, path: Path) -> Path:
    """Tidy CSV: time, group, ours N, OpenSim N, measured N."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time_s", "group", "ours_N", "opensim_N", "measured_N"])
        for g, (o, s) in c.groups.items():
            for t, a, b, m in zip(c.times, o, s, c.measured):
                w.writerow([f"{t:.6f}", g, f"{a:.6g}", f"{b:.6g}", f"{m:.6g}"])
    return path


def plot(c: Comparison, path: Path) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    gs = [g for g in SEED_GROUPS + ("GMEDM", "GRAVITY", "VELOCITY", "RESIDUAL", "SUM")
          if g in c.groups]
    ncol = 4
    nrow = math.ceil(len(gs) / ncol)
    fig, axs = plt.subplots(nrow, ncol, figsize=(4 * ncol, 2.6 * nrow), sharex=True)
    for ax, g in zip(axs.flat, gs):
        o, s = c.groups[g]
        ax.plot(c.times, s / c.body_weight, "k-", lw=2.2, alpha=0.45, label="OpenSim IAA")
        ax.plot(c.times, o / c.body_weight, "C3-", lw=1.2, label="ours (rolling)")
        if g == "SUM":
            ax.plot(c.times, c.measured / c.body_weight, "C0:", lw=1.2, label="measured")
        ax.set_title(g, fontsize=9)
        ax.grid(alpha=0.3)
    for ax in list(axs.flat)[len(gs):]:
        ax.axis("off")
    axs.flat[0].legend(fontsize=7)
    for ax in axs[-1]:
        ax.set_xlabel("time (s)")
    fig.supylabel("vertical GRF contribution (BW)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


# --------------------------------------------------------------------------------------------
# The command: gait-support compare-opensim
# --------------------------------------------------------------------------------------------
def run_comparison(trial: Trial | None = None, output: Path | None = None, *,
                   kinematics: str = "cmc", iaa_dir: Path | None = None, repeat: int = 5,
                   frames: str = "actuation", friction_coefficient: float = 0.5,
                   contact_radius: float = 0.01, residuals: str = "cmc", threshold_n: float = 15.0,
                   quiet: bool = False) -> dict:
    """OpenSim IAA (run now in ``output``/opensim, or read from ``iaa_dir``) and ours on the same
    trial; the table printed, ``compare_opensim.csv``, ``compare_opensim.png`` and ``.json`` in
    ``output``. Returns the summary (per group RMS/correlation, closure, CPU per frame, ratio)."""
    import json
    from .opensim_iaa import read_results, run_iaa
    trial = trial or Trial.subject01()
    miss = trial.missing()
    if miss:
        from .errors import InputError
        raise InputError(f"OpenSim trial files missing: {', '.join(miss[:3])}")
    output = Path(output) if output else Path("out/compare_opensim")
    output.mkdir(parents=True, exist_ok=True)
    if iaa_dir:
        iaa = read_results(Path(iaa_dir), grf_xml=trial.grf_xml)
    else:
        iaa = run_iaa(trial, output / "opensim", threshold=threshold_n,
                      friction_coefficient=friction_coefficient, contact_radius=contact_radius,
                      residuals=residuals, frames=frames)
    model, states, method = trial_states(trial, kinematics=kinematics)
    results, cpu_ours = decompose(model, states, "rolling", threshold_n, repeat=repeat)
    c = compare(results, iaa, model)
    table = format_table(c)
    write_csv(c, output / "compare_opensim.csv")
    plot(c, output / "compare_opensim.png")
    summary = {
        "trial": trial.name, "model": str(trial.model), "frames_ours": len(states),
        "frames_opensim": iaa.frames, "kinematics": f"{kinematics}: {method}",
        "opensim_settings": {k: v for k, v in iaa.settings.items() if k != "setup"},
        "opensim_cpu_s_per_frame": iaa.cpu_per_frame if not iaa_dir else None,
        "ours_cpu_s_per_frame": cpu_ours,
        "ratio": (iaa.cpu_per_frame / cpu_ours) if not iaa_dir else None,
        "spin_on_fraction": c.spin_on_fraction,
        "closure_rms_bw": {k: v / c.body_weight for k, v in c.closure.items()},
        "groups": {r.group: {"rms_n": r.rms_n, "rms_bw": r.rms_bw, "corr": r.corr,
                             "peak_ours_n": r.peak_ours_n, "peak_opensim_n": r.peak_osim_n,
                             "big": bool(r.big)} for r in c.rows},
        "notes": c.notes,
    }
    (output / "compare_opensim.json").write_text(json.dumps(summary, indent=2, default=float))
    if not quiet:
        print(f"{trial.name}: {len(states)} frames, kinematics {kinematics} ({method}); OpenSim "
              f"IAA {iaa.frames} frames" + (f", {1e3 * iaa.cpu_per_frame:.1f} ms CPU/frame"
                                            if not iaa_dir else " (read from " + str(iaa_dir) + ")"))
        print(f"ours (rolling, {threshold_n:g} N): {1e6 * cpu_ours:.0f} µs CPU/frame"
              + (f"; OpenSim / ours = {summary['ratio']:.0f}x" if summary["ratio"] else ""))
        print(f"OpenSim's no-spin constraint on in {100 * c.spin_on_fraction:.0f} % of the "
              "right foot's frames")
        print(table)
        for n in c.notes:
            print("note:", n)
        print(f"{output / 'compare_opensim.csv'}, {output / 'compare_opensim.png'}, "
              f"{output / 'compare_opensim.json'} written")
    return summary


def main_compare(a) -> int:
    """``gait-support compare-opensim`` (see :func:`run_comparison`)."""
    from .errors import InputError
    from .opensim_iaa import opensim_available
    trial = Trial.subject01(Path(a.data) if a.data else None)
    if not a.iaa_dir:
        ok, why = opensim_available()
        if not ok:
            raise InputError(f"OpenSim is needed to run InducedAccelerations: {why} "
                             "(or give --iaa-dir with an earlier run's results)")
    run_comparison(trial, Path(a.output), kinematics=a.kinematics, iaa_dir=a.iaa_dir,
                   repeat=a.repeat, frames=a.frames, friction_coefficient=a.friction_coefficient,
                   contact_radius=a.contact_radius, residuals=a.residuals)
    return 0
