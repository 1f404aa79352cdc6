"""Issue 9 experiments on the simulated walk: the swing join ("offset" or "spline") against
min_knee_flexion, either construction (GRF first, the bundled walk's; or kinematics first, its
KINEMATICS_PRESET), the heel points moved back, any WalkParameters set; per variant the seed's ten
statements (right foot) and the walk's quality numbers. One variant per call, a JSON line appended
to --out:

    PYTHONPATH=. .venv/bin/python benchmarks/swing_sweep.py --knee 10 --join spline \
        --cutoff 3 [--heel-back 0.02] [--out sweep.jsonl]
    PYTHONPATH=. .venv/bin/python benchmarks/swing_sweep.py --construction kinematics \
        --join spline --heel-back 0.03 --set height_harmonics=6 --set height_drop=0.004 \
        --set knee_loading_extra=-4.5 --set pelvis_tilt_offset=-1 --set foot_flat=0.07 \
        --set heel_rocker_lead=0.06
"""
import argparse
import ast
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from gait_support.decomposition import Decomposer
from gait_support.default_model import DATA_FILE, model_from_dict
from gait_support.findings import check
from gait_support.simulate import (WalkDesign, WalkParameters, simulate_walk, summarize,
                                   walk_parameters)
from gait_support.summary import collect


def model_variant(heel_back: float, mtp_down: float = 0.0):
    """The default model with its heel points ``heel_back`` m further back and its MTP joint
    ``mtp_down`` m lower (0.02: the axis on the metatarsal line, which the toe rocker needs; what
    hangs on the toes moved with it, so their world positions do not change)."""
    spec = json.loads(Path(DATA_FILE).read_text())
    for c in spec["contacts"]:
        if c["role"] == "heel":
            c["location"][0] -= heel_back
        if c["body"] == "toes_r":
            c["location"][2] += mtp_down
    for b in spec["bodies"]:
        if b["name"] == "toes_r":
            b["location"][2] -= mtp_down
            b["com"][2] += mtp_down
    for m in spec["muscles"]:
        for body, pt in m["path"]:
            if body == "toes_r":
                pt[2] += mtp_down
    src = f"heel points {heel_back * 100:g} cm back"
    if mtp_down:
        src += f", MTP joint {mtp_down * 100:g} cm lower"
    return model_from_dict(spec, source=src)


def quality(model, d, states):
    BW = model.body_weight
    s = summarize(states)
    names = states[0].actuator_names
    A = np.abs(np.array([st.actuator_forces for st in states]))
    res = {n: float(A[:, i].max()) for i, n in enumerate(names) if not n.endswith("_residual")}
    top = sorted(res.items(), key=lambda kv: -kv[1])[:5]
    pos = np.array([st.contact_positions for st in states])
    f = np.array([st.contact_forces for st in states])
    loaded = np.any(f != 0, axis=2)
    both = loaded[1:] & loaded[:-1]
    slip = np.linalg.norm(pos[1:] - pos[:-1], axis=2)[both]
    qdd = np.array([st.qdd for st in states])
    zs = np.where(loaded, np.inf, pos[..., 2])
    fi, ci_ = np.unravel_index(np.argmin(zs), zs.shape)
    dip = (states[fi].contact_names[ci_], float(states[fi].time))
    feet = np.array(states[0].contact_feet)
    ci = model.coordinate_index
    sw = {}
    allmax = {}
    for side in "rl":
        swing = ~np.any(loaded[:, feet == side], axis=1)
        for r in ("hip_flexion", "knee", "ankle"):
            n = f"{r}_{side}" if f"{r}_{side}" in ci else f"{r}_angle_{side}"
            j = ci[n]
            sw[n] = float(np.abs(qdd[swing, j]).max())
            allmax[n] = float(np.abs(qdd[:, j]).max())
    legs = [i for i, n in enumerate(model.coordinates) if not n.startswith(("pelvis_", "lumbar_"))]
    # stance knee (right) on the design grid
    p = d.p
    ik = d.idx[("knee", "r")]
    ph = np.mod(d.phase(d.ts, "r"), 1.0)
    kn = np.rad2deg(d.sign[("knee", "r")] * d.Q[:, ik])
    hs = float(kn[np.argmin(np.minimum(ph, 1 - ph))])
    ms = (ph > 0.12) & (ph < p.heel_off)
    swk = (ph > p.stance)
    ftot = f[..., 2].sum(axis=1) / BW
    reserve = {key: float(max(A[:, i].max() for i, n in enumerate(names) if n.startswith(key)))
               for key in ("hip_flexion", "mtp_angle", "knee_angle")}
    return dict(peak1=s["peak1"], peak2=s["peak2"], valley=s["valley"],
                grf_total_range=(float(ftot.min()), float(ftot.max())),
                grf_dframe_max=float(np.abs(np.diff(ftot)).max()), reserve_max=reserve,
                residual_rms_pct=100 * s["residual_rms_bw"], reserves_top=top,
                loaded_z_max=float(np.abs(pos[..., 2][loaded]).max()),
                slip_max=float(slip.max()), swing_z_min=float(pos[..., 2][~loaded].min()), swing_dip_at=dip,
                swing_qdd=sw, all_qdd=allmax, legs_qdd_max=float(np.abs(qdd[:, legs]).max()),
                knee_hs=hs, knee_midstance=(float(kn[ms].min()), float(kn[ms].max())),
                knee_swing_peak=float(kn[swk].max()))


