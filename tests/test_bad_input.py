"""Bad gait states never stop the decomposition node (across processes, over loopback DDS).

A test client (tests/ros_scripts/bad_states_client.py) sends the synthetic walk with a bad state
of every kind in between — lengths that disagree with the names, NaN, inf, unknown coordinate
and muscle names, a repeated and a backwards trial time, 200 000-value arrays, 20 000 names,
another model, a negative body weight, no contact, repeated names, NaN time, a NaN contact
force — and a burst of 20 bad states. Every good state gets its contribution; every bad one is
counted on /gait_support/status; the node is still running; the frame after a bad one is flagged
STATUS_AFTER_GAP; each kind of problem is logged, a burst once.
"""
import json
import math
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from graph_helpers import Graph

pytestmark = [pytest.mark.ros]

SCRIPTS = Path(__file__).resolve().parent / "ros_scripts"


@pytest.fixture
def graph(child_env, tmp_path):
    g = Graph(child_env, tmp_path / "logs")
    yield g
    g.close()


def test_bad_states_are_dropped_counted_and_the_node_goes_on(graph, child_env, tmp_path):
    dec = graph.start("decomposition")
    out = tmp_path / "client.json"
    client = subprocess.run([sys.executable, str(SCRIPTS / "bad_states_client.py"), str(out), "60"],
                            env=child_env, capture_output=True, text=True, timeout=180)
    assert client.returncode == 0, client.stdout + client.stderr + graph.log("decomposition")
    r = json.loads(out.read_text())
    plan, support, status = r["plan"], r["support"], r["status"]
    goods = [t for k, t in plan if k == "good"]
    bads = [k for k, _ in plan if k != "good"]
    assert len(bads) == len(r["kinds"]) + 20

    # every good state: exactly one contribution, in order; nothing for a bad one
    assert [t for t, _ in support] == goods
    # the frame after a bad state is flagged, the others are not
    after_bad = set()
    for (k0, _), (k1, t1) in zip(plan, plan[1:]):
        if k0 != "good" and k1 == "good":
            after_bad.add(t1)
    for t, s in support:
        assert s == (1 if t in after_bad else 0), (t, s)

    # every bad state counted on the status topic
    assert status["states_rejected"] == len(bads)
    assert status["frames_published"] == len(goods)
    assert status["states_received"] == len(plan)
    assert status["gaps"] == 0  # rejections are not gaps: no state went missing
    assert status["last_error"]

    # still alive, then a clean stop
    assert dec.poll() is None, graph.log("decomposition")
    assert graph.stop("decomposition") == 0
    log = graph.log("decomposition")
    assert "Traceback" not in log and "internal error" not in log, log
    # each kind of problem named in the log; the burst of 20 logged once or twice, not 20 times
    for why in ("q: ", "qd: not finite", "muscle_forces: not finite", "coordinate_names: unknown",
                "muscle_names: unknown", "does not increase", "more than 10000", "model: the state",
                "body_weight", "both empty", "names repeated", "time: not finite",
                "contact_forces: not finite"):
        assert why in log, why
    assert log.count("state rejected") < len(bads) - 10
    # the good states' contact positions (5 cm off the model's points) are reported, not rejected
    assert "contact_positions: point" in log and "lies 5.0 cm from the model's" in log, log
    assert f"{len(goods)} frames published, {len(bads)} rejected" in log


def test_a_bag_of_the_wrong_type_or_no_bag_exits_2_with_one_line(child_env, tmp_path):
    from gait_support import bag, topics as T
    wrong = tmp_path / "wrong.mcap"
    with bag.BagWriter(wrong) as w:
        w.add_topic(T.STATE, "std_msgs/msg/Float64")
        w.write(T.STATE, {"data": 1.0}, 1)
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"hello, not a bag\n")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(b"\x89MCAP0\r\n" + b"\x01" * 5)
    for path, what in ((wrong, "holds std_msgs/msg/Float64"), (junk, "not an MCAP file"),
                       (cut, "no /gait_support/state messages"),
                       (tmp_path / "missing.mcap", "no such file")):
        r = subprocess.run([sys.executable, "-m", "gait_support.nodes.replay", "--ros-args",
                            "-p", f"bag:={path}"], env=child_env, capture_output=True, text=True,
                           timeout=60)
        assert r.returncode == 2, (path, r.returncode, r.stderr)
        assert what in r.stderr and str(path) in r.stderr, r.stderr
        assert "Traceback" not in r.stderr, r.stderr
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1, r.stderr


def test_a_missing_model_exits_2_with_one_line(child_env, tmp_path):
    for model in (tmp_path / "none.osim", "no_such_model"):
        r = subprocess.run([sys.executable, "-m", "gait_support.nodes.decomposition",
                            "--ros-args", "-p", f"model:={model}"], env=child_env,
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2, r.stderr
        assert str(model) in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_cli_run_refuses_a_bad_bag_before_starting_nodes(tmp_path, capsys):
    from gait_support import bag, cli, topics as T
    wrong = tmp_path / "wrong.mcap"
    with bag.BagWriter(wrong) as w:
        w.add_topic(T.STATE, "std_msgs/msg/Float64")
        w.write(T.STATE, {"data": 1.0}, 1)
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"\x00" * 100)
    for path in (wrong, junk):
        assert cli.main(["run", str(path), "-o", str(tmp_path / "out"), "--quiet"]) == 2
        err = capsys.readouterr().err
        assert str(path) in err and "Traceback" not in err
        assert len(err.strip().splitlines()) == 1, err


