"""Faults: nodes killed (SIGKILL) or stopped (SIGINT/SIGTERM) while the graph runs, and restarted.

* decomposition node killed during a replay and restarted: it resumes with the next state it
  receives, the first frame after the gap is flagged STATUS_AFTER_GAP, nothing is invented for the
  states it missed;
* logger killed: the MCAP written so far is readable up to its last complete chunk; what is lost
  is at most the chunk in progress (flush_interval s, chunk_size bytes);
* logger stopped by SIGINT or SIGTERM: a complete, indexed MCAP;
* replay and decomposition restarted in any order: the graph reconnects by itself (DDS discovery);
* the shared-memory segments a killed node leaves in /dev/shm are removed (our own only).
"""
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gait_support import bag, topics as T
from graph_helpers import Graph, walk_bag, zombie_shm

pytestmark = [pytest.mark.ros, pytest.mark.slow]


@pytest.fixture(scope="module")
def walk(tmp_path_factory):
    p = tmp_path_factory.mktemp("walk") / "walk.mcap"
    walk_bag(p, duration=4.4, rate=200.0)
    return p


@pytest.fixture
def graph(child_env, tmp_path):
    g = Graph(child_env, tmp_path / "logs")
    yield g
    removed = g.close()
    assert zombie_shm(g.shm_before) == [], "shared memory of killed nodes left behind"
    print(f"removed {len(removed)} shared-memory files of killed nodes")


def read(path):
    """(states, supports, statuses, report): trial times; supports as (trial_time, status, log ns)."""
    states, supports, statuses = [], [], []
    with bag.BagReader(path) as r:
        for m in r.raw_messages():
            if m.topic == T.STATE:
                states.append(r.decode(m).trial_time)
            elif m.topic == T.SUPPORT:
                d = r.decode(m)
                supports.append((d.trial_time, int(d.status), m.log_time_ns))
            elif m.topic == T.STATUS:
                statuses.append(r.decode(m))
        return states, supports, statuses, r.report


def start_logger(g, out, name="logger", **kw):
    p = g.start(name, "logger", output=str(out), rrd="", rerun_state_rate=0.0, **kw)
    assert g.wait_log(name, "recording"), g.log(name)
    return p


def start_decomposition(g, name="decomposition"):
    p = g.start(name, "decomposition", publish_groups=False)
    assert g.wait_log(name, "contact model"), g.log(name)
    return p


def test_decomposition_killed_and_restarted_resumes_and_flags_the_gap(graph, walk, tmp_path):
    out = tmp_path / "support.mcap"
    start_logger(graph, out)
    start_decomposition(graph, "dec1")
    graph.start("replay", bag=str(walk), rate=1.0, wait_for_subscribers=2,
                wait_for_support_subscribers=1, linger=1.0)
    assert graph.wait_log("replay", "states,"), graph.log("replay")
    time.sleep(2.0)  # the replay runs 4.4 s
    assert graph.kill("dec1") == -signal.SIGKILL
    start_decomposition(graph, "dec2")
    assert graph.wait_log("replay", "replay done", timeout=60), graph.log("replay")
    time.sleep(1.0)
    assert graph.stop("dec2") == 0
    assert graph.stop("logger") == 0
    states, supports, statuses, report = read(out)
    assert report.complete, report
    want = [s.time for s in bag.read_states(walk)]
    assert states == want  # the logger got every state

    times = [t for t, _, _ in supports]
    assert len(set(times)) == len(times), "a frame published twice"
    assert set(times) <= set(states), "a frame for a state that was never sent"
    # before the kill: consecutive frames from the first state; after the restart: from the
    # first state the new node got, consecutive to the end; in between: nothing (not invented)
    idx = [states.index(t) for t in times]
    gap_at = next(i for i in range(1, len(idx)) if idx[i] != idx[i - 1] + 1)
    before, after = idx[:gap_at], idx[gap_at:]
    assert before == list(range(0, len(before)))
    assert after == list(range(after[0], len(states)))
    missed = after[0] - before[-1] - 1
    assert missed > 0
    status = [s for _, s, _ in supports]
    assert status[gap_at] == 1, "the first frame after the gap must be flagged STATUS_AFTER_GAP"
    assert all(s == 0 for k, s in enumerate(status) if k != gap_at)
    log2 = graph.log("dec2")
    assert "joined the stream" in log2 and "Traceback" not in log2, log2
    gaps = [int(s.gaps) for s in statuses]
    assert max(gaps) == 1
    # the restarted node counts every state of the stream before the first it got as missed
    # (it joined at that state's sequence number), and says so on its status
    assert max(int(s.states_missed) for s in statuses) == after[0]
    print(f"decomposition killed: {missed} states missed ({missed / 200:.2f} s at 200 Hz), "
          f"{len(before)} frames before, {len(after)} after; first after the gap flagged")


