"""compare-contact: one trial decomposed with the points, rolling and weld contact models.

- split_foot_load reproduces a foot's force and its COP with non-negative point forces;
- on a synthetic walk bag (tests/walk.py; shapes and events, not dynamics) the command writes its
  table, CSV and figure, finds all three stance phases, and "weld" equals "points" for every
  contributor without velocity terms while a hindfoot has three or more non-collinear loaded
  points (holding three points of a rigid body still is a weld), but not "rolling";
- on the OpenSim trial (shared data; no OpenSim needed) the three models close on the measured
  GRF and the rolling model's total differs little from the points' while its split differs a lot.
"""
from __future__ import annotations

import csv
import re
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from gait_support import bag  # noqa: E402
from gait_support.cli import main as cli_main  # noqa: E402
from gait_support.compare_contact import (MODELS, PHASES, compare, decompose_all,  # noqa: E402
                                          group_series, phase_labels, run, split_foot_load)
from gait_support.default_model import build_default_model  # noqa: E402

DATA = Path(__file__).resolve().parents[1].parent / "shared/data/opensim_gait2354"


def test_split_reproduces_force_and_cop():
    rng = np.random.default_rng(3)
    for _ in range(20):
        P = np.column_stack([rng.uniform(-0.05, 0.25, 5), rng.uniform(-0.05, 0.05, 5),
                             rng.uniform(0.0, 0.004, 5)])
        w = rng.dirichlet(np.ones(5))
        cop = w @ P
        F = np.array([rng.normal(0, 50), rng.normal(0, 20), rng.uniform(50, 800)])
        f = split_foot_load(P, F, cop)
        assert np.all(f[:, 2] >= -1e-9)
        assert np.allclose(f.sum(axis=0), F, atol=1e-9)
        c = (f[:, 2] @ P[:, :2]) / f[:, 2].sum()
        assert np.allclose(c, cop[:2], atol=1e-3)
    # points off the ground take nothing; no load, no split
    P = np.array([[0, 0, 0.0], [0.2, 0, 0.0], [0.1, 0.05, 0.08]])
    f = split_foot_load(P, np.array([0, 0, 500.0]), np.array([0.1, 0, 0]))
    assert f[2, 2] == 0 and f[:, 2].sum() == pytest.approx(500)
    assert not split_foot_load(P, np.zeros(3), np.zeros(3)).any()


@pytest.fixture(scope="module")
def walk_bag(tmp_path_factory):
    from walk import walk_states
    m = build_default_model()
    p = tmp_path_factory.mktemp("walk") / "walk.mcap"
    bag.write_states(p, walk_states(m, duration=1.2))
    return m, p


