"""MCAP bags: (b) values survive, (c) independent readers accept the file, (d) truncation."""
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from gait_support import bag, messages as M, samples, topics as T

from test_dds import assert_states_equal
from conftest import rerun_cli_env

VENV_BIN = Path(sys.executable).parent
N = 300


@pytest.fixture(scope="module")
def stream():
    lay = samples.layout()
    states = [samples.gait_state(i) for i in range(N)]
    results = [samples.frame_result(i, lay) for i in range(N)]
    return lay, states, results


def write_stream(path, stream, chunk_size=64 * 1024, raw_states=False):
    lay, states, results = stream
    with bag.BagWriter(path, chunk_size=chunk_size) as w:
        w.add_topic(T.STATE)
        w.add_topic(T.LAYOUT)
        w.add_topic(T.SUPPORT)
        t0 = states[0].stamp_ns
        w.write(T.LAYOUT, M.layout_to_fields(lay, t0), t0, t0)
        enc = None
        if raw_states:
            from rclpy.serialization import serialize_message

            from gait_support_msgs.msg import GaitState
            enc = lambda st: serialize_message(M.fill_ros_msg(GaitState(), M.state_to_fields(st)))
        for st, res in zip(states, results):
            data = enc(st) if enc else M.state_to_fields(st)
            w.write(T.STATE, data, st.stamp_ns + 1000, st.stamp_ns)
            w.write(T.SUPPORT, M.contributions_to_fields(res), st.stamp_ns + 2000, st.stamp_ns)
    return path


@pytest.fixture(scope="module")
def bag_path(tmp_path_factory, stream):
    return write_stream(tmp_path_factory.mktemp("bag") / "stream.mcap", stream)


def check_stream_values(states_back, support_back, stream):
    lay, states, results = stream
    assert len(states_back) == len(states) and len(support_back) == len(results)
    for a, b in zip(states, states_back):
        assert_states_equal(a, b, skip=())
    for res, (lay_b, fr) in zip(results, support_back):
        assert lay_b == lay
        for name in ("fz_right", "fz_left", "fz_total", "com_az", "fz_per_newton"):
            np.testing.assert_array_equal(getattr(fr, name), getattr(res, name))
        assert fr.stamp_ns == res.stamp_ns and fr.events == res.events
        assert fr.closure_error == pytest.approx(res.closure_error)


# ---- (b) values ----------------------------------------------------------------------------------
def test_values_survive_with_mcap_ros2_reader(bag_path, stream):
    """Decoded by mcap's own reader + mcap-ros2-support's decoder (not this project's reader)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    states, support, layouts = [], [], {}
    with open(bag_path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary.statistics.message_count == 2 * N + 1
        assert summary.statistics.chunk_count > 5  # chunked (64 KiB chunks)
        assert {c.topic: c.message_encoding for c in summary.channels.values()} == {
            T.STATE: "cdr", T.LAYOUT: "cdr", T.SUPPORT: "cdr"}
        assert {s.name: s.encoding for s in summary.schemas.values()} == {
            T.GAIT_STATE: "ros2msg", T.SUPPORT_LAYOUT: "ros2msg", T.SUPPORT_CONTRIBUTIONS: "ros2msg"}
        assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            if channel.topic != T.LAYOUT:
                assert message.log_time > message.publish_time  # receive time, send time
            if channel.topic == T.STATE:
                states.append(M.state_from_msg(decoded))
            elif channel.topic == T.LAYOUT:
                layouts[decoded.layout_id] = M.layout_from_msg(decoded)
            else:
                lay = layouts[decoded.layout_id]
                support.append((lay, M.contributions_from_msg(decoded, lay)))
    check_stream_values(states, support, stream)


def test_values_survive_with_project_reader(bag_path, stream):
    check_stream_values(list(bag.read_states(bag_path)), list(bag.read_support(bag_path)), stream)


def test_raw_cdr_bytes_from_rclpy(tmp_path, stream):
    """Bytes from rclpy's serializer (what a raw subscription gives) are stored unchanged."""
    p = write_stream(tmp_path / "raw.mcap", stream, raw_states=True)
    check_stream_values(list(bag.read_states(p)), list(bag.read_support(p)), stream)