def test_logger_killed_keeps_everything_up_to_its_last_chunk(graph, walk, tmp_path):
    out = tmp_path / "killed.mcap"
    flush_s = 0.5
    start_logger(graph, out, flush_interval=flush_s)
    start_decomposition(graph)
    graph.start("replay", bag=str(walk), rate=1.0, loop=True, wait_for_subscribers=2,
                wait_for_support_subscribers=1)
    assert graph.wait_log("replay", "states,"), graph.log("replay")
    time.sleep(3.0)
    kill_ns = time.time_ns()
    assert graph.kill("logger") == -signal.SIGKILL
    states, supports, _, report = read(out)
    assert not report.complete and report.chunks > 0
    assert len(states) > 200 and len(supports) > 200
    last_ns = max(m for _, _, m in supports)
    lost_s = (kill_ns - last_ns) / 1e9
    # the chunk in progress: at most flush_interval (+ the 0.25 s check) of messages, plus load
    assert lost_s < flush_s + 0.25 + 1.0, lost_s
    # another reader agrees up to the cut (mcap's own streaming reader)
    from mcap.reader import NonSeekingReader
    n = 0
    with open(out, "rb") as f:
        try:
            for _ in NonSeekingReader(f).iter_messages(log_time_order=False):
                n += 1
        except Exception:  # noqa: BLE001 - the cut record at the end
            pass
    assert n == report.messages
    # (the chunk in progress lives in the writer's memory: the file holds whole chunks only)
    print(f"logger killed: {report.messages} messages in {report.chunks} chunks readable, "
          f"{report.unreadable_bytes} bytes cut, last message recorded {lost_s:.2f} s before "
          f"the kill (flush_interval {flush_s} s)")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_logger_stopped_by_signal_writes_a_complete_indexed_file(graph, walk, tmp_path, sig):
    out = tmp_path / "stopped.mcap"
    start_logger(graph, out)
    start_decomposition(graph)
    graph.start("replay", bag=str(walk), rate=2.0, loop=True, wait_for_subscribers=2,
                wait_for_support_subscribers=1)
    assert graph.wait_log("replay", "states,"), graph.log("replay")
    time.sleep(2.0)
    assert graph.stop("logger", sig) == 0
    states, supports, _, report = read(out)
    assert report.complete and not report.problems, report
    assert len(states) > 100 and len(supports) > 100
    from mcap.reader import make_reader
    with open(out, "rb") as f:
        summ = make_reader(f).get_summary()
    assert summ is not None and summ.chunk_indexes
    assert summ.statistics.message_count == report.messages
    cli = Path(sys.executable).parent / "pymcap-cli"
    if cli.exists():
        r = subprocess.run([str(cli), "doctor", str(out)], capture_output=True, text=True)
        assert r.returncode == 0, r.stdout + r.stderr


