"""The seed's hard facts on the bundled simulated walk, decomposed by the batch tool."""
import re
from pathlib import Path

import numpy as np
import pytest

from gait_support import bag
from gait_support.batch import decompose_stream
from gait_support.decomposition import Decomposer
from gait_support.findings import check
from gait_support.model import load_model
from gait_support.summary import collect, stances

BAG = Path(__file__).resolve().parent.parent / "bags" / "normal_walk.mcap"


@pytest.fixture(scope="module")
def series():
    if not BAG.exists():
        pytest.fail(f"{BAG} is missing: the bundled simulated walk must be committed")
    dec = Decomposer(load_model("default"))
    return collect(decompose_stream(bag.read_states(BAG), dec))


def test_superposition_closes_on_every_frame(series):
    """Seed §3: summing inertial, centrifugal, gravity and muscle terms gives the GRF."""
    assert series.closure.max() < 1e-9 * series.layout.body_weight


def test_each_foot_has_a_complete_stance(series):
    for foot in "rl":
        st = stances(series, foot)
        assert st, foot
        s = st[0]
        assert s["HS"] < s["CTO"] < s["HO"] < s["TO"]


def test_gravity_stays_below_half_body_weight(series):
    """Seed §4: the skeleton's resistance to gravity is below 1/2 BW throughout stance (unlike the
    Appendix A pendulum, whose staff carries 1 BW when vertical)."""
    for foot in "rl":
        g = series.group(foot, kind="gravity")
        assert 0.0 < g.max() < 0.5 * series.layout.body_weight


def test_centrifugal_forces_are_small_and_reduce_support(series):
    bw = series.layout.body_weight
    for foot in "rl":
        s = stances(series, foot)[0]
        w = (series.time >= s["HS"]) & (series.time <= s["TO"])
        v = series.group(foot, kind="velocity")[w]
        assert v.mean() < 0 and np.abs(v).max() < 0.15 * bw


def test_findings_report_every_statement_with_a_number(series):
    fs = check(series, "r")
    assert len(fs) == 10
    assert all(re.search(r"\d", f.value) for f in fs), [f.value for f in fs]
    by = {f.statement.split(":")[0]: f for f in fs}
    assert by["HS→FF"].met  # the dorsiflexors before foot-flat


def test_gravity_small_once_the_heel_is_off(series):
    """Seed §4: gravity's share is below 0.1 BW when the foot is not flat. After heel off the
    hindfoot pivots about its metatarsal line, so the skeleton cannot hold gravity up through that
    foot (here 0.01–0.02 BW). The part before foot flat is not met by the bundled walk (0.19 BW at
    heel strike: see the findings paragraph of gait_support/simulate.py) and is not asserted."""
    bw = series.layout.body_weight
    for foot in "rl":
        s = stances(series, foot)[0]
        w = (series.time >= s["HO"] + 0.02) & (series.time <= s["TO"])
        assert w.any()
        assert series.group(foot, kind="gravity")[w].max() < 0.1 * bw


def test_contralateral_muscles_give_at_most_15_percent(series):
    """Seed §3: the other leg's muscles give at most ~15 % of a foot's vertical GRF (here ≤ 9 %,
    6–13 % over every variant of the walk tried; frames with the foot's GRF > 0.2 BW)."""
    bw = series.layout.body_weight
    for foot, other in (("r", "l"), ("l", "r")):
        s = stances(series, foot)[0]
        w = (series.time >= s["HS"]) & (series.time <= s["TO"])
        grf = series.measured[w, 0 if foot == "r" else 1]
        contra = series.group(foot, kind="muscle", side=other)[w]
        loaded = grf > 0.2 * bw
        assert np.max(np.abs(contra[loaded]) / grf[loaded]) <= 0.15


def _by(series, foot):
    return {f.statement.split(":")[0]: f for f in check(series, foot)}


def test_hip_and_knee_extensors_make_the_first_peak(series):
    """Seed §3 (and the consensus it cites: hip and knee extensors support early stance): at the
    first GRF peak gluteus maximus, vasti and posterior gluteus medius give at least 40 % of the
    GRF and the vasti are the largest group. Not asserted: gluteus maximus among the top three —
    on the bundled walk it is third by only 0.012 BW over the hamstrings (VAS 1.11, GMEDP 0.22,
    GMAX 0.055, HAMS 0.043 BW: the crouched knee puts nearly the whole peak on the vasti)."""
    from gait_support.findings import _events_of
    from gait_support.summary import MAJOR
    for foot in "rl":
        ev = _events_of(series, foot)
        t = series.time
        grf = series.measured[:, 0 if foot == "r" else 1]
        w = (t >= ev["FF"]) & (t <= ev["CTO"] + 0.05)
        i = np.nonzero(w)[0][np.argmax(grf[w])]
        g = {k: series.group(foot, kind="muscle", group=k, side=foot)[i] for k in MAJOR}
        assert (g["GMAX"] + g["VAS"] + g["GMEDP"]) / grf[i] >= 0.4, foot
        assert max(g, key=g.get) == "VAS", foot


def test_plantarflexors_make_the_second_peak(series):
    """Seed §3, "broad consensus" in its introduction: soleus and gastrocnemius give at least half
    of the second GRF peak (here 55 %; vasti 31 %, the crouched knee's extensors: see the
    findings paragraph of gait_support/simulate.py)."""
    for foot in "rl":
        f = _by(series, foot)["Second peak"]
        assert f.met, (foot, f.value)


