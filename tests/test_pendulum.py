"""The seed's Appendix A: a single inverted pendulum whose tip is on the ground.

θ is the angle of the staff with the ground, mass m at distance l from the ground contact.
Eq. A.5 (point mass): F_gy = −m l sinθ θ̇² + m g sin²θ; gravity's share m g sin²θ, the
centrifugal share −m l sinθ θ̇². With a rotational inertia I about the mass centre, A.1–A.4 give
gravity's share m g (1 − m l² cos²θ / (m l² + I)) and the same centrifugal share.

The tip is a small body ("foot", mass m_f, free to translate) hinged to the staff: the contact point
is free until the decomposition pins it, and the mass matrix stays regular for a point mass. The
foot's own weight goes straight into the ground: gravity's share gains m_f g, nothing else.
"""
import numpy as np
import pinocchio as pin
import pytest

from gait_support.decomposition import Decomposer
from gait_support.model import (ContactPoint, CoordinateMap, Dof, Model, SkeletonBuilder)
from gait_support.state import GaitState

M_KG, MF_KG, L_M, G = 70.0, 1.0, 1.0, 9.81
BW = (M_KG + MF_KG) * G


def pendulum(inertia: float) -> Model:
    b = SkeletonBuilder("pendulum", gravity=G)
    trans = [Dof("prismatic", (1, 0, 0), "x"), Dof("prismatic", (0, 1, 0), "y"),
             Dof("prismatic", (0, 0, 1), "z")]
    b.add_body("foot", "ground", pin.SE3.Identity(), trans, MF_KG, (0, 0, 0), np.eye(3) * 1e-3)
    # θ about −y: the staff (local x) points along (cos θ, 0, sin θ)
    b.add_body("staff", "foot", pin.SE3.Identity(), [Dof("revolute", (0, -1, 0), "theta")],
               M_KG, (L_M, 0, 0), np.eye(3) * inertia)
    cm = CoordinateMap(b.full_coordinates, b.full_coordinates)
    return Model("pendulum", b.model, b.bodies, cm,
                 contacts=[ContactPoint("tip", "r", "foot", (0, 0, 0), "heel")])


def state(model: Model, theta: float, thetad: float, inertia: float) -> GaitState:
    """The true motion with the tip pinned: θ̈ from Eq. A.1, GRF from A.2–A.3."""
    thdd = -M_KG * G * L_M * np.cos(theta) / (M_KG * L_M**2 + inertia)
    # mass centre at (l cosθ, l sinθ): its acceleration
    ax = L_M * (-np.sin(theta) * thdd - np.cos(theta) * thetad**2)
    az = L_M * (np.cos(theta) * thdd - np.sin(theta) * thetad**2)
    f = np.array([M_KG * ax, 0.0, M_KG * (az + G) + MF_KG * G])
    return GaitState(time=0.0, coordinate_names=("x", "y", "z", "theta"),
                     q=[0, 0, 0, theta], qd=[0, 0, 0, thetad], qdd=[0, 0, 0, thdd],
                     contact_names=("tip",), contact_positions=[[0, 0, 0]],
                     contact_forces=[f], body_weight=BW)


@pytest.mark.parametrize("inertia", [0.0, 5.0])
def test_appendix_a_gravity_and_centrifugal(inertia):
    model = pendulum(inertia)
    dec = Decomposer(model)
    gi, vi, ii = (dec.layout.index(n) for n in ("gravity", "velocity", "inertial"))
    for theta in np.linspace(np.radians(20), np.radians(160), 15):
        for thetad in (-2.0, -1.0, 0.0, 0.7, 1.5):
            st = state(model, theta, thetad, inertia)
            res = dec.decompose(st)
            if st.contact_forces[0, 2] <= 0.01 * BW:
                # the pendulum would leave the ground: nothing is enforced; the force left is
                # applied as it is, by the contact_unenforced contributor alone
                ci = dec.layout.index("contact_unenforced")
                assert res.enforced_points == ()
                assert not np.any(np.delete(res.fz_total, ci))
                assert res.closure_error_bw < 1e-12
                continue
            grav = MF_KG * G + M_KG * G * (
                1 - M_KG * L_M**2 * np.cos(theta)**2 / (M_KG * L_M**2 + inertia))
            cent = -M_KG * L_M * np.sin(theta) * thetad**2
            assert res.fz_total[gi] == pytest.approx(grav, rel=1e-9, abs=1e-9 * BW)
            assert res.fz_total[vi] == pytest.approx(cent, rel=1e-9, abs=1e-9 * BW)
            if inertia == 0.0:  # the seed's point-mass form, Eq. A.5
                assert res.fz_total[gi] - MF_KG * G == pytest.approx(
                    M_KG * G * np.sin(theta)**2, rel=1e-9, abs=1e-9 * BW)
            # the true motion is rigid contact: no inertial component
            assert abs(res.fz_total[ii]) < 1e-9 * BW
            # superposition: the parts add up to the ground force (A.5)
            assert res.closure_error_bw < 1e-9


def test_superposition_when_the_contact_point_accelerates():
    """Any force at the tip, with q̈ from Eq. 1: the tip accelerates, the inertial component (Eq. 7)
    takes the difference and the parts still add up to the applied ground force."""
    model = pendulum(5.0)
    dec = Decomposer(model)
    pm, data = model.pin_model, model.pin_model.createData()
    rng = np.random.default_rng(1)
    ii = dec.layout.index("inertial")
    for _ in range(20):
        q = np.array([0, 0, 0, rng.uniform(0.4, 2.7)])  # x, y, z of the foot, θ
        qd = np.array([rng.normal(), 0, rng.normal(), rng.normal()])
        f = np.array([rng.normal(0, 100), 0, rng.uniform(50, 900)])
        pin.computeJointJacobians(pm, data, q)
        pin.framesForwardKinematics(pm, data, q)
        Jt = pin.getFrameJacobian(pm, data, pm.getFrameId("foot"), pin.LOCAL_WORLD_ALIGNED)[:3]
        qdd = np.linalg.solve(pin.crba(pm, data, q), Jt.T @ f - pin.nonLinearEffects(pm, data, q, qd))
        st = GaitState(time=0.0, coordinate_names=("x", "y", "z", "theta"), q=q, qd=qd, qdd=qdd,
                       contact_names=("tip",), contact_positions=[[0, 0, 0]],
                       contact_forces=[f], body_weight=BW)
        res = dec.decompose(st)
        assert res.closure_error_bw < 1e-9
        assert np.allclose(res.force_right.sum(axis=0), f, rtol=0, atol=1e-7)
        assert abs(res.fz_total[ii]) > 1e-3  # the tip is not at rest: Eq. 7 is needed
