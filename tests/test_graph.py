"""The node suite end to end: replay → decomposition → logger as separate processes over DDS
(loopback), on the bundled simulated walk."""
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil
import pytest

from gait_support import bag
from gait_support.batch import decompose_stream
from gait_support.decomposition import Decomposer
from gait_support.launcher import run_graph
from gait_support.model import load_model
from gait_support.topics import LAYOUT, STATE, SUPPORT

BAG = Path(__file__).resolve().parent.parent / "bags" / "normal_walk.mcap"

pytestmark = [pytest.mark.ros, pytest.mark.slow]


@pytest.fixture(scope="module")
def graph_run(tmp_path_factory):
    if not BAG.exists():
        pytest.fail(f"{BAG} is missing: the bundled simulated walk must be committed")
    out = tmp_path_factory.mktemp("graph")
    before = {p.pid for p in psutil.Process().children(recursive=True)}
    # a domain of its own: a node another test left running must not count as a subscriber
    from conftest import claim_domain_id
    res = run_graph(BAG, out, rate=2.0, quiet=True, timeout_s=240, domain_id=claim_domain_id())
    left = [p for p in psutil.Process().children(recursive=True) if p.pid not in before]
    return res, left


def test_every_process_exits_zero_and_none_is_left(graph_run):
    res, left = graph_run
    assert res.codes == {"replay": 0, "decomposition": 0, "logger": 0}
    assert left == []


def test_every_state_gets_exactly_one_contribution_recorded(graph_run):
    res, _ = graph_run
    counts = {}
    stamps = {STATE: [], SUPPORT: []}
    for m in bag.BagReader(res.mcap).raw_messages():
        counts[m.topic] = counts.get(m.topic, 0) + 1
    for topic, msg, _ in bag.read_messages(res.mcap, [STATE, SUPPORT]):
        stamps[topic].append(msg.trial_time)
    assert counts[STATE] == res.states
    assert counts[SUPPORT] == res.states
    assert counts[LAYOUT] >= 1
    assert sorted(stamps[SUPPORT]) == sorted(stamps[STATE])
    assert len(set(stamps[SUPPORT])) == res.states


def test_recorded_values_equal_the_batch_tool(graph_run):
    res, _ = graph_run
    dec = Decomposer(load_model("default"))
    want = {round(r.time, 9): r for r in decompose_stream(bag.read_states(BAG), dec)}
    n = 0
    for layout, fr in bag.read_support(res.mcap):
        r = want[round(fr.trial_time, 9)]
        assert layout.names == r.layout.names
        np.testing.assert_allclose(fr.fz_total, r.fz_total, rtol=0, atol=1e-9)
        np.testing.assert_allclose(fr.com_az, r.com_az, rtol=0, atol=1e-12)
        assert fr.events == r.events
        n += 1
    assert n == res.states