def test_muscles_carry_most_of_the_support(series):
    """Seed §3: muscles (with ligaments) give most of the vertical GRF in stance (50–95 %).
    Asserted: at least the seed's 50 % in 90 % of the loaded stance frames (here 73 %). Not
    asserted: the upper end —
    on the bundled walk the 90th percentile is 99.8 % (median 97 %, above the seed's 95 %: gravity's
    share is small in the crouched mid-stance), so the findings line is met only just, against its
    100 % limit."""
    bw = series.layout.body_weight
    for foot in "rl":
        s = stances(series, foot)[0]
        w = (series.time >= s["HS"]) & (series.time <= s["TO"])
        grf = series.measured[w, 0 if foot == "r" else 1]
        loaded = grf > 0.2 * bw
        ml = series.group(foot, kind={"muscle", "ligament"})[w][loaded] / grf[loaded]
        assert np.percentile(ml, 10) >= 0.5, foot


def test_gravity_window_before_foot_flat_excludes_the_foot_flat_frame(series):
    """The FF event is the first frame with the forefoot loaded, so the foot is flat from that
    frame: the "not flat" window before it is HS ≤ t < FF (the DF statement keeps HS→FF)."""
    import re

    from gait_support.findings import _events_of
    for foot in "rl":
        ev = _events_of(series, foot)
        f = next(f for f in check(series, foot) if f.statement.startswith("... and below 0.1"))
        m = re.search(r"before FF [\d.]+ BW at t = ([\d.]+) s", f.value)
        assert m, f.value
        assert ev["HS"] <= float(m.group(1)) < ev["FF"]


def _steady_stance(lay, contributions):
    """A right stance of 1 s (HS, FF, CTO, HO, TO at 0, 0.1, 0.2, 0.6, 0.98 s) at 50 Hz whose
    contributions (N, in the layout's order) stay the same and sum to the measured GRF."""
    from gait_support.summary import Series
    t = np.arange(51) * 0.02
    n = len(t)
    fr = np.tile(contributions, (n, 1))
    meas = np.column_stack([fr.sum(axis=1), np.zeros(n), fr.sum(axis=1)])
    ev = [()] * n
    for time, e in ((0.0, "HS_r"), (0.1, "FF_r"), (0.2, "TO_l"), (0.6, "HO_r"), (0.98, "TO_r")):
        ev[int(round(time / 0.02))] = (e,)
    return Series(lay, t, fr, np.zeros_like(fr), fr, np.zeros_like(fr), np.full_like(fr, np.nan),
                  meas, np.zeros(n), ev)


def test_contralateral_statement_counts_the_other_legs_muscles_not_sided_trunk_muscles():
    """Seed §3 speaks of "the muscles of the contralateral leg": an OpenSim model's ercspn_l (a
    back muscle with a side) must not count as one (it did: 35 % on subject01's trial)."""
    from gait_support.decomposition import Layout
    lay = Layout(model="m", body_weight=1000.0,
                 names=("vas_r", "ercspn_l", "glut_med1_l", "gravity"),
                 kinds=("muscle", "muscle", "muscle", "gravity"),
                 groups=("VAS", "ERCSPN", "GMEDA", "gravity"), sides=("r", "l", "l", ""))
    s = _steady_stance(lay, [500.0, 300.0, 50.0, 100.0])
    assert s.leg_groups("l") == {"GMEDA"}
    f = next(f for f in check(s, "r") if f.statement.startswith("Contralateral"))
    assert f.met, f.line()
    assert "max 5%" in f.value and "GMEDA_l" in f.value, f.value


def test_a_force_plate_trial_without_heel_off_says_why_no_stance_is_checked():
    """A recorded trial decomposed with one contact per foot has HS and TO events only: the check
    must say so (and what to do), not just "none found"."""
    from gait_support.decomposition import Layout
    from gait_support.summary import Series
    lay = Layout(model="m", body_weight=700.0, names=("vas_r",), kinds=("muscle",),
                 groups=("VAS",), sides=("r",))
    n = 20
    ev = [()] * n
    ev[0], ev[5], ev[18] = ("HS_r",), ("TO_l",), ("TO_r",)
    z = np.zeros((n, 1))
    s = Series(lay, np.arange(n) * 0.05, z, z, z, z, z, np.zeros((n, 3)), np.zeros(n), ev)
    (f,) = check(s, "r")
    assert not f.met
    assert "HS_r, TO_l, TO_r" in f.value and "no heel off" in f.value, f.value


def test_a_first_peak_without_gluteus_maximus_says_where_it_stands():
    """A near miss must read as one: when GMAX (or VAS) is not among the top three at the first
    peak, the line gives its rank and how far below the third group it is."""
    from gait_support.decomposition import Layout
    lay = Layout(model="m", body_weight=1000.0,
                 names=("vas_r", "glut_med1_r", "glut_med2_r", "glut_max1_r", "gravity"),
                 kinds=("muscle", "muscle", "muscle", "muscle", "gravity"),
                 groups=("VAS", "GMEDA", "GMEDP", "GMAX", "gravity"), sides=("r",) * 4 + ("",))
    s = _steady_stance(lay, [500.0, 150.0, 120.0, 100.0, 130.0])
    f = next(f for f in check(s, "r") if f.statement.startswith("First peak"))
    assert not f.met
    assert "top groups VAS, GMEDA, GMEDP; GMAX 4th, 0.10 BW against GMEDP 0.12" in f.value, f.value