def test_command_on_a_walk(walk_bag, tmp_path, capsys):
    m, p = walk_bag
    assert cli_main(["compare-contact", str(p), "-o", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "mean rolling" in out and "RMS weld-pts" in out
    csv_path, png = tmp_path / "walk_contact.csv", tmp_path / "walk_contact.png"
    assert png.stat().st_size > 20_000
    rows = list(csv.DictReader(open(csv_path)))
    assert {r["contact_model"] for r in rows} == set(MODELS)
    assert {r["phase"] for r in rows} == {"all", *PHASES}
    assert {"GAS", "SOL", "GRAVITY", "INERTIAL", "SUM"} <= {r["group"] for r in rows}


def test_weld_is_points_on_a_flat_hindfoot(walk_bag):
    m, p = walk_bag
    states = list(bag.read_states(p))
    results, states = decompose_all(m, states)
    labels = phase_labels(m, states)
    assert set(labels) >= set(PHASES)
    lay = results["points"][0].layout
    novel = np.array([k not in ("velocity", "inertial") for k in lay.kinds])
    hind = {c.name for c in m.contacts if c.body == "calcn_r"}
    toes = {c.name for c in m.contacts if c.body == "toes_r"}
    thr = 0.01 * m.body_weight
    same = diff = flat = 0
    for st, a, w, r in zip(states, results["points"], results["weld"], results["rolling"]):
        loaded = {n for n, f in zip(st.contact_names, st.contact_forces) if f[2] > thr}
        if len(loaded & hind) >= 3:
            assert np.allclose(a.fz_right[novel], w.fz_right[novel], atol=1e-6)
            same += 1
            if not loaded & toes:  # the hindfoot alone: rolling lets it turn about its COP
                flat += 1
                diff += np.abs(a.fz_right[novel] - r.fz_right[novel]).max() > 1.0
    assert same > 10 and flat > 10 and diff > 0.8 * flat, (same, flat, diff)


@pytest.mark.slow
@pytest.mark.skipif(not (DATA / "reference_cmc").is_dir(),
                    reason=f"shared OpenSim data not found at {DATA}")
def test_opensim_trial(tmp_path):
    r = run(str(DATA), tmp_path, quiet=True)
    bw = r["body_weight"]
    assert r["frames"] == 54 and r["counts"]["mid"] > 10 and r["counts"]["late"] > 10
    for cm in MODELS:
        assert r["closure_max_n"][cm] < 0.03 * bw
    s = {cm: group_series(res) for cm, res in r["results"].items()}
    assert np.sqrt(np.mean((s["rolling"]["SUM"] - s["points"]["SUM"]) ** 2)) < 0.02 * bw
    rows = {(x.phase, x.group): x for x in r["rows"]}
    # mid-stance: the split loads the toe point in every frame (~0.25 BW), which rolling holds
    # as a point (its load is on the toes, across the MTP joint), so the foot cannot pitch about
    # the hindfoot's COP and rolling is points; late stance, on the metatarsal heads' COP, it can:
    # the plantarflexors' share differs by tenths of BW
    for g in ("GAS", "SOL", "VAS", "GRAVITY"):
        assert rows[("mid", g)].rms_vs_points["rolling"] < 0.02 * bw, g
    assert rows[("late", "GAS")].rms_vs_points["rolling"] > 0.1 * bw


# ------------------------------------------------------------------------------------------------
# import-opensim --contact points: the seed's contact model on a recording, through the CLI
# ------------------------------------------------------------------------------------------------
@pytest.mark.skipif(not (DATA / "reference_cmc").is_dir(),
                    reason=f"shared OpenSim data not found at {DATA}")
def test_a_recording_imported_with_contact_points_has_the_seeds_events_and_closes(tmp_path,
                                                                                   capsys):
    """The plates' loads split over five points per foot reproduce each plate's force and COP;
    decomposed with those points (``--contacts``) the trial has HS < FF < CTO < HO < TO for the
    right foot, so every statement of the check is evaluated, and Σ contributions = the measured
    GRF (static optimization makes the equations of motion hold)."""
    from gait_support import bag
    from gait_support.cli import main
    from gait_support.model import read_contacts
    from gait_support.opensim_import import import_trial
    from gait_support.summary import collect, stances
    from gait_support.findings import check
    osim, ik = DATA / "subject01_simbody_adjusted.osim", DATA / "subject01_walk1_ik.mot"
    grf, act = DATA / "subject01_walk1_grf.xml", DATA / "reference_cmc/subject01_walk1_Actuation_force.sto"
    out = tmp_path / "t.mcap"
    assert main(["import-opensim", str(osim), "--kinematics", str(ik), "--grf", str(grf),
                 "--rate", "100", "--contact", "points", "-o", str(out)]) == 0
    cfile = tmp_path / "t.contacts.json"
    pts = read_contacts(cfile)
    assert [p.role for p in pts if p.foot == "r"] == ["heel", "heel", "met", "met", "toe"]
    # each foot's point forces sum to its plate's force, and reproduce its COP wherever the COP
    # lies within the hull of the points near the ground (outside it: the nearest attainable)
    from scipy.spatial import Delaunay
    _, plates = import_trial(osim, ik, grf=grf, rate=100)
    states = list(bag.read_states(out))
    assert len(states) == len(plates)
    feet = np.array(states[0].contact_feet)
    inside = 0
    for st, pl in zip(states, plates):
        for k, foot in enumerate(pl.foot_names):
            if pl.foot_forces[k][2] <= 0:
                continue
            sel = feet == foot
            F, P = st.contact_forces[sel], st.contact_positions[sel]
            np.testing.assert_allclose(F.sum(axis=0), pl.foot_forces[k], atol=1e-9)
            cand = P[P[:, 2] <= P[:, 2].min() + 0.02, :2]
            if len(cand) < 3 or Delaunay(cand).find_simplex(pl.foot_cops[k][:2]) < 0:
                continue
            inside += 1
            cop = (F[:, 2] @ P[:, :2]) / F[:, 2].sum()
            assert np.linalg.norm(cop - pl.foot_cops[k][:2]) < 2e-3, (st.time, foot)
    assert inside > 50
    so, sup = tmp_path / "so.mcap", tmp_path / "sup.mcap"
    common = ["--model", str(osim), "--actuators", str(act), "--contacts", str(cfile)]
    assert main(["estimate-forces", str(out), "-o", str(so)] + common) == 0
    assert main(["decompose", str(so), "-o", str(sup)] + common) == 0
    s = collect(bag.read_support(sup))
    assert s.closure.max() < 1e-6 * s.layout.body_weight
    st = stances(s, "r")
    assert st, s.events
    ff = [t for t, ev in zip(s.time, s.events) if "FF_r" in ev]
    assert ff and st[0]["HS"] < ff[0] < st[0]["CTO"] < st[0]["HO"] < st[0]["TO"]
    assert len(check(s, "r")) == 10
    # compare-contact on the same points (--contacts), the three contact models side by side
    capsys.readouterr()
    assert main(["compare-contact", str(so), "-o", str(tmp_path / "cc"), "--max-frames", "40"]
                + common) == 0
    said = capsys.readouterr().out
    m = re.search(r"largest closure error \(N\): points ([\d.e+-]+), rolling ([\d.e+-]+), "
                  r"weld ([\d.e+-]+)", said)
    assert m and max(map(float, m.groups())) < 1e-6 * s.layout.body_weight, said
    assert (tmp_path / "cc" / "so_contact.csv").exists()
    # without them no state matches the model's points: one line naming the file and the option
    without = ["--model", str(osim), "--actuators", str(act)]
    assert main(["compare-contact", str(so), "-o", str(tmp_path / "cc2"), "--max-frames", "5"]
                + without) == 2
    err = capsys.readouterr().err
    assert "so.mcap: no state could be decomposed" in err and "--contacts" in err, err


def test_a_bad_contacts_file_is_refused_naming_the_file_and_field(tmp_path, capsys):
    import json
    from gait_support.cli import main
    from gait_support.model import CONTACTS_FORMAT, ModelError, read_contacts, load_model
    good = {"name": "heel_r", "foot": "r", "body": "calcn_r", "location": [0, 0, 0],
            "role": "heel"}
    cases = [("not json", "not JSON"),
             (json.dumps({"format": "x", "contacts": [good]}), "format"),
             (json.dumps({"format": CONTACTS_FORMAT, "contacts": []}), "contacts"),
             (json.dumps({"format": CONTACTS_FORMAT, "contacts": [{**good, "location": [0, 0]}]}),
              "contacts[0]: location"),
             (json.dumps({"format": CONTACTS_FORMAT, "contacts": [{**good, "role": "ball"}]}),
              "contacts[0]: role"),
             (json.dumps({"format": CONTACTS_FORMAT, "contacts": [{**good, "body": "shoe"}]}),
              "contacts[0]: body"),
             (json.dumps({"format": CONTACTS_FORMAT, "contacts": [{"name": "a"}]}),
              "contacts[0]: foot: missing")]
    model = load_model("default")
    for i, (text, field) in enumerate(cases):
        p = tmp_path / f"c{i}.json"
        p.write_text(text)
        with pytest.raises(ModelError) as e:
            read_contacts(p, model)
        assert str(p) in str(e.value) and field in str(e.value), str(e.value)
    # the CLI: one line naming the file, exit 2, nothing written
    out = tmp_path / "x.mcap"
    walk = Path(__file__).resolve().parents[1] / "bags" / "normal_walk.mcap"
    assert main(["decompose", str(walk), "-o", str(out), "--contacts",
                 str(tmp_path / "missing.json")]) == 2
    err = capsys.readouterr().err
    assert "missing.json" in err and "contacts file" in err


@pytest.mark.skipif(not (DATA / "reference_cmc").is_dir(),
                    reason=f"shared OpenSim data not found at {DATA}")
def test_contact_points_are_not_placed_from_a_window_without_a_heel_strike():
    """CMC's window (0.83–1.19 s) is right single support: the heel points would be placed from a
    mid-stance COP, so the placement is refused, naming the input and the time."""
    from gait_support.compare_contact import plate_contacts
    from gait_support.errors import InputError
    from gait_support.opensim_import import import_trial
    act = DATA / "reference_cmc/subject01_walk1_Actuation_force.sto"
    model, states = import_trial(DATA / "subject01_simbody_adjusted.osim",
                                 DATA / "subject01_walk1_ik.mot", forces=act,
                                 grf=DATA / "subject01_walk1_grf.xml")
    with pytest.raises(InputError, match=r"grf\.xml: the right foot is loaded from the first "
                                         r"frame \(t = 0\.83"):
        plate_contacts(model, states, source=str(DATA / "subject01_walk1_grf.xml"))
