"""Static optimization (estimate-forces) and import-opensim on the shared OpenSim trial."""
from pathlib import Path

import numpy as np
import pytest

from gait_support.decomposition import Decomposer
from gait_support.static_optimization import StaticOptimizer

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "opensim_gait2354"
needs_data = pytest.mark.skipif(not DATA.is_dir(), reason=f"{DATA} not present")


@pytest.fixture(scope="module")
def trial():
    from gait_support.opensim_import import import_trial
    cmc = DATA / "reference_cmc"
    return import_trial(DATA / "subject01_simbody_adjusted.osim", DATA / "subject01_walk1_ik.mot",
                        forces=cmc / "subject01_walk1_Actuation_force.sto",
                        grf=DATA / "subject01_walk1_grf.xml")


@needs_data
def test_import_gives_the_cmc_window_with_both_feet_loads(trial):
    model, states = trial
    assert 0.83 <= states[0].time < 0.85 and 1.17 < states[-1].time <= 1.19
    assert len(states) == 22  # the IK file's 60 Hz rows inside CMC's 0.83–1.19 s
    assert all(s.foot_names == ("l", "r") for s in states)
    # right single support (left toe-off at 0.7933 s, left heel strike at 1.2433 s)
    assert all(s.foot_forces[1, 2] > 500 and s.foot_forces[0, 2] < 15 for s in states)
    # the CMC forces arrive by name, with the residuals and reserves as actuators
    assert len(states[0].muscle_names) == 54 and "FY" in states[0].actuator_names


@needs_data
def test_static_optimization_satisfies_the_equations_and_tracks_cmc(trial):
    """Σ muscle + actuator generalized forces = what the motion needs, to round-off; the major
    muscles' forces correlate with OpenSim's CMC (which adds co-contraction and activation
    dynamics that static optimization does not have)."""
    model, states = trial
    so = StaticOptimizer(model)
    est = [so.solve(s) for s in states]
    for s in est[::5]:
        need, R = so.need(s)
        tau = R @ s.muscle_forces
        for a, f in zip(model.actuators, s.actuator_forces):
            tau[model.coordinate_index[a.coordinate]] += f
        assert np.max(np.abs(tau - need)) < 1e-6 * max(1.0, np.abs(need).max())
        assert np.all(s.muscle_forces >= -1e-9)
        assert np.all(s.muscle_forces <= np.array([m.max_isometric_force
                                                   for m in model.muscles]) + 1e-6)
    names = states[0].muscle_names
    cmc = np.array([s.muscle_forces for s in states])
    mine = np.array([s.muscle_forces for s in est])
    for m in ("med_gas_r", "vas_int_r", "glut_med1_r", "iliacus_r", "psoas_r"):
        i = names.index(m)
        assert np.corrcoef(cmc[:, i], mine[:, i])[0, 1] > 0.85, m
    # with these forces Eq. 1 holds exactly (the residuals take the rest), so the decomposition
    # of the measured GRF closes to round-off
    dec = Decomposer(model, threshold_bw=15.0 / model.body_weight)
    for b in est[::3]:
        assert dec.decompose(b).closure_error_bw < 1e-9


@needs_data
def test_recording_closes_within_the_dynamic_inconsistency_of_the_data(trial):
    """Measured GRF vs the sum of contributions: IK kinematics + CMC forces are not exactly
    consistent (OpenSim's own IAA total misses by ~0.02 BW RMS); ours stays within 0.05 BW."""
    model, states = trial
    dec = Decomposer(model, threshold_bw=15.0 / model.body_weight)
    err = np.array([dec.decompose(s).closure_error_bw for s in states])
    assert np.sqrt(np.mean(err ** 2)) < 0.05
