"""Visual inspection: the Rerun recording (read back with Rerun's own reader, rendered in Rerun's
headless viewer) and the report figure, on a synthetic walk of tests/biped.py decomposed by the
engine (tests/walk.py: heel-strike to toe-off on both feet, two gait cycles)."""
from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from gait_support import bag, report, rerun_view as RV, summary
from conftest import rerun_cli_env
from gait_support.batch import decompose_stream
from gait_support.decomposition import Decomposer
from gait_support.messages import contributions_to_fields, layout_to_fields, state_to_fields
from gait_support.topics import LAYOUT, STATE, SUPPORT

sys.path.insert(0, str(Path(__file__).resolve().parent))
from biped import build_biped  # noqa: E402
from walk import walk_states  # noqa: E402

RATE = 200.0


@pytest.fixture(scope="module")
def trial():
    model = build_biped()
    states = walk_states(model, duration=2.4, rate=RATE)
    results = list(decompose_stream(states, Decomposer(model)))
    assert len(results) == len(states)
    return model, states, results


@pytest.fixture(scope="module")
def rrd(trial, tmp_path_factory):
    model, states, results = trial
    path = tmp_path_factory.mktemp("view") / "walk.rrd"
    info = RV.record(path, results, states, model=model, state_rate=50.0)
    assert info["frames"] == len(results) and info["heel_strikes"] == 3
    return path


def _reader(path):
    from rerun.chunk import RrdReader  # needs rerun-sdk[catalog]
    return RrdReader(str(path)).stream().collect()


def _rows(store, contents, column, index="time"):
    """(index values (ns or sequence), list of per-row Python values) of one column."""
    t = store.reader(index=index, contents=contents).to_arrow_table()
    idx = t.column(index).to_numpy()
    if idx.dtype.kind == "m":
        idx = idx.astype("timedelta64[ns]").astype(np.int64)
    vals = t.column(column).to_pylist()
    keep = [i for i, v in enumerate(vals) if v is not None]
    return idx[keep], [vals[i] for i in keep]


def _ns(t):
    return np.round(np.asarray(t) * 1e9).astype(np.int64)


# ----------------------------------------------------------------------------------------------
# The .rrd read back
# ----------------------------------------------------------------------------------------------
def test_recording_has_the_figure_entities_and_a_blueprint(rrd):
    store = _reader(rrd)
    cols = set(store.reader(index="time", contents="/**").to_arrow_table().column_names)
    ents = {c.split(":")[0] for c in cols if ":" in c}
    want = {"/support/right/grf", "/support/right/total", "/support/right/fig1",
            "/support/right/fig2", "/support/right/fig3/early",  # no GMEDA/GMEDP: no mid
            "/support/right/fig3/late", "/support/left/fig1", "/com/fig6a", "/com/fig6b",
            "/support/right/events", "/com/events", "/support/closure", "/events",
            "/world/skeleton/segments", "/world/skeleton/joints", "/world/contacts",
            "/world/grf/input", "/world/grf/contributions", "/world/com"}
    assert want <= ents, want - ents
    # the default blueprint travels with the recording (a blueprint store in the same file)
    out = subprocess.run([str(_rerun_exe()), "rrd", "stats", str(rrd)], capture_output=True,
                         text=True, timeout=60, env=rerun_cli_env())
    assert out.returncode == 0, out.stderr[-2000:]
    assert "/container/" in out.stdout and "/view/" in out.stdout


