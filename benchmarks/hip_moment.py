"""Issue 9 diagnostic: the stance (right) hip's net sagittal moment by inverse dynamics, and what
makes it. Same variant options as ``swing_sweep.py`` (``--construction``, ``--join``,
``--heel-back``, ``--set key=value``); ``--bundled`` reads bags/normal_walk.mcap instead.

    PYTHONPATH=. .venv/bin/python benchmarks/hip_moment.py --construction kinematics \
        --join spline --heel-back 0.03 --set height_harmonics=6 --set height_drop=0.004 \
        --set knee_loading_extra=-4.5 --set pelvis_tilt_offset=-1 --set foot_flat=0.07 \
        --set heel_rocker_lead=0.06

τ = M(q)q̈ + h(q, q̇) − Σ Jᵢᵀ fᵢ (Pinocchio), row hip_flexion_r, in N·m/kg, printed with extension
positive (``ext``). The same moment is split two ways about the hip centre O and the hip flexion
axis a (world), which must both give τ:

* bottom-up (right leg: femur, tibia, foot, toes): τ = a·[Σ_R (D_b − G_b) − Σ_{i∈R} (pᵢ − O) × fᵢ],
  with the GRF's part split into its horizontal (fx, fy) and vertical (fz) components;
* top-down (pelvis + torso, left leg): τ = a·[Σ_U (G_b − D_b) + Σ_{i∈L} (pᵢ − O) × fᵢ];

D_b the body's dynamic wrench (rate of momentum) moment about O, G_b its weight's moment.

Measured (issue 9, the best kinematics-first variant above; phases t / 1.1 s from right heel
strike): extensor 0.0 / −0.19 / −0.81 / +1.85 / −0.26 N·m/kg at 5 / 10 / 13 / 20 / 30 %, flexor
−1.88 at t = 0.13 s, +2.16 at 0.20 s. Bottom-up at 0.13 s: vertical GRF +1.35, horizontal GRF −3.22
(right Fx −0.37 BW), leg −0.0; top-down: the left (swing) leg −1.70, pelvis + torso −0.26. The
cause: around the left toe off (t ≈ 0.11–0.125 s) the left hip accelerates into extension (−85
rad/s²) and the knee toward extension (+155), then both reverse (+105, −173 rad/s² at 0.18–0.2 s):
the whole body's L̇_y swings +2.2 → −2.35 N·m/kg, which the design's moment balance
m z c̈_x = (c_x − p_x) F_z − L̇_y turns into a braking spike and then a propulsive Fx (−0.37 →
+0.17 BW by 0.2 s). The bundled walk has the same pattern (−0.59 at t = 0.145 s, +3.55 at 0.195 s).
``stance=0.58`` (+ ``pelvis_tilt_offset=-2``) keeps it extensor from 8 % to ~35 % (+0.18 / +0.44 /
+0.92 / +0.03 at 10 / 13 / 20 / 30 %), but the first peak is still VAS, GMEDA, GMEDP (GMAX ~0.06 BW).
"""
import argparse
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin

sys.path.insert(0, str(Path(__file__).parent))
from swing_sweep import model_variant, walk_params  # noqa: E402

from gait_support.simulate import (ForceSolver, WalkDesign, WalkParameters, _Kin,  # noqa: E402
                                   simulate_walk)


def build(a):
    if a.bundled:
        from gait_support import bag
        from gait_support.model import load_model
        model = load_model("default")
        return model, list(bag.read_states("bags/normal_walk.mcap")), WalkParameters()
    model = model_variant(a.heel_back, a.mtp_down)
    p, _ = walk_params(a)
    states = simulate_walk(model, params=p, design=WalkDesign(model, p).build())
    return model, states, p


