"""Muscle forces when a recording has none: static optimization, frame by frame.

Per frame, the least sum of squared activations a_i = F_i / F_max,i such that the muscles'
generalized forces plus the reserve and residual actuators equal what the motion needs:

    R(q) F + Σ_j e_j u_j F_opt,j = τ_need = I(q) q̈ + h(q, q̇) − Γ(q, q̇) − Σ_k J_kᵀ f_k
    min Σ_i (F_i / F_max,i)² + Σ_j u_j²,   0 ≤ F_i ≤ F_max,i

(f_k: the measured contact loads; Γ: ligaments). Each actuator's control u_j takes the remainder of
its coordinate's equation, so the problem becomes a bounded linear least-squares problem in F
(scipy.optimize.lsq_linear); a coordinate without an actuator gets a stiff penalty instead, so its
equation holds to ~1e-6 of its scale. Activation is bounded by 1 at every length and speed (no
force–length–velocity scaling: a stated simplification).

The criterion stays unweighted here, unlike the simulated walk's (``simulate.muscle_weights``,
Σ F_max,i a_i²), because on the shared trial (subject01_walk1, right single support 0.83–1.19 s,
gait2354's muscles) the strength-weighted criterion does not track OpenSim's CMC better: forces
correlate at r = 0.994 / 0.955 / 0.900 / 0.957 (medial gastrocnemius, vastus intermedius, anterior
gluteus medius, iliacus) against 0.990 / 0.935 / 0.911 / 0.961 unweighted, and the RMS differences
from CMC grow for soleus (295 against 202 N) and gastrocnemius (435 against 321 N): CMC gives
soleus/gastrocnemius forces of 0.23, the unweighted criterion 0.52, the weighted 0.71.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pinocchio as pin
from scipy.optimize import lsq_linear

from .decomposition import Decomposer, MusclePaths, _JointKinematics, _point_jacobians
from .model import Model
from .state import GaitState

HARD = 1e4  # weight of a coordinate's equation that no actuator can take up (per N m)


class StaticOptimizer:
    def __init__(self, model: Model):
        self.model = model
        self.dec = Decomposer(model)  # for its index maps, kinematics helpers and ligament law
        self.paths = MusclePaths(model)
        self.data = model.pin_model.createData()
        self.kin = _JointKinematics(model.pin_model.njoints)
        self.fmax = np.array([m.max_isometric_force for m in model.muscles], float)
        n = model.n
        # per coordinate: the actuators on it and their optimal forces
        self.act_of = [[] for _ in range(n)]
        for j, a in enumerate(model.actuators):
            self.act_of[model.coordinate_index[a.coordinate]].append((j, a.optimal_force))
        # the equation of coordinate c costs (Σ_j F_opt,j²)^(-1/2) per N m of remainder
        self.w = np.array([1.0 / np.sqrt(sum(f * f for _, f in acts)) if acts else HARD
                           for acts in self.act_of])

    def need(self, st: GaitState):
        """τ_need (model coordinates) and R (n × muscles) at the state."""
        m, pm, data = self.model, self.model.pin_model, self.data
        qmap, _, _, cmap = self.dec._index_maps(st)
        q, qd, qdd = st.q[qmap], st.qd[qmap], st.qdd[qmap]
        qf, vf, af, T = m.coordinate_map.full(q, qd)
        pin.forwardKinematics(pm, data, qf, vf, af)
        pin.computeJointJacobians(pm, data)
        J = data.J.copy()
        kin = self.kin.update(data)
        _, R = self.paths.moment_arms(data, kin.rot, kin.trans, J, q, T)
        M = pin.crba(pm, data, qf)
        h = pin.nonLinearEffects(pm, data, qf, vf)
        qdd_f = T @ qdd + af
        tau_full = M @ qdd_f + h
        ext = np.zeros(pm.nv)
        if len(st.contact_names):
            idx = self.dec.contacts.joint[cmap]
            P = kin.world(idx, self.dec.contacts.local[cmap])
            Jc = _point_jacobians(J, P, self.dec._support[idx])
            ext = np.einsum("nik,ni->k", Jc, st.contact_forces)
        for foot, body, F, cop, Tq in zip(st.foot_names, st.foot_bodies or (), st.foot_forces,
                                          st.foot_cops, st.foot_torques):
            jid = m.bodies[body].joint_id
            sup = self.dec._support[[jid]]
            Jp = _point_jacobians(J, np.asarray(cop)[None, :], sup)[0]
            ext += Jp.T @ F + (J[3:] * sup).T @ Tq
        need = T.T @ (tau_full - ext) - self.dec._ligament_torque(q, qd)
        return need, R

    def solve(self, st: GaitState) -> GaitState:
        """The state with muscle forces and actuator forces filled in."""
        need, R = self.need(st)
        w = self.w
        A = np.vstack([np.diag(1.0 / self.fmax), R * w[:, None]])
        b = np.concatenate([np.zeros(len(self.fmax)), need * w])
        res = lsq_linear(A, b, bounds=(np.zeros_like(self.fmax), self.fmax), method="bvls",
                         tol=1e-12, max_iter=2000)
        F = res.x
        rem = need - R @ F
        u = np.zeros(len(self.model.actuators))
        for c, acts in enumerate(self.act_of):
            tot = sum(f * f for _, f in acts)
            for j, f in acts:  # share the remainder as the least-squares controls do
                u[j] = rem[c] * f / tot
        Fa = u * np.array([a.optimal_force for a in self.model.actuators])
        return replace(st, muscle_names=self.model.muscle_names, muscle_forces=F,
                       actuator_names=self.model.actuator_names, actuator_forces=Fa)


def estimate(states, model: Model):
    so = StaticOptimizer(model)
    for st in states:
        yield so.solve(st)


def main_estimate(a) -> int:
    from . import bag
    from .model import load_model
    model = load_model(a.model, a.actuators, getattr(a, "contacts", None))
    n = bag.write_states(a.output, estimate(bag.read_states(a.input), model))
    print(f"{a.output}: muscle forces of {n} states by static optimization "
          f"({len(model.muscles)} muscles, {len(model.actuators)} actuators)")
    return 0