def test_each_series_is_the_sum_of_the_contributors_it_stands_for(trial, rrd):
    model, states, results = trial
    lay = results[0].layout
    bw = lay.body_weight
    store = _reader(rrd)
    k, g, sd = (np.array(x) for x in (lay.kinds, lay.groups, lay.sides))
    FR = np.array([r.fz_right for r in results])
    FL = np.array([r.fz_left for r in results])
    CA = np.array([r.com_az for r in results])
    meas = np.array([r.measured for r in results])
    times = _ns([r.time for r in results])

    def check(entity, names, expected):
        idx, vals = _rows(store, entity, f"{entity}:Scalars:scalars")
        got_names = _rows(store, entity, f"{entity}:SeriesLines:names")[1][0]
        assert list(got_names) == names
        assert np.array_equal(idx, times)
        np.testing.assert_allclose(np.array(vals), np.column_stack(expected), rtol=0, atol=1e-9)

    musc, lig = k == "muscle", k == "ligament"
    check("/support/right/grf", ["GRF (input)"], [meas[:, 0] / bw])
    check("/support/left/total", ["Total"], [FL.sum(axis=1) / bw])
    check("/support/right/fig1",
          ["Inertial", "Centrifugal", "Gravity", "Muscles+Ligaments",
           "Other (actuators, unenforced contact)"],
          [FR[:, k == "inertial"].sum(1) / bw, FR[:, k == "velocity"].sum(1) / bw,
           FR[:, k == "gravity"].sum(1) / bw, FR[:, musc | lig].sum(1) / bw,
           FR[:, (k == "actuator") | (k == "contact")].sum(1) / bw])
    check("/support/left/fig2", ["Muscles+Ligaments", "Ipsi. Muscles+Ligaments", "Contra. Muscles"],
          [FL[:, musc | lig].sum(1) / bw, FL[:, (musc & (sd != "r")) | lig].sum(1) / bw,
           FL[:, musc & (sd == "r")].sum(1) / bw])
    # the biped has VAS, SOL, GMAX: Fig. 3 shows those it has
    check("/support/right/fig3/early", ["GMAX", "VAS"],
          [FR[:, musc & (g == "GMAX") & (sd == "r")].sum(1) / bw,
           FR[:, musc & (g == "VAS") & (sd == "r")].sum(1) / bw])
    check("/support/left/fig3/late", ["SOL", "Ligaments"],
          [FL[:, musc & (g == "SOL") & (sd == "l")].sum(1) / bw, FL[:, lig].sum(1) / bw])
    check("/com/fig6a", ["Muscles+Ligaments", "Gravity", "Total", "Major Muscles"],
          [CA[:, musc | lig].sum(1), CA[:, k == "gravity"].sum(1), CA.sum(1),
           CA[:, musc & np.isin(g, RV.MAJOR_FIG6)].sum(1)])
    check("/com/fig6b", ["GMAX", "VAS", "SOL", "CSOL", "CGMAX", "CVAS", "LIG"],
          [CA[:, musc & (g == x) & (sd == s)].sum(1) for x, s in
           (("GMAX", "r"), ("VAS", "r"), ("SOL", "r"), ("SOL", "l"), ("GMAX", "l"),
            ("VAS", "l"))] + [CA[:, lig].sum(1)])
    # the sum of contributions closes on the input where the engine says it does
    idx, clo = _rows(store, "/support/closure", "/support/closure:Scalars:scalars")
    np.testing.assert_allclose(np.ravel(clo), [r.closure_error / bw for r in results], atol=1e-12)


def test_both_timelines_and_the_gait_cycle_percent(trial, rrd):
    _, _, results = trial
    times = np.array([r.time for r in results])
    hs = [r.time for r in results if "HS_r" in r.events]
    store = _reader(rrd)
    t = store.reader(index="time", contents="/support/right/grf").to_arrow_table()
    assert np.array_equal(t.column("time").to_numpy().astype("timedelta64[ns]").astype(np.int64),
                          _ns(times))
    cyc = t.column(RV.CYCLE).to_numpy()
    want = np.where(times < hs[1], (times - hs[0]) / (hs[1] - hs[0]),
                    1.0 + (times - hs[1]) / (hs[2] - hs[1])) * 10000.0
    np.testing.assert_array_equal(cyc, np.round(want).astype(np.int64))
    assert cyc[np.argmin(np.abs(times - hs[0]))] == 0
    assert cyc[np.argmin(np.abs(times - hs[1]))] == 10000


def test_gait_events_are_marked_on_the_grf_and_logged(trial, rrd):
    _, _, results = trial
    bw = results[0].layout.body_weight
    store = _reader(rrd)
    other = {"HS_l": "CHS", "TO_l": "CTO"}
    want = [(r.time, e, r.measured[0] / bw) for r in results for e in r.events
            if e.endswith("_r") or e in other]
    idx, y = _rows(store, "/support/right/events", "/support/right/events:Scalars:scalars")
    _, markers = _rows(store, "/support/right/events", "/support/right/events:SeriesPoints:markers")
    assert list(idx) == list(_ns([w[0] for w in want]))
    np.testing.assert_allclose(np.ravel(y), [w[2] for w in want], atol=1e-12)
    shape = ["Circle", "Diamond", "Square", "Cross", "Plus", "Up", "Down", "Left", "Right",
             "Asterisk"]  # MarkerShape enum order, 1-based
    got = [shape[m[0] - 1] for m in markers]
    label = [other.get(e, e.split("_")[0]) for _, e, _ in want]
    assert got == [RV._EVENT_MARKERS[x] for x in label]
    idx, text = _rows(store, "/events", "/events:TextLog:text")
    all_events = [(r.time, e) for r in results for e in r.events]
    assert len(text) == len(all_events)
    assert [t[0].split(":")[0] for t in text] == [e for _, e in all_events]
    assert "heel-strike, right foot" in " ".join(t[0] for t in text)


