"""The seed's hard facts on the bundled simulated walk (the optimized construction), decomposed
by the batch tool, on both feet. The walk meets all ten statements; nine are asserted as they
stand. The tenth, soleus about twice gastrocnemius, is met by static optimization's forces (1.38
against the check's 1.3) but is a property of the force estimate more than of the walk: what is
asserted is the decomposition's side of it, the ratio at equal activations."""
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


def test_gravity_small_when_the_foot_is_not_flat(series):
    """Seed §4: gravity's share is below 0.1 BW when the foot is not flat. Before foot flat the
    foot rolls on its heel points, at the heel's end (here 0.05 BW); after heel off the hindfoot
    pivots about its metatarsal line (0.04 BW): either way the skeleton cannot hold gravity up
    through that foot as it does through a flat one (0.34 BW in mid-stance)."""
    from gait_support.findings import _events_of
    bw = series.layout.body_weight
    t = series.time
    for foot in "rl":
        ev = _events_of(series, foot)
        g = series.group(foot, kind="gravity")
        before = (t >= ev["HS"]) & (t < ev["FF"])
        after = (t >= ev["HO"] + 0.02) & (t <= ev["TO"])
        flat = (t >= ev["FF"]) & (t <= ev["HO"])
        assert before.any() and after.any()
        assert g[before].max() < 0.1 * bw and g[after].max() < 0.1 * bw, foot
        assert g[flat].max() > 0.2 * bw, foot  # the contrast the statement draws


def test_contralateral_muscles_give_at_most_15_percent(series):
    """Seed §3: the other leg's muscles give at most ~15 % of a foot's vertical GRF (here ≤ 11 %,
    as the other foot leaves the ground; frames with the foot's GRF > 0.2 BW)."""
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
    GRF (here 55 %), the vasti are the largest group and gluteus maximus is in the top three
    (VAS 0.31, GMAX 0.18, GMEDP 0.17 BW; next GMEDA 0.13: a thin margin, as subject01's own, 0.01
    BW, is)."""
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
        assert "GMAX" in sorted(g, key=g.get)[-3:], (foot, g)


def test_gluteus_medius_with_gravity_carry_mid_stance(series):
    """Seed §3: from contralateral toe off to heel off gluteus medius (anterior + posterior) is the
    largest muscle group and with gravity carries more than half the foot's GRF (here GMED 0.30 +
    gravity 0.28 BW; next VAS 0.19 BW, with the knee at 7–18°)."""
    from gait_support.findings import _events_of
    from gait_support.summary import MAJOR
    bw = series.layout.body_weight
    t = series.time
    for foot in "rl":
        ev = _events_of(series, foot)
        w = (t >= ev["CTO"]) & (t <= ev["HO"])
        grf = series.measured[w, 0 if foot == "r" else 1].mean()
        g = {k: series.group(foot, kind="muscle", group=k, side=foot)[w].mean() for k in MAJOR}
        gmed = g.pop("GMEDA") + g.pop("GMEDP")
        grav = series.group(foot, kind="gravity")[w].mean()
        assert gmed > max(g.values()), (foot, gmed / bw, max(g, key=g.get))
        assert gmed + grav > 0.5 * grf, foot


def test_plantarflexors_make_the_second_peak(series):
    """Seed §3, "broad consensus" in its introduction: soleus and gastrocnemius give at least half
    of the second GRF peak (here 87 %; rectus femoris 10 %, ligaments −11 %: the toes' soft
    extension ligament with the toe on the ground, unloaded)."""
    for foot in "rl":
        f = _by(series, foot)["Second peak"]
        assert f.met, (foot, f.value)


def test_soleus_gives_twice_gastrocnemius_at_equal_activation(series):
    """Seed §3: in late stance soleus gives about twice gastrocnemius' support. Per newton the two
    are near (HO→TO: soleus 0.35, the gastrocnemii 0.32 / 0.28 N/N of vertical GRF), so at equal
    activations (forces ∝ F_max: 2839 against 1113 + 488 N) soleus gives 2.0 times
    gastrocnemius — the seed's ratio. The walk's own ratio (1.38) is its static optimization's:
    it activates gastrocnemius ~1.4 times soleus there (0.43 against 0.30), the late-stance
    knee's flexor moment being one gastrocnemius also serves."""
    from gait_support.findings import _events_of
    model = load_model("default")
    fmax = {m.name: m.max_isometric_force for m in model.muscles}
    names = series.layout.names
    t = series.time
    for foot in "rl":
        ev = _events_of(series, foot)
        P = series.fz_per_newton[(t >= ev["HO"]) & (t <= ev["TO"])]
        sol = P[:, names.index(f"soleus_{foot}")] * fmax[f"soleus_{foot}"]
        gas = sum(P[:, names.index(f"{h}_gas_{foot}")] * fmax[f"{h}_gas_{foot}"]
                  for h in ("med", "lat"))
        assert np.all(np.isfinite(sol)) and np.all(np.isfinite(gas))
        assert 1.7 <= sol.sum() / gas.sum() <= 2.3, (foot, sol.sum() / gas.sum())


def test_muscles_carry_most_of_the_support(series):
    """Seed §3: muscles (with ligaments) give most of the vertical GRF in stance (50–95 %).
    Asserted over the 10th to 90th percentile of the loaded stance frames: at least the seed's
    50 % (here 63 %: gravity's 0.34 BW in mid-stance) and at most the findings line's 100 % (here
    99 %, a thin margin; median 91 %)."""
    bw = series.layout.body_weight
    for foot in "rl":
        s = stances(series, foot)[0]
        w = (series.time >= s["HS"]) & (series.time <= s["TO"])
        grf = series.measured[w, 0 if foot == "r" else 1]
        loaded = grf > 0.2 * bw
        ml = series.group(foot, kind={"muscle", "ligament"})[w][loaded] / grf[loaded]
        lo, hi = np.percentile(ml, [10, 90])
        assert lo >= 0.5 and hi <= 1.0, (foot, lo, hi)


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
