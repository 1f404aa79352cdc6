"""Our decomposition against OpenSim 4.6 InducedAccelerations on subject01's CMC trial (issue 9).

OpenSim runs in a child process (gait_support.opensim_iaa) on the 54 rows of CMC's states at the
Actuation_force times; ours decomposes CMC's q/u/udot, muscle and actuator forces and the
measured GRF with the rolling contact model and the same 15 N threshold.

What agreement can be asked for, and why:
- The model is the same file (OpenSim's M, g, muscle lengths and moment arms equal ours to
  round-off: tests/test_opensim_import.py), gait2354 has no wrapping surfaces, and the constraint
  is the same: COP material point held still (Simbody's PointInPlane + two NoSlip1D: their
  acceleration equations are the material point's) and no spin about the vertical. So muscles,
  gravity and velocity must agree to far better than the seed's figures resolve: RMS < 1 N
  (0.14 % BW) and correlation > 0.9999 for every group that carries > 5 % BW.
- CMC's residuals FX..MZ are point/torque actuators on the pelvis in OpenSim and coordinate
  actuators in ours (opensim_model.actuators_from_names drops their cross terms): a difference of
  a fraction of a newton, which vanishes when OpenSim is given coordinate actuators too.
- Closure: the like-for-like sum (no inertial term; OpenSim's "total") can be no better than
  OpenSim's, within that residual difference; ours with the inertial term closes to what CMC's
  own data allow (they violate Eq. 1 by ~1 N m at the stance joints): < 0.02 BW RMS.
- OpenSim re-checks its constraint's unilateral conditions on the "total" multipliers: with a
  contact radius of ~0 it switches the no-spin constraint off whenever the spin torque is
  positive, and the muscle-by-muscle answer changes by several % BW (ours keeps it on).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gait_support.compare_opensim import (SEED_GROUPS, compare, decompose, format_table,
                                          trial_states)
from gait_support.opensim_iaa import Trial, opensim_available, run_iaa

DATA = Path(__file__).resolve().parents[1].parent / "shared/data/opensim_gait2354"
TRIAL = Trial.subject01(DATA)
_OK, _WHY = opensim_available()

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(bool(TRIAL.missing()),
                       reason=f"shared OpenSim data not found at {DATA}"),
    pytest.mark.skipif(not _OK, reason=f"OpenSim not available: {_WHY}"),
]


@pytest.fixture(scope="module")
def ours():
    model, states, _ = trial_states(TRIAL)
    results, cpu = decompose(model, states, "rolling", 15.0)
    return model, results, cpu


@pytest.fixture(scope="module")
def opensim(tmp_path_factory):
    return run_iaa(TRIAL, tmp_path_factory.mktemp("iaa"), frames="actuation")


def test_opensim_ran_every_frame(opensim):
    assert opensim.frames == 54
    assert opensim.times[0] == pytest.approx(0.83) and opensim.times[-1] == pytest.approx(1.19)
    assert len(opensim.contributors) == 54 + 23 + 2  # muscles, CMC actuators, gravity, velocity
    assert opensim.cpu_seconds > 0 and 1e-4 < opensim.cpu_per_frame < 10.0
    # right single support: the left foot's constraint is off, the right one's on with no-spin
    assert opensim.enforced["r"].all() and not opensim.enforced["l"].any()
    assert opensim.spin_on["r"].all() and opensim.slip_on["r"].all()
    # superposition: OpenSim's contributors add up to its "total"
    assert np.abs(opensim.fz["r"].sum(axis=1) - opensim.total["r"]).max() < 1e-6


def test_groups_agree_with_opensim(ours, opensim):
    model, results, _ = ours
    c = compare(results, opensim, model)
    print("\n" + format_table(c))
    bw = model.body_weight
    for g in SEED_GROUPS + ("GMEDM", "GRAVITY", "VELOCITY", "RESERVE", "MUSCLES"):
        r = c.row(g)
        assert r.rms_n < 1.0, (g, r)
        if r.big:
            assert r.corr > 0.9999, (g, r)
    for g in ("VAS", "GAS", "SOL", "DF", "GRAVITY", "MUSCLES"):
        assert c.row(g).big  # the trial has something to compare (0.83–1.19 s: mid/late stance)
    assert c.row("RESIDUAL").rms_n < 1.0  # point/torque vs coordinate actuators on the pelvis
    # every single contributor, not only the groups
    assert max(v[0] for v in c.per_contributor.values()) < 0.5
    # closure against the measured vertical GRF (OpenSim's own total misses by ~0.013 BW here)
    cl = c.closure
    assert 0.005 * bw < cl["opensim_total"] < 0.03 * bw
    assert cl["ours_without_inertial"] <= cl["opensim_total"] + 0.5
    assert cl["ours_with_inertial"] < 0.02 * bw


def test_residual_mapping_is_the_only_difference(ours, tmp_path):
    model, results, _ = ours
    iaa = run_iaa(TRIAL, tmp_path, frames="actuation", residuals="coordinate")
    c = compare(results, iaa, model)
    assert c.row("RESIDUAL").rms_n < 0.01
    assert c.row("SUM").rms_n < 0.1


def test_opensim_dropping_the_spin_constraint_changes_the_answer(ours, tmp_path):
    """contact_radius ~0: OpenSim's unilateral check turns the no-spin constraint off at the
    frames whose spin torque on the foot is positive; read back from the reactions."""
    model, results, _ = ours
    iaa = run_iaa(TRIAL, tmp_path, frames="actuation", contact_radius=1e-9)
    c = compare(results, iaa, model)
    assert 0.3 < c.spin_on_fraction < 0.99
    off = ~iaa.spin_on["r"]
    on_rows = [i for i in range(len(iaa.times)) if not off[i]]
    ours_fz = np.array([r.fz_total for r in results])
    # where OpenSim kept the constraint, the answers still agree contributor by contributor
    lay = results[0].layout
    j_sol, k_sol = lay.index("soleus_r"), iaa.column("soleus_r")
    assert np.abs(ours_fz[on_rows, j_sol] - iaa.fz["r"][on_rows, k_sol]).max() < 0.5
    # where it dropped it, they do not: some group moves by > 1 % BW
    assert max(r.rms_n for r in c.rows if r.group in SEED_GROUPS) > 0.01 * model.body_weight