def test_3d_kinematics_equal_forward_kinematics_and_the_state(trial, rrd):
    model, states, results = trial
    store = _reader(rrd)
    idx, joints = _rows(store, "/world/skeleton/joints",
                        "/world/skeleton/joints:Points3D:positions")
    assert len(idx) == 120  # 2.4 s at 50 Hz
    by_t = {int(round(s.time * 1e9)): s for s in states}
    pm, data = model.pin_model, model.pin_model.createData()
    for i in (0, 37, 119):
        st = by_t[int(idx[i])]
        pin.forwardKinematics(pm, data, st.q)  # the biped's full coordinates are its coordinates
        want = np.array([data.oMi[j].translation for j in range(1, pm.njoints)])
        np.testing.assert_allclose(np.array(joints[i]), want, atol=2e-6)  # float32 in Rerun
        com = pin.centerOfMass(pm, data, st.q)
        _, coms = _rows(store, "/world/com", "/world/com:Points3D:positions")
        np.testing.assert_allclose(coms[i][0], com, atol=2e-6)
    _, cps = _rows(store, "/world/contacts", "/world/contacts:Points3D:positions")
    _, vec = _rows(store, "/world/grf/input", "/world/grf/input:Arrows3D:vectors")
    _, cvec = _rows(store, "/world/grf/contributions", "/world/grf/contributions:Arrows3D:vectors")
    res_t = {int(round(r.time * 1e9)): r for r in results}
    s = RV.ARROW_M_PER_BW / model.body_weight
    for i in (10, 60):
        st = by_t[int(idx[i])]
        np.testing.assert_allclose(np.array(cps[i]), st.contact_positions, atol=2e-6)
        feet = np.array(st.contact_feet)
        F = [st.contact_forces[feet == f].sum(axis=0) * s for f in "rl"]
        np.testing.assert_allclose(np.array(vec[i]), F, atol=2e-6)
        r = res_t[int(idx[i])]
        np.testing.assert_allclose(np.array(cvec[i])[:, 2],
                                   [r.fz_right.sum() * s, r.fz_left.sum() * s], atol=2e-6)
    _, strips = _rows(store, "/world/skeleton/segments",
                      "/world/skeleton/segments:LineStrips3D:strips")
    assert len(strips[0]) == pm.njoints - 2 + 2  # parent→child segments, toe tips


def test_live_stream_estimates_the_cycle_and_decimates(trial, tmp_path):
    _, _, results = trial
    path = tmp_path / "live.rrd"
    rec = RV.open_recording(rrd=str(path))
    rs = RV.RerunSupport(rec, batch=7, plot_rate=50.0)
    for r in results:
        rs.add_frame(r)
    rs.flush()
    rec.flush()
    rec.disconnect()
    store = _reader(path)
    idx, _ = _rows(store, "/support/right/fig1", "/support/right/fig1:Scalars:scalars")
    ev_t = {_ns(r.time).item() for r in results if r.events}
    assert ev_t <= set(idx.tolist())  # every event frame is kept
    assert len(idx) < len(results) / 3  # 200 → 50 Hz, plus event frames
    # before the first right heel-strike: on the time timeline only
    hs0 = min(r.time for r in results if "HS_r" in r.events)
    t = store.reader(index=RV.CYCLE, contents="/support/right/fig1").to_arrow_table()
    cyc = t.column(RV.CYCLE).to_numpy()
    assert len(cyc) == np.sum(idx >= _ns(hs0)) and cyc.min() == 0
    assert np.all(np.diff(cyc) >= 0)