def _mcap_ros2_encoder(msgtype, kind):
    """mcap_ros2's encoder of a type into CDR of ``kind`` (its public one writes little-endian)."""
    import io
    from mcap_ros2._cdr import CdrWriter
    from mcap_ros2._dynamic import TimeDefinition, _for_each_msgdef, _write_complex_type
    defs = {"builtin_interfaces/Time": TimeDefinition}

    def add(name, short, d):
        defs[name] = defs[short] = d
    _for_each_msgdef(msgtype, M.schema_text(msgtype), add)

    def enc(fields):
        buf = io.BytesIO()
        d = defs[msgtype]
        _write_complex_type(d.msg_name, d.fields, defs, fields, CdrWriter(buf, kind=kind))
        return buf.getvalue()
    return enc


def test_the_fast_decoder_and_mcap_ros2_read_the_same_bags(tmp_path, stream):
    """The project's reader decodes GaitState/SupportContributions/SupportLayout with
    gait_support.cdr; big-endian CDR (which it does not read) goes to mcap_ros2: same states."""
    from mcap_ros2._cdr import EncapsulationKind
    from gait_support import cdr
    lay, states, results = stream
    be = _mcap_ros2_encoder(T.GAIT_STATE, EncapsulationKind.CDR_BE)
    le = _mcap_ros2_encoder(T.GAIT_STATE, EncapsulationKind.CDR_LE)
    p = tmp_path / "be.mcap"
    with bag.BagWriter(p) as w:
        for i, st in enumerate(states[:20]):
            f = M.state_to_fields(st)
            assert le(f) == w.encode(T.STATE, f)  # gait_support.cdr writes mcap_ros2's bytes
            w.write(T.STATE, be(f) if i % 2 else le(f), st.stamp_ns)
    back = list(bag.read_states(p))
    for a, b in zip(states[:20], back):
        assert_states_equal(a, b, skip=())
    with bag.BagReader(p) as r:
        kinds = [type(r.decode(m)) for m in r.raw_messages()]
    assert isinstance(kinds[0], type) and issubclass(kinds[0], tuple)  # gait_support.cdr's
    assert not issubclass(kinds[1], tuple)  # mcap_ros2's, for big-endian
    assert cdr.codec(T.GAIT_STATE, M.schema_text(T.GAIT_STATE)) is not None


def test_write_states_helper(tmp_path, stream):
    _, states, _ = stream
    assert bag.write_states(tmp_path / "s.mcap", states[:50]) == 50
    back = list(bag.read_states(tmp_path / "s.mcap"))
    for a, b in zip(states, back):
        assert_states_equal(a, b, skip=())
    assert len(back) == 50


def test_read_support_waits_for_late_layout(tmp_path, stream):
    lay, _, results = stream
    with bag.BagWriter(tmp_path / "late.mcap") as w:
        for k, res in enumerate(results[:5]):
            w.write(T.SUPPORT, M.contributions_to_fields(res), res.stamp_ns)
            if k == 2:
                w.write(T.LAYOUT, M.layout_to_fields(lay), res.stamp_ns)
    got = list(bag.read_support(tmp_path / "late.mcap"))
    assert [fr.stamp_ns for _, fr in got] == [r.stamp_ns for r in results[:5]]


def test_read_support_skips_frames_without_layout(tmp_path, stream, caplog):
    _, _, results = stream
    with bag.BagWriter(tmp_path / "nolayout.mcap") as w:
        for res in results[:3]:
            w.write(T.SUPPORT, M.contributions_to_fields(res), res.stamp_ns)
    assert list(bag.read_support(tmp_path / "nolayout.mcap")) == []
    assert "3 support frames skipped" in caplog.text


def test_writer_errors(tmp_path):
    w = bag.BagWriter(tmp_path / "e.mcap")
    with pytest.raises(bag.BagError, match="needs a message type"):
        w.add_topic("/other")
    w.add_topic("/other", "std_msgs/msg/String")
    with pytest.raises(bag.BagError, match="already has type"):
        w.add_topic("/other", "std_msgs/Header")
    with pytest.raises(bag.BagError, match="e.mcap: cannot encode a gait_support_msgs/msg/GaitState"):
        w.write(T.STATE, {"q": "not numbers"})
    w.write("/other", {"data": "hello"}, 5)
    w.close()
    w.close()  # idempotent
    with pytest.raises(bag.BagError, match="closed"):
        w.write("/other", {"data": "x"}, 6)
    msgs = list(bag.read_messages(tmp_path / "e.mcap"))
    assert [(t, m.data, ts) for t, m, ts in msgs] == [("/other", "hello", 5)]


