"""Muscle-tendon lengths and moment arms of a model at a pose, from the engine's MusclePaths.

Moment arms are R = −∂l/∂q (analytic, from the path points' Jacobians), the matrix of Eq. 1 of the
seed: a positive R[c, i] means muscle i, pulling, drives coordinate c in its positive direction.
Units: m for translational and rotational coordinates alike (N m per N for rotations).
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from .decomposition import MusclePaths
from .model import Model

_PATHS: dict = {}


def _paths(model: Model) -> tuple[MusclePaths, object]:
    key = id(model)
    hit = _PATHS.get(key)
    if hit is None or hit[0].model is not model:
        hit = (MusclePaths(model), model.pin_model.createData())
        if len(_PATHS) > 8:
            _PATHS.clear()
        _PATHS[key] = hit
    return hit


def moment_arms(model: Model, q) -> tuple[np.ndarray, np.ndarray]:
    """(lengths (m,), R (n, m)) at model coordinates q: lengths of every muscle path (m) and the
    moment arms R = −∂l/∂q, one row per model coordinate, one column per muscle (model order)."""
    q = np.asarray(q, float).reshape(-1)
    if len(q) != model.n:
        raise ValueError(f"q: {len(q)} values for {model.n} coordinates of model {model.name}")
    paths, data = _paths(model)
    pm = model.pin_model
    cm = model.coordinate_map
    qf, _, _, T = cm.full(q, np.zeros(model.n))
    pin.forwardKinematics(pm, data, qf)
    pin.computeJointJacobians(pm, data, qf)
    rot = np.zeros((pm.njoints, 3, 3))
    trans = np.zeros((pm.njoints, 3))
    rot[0] = np.eye(3)
    for j in range(1, pm.njoints):
        rot[j] = data.oMi[j].rotation
        trans[j] = data.oMi[j].translation
    return paths.moment_arms(data, rot, trans, data.J, q, None if cm.is_identity else T)


def moment_arm(model: Model, q, muscle: str, coordinate: str) -> float:
    """The moment arm (m) of one muscle about one coordinate at q."""
    _, R = moment_arms(model, q)
    return float(R[model.coordinate_index[coordinate], model.muscle_names.index(muscle)])


def muscle_lengths(model: Model, q) -> np.ndarray:
    """Path lengths (m) of every muscle at q (model order)."""
    return moment_arms(model, q)[0]
