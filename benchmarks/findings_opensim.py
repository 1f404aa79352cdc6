"""Issue 9: the seed's ten statements on a real recording — OpenSim's subject01 walk (gait2354) —
decomposed with the seed's own contact model, to tell which misses on the simulated walk come
from that walk and which from the method.

Inputs (read by path from ../shared/data/opensim_gait2354, nothing written there): the IK
kinematics (0.4–1.6 s, smoothing splines at ``--cutoff`` Hz, evaluated at ``--rate`` Hz), the
force plates, and muscle forces by static optimization (``gait_support.static_optimization``,
CMC's reserve and residual actuators take what the muscles cannot), since OpenSim's CMC forces
cover only 0.83–1.19 s. Contact: the seed's model (a), five points per foot placed from the
trial's COP path and the measured load split over them reproducing the COP
(``compare_contact.plate_contacts`` / ``split_states``, what ``gait-support import-opensim
--contact points`` does); points above 1 % BW are held.
The right foot's stance (HS 0.615 s, TO 1.42 s at the 1 % BW threshold) is checked by
``gait_support.findings``:

    .venv/bin/python benchmarks/findings_opensim.py [--rate 200] [--cutoff 6] [--csv out.csv]
"""
import argparse
import sys
import time
from pathlib import Path

import numpy as np

from gait_support.compare_contact import opensim_trial, plate_contacts, split_states
from gait_support.compare_opensim import load_model
from gait_support.decomposition import Decomposer
from gait_support.findings import check
from gait_support.opensim_iaa import Trial
from gait_support.opensim_import import import_trial
from gait_support.opensim_model import with_contacts
from gait_support.static_optimization import StaticOptimizer
from gait_support.summary import MAJOR, collect, stances


def trial_states(rate: float, cutoff: float, t0: float = 0.45, t1: float = 1.55):
    """(model with contact points and CMC's reserve actuators, per-point GaitStates) — what
    ``gait-support import-opensim --contact points --rate R`` writes."""
    trial = Trial.subject01()
    model = load_model(trial)  # with CMC's residual and reserve actuators
    ik = Path(trial.grf_xml).parent / "subject01_walk1_ik.mot"
    _, states = import_trial(trial.model, ik, grf=trial.grf_xml, start=t0, end=t1, rate=rate,
                             cutoff_hz=cutoff)
    model = with_contacts(model, plate_contacts(model, states))
    return model, split_states(model, states)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rate", type=float, default=200.0)
    ap.add_argument("--cutoff", type=float, default=6.0)
    ap.add_argument("--csv", default=None)
    a = ap.parse_args()
    t_start = time.time()
    model, states = trial_states(a.rate, a.cutoff)
    so = StaticOptimizer(model)
    states = [so.solve(st) for st in states]
    dec = Decomposer(model)  # the seed's contact model, 1 % BW threshold
    res = [dec.decompose(st) for st in states]
    s = collect(res)
    bw = model.body_weight
    closure = max(abs(r.closure_error) for r in res)
    acts = np.array([np.abs(st.actuator_forces).max() for st in states])
    print(f"subject01_walk1, {len(states)} frames at {a.rate:g} Hz ({a.cutoff:g} Hz smoothing), "
          f"static optimization; largest reserve or residual {acts.max():.1f} N·m or N"
          f"; largest closure error {closure:.2e} N")
    fs = check(s, "r")
    for f in fs:
        print("  " + f.line())
    print(f"  {sum(bool(f.met) for f in fs)} of {len(fs)} met ({time.time() - t_start:.0f} s)")
    # mid-stance (CTO→HO) inside CMC's window, with SO's forces and with CMC's own
    ev = stances(s, "r")[0]
    m2, cmc_states = opensim_trial()
    d2 = Decomposer(m2)
    s2 = collect(d2.decompose(st) for st in cmc_states)
    lo, hi = max(ev["CTO"], s2.time[0]), min(ev["HO"], s2.time[-1])
    print(f"  mid-stance means, {lo:.3f}–{hi:.3f} s (CTO→HO within CMC's window), BW:")
    for name, ser in (("static optimization", s), ("CMC (reference)", s2)):
        w = (ser.time >= lo) & (ser.time <= hi)
        vals = {g: ser.group("r", kind="muscle", group=g, side="r")[w].mean() / bw
                for g in ("GMEDA", "GMEDP", "VAS", "GMAX", "SOL", "GAS", "DF")}
        grav = ser.group("r", kind="gravity")[w].mean() / bw
        grf = ser.measured[w, 0].mean() / bw
        print(f"    {name:20s} GMED {vals['GMEDA'] + vals['GMEDP']:.2f} (A {vals['GMEDA']:.2f}, "
              f"P {vals['GMEDP']:.2f}), VAS {vals['VAS']:.2f}, GMAX {vals['GMAX']:.2f}, SOL "
              f"{vals['SOL']:.2f}, GAS {vals['GAS']:.2f}, gravity {grav:.2f}; GRF {grf:.2f} "
              f"({int(w.sum())} frames)")
    ik = model.coordinate_index["knee_angle_r"]
    w = (s.time >= lo) & (s.time <= hi)
    kn = -np.rad2deg(np.array([st.q[ik] for st in states]))[w]  # gait2354: flexion negative
    print(f"    right knee flexion there {kn.min():.0f}–{kn.max():.0f}°")
    if a.csv:
        with open(a.csv, "w") as fh:
            fh.write("time_s,measured_r_N," + ",".join(MAJOR) + ",gravity,velocity\n")
            for i, t in enumerate(s.time):
                row = [s.group("r", kind="muscle", group=g, side="r")[i] for g in MAJOR]
                fh.write(f"{t:.4f},{s.measured[i, 0]:.2f}," + ",".join(f"{v:.2f}" for v in row)
                         + f",{s.group('r', kind='gravity')[i]:.2f},"
                         f"{s.group('r', kind='velocity')[i]:.2f}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
