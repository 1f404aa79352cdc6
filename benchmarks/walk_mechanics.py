"""Issue 9 diagnostic: the mechanics on which the seed's mid-stance and first-peak statements turn,
on a simulated walk and on OpenSim's subject01 walk side by side (inverse dynamics with Pinocchio,
τ = M(q)q̈ + h(q, q̇) − τ_lig − Σ Jᵢᵀ fᵢ, in N·m/kg; right foot, phases of its stance HS → TO).

    .venv/bin/python benchmarks/walk_mechanics.py                # the bundled walk
    .venv/bin/python benchmarks/walk_mechanics.py --no-subject   # without ../shared
    PYTHONPATH=. .venv/bin/python benchmarks/walk_mechanics.py --variant --construction \
        kinematics --join spline --heel-back 0.03 --set ...      # a swing_sweep.py variant

Three tables per walk:

1. stance: knee flexion, net knee moment (extensor +), the right foot's centre of pressure ahead of
   the knee centre, the vasti's knee moment — what the vasti's mid-stance share follows;
2. around the first peak (GRF maximum between FF and CTO + 0.05 s): the stance hip's flexion,
   abductor and internal-rotation moments (extensor, abductor, internal +), the foot's free moment
   about its centre of pressure, its medio-lateral force, the whole body's L̇ (about the COM) and
   gluteus maximus's force — what decides whether gluteus maximus helps make the first peak;
3. the other (left) leg's pre-swing, 0.12 s before its toe off to toe off: hindfoot pitch (heel
   up +), hip, knee and ankle angles and rates — where that L̇ comes from.

subject01: the path of ``benchmarks/findings_opensim.py`` (IK at 200 Hz, 6 Hz smoothing, the plates
split over five points per foot, static optimization); the split has no free moment (the plates'
measured one, ``ground_torque_y``, is −0.9…+4.4 N·m on the right plate over the stance).
"""
import argparse
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin

sys.path.insert(0, str(Path(__file__).parent))

from gait_support.decomposition import Decomposer  # noqa: E402
from gait_support.simulate import ForceSolver, WalkParameters, _Kin  # noqa: E402
from gait_support.findings import _events_of, check  # noqa: E402
from gait_support.summary import collect  # noqa: E402