def walk_params(a) -> tuple:
    """(WalkParameters, the values set) of the command line's variant (construction, join, --knee,
    --lift, --set key=value)."""
    kw = dict(swing_join=a.join, swing_cutoff=a.cutoff, swing_order=a.order,
              swing_intervals=a.intervals)
    if getattr(a, "knee", None) is not None:
        kw["min_knee_flexion"] = a.knee
    if getattr(a, "lift", None) is not None:
        kw["swing_knee_lift"] = a.lift
    for kv in a.set:
        k, v = kv.split("=")
        d0 = getattr(WalkParameters(), k)
        kw[k] = ast.literal_eval(v) if isinstance(d0, (tuple, bool)) else type(d0)(v)
    base = WalkParameters() if a.construction == "grf" else walk_parameters("kinematics")
    return replace(base, **kw), kw


def variant_arguments(ap):
    """The options that make a variant (model and WalkParameters; :func:`walk_params` reads
    them), added to ``ap``."""
    ap.add_argument("--construction", default="grf", choices=("grf", "kinematics"))
    ap.add_argument("--knee", type=float, default=None, help="min_knee_flexion (default: the "
                    "construction's)")
    ap.add_argument("--join", default="offset")
    ap.add_argument("--cutoff", type=float, default=3.5)
    ap.add_argument("--order", type=int, default=3)
    ap.add_argument("--intervals", type=int, default=40)
    ap.add_argument("--lift", type=float, default=None)
    ap.add_argument("--heel-back", type=float, default=0.0)
    ap.add_argument("--mtp-down", type=float, default=0.0)
    ap.add_argument("--set", action="append", default=[], help="extra WalkParameters key=value")
    return ap


def main():
    ap = variant_arguments(argparse.ArgumentParser())
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    t0 = time.time()
    model = model_variant(a.heel_back, a.mtp_down)
    p, kw = walk_params(a)
    d = WalkDesign(model, p).build()
    states = simulate_walk(model, params=p, design=d)
    q = quality(model, d, states)
    dec = Decomposer(model)
    sr = collect(dec.decompose(st) for st in states)
    fs = check(sr, "r")
    q["velocity_absmax_bw"] = float(np.abs(sr.group("r", kind="velocity")).max()
                                    / model.body_weight)
    out = dict(construction=a.construction, params=kw, heel_back=a.heel_back, mtp_down=a.mtp_down, met=int(sum(bool(f.met) for f in fs)),
               findings=[f.line() for f in fs], quality=q, seconds=time.time() - t0)
    txt = json.dumps(out, default=float)
    if a.out:
        with open(a.out, "a") as fh:
            fh.write(txt + "\n")
    print(f"{a.construction} heel_back {a.heel_back} {kw}: {out['met']} of {len(fs)}")
    for line in out["findings"]:
        print("  " + line)
    print("  quality:", json.dumps(q))
    return 0


if __name__ == "__main__":
    sys.exit(main())
