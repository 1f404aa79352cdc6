"""A small 3D biped for engine tests that must not depend on the embedded default model.

Pelvis with 6 DOF, each leg: hip 3, knee 1, ankle 2 (universal), mtp 1; hindfoot with 4 contact
points, toes with 1 (as the seed). Two muscles per leg with via points, ligaments, residuals.
"""
import numpy as np
import pinocchio as pin

from gait_support.model import (ContactPoint, CoordinateActuator, CoordinateMap, Dof, Ligament,
                                Model, Muscle, PathPoint, SkeletonBuilder)


def _box_inertia(m, a, b, c):
    return m / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])


def build_biped() -> Model:
    b = SkeletonBuilder("test_biped")
    pel = [Dof("prismatic", (1, 0, 0), "pelvis_tx"), Dof("prismatic", (0, 1, 0), "pelvis_ty"),
           Dof("prismatic", (0, 0, 1), "pelvis_tz"), Dof("revolute", (0, 1, 0), "pelvis_tilt"),
           Dof("revolute", (1, 0, 0), "pelvis_list"), Dof("revolute", (0, 0, 1), "pelvis_rot")]
    b.add_body("pelvis", "ground", pin.SE3.Identity(), pel, 30.0, (0, 0, 0.2),
               _box_inertia(30.0, 0.25, 0.35, 0.6))
    muscles, contacts, ligs = [], [], []
    for s, y in (("r", -0.09), ("l", 0.09)):
        sg = -1.0 if s == "r" else 1.0
        hip = [Dof("revolute", (0, -1, 0), f"hip_flexion_{s}"),
               Dof("revolute", (sg, 0, 0), f"hip_adduction_{s}"),
               Dof("revolute", (0, 0, sg), f"hip_rotation_{s}")]
        b.add_body(f"femur_{s}", "pelvis", pin.SE3(np.eye(3), np.array([0, y, 0])), hip, 9.0,
                   (0, 0, -0.18), _box_inertia(9.0, 0.1, 0.1, 0.42))
        b.add_body(f"tibia_{s}", f"femur_{s}", pin.SE3(np.eye(3), np.array([0, 0, -0.42])),
                   [Dof("revolute", (0, 1, 0), f"knee_{s}")], 3.5, (0, 0, -0.18),
                   _box_inertia(3.5, 0.08, 0.08, 0.42))
        b.add_body(f"calcn_{s}", f"tibia_{s}", pin.SE3(np.eye(3), np.array([0, 0, -0.42])),
                   [Dof("revolute", (0, -1, 0.1), f"ankle_{s}"),
                    Dof("revolute", (0.8, 0.1 * sg, 0.6), f"subtalar_{s}")],
                   1.0, (0.05, 0, -0.04), _box_inertia(1.0, 0.18, 0.08, 0.06))
        b.add_body(f"toes_{s}", f"calcn_{s}", pin.SE3(np.eye(3), np.array([0.16, 0, -0.07])),
                   [Dof("revolute", (0, -1, 0), f"mtp_{s}")], 0.2, (0.03, 0, 0),
                   _box_inertia(0.2, 0.06, 0.08, 0.02))
        for name, role, p in ((f"heel_med_{s}", "heel", (-0.04, -sg * 0.025, -0.08)),
                              (f"heel_lat_{s}", "heel", (-0.04, sg * 0.025, -0.08)),
                              (f"met_med_{s}", "met", (0.16, -sg * 0.035, -0.08)),
                              (f"met_lat_{s}", "met", (0.15, sg * 0.04, -0.08))):
            contacts.append(ContactPoint(name, s, f"calcn_{s}", p, role))
        contacts.append(ContactPoint(f"toe_{s}", s, f"toes_{s}", (0.06, 0, -0.01), "toe"))
        muscles += [
            Muscle(f"vas_{s}", "VAS", s, 3000.0, (
                PathPoint(f"femur_{s}", (0.03, 0, -0.2)), PathPoint(f"femur_{s}", (0.05, 0, -0.38)),
                PathPoint(f"tibia_{s}", (0.05, 0, -0.05)))),
            Muscle(f"soleus_{s}", "SOL", s, 4000.0, (
                PathPoint(f"tibia_{s}", (-0.02, 0, -0.15)), PathPoint(f"calcn_{s}", (-0.05, 0, 0.02)))),
            Muscle(f"glmax_{s}", "GMAX", s, 1500.0, (
                PathPoint("pelvis", (-0.12, y, 0.08)), PathPoint("pelvis", (-0.12, y, -0.03)),
                PathPoint(f"femur_{s}", (-0.03, 0, -0.1)))),
        ]
        ligs.append(Ligament(f"knee_lig_{s}", f"knee_{s}", s, 0.0, 2.2, 2.0, 20.0, 2.0, 20.0, 0.5))
        ligs.append(Ligament(f"mtp_lig_{s}", f"mtp_{s}", s, -0.5, 0.7, 3.0, 15.0, 3.0, 15.0, 0.1))
    acts = [CoordinateActuator(f"{c}_residual", c, "residual") for c in
            ("pelvis_tx", "pelvis_ty", "pelvis_tz", "pelvis_tilt", "pelvis_list", "pelvis_rot")]
    cm = CoordinateMap(b.full_coordinates, b.full_coordinates)
    return Model("test_biped", b.model, b.bodies, cm, muscles=muscles, ligaments=ligs,
                 actuators=acts, contacts=contacts)


def standing_q(model: Model) -> np.ndarray:
    q = np.zeros(model.n)
    q[model.coordinate_index["pelvis_ty"]] = 0.0
    # sole at z = 0: pelvis height = leg length + foot
    q[model.coordinate_index["pelvis_tz"]] = 0.42 + 0.42 + 0.08
    return q