def test_the_mcap_opens_with_independent_readers(graph_run):
    res, _ = graph_run
    cli = Path(sys.executable).parent / "pymcap-cli"
    out = subprocess.run([str(cli), "doctor", str(res.mcap)], capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    with open(res.mcap, "rb") as f:
        r = make_reader(f, decoder_factories=[DecoderFactory()])
        summ = r.get_summary()
        assert summ.statistics.message_count == sum(summ.statistics.channel_message_counts.values())
        assert {c.topic for c in summ.channels.values()} >= {STATE, SUPPORT, LAYOUT}
        for ch in summ.channels.values():
            assert "offered_qos_profiles" in ch.metadata
        n = sum(1 for _ in r.iter_decoded_messages(topics=[SUPPORT]))
    assert n == res.states


def test_the_rerun_recording_has_the_support_series(graph_run):
    res, _ = graph_run
    assert res.rrd is not None and res.rrd.stat().st_size > 0
    from rerun.chunk import RrdReader  # noqa: F401  (needs rerun-sdk[catalog])
    table = RrdReader(str(res.rrd)).stream().collect().reader(
        index="time", contents="/support/**").to_arrow_table()
    assert table.num_rows == res.states, (table.num_rows, res.states)  # one row per frame


def test_group_topics_carry_each_frames_sums_by_group(ros_session_env):
    """The std_msgs/Float64 groups/* topics (for plain plotters): per frame, the sum of fz_total
    over the group's contributors, the total and the measured force — as the support frame has
    them. The decomposition node in this process, states given to it as CDR bytes (as its raw
    subscription takes them), a subscriber in another node."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.serialization import serialize_message
    from rclpy.signals import SignalHandlerOptions
    from std_msgs.msg import Float64

    from gait_support import messages as M, topics as T
    from gait_support.nodes.common import qos_profile
    from gait_support.nodes.decomposition import _node_class
    from gait_support_msgs.msg import GaitState, SupportContributions
    from graph_helpers import walk_states

    states = walk_states(duration=0.2, rate=200.0)
    cdr = [bytes(serialize_message(M.fill_ros_msg(GaitState(), M.state_to_fields(s))))
           for s in states]
    rclpy.init(args=["x", "--ros-args", "-p", "groups_rate:=0.0", "-p", "wait_for_output:=0.0"],
               signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = _node_class()()
        sink = rclpy.create_node("group_sink")
        keys = ("SOL_r", "VAS_l", "GMAX_r", "gravity", "inertial", "total", "measured")
        got = {k: [] for k in keys}
        frames = []
        for k in keys:
            sink.create_subscription(Float64, f"{T.GROUPS_PREFIX}/{k}",
                                     lambda m, k=k: got[k].append(m.data), qos_profile(T.SUPPORT))
        sink.create_subscription(SupportContributions, T.SUPPORT, frames.append,
                                 qos_profile(T.SUPPORT))
        ex = SingleThreadedExecutor()
        ex.add_node(node)
        ex.add_node(sink)

        def spin_until(cond, timeout=10.0):
            t_end = time.monotonic() + timeout
            while not cond() and time.monotonic() < t_end:
                ex.spin_once(timeout_sec=0.02)
            return cond()

        assert spin_until(lambda: node.pub_support.get_subscription_count() > 0)
        node.on_state(cdr[0], None)  # the first frame sets up the group publishers
        assert spin_until(lambda: all(node._group_pubs[k].get_subscription_count() > 0
                                      for k in keys))
        node._refresh_listeners()
        for d in cdr[1:]:
            node.on_state(d, None)
        n = len(cdr) - 1
        # every frame after the topics were listened to (the first one too, if they matched
        # in time): the values belong to the last frames, in order
        assert spin_until(lambda: len(frames) == len(cdr) and all(len(v) >= n
                                                                  for v in got.values())), (
            len(frames), {k: len(v) for k, v in got.items()}, node.published, node.rejected)
        assert node._decoder.fast == n and node._encoder is not None  # the fast paths were used
        lay = node._layout
        for k in keys:
            assert len(got[k]) <= len(cdr)
            got[k] = got[k][-n:]
        for i, fr in enumerate(frames[-n:]):
            fz = np.asarray(fr.fz_total)
            for k, g, side in (("SOL_r", "SOL", "r"), ("VAS_l", "VAS", "l"),
                               ("GMAX_r", "GMAX", "r")):
                m = lay.mask(kind="muscle", group=g, side=side)
                assert m.any()
                assert got[k][i] == pytest.approx(fz[m].sum(), rel=1e-12, abs=1e-9), (k, i)
            for k, g in (("gravity", "GRAVITY"), ("inertial", "INERTIAL")):
                assert got[k][i] == pytest.approx(fz[lay.mask(group=g)].sum(), rel=1e-12,
                                                  abs=1e-9), (k, i)
            assert got["total"][i] == pytest.approx(fr.total_fz_total, rel=1e-12, abs=1e-9)
            assert got["measured"][i] == fr.measured_fz_total
        node.destroy_node()
        sink.destroy_node()
    finally:
        rclpy.try_shutdown()


def test_logger_compression_parameter(child_env, tmp_path):
    """The logger's chunks compressed as its ``compression`` parameter says (lz4 here), every
    state recorded and readable; an unknown value is refused with one line (exit 2)."""
    from mcap.reader import make_reader

    from graph_helpers import Graph, walk_bag

    walk = tmp_path / "walk.mcap"
    n = walk_bag(walk, duration=0.5, rate=200.0)
    g = Graph(child_env, tmp_path / "logs")
    try:
        out = tmp_path / "lz4.mcap"
        g.start("logger", "logger", output=str(out), compression="lz4", rerun_state_rate=0.0,
                stop_after=n, topics="['/gait_support/state']")
        assert g.wait_log("logger", "recording"), g.log("logger")
        g.start("replay", "replay", bag=str(walk), rate=0.0, wait_for_subscribers=1)
        assert g.procs["logger"].wait(timeout=60) == 0, g.log("logger")
        bad = g.start("bad", "logger", output=str(tmp_path / "bad.mcap"), compression="gzip")
        assert bad.wait(timeout=60) == 2
        assert "compression" in g.log("bad") and "Traceback" not in g.log("bad")
    finally:
        g.close()
    with open(out, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary.chunk_indexes
    assert {c.compression for c in summary.chunk_indexes} == {"lz4"}
    with bag.BagReader(out) as r:
        assert sum(1 for _ in r.raw_messages([STATE])) == n


SHARED = Path(__file__).resolve().parents[1].parent / "shared/data/opensim_gait2354"


@pytest.mark.skipif(not (SHARED / "reference_cmc").is_dir(),
                    reason=f"shared OpenSim data not found at {SHARED}")
def test_a_recording_with_contact_points_runs_through_the_node_suite(tmp_path):
    """An OpenSim recording imported with the seed's contact points (``import-opensim --contact
    points``) replayed through the three processes with ``--model X.osim --actuators …
    --contacts …``: every state decomposed, equal to the batch tool's, heel off among the events."""
    from conftest import claim_domain_id
    from gait_support.cli import main
    osim = SHARED / "subject01_simbody_adjusted.osim"
    act = SHARED / "reference_cmc/subject01_walk1_Actuation_force.sto"
    trial = tmp_path / "t.mcap"
    # (the whole IK window: CMC's forces cover single support only, without a heel strike)
    assert main(["import-opensim", str(osim), "--kinematics", str(SHARED / "subject01_walk1_ik.mot"),
                 "--grf", str(SHARED / "subject01_walk1_grf.xml"), "--contact", "points",
                 "-o", str(trial)]) == 0
    contacts = tmp_path / "t.contacts.json"
    res = run_graph(trial, tmp_path / "out", model=str(osim), actuators=str(act),
                    contacts=str(contacts), rate=2.0, rrd=False, quiet=True, timeout_s=240,
                    domain_id=claim_domain_id())
    assert res.codes == {"replay": 0, "decomposition": 0, "logger": 0}
    live = {round(msg.trial_time, 6): np.asarray(msg.fz_right)
            for _, msg, _ in bag.read_messages(res.mcap, [SUPPORT])}
    assert len(live) == res.states > 0
    dec = Decomposer(load_model(str(osim), str(act), str(contacts)))
    events = []
    for st in bag.read_states(trial):
        r = dec.decompose(st)
        np.testing.assert_allclose(live[round(st.time, 6)], r.fz_right, rtol=0, atol=1e-9)
        events += r.events
    assert "HO_r" in events