def test_the_view_command_reads_states_layout_and_support_from_one_mcap(trial, tmp_path):
    from gait_support.cli import main
    from gait_support.model import load_model
    _, _, results = trial
    # the logger's MCAP has all three topics; states of the default model for its skeleton
    dm = load_model("default")
    dstates = walk_states(dm, duration=2.4, rate=RATE)
    mcap = tmp_path / "logged.mcap"
    with bag.BagWriter(mcap) as w:
        w.add_topic(STATE)
        w.add_topic(LAYOUT)
        w.add_topic(SUPPORT)
        for i, (st, r) in enumerate(zip(dstates[:120], results[:120])):
            ns = int(round(r.time * 1e9))
            w.write(STATE, state_to_fields(st), ns, ns)
            if i == 0:
                w.write(LAYOUT, layout_to_fields(r.layout, ns), ns, ns)
            w.write(SUPPORT, contributions_to_fields(r, ns), ns, ns)
    out = tmp_path / "logged.rrd"
    assert main(["view", str(mcap), "-o", str(out)]) == 0
    store = _reader(out)
    idx, _ = _rows(store, "/world/skeleton/joints", "/world/skeleton/joints:Points3D:positions")
    assert len(idx) == 30  # 0.6 s at 50 Hz
    idx, _ = _rows(store, "/support/right/fig1", "/support/right/fig1:Scalars:scalars")
    assert len(idx) == 120
    # decompose output has no states: plots only, or --states
    out2 = tmp_path / "plots.rrd"
    assert main(["view", str(mcap), "-o", str(out2), "--state-rate", "0"]) == 0
    cols = _reader(out2).reader(index="time", contents="/**").to_arrow_table().column_names
    assert not any(c.startswith("/world/skeleton") for c in cols)


# ----------------------------------------------------------------------------------------------
# The report
# ----------------------------------------------------------------------------------------------
def test_report_has_the_seed_figures_and_its_numbers_are_the_data(trial, tmp_path):
    _, _, results = trial
    s = summary.collect(results)
    png = tmp_path / "report.png"
    fig = report.draw(s, png, foot="r")
    if os.environ.get("GAIT_SUPPORT_SCREENSHOTS"):
        shutil.copy(png, Path(os.environ["GAIT_SUPPORT_SCREENSHOTS"]) / "report.png")
    titles = [ax.get_title() for ax in fig.axes]
    for f in ("Fig. 1:", "Fig. 2:", "Fig. 3A:", "Fig. 3B:", "Fig. 3C:", "Fig. 5A:", "Fig. 5B:",
              "Fig. 5C:", "Fig. 6A:", "Fig. 6B:"):
        assert sum(t.startswith(f) for t in titles) == 1, (f, titles)
    ax = {t.split(":")[0]: a for t, a in zip(titles, fig.axes)}
    bw = s.layout.body_weight
    c = report.cycle(s, "r")
    hs = [r.time for r in results if "HS_r" in r.events]
    assert (c.t0, c.t1) == (hs[0], hs[1]) and c.x[0] == 0 and c.x[-1] == 100
    lines = {ln.get_label(): ln for ln in ax["Fig. 1"].get_lines()}
    L = s.layout
    np.testing.assert_allclose(lines["Muscles+Ligaments"].get_ydata(),
                               s.fz_right[c.mask][:, L.mask(kind={"muscle", "ligament"})].sum(1)
                               / bw, atol=1e-12)
    np.testing.assert_allclose(lines["GRF (input)"].get_ydata(), s.measured[c.mask, 0] / bw)
    np.testing.assert_allclose(lines["GRF (input)"].get_xdata(), c.x)
    sol = {ln.get_label(): ln for ln in ax["Fig. 3C"].get_lines()}["SOL"]
    np.testing.assert_allclose(sol.get_ydata(), s.group("r", kind="muscle", group="SOL",
                                                         side="r")[c.mask] / bw, atol=1e-12)
    # Fig. 2's shaded region is the stack ipsi + contra, whose top is Muscles+Ligaments
    polys = ax["Fig. 2"].collections[:2]
    top = polys[1].get_paths()[0].vertices
    n = c.mask.sum()
    ml = s.fz_right[c.mask][:, L.mask(kind={"muscle", "ligament"})].sum(1) / bw
    edge = top[n + 2:2 * n + 2][::-1]  # path: start, bottom edge, top edge backwards, close
    np.testing.assert_allclose(edge[:, 0], c.x)
    np.testing.assert_allclose(edge[:, 1], ml, atol=1e-9)
    com = {ln.get_label(): ln for ln in ax["Fig. 6A"].get_lines()}["Total"]
    np.testing.assert_allclose(com.get_ydata(), s.com_az[c.mask].sum(1), atol=1e-12)
    # events marked: HS, FF, CTO, HO, CHS, MO, TO inside the first stance
    texts = {t.get_text() for t in ax["Fig. 1"].texts}
    assert {"HS", "FF", "CTO", "HO", "CHS", "MO", "TO"} <= texts
    # the PNG: every panel drawn (non-blank regions on a 4 × 3 grid)
    import matplotlib.image as mpimg
    img = mpimg.imread(png)[..., :3]
    h, w = img.shape[:2]
    for i in range(4):
        for j in range(3):
            cell = img[int(h * (i + 0.2) / 4):int(h * (i + 0.8) / 4),
                       int(w * (j + 0.2) / 3):int(w * (j + 0.8) / 3)]
            assert (cell.min(axis=2) < 0.9).mean() > 0.01, (i, j)  # axes, lines, labels