def test_a_split_recording_is_complete_bags_each_readable_alone(tmp_path, stream):
    """split_duration: a new file at the first message a span after the file's first; each file
    is a complete bag whose support frames read alone (the layout is written again at its start);
    together they hold every message once, in order. split_size: files of at least that size."""
    lay, states, results = stream
    dt = states[1].stamp_ns - states[0].stamp_ns
    out = tmp_path / "rec.mcap"
    with bag.SplitBagWriter(out, split_duration_s=40 * dt / 1e9, chunk_size=8 * 1024) as w:
        for t in (T.STATE, T.LAYOUT, T.SUPPORT):
            w.add_topic(t)
        t0 = states[0].stamp_ns
        w.write(T.LAYOUT, M.layout_to_fields(lay, t0), t0, t0)
        for st, res in zip(states, results):
            w.write(T.STATE, M.state_to_fields(st), st.stamp_ns, st.stamp_ns)
            w.write(T.SUPPORT, M.contributions_to_fields(res), st.stamp_ns, st.stamp_ns)
    files = bag.split_paths(out)
    assert files == w.paths == [tmp_path / f"rec_{k}.mcap" for k in range(-(-N // 40))]
    assert not out.exists() and w.message_count == 1 + 2 * N
    states_back, support_back = [], []
    for k, f in enumerate(files):
        with bag.BagReader(f) as r:
            msgs = list(r.raw_messages())
            assert r.report.complete and not r.report.problems, r.report
            meta = r.rosbag2_metadata()
        assert msgs[0].topic == T.LAYOUT  # first in every file
        st = list(bag.read_states(f))
        assert len(st) == (40 if k < len(files) - 1 else N - 40 * k)
        assert st[0].stamp_ns == states[40 * k].stamp_ns
        got = list(bag.read_support(f))
        assert len(got) == len(st)  # readable alone
        states_back += st
        support_back += got
        assert meta["message_count"] == len(msgs) and meta["relative_file_paths"] == [f.name]
    check_stream_values(states_back, support_back, stream)
    # by size
    out2 = tmp_path / "size.mcap"
    with bag.SplitBagWriter(out2, split_size=48 * 1024, chunk_size=8 * 1024) as w2:
        w2.write(T.LAYOUT, M.layout_to_fields(lay, t0), t0)
        for st, res in zip(states, results):
            w2.write(T.STATE, M.state_to_fields(st), st.stamp_ns)
            w2.write(T.SUPPORT, M.contributions_to_fields(res), st.stamp_ns)
    sizes = [f.stat().st_size for f in bag.split_paths(out2)]
    assert len(sizes) >= 3 and min(sizes[:-1]) >= 48 * 1024, sizes
    assert sum(len(list(bag.read_support(f))) for f in bag.split_paths(out2)) == N
    with pytest.raises(bag.BagError, match=r"rec.mcap: no such file \(a split recording: "
                       r"rec_0.mcap … rec_7.mcap, 8 files"):
        bag.BagReader(out)
    with pytest.raises(ValueError, match="split_duration_s and split_size"):
        bag.SplitBagWriter(tmp_path / "bad.mcap", split_duration_s=-1)


# ---- (c) other readers -------------------------------------------------------------------------
def test_pymcap_cli_doctor_and_info(bag_path):
    doc = subprocess.run([str(VENV_BIN / "pymcap-cli"), "doctor", str(bag_path)],
                         capture_output=True, text=True, timeout=120)
    assert doc.returncode == 0, doc.stdout + doc.stderr
    assert "passed MCAP doctor checks" in doc.stdout
    assert "error" not in doc.stdout.lower().replace("0 errors", "")
    info = subprocess.run([str(VENV_BIN / "pymcap-cli"), "info", str(bag_path)],
                          capture_output=True, text=True, timeout=120, env={**os.environ, "COLUMNS": "200"})
    assert info.returncode == 0, info.stderr
    assert "ros2" in info.stdout and f"{2 * N + 1}" in info.stdout.replace(",", "")
    for topic in (T.STATE, T.LAYOUT, T.SUPPORT):
        assert topic in info.stdout


def test_rerun_mcap_check(bag_path):
    exe = Path(sys.prefix) / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}" \
        / "site-packages" / "rerun_cli" / "rerun"
    if not exe.exists():
        pytest.skip("rerun CLI not installed")
    r = subprocess.run([str(exe), "mcap", "check", str(bag_path)], capture_output=True, text=True,
                       timeout=120, env=rerun_cli_env())
    assert r.returncode == 0, r.stdout + r.stderr
    lines = [x for x in r.stdout.splitlines() if x.strip().startswith(("ok", "warn", "error"))]
    assert len(lines) == 3 and all(x.split()[0] == "ok" for x in lines), r.stdout


def test_rosbags_reads_the_mcap(bag_path, stream):
    """rosbags (its own MCAP reader, CDR decoder and message parser) reads every value."""
    from rosbags.highlevel import AnyReader
    from rosbags.interfaces import QosDurability

    lay, states, results = stream
    with AnyReader([Path(bag_path)]) as r:
        conns = {c.topic: c for c in r.connections}
        assert conns[T.STATE].msgtype == T.GAIT_STATE and conns[T.STATE].msgcount == N
        qos = conns[T.LAYOUT].ext.offered_qos_profiles[0]
        assert qos.durability == QosDurability.TRANSIENT_LOCAL and qos.depth == 1
        assert r.message_count == 2 * N + 1
        got_states, got_support = [], []
        for c, t, raw in r.messages():
            m = r.deserialize(raw, c.msgtype)
            if c.topic == T.STATE:
                got_states.append(m)
            elif c.topic == T.SUPPORT:
                got_support.append(m)
            else:
                assert m.layout_id == lay.layout_id and tuple(m.names) == lay.names
    assert len(got_states) == N and len(got_support) == N
    for st, m in zip(states, got_states):
        assert m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == st.stamp_ns
        np.testing.assert_array_equal(m.q, st.q)
        np.testing.assert_array_equal(m.muscle_forces, st.muscle_forces)
        assert [c.name for c in m.contact_points] == list(st.contact_names)
        np.testing.assert_array_equal([c.force for c in m.contact_points], st.contact_forces)
        np.testing.assert_array_equal([f.center_of_pressure for f in m.foot_loads], st.foot_cops)
    for res, m in zip(results, got_support):
        np.testing.assert_array_equal(m.fz_total, res.fz_total)
        np.testing.assert_array_equal(m.fz_per_newton, res.fz_per_newton)


def test_rosbag2_metadata_record_parses_as_rosbag2_metadata(bag_path, tmp_path):
    """serialized_metadata is a rosbag2 metadata.yaml body: rosbags' rosbag2 reader accepts it."""
    from rosbags.rosbag2 import Reader

    r = bag.BagReader(bag_path)
    list(r.raw_messages())
    meta = r.rosbag2_metadata()
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    assert meta["message_count"] == 2 * N + 1
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
    assert counts == {T.STATE: N, T.LAYOUT: 1, T.SUPPORT: N}
    assert meta["relative_file_paths"] == [Path(bag_path).name]
    d = tmp_path / "bagdir"
    d.mkdir()
    shutil.copy(bag_path, d / Path(bag_path).name)
    (d / "metadata.yaml").write_text(yaml.safe_dump({"rosbag2_bagfile_information": meta}))
    with Reader(d) as rb:
        assert rb.message_count == 2 * N + 1
        assert rb.duration == meta["duration"]["nanoseconds"] + 1  # rosbags: end is exclusive
        assert rb.start_time == meta["starting_time"]["nanoseconds_since_epoch"]
        assert {c.topic: c.msgcount for c in rb.connections} == counts
        assert rb.ros_distro == "kilted"
    # Channel metadata: offered_qos_profiles as a YAML list and the type hash.
    ch = {c.topic: c for c in r.channels.values()}
    q = yaml.safe_load(ch[T.STATE].metadata["offered_qos_profiles"])
    assert q[0]["reliability"] == "reliable" and q[0]["depth"] == T.QOS[T.STATE]["depth"]
    assert ch[T.STATE].metadata["topic_type_hash"].startswith("RIHS01_")


# ---- (d) truncation and errors -----------------------------------------------------------------
def chunk_ends(path):
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        s = make_reader(f).get_summary()
    return sorted((ci.chunk_start_offset + ci.chunk_length, ci) for ci in s.chunk_indexes)


def test_truncated_file_yields_every_complete_chunk(tmp_path, stream, caplog):
    full = write_stream(tmp_path / "full.mcap", stream, chunk_size=32 * 1024)
    data = full.read_bytes()
    ends = chunk_ends(full)
    assert len(ends) > 10
    all_msgs = list(bag.BagReader(full).raw_messages())
    # Cut inside chunk k: the messages of chunks 0..k-1 come back, nothing else.
    for k in (1, len(ends) // 2, len(ends) - 1):
        end_prev = ends[k - 1][0]
        cut = ends[k][1].chunk_start_offset + ends[k][1].chunk_length // 2
        p = tmp_path / f"cut{k}.mcap"
        p.write_bytes(data[:cut])
        r = bag.BagReader(p)
        got = list(r.raw_messages())
        want = [m for m in all_msgs if any(ci.message_start_time <= m.log_time_ns <= ci.message_end_time
                                           for _, ci in ends[:k])]
        assert [(m.topic, m.log_time_ns, m.data) for m in got] == \
            [(m.topic, m.log_time_ns, m.data) for m in want]
        assert not r.report.complete
        # Unreadable: from the end of the last complete record (message indexes follow a chunk).
        assert end_prev < cut - r.report.unreadable_bytes <= ends[k][1].chunk_start_offset
        assert "unreadable" in str(r.report) and p.name in str(r.report)
    # Decoded reading of a cut file works too.
    p = tmp_path / "cut_decoded.mcap"
    p.write_bytes(data[: ends[3][0] + 5])
    assert len(list(bag.read_states(p))) > 0
    assert "bytes unreadable" in caplog.text


def test_killed_writer_loses_at_most_the_open_chunk(tmp_path, child_env):
    chunk = 64 * 1024
    n = 200
    p = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, str(Path(__file__).parent / "ros_scripts" /
                                                 "bag_writer_killed.py"), str(p), str(n), str(chunk)],
                            stdout=subprocess.PIPE, text=True, env=child_env)
    try:
        assert proc.stdout.readline().strip() == f"written {n}"
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    r = bag.BagReader(p)
    got = [M.state_from_msg(m) for _, m, _ in r.messages()]
    msg_size = len(bag.BagWriter(tmp_path / "x.mcap").encode(T.STATE, M.state_to_fields(
        samples.gait_state(0))))
    per_chunk = chunk // (msg_size + 31) + 1
    assert n - per_chunk <= len(got) < n, (len(got), per_chunk)
    for i, st in enumerate(got):
        assert_states_equal(samples.gait_state(i), st, skip=())
    assert not r.report.complete  # (no summary: the writer never closed the file)


def test_not_mcap_errors_name_the_file(tmp_path):
    p = tmp_path / "notes.txt"
    p.write_text("hello, this is not a bag")
    with pytest.raises(bag.BagError, match=r"notes\.txt: not an MCAP file") as e:
        bag.BagReader(p)
    assert "\n" not in str(e.value)
    (tmp_path / "empty.mcap").write_bytes(b"")
    with pytest.raises(bag.BagError, match=r"empty\.mcap: empty file"):
        list(bag.read_messages(tmp_path / "empty.mcap"))
    with pytest.raises(bag.BagError, match=r"missing\.mcap: no such file"):
        list(bag.read_states(tmp_path / "missing.mcap"))
    with pytest.raises(bag.BagError, match="is a directory"):
        bag.BagReader(tmp_path)


def test_corrupt_chunk_is_skipped_and_counted(tmp_path, stream):
    full = write_stream(tmp_path / "c.mcap", stream, chunk_size=32 * 1024)
    ends = chunk_ends(full)
    data = bytearray(full.read_bytes())
    ci = ends[2][1]
    mid = ci.chunk_start_offset + ci.chunk_length - 100  # inside the compressed data
    data[mid:mid + 8] = b"\xff" * 8
    p = tmp_path / "corrupt.mcap"
    p.write_bytes(bytes(data))
    r = bag.BagReader(p)
    got = list(r.raw_messages())
    assert 0 < len(got) < 2 * N + 1
    assert r.report.complete and r.report.unreadable_bytes > 0
    assert any("chunk at byte" in x for x in r.report.problems)


def test_the_fast_message_adder_writes_what_mcap_writes(tmp_path, stream):
    """BagWriter puts messages straight into mcap's chunk builder: the file is byte for byte the
    one mcap.writer.Writer.add_message makes (chunks, indexes, statistics)."""
    lay, states, results = stream
    files = []
    for fast in (True, False):
        p = tmp_path / ("fast" if fast else "mcap") / "b.mcap"
        with bag.BagWriter(p, chunk_size=16 * 1024) as w:
            assert w._fast is not None
            if not fast:
                w._fast = None
            for k, st in enumerate(states[:120]):
                t = st.stamp_ns + (5000 if k % 7 == 3 else 0)  # out of order now and then
                w.write(T.STATE, M.state_to_fields(st), t, st.stamp_ns, sequence=k)
                if k % 2:
                    w.write(T.SUPPORT, M.contributions_to_fields(results[k]), t + 1, t)
        files.append(p.read_bytes())
    assert files[0] == files[1]