def test_run_split_by_duration_writes_parts_that_together_hold_every_frame(tmp_path, capsys):
    """``gait-support run BAG --split-duration 0.5``: the logger's parts support_0.mcap, _1, …
    (no support.mcap), each readable alone, together every state's frame once; the printed
    summary covers all of them (its closure line counts every frame)."""
    from conftest import claim_domain_id
    from gait_support.cli import main
    out = tmp_path / "out"
    assert main(["run", str(BAG), "-o", str(out), "--split-duration", "0.5", "--no-rrd",
                 "--quiet", "--rate", "2", "--domain-id", str(claim_domain_id())]) == 0
    printed = capsys.readouterr().out
    parts = bag.split_paths(out / "support.mcap")
    assert len(parts) >= 2 and not (out / "support.mcap").exists()
    times = []
    for f in parts:
        times += [round(fr.trial_time, 9) for _, fr in bag.read_support(f)]
    n = sum(1 for _ in bag.read_states(BAG))
    assert sorted(times) == sorted(set(times)) and len(times) == n
    assert f"({len(parts)} files)" in printed and f"over {n} frames" in printed


def test_run_refuses_a_negative_split_before_starting_nodes(tmp_path, capsys):
    from gait_support.cli import main
    assert main(["run", str(BAG), "-o", str(tmp_path / "out"), "--split-size", "-5",
                 "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "split_size -5" in err and "Traceback" not in err