def test_report_command_writes_png_and_pdf(trial, tmp_path):
    from gait_support.cli import main
    _, _, results = trial
    mcap = tmp_path / "support.mcap"
    with bag.BagWriter(mcap) as w:
        for i, r in enumerate(results):
            ns = int(round(r.time * 1e9))
            if i == 0:
                w.write(LAYOUT, layout_to_fields(r.layout, ns), ns, ns)
            w.write(SUPPORT, contributions_to_fields(r, ns), ns, ns)
    for name in ("r.png", "r.pdf"):
        assert main(["report", str(mcap), "-o", str(tmp_path / name)]) == 0
        assert (tmp_path / name).stat().st_size > 20_000
    assert (tmp_path / "r.pdf").read_bytes()[:5] == b"%PDF-"


# ----------------------------------------------------------------------------------------------
# A real viewer, headless
# ----------------------------------------------------------------------------------------------
def _rerun_exe() -> Path:
    import rerun_cli
    return Path(rerun_cli.__file__).parent / "rerun"


def _vulkan_software_driver() -> bool:
    d = Path("/usr/share/vulkan/icd.d")
    return d.is_dir() and any(p.name.startswith("lvp_icd") for p in d.iterdir())


@pytest.fixture(scope="module")
def viewer(tmp_path_factory):
    """Rerun's native viewer, headless (software Vulkan: Debian mesa-vulkan-drivers), gRPC on
    127.0.0.1 only; stopped at the end (only the process it started)."""
    if not _vulkan_software_driver():
        pytest.skip("no software Vulkan driver (Debian mesa-vulkan-drivers; "
                    "scripts/setup.sh installs it when run as root)")
    from rerun.experimental import ViewerClient
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    log = tmp_path_factory.mktemp("viewer") / "viewer.log"
    env = rerun_cli_env(WGPU_BACKEND="vulkan", XDG_RUNTIME_DIR=str(log.parent))
    proc = subprocess.Popen([str(_rerun_exe()), "--headless", "--bind", "127.0.0.1",
                             "--port", str(port), "--hide-welcome-screen"],
                            stdout=open(log, "w"), stderr=subprocess.STDOUT, env=env)
    client = None
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 30:
            if proc.poll() is not None:
                pytest.skip(f"the headless viewer exited: {log.read_text()[-800:]}")
            try:
                client = ViewerClient(f"rerun+http://127.0.0.1:{port}/proxy")
                client.get_state()
                break
            except Exception:  # noqa: BLE001 - not up yet
                client = None
                time.sleep(0.2)
        if client is None:
            pytest.fail(f"headless viewer not reachable: {log.read_text()[-800:]}")
        yield client, log
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)


def _png(data: bytes) -> np.ndarray:
    import io

    import matplotlib.image as mpimg
    return mpimg.imread(io.BytesIO(data), format="png")[..., :3]