class HipID:
    def __init__(self, model, p):
        self.model = model
        self.kin = _Kin(model)
        self.solver = ForceSolver(model, self.kin, p)
        pm = self.kin.pm
        self.mass = sum(pm.inertias[i].mass for i in range(1, pm.njoints))
        jid = {n: i for i, n in enumerate(pm.names)}
        self.j_hip = jid["hip_r"]
        self.right = {jid[n] for n in ("hip_r", "knee_r", "ankle_r", "mtp_r")}
        self.pelvis = {jid["ground_pelvis"], jid["lumbar"]}
        self.left = {jid[n] for n in ("hip_l", "knee_l", "ankle_l", "mtp_l")}
        self.i_hip = model.coordinate_index["hip_flexion_r"]
        self.g = pm.gravity.linear.copy()

    def frame(self, st):
        model, kin, pm = self.model, self.kin, self.kin.pm
        data = kin.data
        q, qd, qdd = st.q, st.qd, st.qdd
        qf, vf, af, T = model.coordinate_map.full(q, qd)
        a_full = T @ qdd + af
        # ID row by the solver's own route: b = M q̈ + h − τ_lig; net = b + τ_lig − Σ Jᵀ f
        b, R = self.solver.dynamics(q, qd, qdd)
        tau_lig = self.solver.ligament_torque(q, qd)
        jf = np.zeros(model.n)
        for name, f in zip(st.contact_names, st.contact_forces):
            jf += self.solver.contact_jacobian(name).T @ f
        net = (b + tau_lig - jf)[self.i_hip]
        muscle = float(R[self.i_hip] @ st.muscle_forces)
        act = sum(f for a_, f in zip(model.actuators, st.actuator_forces)
                  if a_.coordinate == "hip_flexion_r")
        # wrenches about O, projected on the hip flexion axis
        pin.forwardKinematics(pm, data, qf, vf, a_full)
        pin.updateFramePlacements(pm, data)
        O = data.oMi[self.j_hip].translation.copy()
        J = pin.computeJointJacobians(pm, data, qf)
        Jh = pin.getJointJacobian(pm, data, self.j_hip, pin.LOCAL_WORLD_ALIGNED) @ T
        ax = Jh[3:, self.i_hip]
        ax = ax / np.linalg.norm(ax)
        parts = {}
        for i in range(1, pm.njoints):
            Y = pm.inertias[i]
            v, acc = data.v[i], data.a[i]
            f_loc = Y * acc + v.cross(Y * v)  # dynamic wrench, local frame (spatial algebra)
            fw = data.oMi[i].act(f_loc)  # world frame, about the world origin
            D = fw.angular - np.cross(O, fw.linear)  # about O
            c = data.oMi[i].act(Y.lever)
            G = np.cross(c - O, Y.mass * self.g)
            parts[i] = (float(ax @ D), float(ax @ G))
        grf = {"r_h": 0.0, "r_v": 0.0, "l": 0.0}
        feet = np.array(st.contact_feet)
        for fo, pt, f in zip(feet, st.contact_positions, st.contact_forces):
            if fo == "r":
                grf["r_h"] += float(ax @ np.cross(pt - O, np.array([f[0], f[1], 0.0])))
                grf["r_v"] += float(ax @ np.cross(pt - O, np.array([0.0, 0.0, f[2]])))
            else:
                grf["l"] += float(ax @ np.cross(pt - O, f))
        m = self.mass
        legD = sum(parts[i][0] for i in self.right)
        legG = sum(parts[i][1] for i in self.right)
        bottom = legD - legG - grf["r_h"] - grf["r_v"]
        pelD = sum(parts[i][0] for i in self.pelvis)
        pelG = sum(parts[i][1] for i in self.pelvis)
        lD = sum(parts[i][0] for i in self.left)
        lG = sum(parts[i][1] for i in self.left)
        top = (pelG - pelD) + (lG - lD) + grf["l"]
        pin.computeCentroidalMomentumTimeVariation(pm, data, qf, vf, a_full)
        Ldot = data.dhg.angular.copy()
        com = data.com[0].copy()
        ftot = st.contact_forces.sum(axis=0)
        fr = st.contact_forces[feet == "r"].sum(axis=0)
        pr = st.contact_positions[feet == "r"]
        wz = st.contact_forces[feet == "r", 2]
        cop = (pr * wz[:, None]).sum(axis=0) / wz.sum() if wz.sum() > 0 else np.full(3, np.nan)
        # extension positive (the flexion coordinate's torque, negated)
        return dict(t=st.time, ext=-net / m, check_bottom=-bottom / m, check_top=-top / m,
                    muscle=-muscle / m, lig=-float(tau_lig[self.i_hip]) / m, act=-act / m,
                    grf_h=grf["r_h"] / m, grf_v=grf["r_v"] / m, leg_inertia=-legD / m,
                    leg_gravity=legG / m, pel_inertia=pelD / m, pel_gravity=-pelG / m,
                    left_leg=(lD - lG) / m, left_grf=-grf["l"] / m,
                    Fx=fr[0] / self.model.body_weight, Fz=fr[2] / self.model.body_weight,
                    cop_minus_hip=cop[0] - O[0], hip_height=O[2] - (cop[2] if wz.sum() > 0 else 0),
                    pelvis_tilt=np.rad2deg(st.q[self.model.coordinate_index["pelvis_tilt"]]),
                    hip_flex=np.rad2deg(st.q[self.i_hip]), Ldot_y=Ldot[1] / m,
                    FxTot=ftot[0] / self.model.body_weight, com_minus_hip=com[0] - O[0],
                    knee=np.rad2deg(st.q[self.model.coordinate_index["knee_angle_r"]]),
                    resid=(-bottom + top) / m)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--construction", default="kinematics", choices=("grf", "kinematics"))
    ap.add_argument("--join", default="spline")
    ap.add_argument("--heel-back", type=float, default=0.0)
    ap.add_argument("--mtp-down", type=float, default=0.0)
    ap.add_argument("--cutoff", type=float, default=3.5)
    ap.add_argument("--order", type=int, default=3)
    ap.add_argument("--intervals", type=int, default=40)
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--bundled", action="store_true")
    ap.add_argument("--cycle", type=float, default=None)
    ap.add_argument("--phases", default="0.02,0.05,0.08,0.10,0.13,0.16,0.20,0.25,0.30,0.40,0.50")
    ap.add_argument("--times", default=None, help="t0,t1,dt: print these times instead")
    a = ap.parse_args()
    model, states, p = build(a)
    hid = HipID(model, p)
    cyc = a.cycle or p.cycle_time
    # right heel strike is t = 0 (phase 0 of the design); its points are loaded a little later
    t_hs = next(st.time for st in states
                if np.any(st.contact_forces[np.array(st.contact_feet) == "r", 2] > 0))
    rows = []
    for st in states:
        r = hid.frame(st)
        r["ph"] = r["t"] / cyc
        rows.append(r)
    ph = np.array([r["ph"] for r in rows])
    ext = np.array([r["ext"] for r in rows])
    stance = (ph >= 0) & (ph <= p.stance)
    sign = np.sign(ext[stance])
    cross = [ph[stance][k + 1] for k in range(len(sign) - 1) if sign[k] > 0 >= sign[k + 1]]
    print(f"mass {hid.mass:.2f} kg, right foot loaded from t={t_hs:.3f}; extensor→flexor crossings at phases "
          f"{[round(c, 3) for c in cross]}; ext peak {ext[stance].max():.3f} N·m/kg at "
          f"{ph[stance][np.argmax(ext[stance])]:.3f}; flexor peak {ext[stance].min():.3f} at "
          f"{ph[stance][np.argmin(ext[stance])]:.3f}")
    keys = ["ph", "t", "ext", "muscle", "act", "grf_v", "grf_h", "leg_inertia", "leg_gravity",
            "pel_inertia", "pel_gravity", "left_leg", "left_grf", "resid", "Fz", "Fx", "FxTot",
            "Ldot_y", "cop_minus_hip", "com_minus_hip", "hip_height", "pelvis_tilt", "hip_flex", "knee"]
    def at(key, x):
        return float(np.interp(x, ph, [r[key] for r in rows]))
    win = (ph >= 0.0) & (ph <= 0.30)
    print("SUMMARY ext@5/10/13/20/30% " + " ".join(f"{at('ext', x):+.2f}" for x in
          (0.05, 0.10, 0.13, 0.20, 0.30)) +
          f" | ext min 5-20% {ext[(ph >= .05) & (ph <= .2)].min():+.2f} max {ext[win].max():+.2f}"
          f" | Fx_r min/max 0-30% {min(r['Fx'] for r, w in zip(rows, win) if w):+.3f}/"
          f"{max(r['Fx'] for r, w in zip(rows, win) if w):+.3f} BW"
          f" | Ldot_y range 0-30% {min(r['Ldot_y'] for r, w in zip(rows, win) if w):+.2f}/"
          f"{max(r['Ldot_y'] for r, w in zip(rows, win) if w):+.2f} N m/kg"
          f" | last ext->flex crossing {max([c for c in cross if c < 0.5], default=float('nan')):.3f}")
    print(" ".join(f"{k[:8]:>8s}" for k in keys))
    if a.times:
        t0, t1, dt = (float(x) for x in a.times.split(","))
        sel = [int(np.argmin(np.abs(np.array([r["t"] for r in rows]) - t)))
               for t in np.arange(t0, t1 + 1e-9, dt)]
    else:
        sel = [int(np.argmin(np.abs(ph - float(x)))) for x in a.phases.split(",")]
    for i in sel:
        r = rows[i]
        print(" ".join(f"{r[k]:8.3f}" for k in keys))
    return 0


if __name__ == "__main__":
    sys.exit(main())
