"""The node suite end to end: replay → decomposition → logger as separate processes over DDS
(loopback), on the bundled simulated walk."""
import subprocess
import sys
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
    import rerun as rr
    from rerun.chunk import RrdReader  # noqa: F401  (needs rerun-sdk[catalog])
    table = RrdReader(str(res.rrd)).stream().collect().reader(
        index="time", contents="/support/**").to_arrow_table()
    assert table.num_rows >= res.states * 0.99
    assert rr is not None