def test_the_viewer_renders_the_plots_and_the_skeleton(viewer, rrd, tmp_path):
    client, log = viewer
    client.open(str(rrd))
    state = None
    for _ in range(50):  # wait until the recording and its blueprint are in
        state = client.get_state()
        if state.active_recording and any(v.name.startswith("Fig. 1 right") for v in state.views):
            break
        time.sleep(0.2)
    names = {v.name: v for v in state.views}
    assert any(n.startswith("Fig. 3A right") for n in names), list(names)
    client.set_time(RV.CYCLE, sequence=2500, play_state="paused")
    time.sleep(0.5)
    full = tmp_path / "viewer.png"
    client.save_screenshot(str(full))
    img = _png(full.read_bytes())
    assert img.shape[0] >= 600 and img.std() > 0.05
    state = client.get_state()
    for v in state.views:
        assert not v.reports, (v.name, v.reports)  # nothing failed to visualize
    fig1 = next(v for v in state.views if v.name.startswith("Fig. 1 right"))
    plot = _png(client.take_screenshot(fig1.view_id))
    # the thick gray GRF line and coloured series: many distinct colours, not a blank view
    colours = np.unique((plot * 31).astype(int).reshape(-1, 3), axis=0)
    assert len(colours) > 60 and plot.std() > 0.04
    gray = np.all(np.abs(plot - 150 / 255) < 0.03, axis=2)
    assert gray.mean() > 0.002  # the GRF line
    v3d = next(v for v in state.views if v.view_class == "3D")
    scene = _png(client.take_screenshot(v3d.view_id))
    red = (scene[..., 0] > 0.8) & (scene[..., 1] < 0.45) & (scene[..., 2] < 0.4)  # right leg
    blue = (scene[..., 2] > 0.8) & (scene[..., 0] < 0.45)  # left leg
    assert red.sum() > 50 and blue.sum() > 50
    shots = Path(os.environ.get("GAIT_SUPPORT_SCREENSHOTS", "")) if os.environ.get(
        "GAIT_SUPPORT_SCREENSHOTS") else None
    if shots:
        shots.mkdir(parents=True, exist_ok=True)
        shutil.copy(full, shots / "viewer.png")


def test_live_stream_into_the_viewer(viewer, trial, tmp_path):
    """The logger's path: frames streamed over gRPC (loopback) in small batches, with states."""
    client, log = viewer
    model, states, results = trial
    url = client.url
    rec = RV.open_recording(connect=url, recording_id="live-test")
    rs = RV.RerunSupport(rec, batch=50, model=model)
    for st, r in zip(states, results):
        if rs.wants_state(st.time):
            rs.add_state(st)
        rs.add_frame(r)
    rs.flush()
    rec.flush()
    rec.disconnect()
    rid = None
    for _ in range(50):
        state = client.get_state()
        rid = next((r for r in state.recordings if r.store_id.endswith(":live-test")), None)
        if rid and any(t.name == "time" and t.end >= _ns(results[-1].time) for t in rid.timelines):
            break
        time.sleep(0.2)
    assert rid is not None, [r.store_id for r in client.get_state().recordings]
    client.set_time("time", duration=1.0, play_state="paused", recording=rid.store_id)
    time.sleep(0.5)
    state = client.get_state()
    fig1 = next(v for v in state.views if v.name.startswith("Fig. 1 right"))
    plot = _png(client.take_screenshot(fig1.view_id))
    assert plot.std() > 0.04 and len(np.unique((plot * 31).astype(int).reshape(-1, 3),
                                               axis=0)) > 60


def test_fig2_splits_every_muscle_once_between_ipsi_and_contra_with_a_sided_trunk_muscle():
    """Seed Fig. 2: ipsi. muscles+ligaments + contra. (leg) muscles = muscles+ligaments. A back
    muscle with a side (gait2354's ercspn_l) belongs to neither leg: it goes to the ipsi. share,
    not to the contralateral leg's (where it was counted)."""
    from gait_support.decomposition import Layout
    lay = Layout(model="m", body_weight=700.0,
                 names=("vas_r", "vas_l", "ercspn_l", "ercspn_r", "lig_knee_r", "gravity"),
                 kinds=("muscle", "muscle", "muscle", "muscle", "ligament", "gravity"),
                 groups=("VAS", "VAS", "ERCSPN", "ERCSPN", "LIG", "gravity"),
                 sides=("r", "l", "l", "r", "r", ""))
    P = RV.panels(lay)["/support/right/fig2"]
    W = dict(zip(P.names, P.W))
    np.testing.assert_array_equal(W["Ipsi. Muscles+Ligaments"] + W["Contra. Muscles"],
                                  W["Muscles+Ligaments"])
    np.testing.assert_array_equal(W["Contra. Muscles"][:-1], [0, 1, 0, 0, 0, 0])