class Mechanics:
    """Per-frame inverse dynamics and kinematics of one walk (states on ``model``)."""

    def __init__(self, model, states):
        self.model, self.states = model, states
        self.kin = _Kin(model)
        self.solver = ForceSolver(model, self.kin, WalkParameters())
        self.ci = model.coordinate_index
        self.mkg = model.body_weight / 9.81
        dec = Decomposer(model)
        series = collect([dec.decompose(st) for st in states])
        self.events = _events_of(series, "r")
        self.findings = check(series, "r")
        self.grf_r = series.measured[:, 0]  # the right foot's vertical GRF, as the check reads it
        self.times = np.array([st.time for st in states])
        names = model.muscle_names
        self.vas = [i for i, n in enumerate(names) if n.startswith(("vas", "VAS"))]
        self.gmax = [i for i, n in enumerate(names) if n.startswith(("glut_max", "gmax"))]
        self.rows = [self.frame(st) for st in states]  # each state's inverse dynamics, once

    def at(self, t):
        """(state, its row) nearest to time t."""
        i = int(np.argmin(np.abs(self.times - t)))
        return self.states[i], self.rows[i]

    def frame(self, st):
        m, ci, kin = self.model, self.ci, self.kin
        b, R = self.solver.dynamics(st.q, st.qd, st.qdd)
        jf = np.zeros(m.n)
        for name, f in zip(st.contact_names, st.contact_forces):
            jf += self.solver.contact_jacobian(name).T @ f
        net = (b + self.solver.ligament_torque(st.q, st.qd) - jf) / self.mkg
        feet = np.array(st.contact_feet)
        P, F = st.contact_positions[feet == "r"], st.contact_forces[feet == "r"]
        Ft = F.sum(axis=0)
        cop = (P * F[:, 2:3]).sum(axis=0) / Ft[2] if Ft[2] > 1.0 else np.full(3, np.nan)
        tz = float(np.cross(P - cop, F).sum(axis=0)[2]) if Ft[2] > 1.0 else 0.0
        kin.fk(st.q)
        knee_x = kin.pose("tibia_r").translation[0]
        R_c = kin.pose("calcn_l").rotation
        qf, vf, af, T = m.coordinate_map.full(st.q, st.qd)
        pin.computeCentroidalMomentumTimeVariation(kin.pm, kin.data, qf, vf, T @ st.qdd + af)
        deg = np.rad2deg
        return dict(
            knee=-deg(st.q[ci["knee_angle_r"]]), knee_ext=net[ci["knee_angle_r"]],
            cop_knee=cop[0] - knee_x,
            vas=float(R[ci["knee_angle_r"], self.vas] @ st.muscle_forces[self.vas]) / self.mkg,
            hip_ext=-net[ci["hip_flexion_r"]], hip_abd=-net[ci["hip_adduction_r"]],
            hip_int=net[ci["hip_rotation_r"]], tz=tz / self.mkg, fy=Ft[1] / m.body_weight,
            fz=Ft[2] / m.body_weight, ldot=kin.data.dhg.angular / self.mkg,
            gmax=float(st.muscle_forces[self.gmax].sum()),
            pitch_l=-deg(np.arcsin(np.clip(R_c[2, 0], -1.0, 1.0))),
            hip_l=deg(st.q[ci["hip_flexion_l"]]), hip_l_d=st.qd[ci["hip_flexion_l"]],
            knee_l=-deg(st.q[ci["knee_angle_l"]]), knee_l_d=-st.qd[ci["knee_angle_l"]],
            ankle_l=deg(st.q[ci["ankle_angle_l"]]), ankle_l_d=st.qd[ci["ankle_angle_l"]])

    def report(self, label):
        ev = self.events
        hs, to = ev["HS"], ev["TO"]
        print(f"== {label}: HS {hs:.3f}, FF {ev['FF']:.3f}, CTO {ev['CTO']:.3f}, "
              f"HO {ev['HO']:.3f}, TO {to:.3f} s")
        print("  1. stance    phase     t   knee°  knee ext  COP−knee m  VAS ext")
        for f in np.arange(0.0, 1.0001, 0.1):
            st, r = self.at(hs + f * (to - hs))
            print(f"               {f:4.1f}  {st.time:.3f}  {r['knee']:5.1f}  {r['knee_ext']:+7.2f}"
                  f"  {r['cop_knee']:+9.3f}  {r['vas']:+7.2f}")
        w = (self.times >= ev["CTO"]) & (self.times <= ev["HO"])
        rows = [r for r, k in zip(self.rows, w) if k]
        print(f"     CTO→HO means: knee {np.mean([r['knee'] for r in rows]):.1f}°, knee extensor "
              f"{np.mean([r['knee_ext'] for r in rows]):+.2f}, by the vasti "
              f"{np.mean([r['vas'] for r in rows]):+.2f} N·m/kg")
        w = (self.times >= ev["FF"]) & (self.times <= ev["CTO"] + 0.05)  # the check's window
        t1 = self.times[np.nonzero(w)[0][np.argmax(self.grf_r[w])]]
        print(f"  2. first peak t = {t1:.3f} s   hip ext  abd   int  | Tz     Fy    Fz  | "
              "L̇x    L̇y    L̇z  | GMAX N")
        for dt in (-0.04, -0.02, 0.0, 0.02, 0.04):
            st, r = self.at(t1 + dt)
            L = r["ldot"]
            print(f"     {st.time:.3f}  {r['hip_ext']:+10.2f} {r['hip_abd']:+5.2f} "
                  f"{r['hip_int']:+5.2f} |"
                  f" {r['tz']:+.3f} {r['fy']:+.2f} {r['fz']:.2f} | {L[0]:+.2f} {L[1]:+.2f} "
                  f"{L[2]:+.2f} | {r['gmax']:5.0f}")
        self._preswing()
        miss = [f.line() for f in self.findings if not f.met]
        n = len(self.findings)
        print(f"  the seed's statements: {n - len(miss)} of {n} met"
              + "".join("\n    " + x for x in miss))

    def _preswing(self):
        ev = self.events
        print("  3. left pre-swing   t−TO   pitch°  hip°  rad/s   knee°  rad/s  ankle°  rad/s")
        for dt in (-0.12, -0.09, -0.06, -0.03, 0.0):
            _, r = self.at(ev["CTO"] + dt)
            print(f"                  {dt:+6.2f}  {r['pitch_l']:6.1f} {r['hip_l']:6.1f} "
                  f"{r['hip_l_d']:+5.2f}  {r['knee_l']:6.1f} {r['knee_l_d']:+5.2f}  "
                  f"{r['ankle_l']:6.1f} {r['ankle_l_d']:+5.2f}")


def subject01():
    from findings_opensim import trial_states
    from gait_support.static_optimization import StaticOptimizer
    model, states = trial_states(200.0, 6.0)
    so = StaticOptimizer(model)
    return model, [so.solve(st) for st in states]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--walk", default="bags/normal_walk.mcap", help="a bag on the default model")
    ap.add_argument("--variant", action="store_true", help="simulate a swing_sweep.py variant "
                    "(its options follow) instead of reading --walk")
    ap.add_argument("--no-subject", action="store_true", help="skip subject01 (../shared)")
    a, rest = ap.parse_known_args()
    if rest and not a.variant:
        ap.error(f"unrecognized arguments: {' '.join(rest)} (variant options need --variant)")
    if a.variant:
        from swing_sweep import model_variant, variant_arguments, walk_params
        from gait_support.simulate import WalkDesign, simulate_walk
        va = variant_arguments(argparse.ArgumentParser()).parse_args(rest)
        model = model_variant(va.heel_back, va.mtp_down)
        p, kw = walk_params(va)
        states = simulate_walk(model, params=p, design=WalkDesign(model, p).build())
        label = f"variant {kw}"
    else:
        from gait_support import bag
        from gait_support.model import load_model
        model, states, label = load_model("default"), list(bag.read_states(a.walk)), a.walk
    Mechanics(model, states).report(label)
    if not a.no_subject:
        Mechanics(*subject01()).report("subject01 (gait2354, static optimization)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