BUNDLED = Path(__file__).resolve().parents[1] / "bags" / "normal_walk.mcap"


def test_a_truncated_bag_replays_every_recoverable_state(tmp_path):
    """Cut the bundled walk (or the synthetic one if the bundled bag is absent) in the middle of
    a chunk; `gait-support run` replays every state of the complete chunks, each decomposed."""
    from gait_support import bag, topics as T
    from gait_support.launcher import count_states, run_graph
    from graph_helpers import walk_bag
    src = BUNDLED
    if not src.exists():
        src = tmp_path / "walk.mcap"
        walk_bag(src, duration=1.1, rate=200.0, chunk_size=16 * 1024)
    data = src.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    with bag.BagReader(cut) as r:
        recoverable = [m.log_time_ns for m in r.raw_messages([T.STATE])]
        assert not r.report.complete
    full = count_states(src)
    assert 0 < len(recoverable) < full
    assert count_states(cut) == len(recoverable)
    res = run_graph(cut, tmp_path / "out", rate=4.0, rrd=False, quiet=True, timeout_s=120)
    assert res.codes == {"replay": 0, "decomposition": 0, "logger": 0}
    counts = {}
    for m in bag.BagReader(res.mcap).raw_messages():
        counts[m.topic] = counts.get(m.topic, 0) + 1
    assert counts[T.STATE] == len(recoverable) == res.states
    assert counts[T.SUPPORT] == len(recoverable)
    print(f"{src.name} cut at 60 %: {len(recoverable)} of {full} states recovered and replayed")


def test_an_unexpected_error_on_a_state_is_counted_and_the_node_goes_on(ros_session_env):
    """Whatever a state makes the engine raise (here a RuntimeError, as a bug would), the node
    drops that state with a reason, logs the traceback once, and decomposes the next one."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from gait_support.nodes.decomposition import _node_class
    from gait_support import messages as M
    from gait_support_msgs.msg import GaitState
    from graph_helpers import walk_states
    states = walk_states(duration=0.05, rate=200.0)
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = _node_class()()
        real = node.dec.decompose
        calls = {"n": 0}

        def flaky(st, status=0):
            calls["n"] += 1
            if calls["n"] % 3 == 2:
                raise RuntimeError("engine bug")
            return real(st, status=status)

        node.dec.decompose = flaky
        for s in states:
            node.on_state(M.fill_ros_msg(GaitState(), M.state_to_fields(s)), None)
        n = len(states)
        bad = sum(1 for k in range(1, n + 1) if k % 3 == 2)
        assert node.received == n and node.rejected == bad and node.published == n - bad
        assert node.last_error == "internal error: RuntimeError: engine bug"
        node.destroy_node()
    finally:
        rclpy.try_shutdown()


def test_gait_support_run_on_a_bag_with_bad_states_finishes_by_itself(tmp_path):
    """Rejected states have no support message: the decomposition and the logger still stop by
    themselves (stop_after counts rejections), not stopped by the launcher's drain timeout."""
    import math
    from gait_support import bag, topics as T
    from gait_support.launcher import run_graph
    from graph_helpers import walk_states
    states = walk_states(duration=0.5, rate=200.0)
    bad = set(range(10, len(states), 17))
    for i in bad:
        states[i].qd[2] = math.nan
    src = tmp_path / "some_bad.mcap"
    bag.write_states(src, states)
    res = run_graph(src, tmp_path / "out", rate=4.0, rrd=False, quiet=True, timeout_s=180,
                    drain_s=90)
    assert res.codes == {"replay": 0, "decomposition": 0, "logger": 0}
    counts = {}
    for m in bag.BagReader(res.mcap).raw_messages():
        counts[m.topic] = counts.get(m.topic, 0) + 1
    assert counts[T.STATE] == len(states)
    assert counts[T.SUPPORT] == len(states) - len(bad)
    assert res.stopped is None, res.stopped  # every node finished by itself (not by the drain)


def test_rate_limited_warnings_of_one_kind_do_not_hide_another(monkeypatch):
    """The nodes' warning limiter is per kind: a flood of one kind of rejection is suppressed
    (counted, said with the next one of its kind), while another kind is still logged at once.
    (It shared one period: a contact-position warning and a rejection throttled each other.)"""
    from gait_support.nodes import common
    clock = [100.0]
    monkeypatch.setattr(common.time, "monotonic", lambda: clock[0])
    said = []

    class Log:
        def warning(self, text):
            said.append(text)
    log = common.RateLimitedLog(Log(), period_s=2.0, max_keys=3)
    assert log.warning("a1", key="a")
    assert not log.warning("a2", key="a")  # the same kind within 2 s
    assert log.warning("b1", key="b")  # another kind: at once
    clock[0] += 1.0
    assert not log.warning("a3", key="a") and not log.warning("b2", key="b")
    clock[0] += 1.5
    assert log.warning("a4", key="a")
    assert said == ["a1", "b1", "a4 (and 2 more since)"]
    # past max_keys the new kinds share one bucket, so they cannot flood either
    assert log.warning("c1", key="c")
    assert log.warning("d1", key="d") and not log.warning("e1", key="e")