def test_logger_splitting_its_recording_leaves_complete_files_that_read_alone(graph, walk,
                                                                             tmp_path):
    """split_duration 0.5 s on a live graph: out_0.mcap, out_1.mcap, … each a complete bag that
    starts with the layout (its support frames read alone); together every state once, in order,
    and a support frame for each (but the last few in flight at the stop)."""
    out = tmp_path / "split.mcap"
    start_logger(graph, out, split_duration=0.5)
    start_decomposition(graph)
    graph.start("replay", bag=str(walk), rate=2.0, loop=True, wait_for_subscribers=2,
                wait_for_support_subscribers=1)
    assert graph.wait_log("replay", "states,"), graph.log("replay")
    time.sleep(2.5)
    assert graph.stop("logger", signal.SIGINT) == 0
    files = bag.split_paths(out)
    assert len(files) >= 4 and not out.exists(), files
    state_logs, n_support = [], 0
    for k, f in enumerate(files):
        _, supports, _, report = read(f)
        assert report.complete and not report.problems, (f, report)
        with bag.BagReader(f) as r:
            msgs = list(r.raw_messages())
        times = [m.log_time_ns for m in msgs]
        # the layout before any support frame (once it has come, written again first in a file)
        topics = [m.topic for m in msgs]
        if T.SUPPORT in topics:
            assert T.LAYOUT in topics[:topics.index(T.SUPPORT)], f
        assert k < 2 or topics[0] == T.LAYOUT, f
        # 0.5 s from the file's first message (log times are reception times: the topics' queues
        # are taken in turn, so a message received earlier can be written a little later)
        assert (max(times) - min(times)) / 1e9 < 0.75, f
        assert len(list(bag.read_support(f))) == len(supports)  # readable alone
        state_logs += [m.log_time_ns for m in msgs if m.topic == T.STATE]
        n_support += len(supports)
    # every state once, in order, across the files; a support frame for each (but those in
    # flight at the stop)
    assert len(state_logs) > 400 and state_logs == sorted(set(state_logs))
    assert abs(n_support - len(state_logs)) <= 20


def test_replay_and_decomposition_restarted_in_any_order_reconnect(graph, walk, tmp_path):
    out = tmp_path / "restarts.mcap"
    # 1. the replay first, publishing to nobody; then the logger and the decomposition
    graph.start("replay1", "replay", bag=str(walk), rate=1.0, loop=True)
    assert graph.wait_log("replay1", "states,"), graph.log("replay1")
    start_logger(graph, out)
    start_decomposition(graph, "dec1")
    phases = []

    def phase(name, seconds=2.5):
        t0 = time.time_ns()
        time.sleep(seconds)
        phases.append((name, t0, time.time_ns()))

    phase("decomposition joins a running replay", 3.0)
    # 2. the replay killed and started again (a new stream from its first state)
    graph.kill("replay1")
    graph.start("replay2", "replay", bag=str(walk), rate=1.0, loop=True)
    assert graph.wait_log("replay2", "states,"), graph.log("replay2")
    phase("new replay")
    # 3. the decomposition killed and started again
    graph.kill("dec1")
    start_decomposition(graph, "dec2")
    phase("new decomposition")
    # 4. both killed; the decomposition comes back first, then the replay
    graph.kill("replay2")
    graph.kill("dec2")
    start_decomposition(graph, "dec3")
    graph.start("replay3", "replay", bag=str(walk), rate=1.0, loop=True)
    assert graph.wait_log("replay3", "states,"), graph.log("replay3")
    phase("decomposition first, then replay")
    graph.stop("replay3")
    graph.stop("dec3")
    assert graph.stop("logger") == 0
    _, supports, _, report = read(out)
    assert report.complete
    for name, t0, t1 in phases:
        n = sum(1 for _, _, ns in supports if t0 <= ns <= t1)
        # 200 Hz: at least a second's worth of frames in each phase (discovery takes < 1 s)
        assert n > 200, (name, n, [graph.log(k)[-2000:] for k in ("dec1", "dec2", "dec3")])
        print(f"{name}: {n} frames in {(t1 - t0) / 1e9:.1f} s")
    for k in ("dec1", "dec2", "dec3"):
        assert "Traceback" not in graph.log(k), graph.log(k)
    assert "new stream" in graph.log("dec1")
