"""Message schemas and conversions: core types <-> field dicts <-> rclpy / mcap_ros2 messages."""
import array

import numpy as np
import pytest

from gait_support import messages as M, samples, topics as T
from gait_support.state import GaitState

from test_dds import assert_states_equal


def test_schema_has_dependent_definitions_in_rosbag2_layout():
    text = M.schema_text(T.GAIT_STATE)
    blocks = text.split("\n" + "=" * 80 + "\n")
    assert blocks[0].startswith("# One instant of a gait trial")
    names = [b.splitlines()[0] for b in blocks[1:]]
    assert names == ["MSG: std_msgs/Header", "MSG: builtin_interfaces/Time",
                     "MSG: gait_support_msgs/ContactPoint", "MSG: gait_support_msgs/FootLoad"]
    assert "float64[3] center_of_pressure" in blocks[4]
    # Each dependency once, also where two types share them.
    assert M.dependencies(T.SUPPORT_CONTRIBUTIONS) == ("std_msgs/Header", "builtin_interfaces/Time")
    assert M.dependencies("gait_support_msgs/ContactPoint") == ()


def test_field_types_parsing():
    text = ("# c\nstd_msgs/Header header\nHeader h2 # old style\nFoo[] foos\nbar_msgs/Baz[<=3] b\n"
            "string<=10 s\nuint8 X=1\nfloat64[3] v 0 # default\n")
    assert M.field_types(text, "pkg") == ["std_msgs/Header", "std_msgs/Header", "pkg/Foo",
                                          "bar_msgs/Baz"]
    with pytest.raises(M.MessageDefinitionError):
        M.field_types("float64\n", "pkg")


def test_msg_text_falls_back_to_installed_share(monkeypatch, tmp_path):
    d = tmp_path / "share" / "gait_support_msgs" / "msg"
    d.mkdir(parents=True)
    (d / "FootLoad.msg").write_text("string foot\n")
    monkeypatch.setattr(M, "__file__", str(tmp_path / "x" / "gait_support" / "messages.py"))
    monkeypatch.setattr(M.sys, "prefix", str(tmp_path))
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    M.msg_file.cache_clear()
    M.msg_text.cache_clear()
    try:
        assert M.msg_text("gait_support_msgs/msg/FootLoad") == "string foot\n"
        with pytest.raises(M.MessageDefinitionError, match="GaitState"):
            M.msg_text("gait_support_msgs/GaitState")
        # The two standard definitions are built in.
        assert "uint32 nanosec" in M.msg_text("builtin_interfaces/msg/Time")
    finally:
        M.msg_file.cache_clear()
        M.msg_text.cache_clear()


def test_type_names():
    assert M.normalize_type("a/B") == "a/msg/B" and M.normalize_type("a/msg/B") == "a/msg/B"
    assert M.short_type("a/msg/B") == "a/B"
    with pytest.raises(M.MessageDefinitionError):
        M.normalize_type("nope")


def test_state_fields_round_trip_via_dict():
    st = samples.gait_state(3)
    f = M.state_to_fields(st)
    assert isinstance(f["q"], array.array) and f["q"].typecode == "d"
    assert f["header"] == {"stamp": {"sec": st.stamp_ns // 10**9, "nanosec": st.stamp_ns % 10**9},
                           "frame_id": "ground"}
    back = M.state_from_msg(f)
    assert_states_equal(st, back, skip=())


def test_state_without_optional_parts():
    st = GaitState(time=0.5, coordinate_names=("a", "b"), q=[1, 2], qd=[0, 0], qdd=[3, 4])
    back = M.state_from_msg(M.state_to_fields(st, stamp_ns=123))
    assert back.stamp_ns == 123
    assert back.contact_names == () and back.foot_names == () and back.contact_feet == ()
    assert back.contact_positions.shape == (0, 3) and np.isnan(back.body_weight)
    assert_states_equal(st, back)


def test_contact_feet_and_bodies_may_be_absent():
    st = samples.gait_state(1)
    st.contact_feet = ()
    st.foot_bodies = ()
    back = M.state_from_msg(M.state_to_fields(st))
    assert back.contact_feet == () and back.foot_bodies == ()


def test_layout_round_trip_and_id_check():
    lay = samples.layout()
    f = M.layout_to_fields(lay, stamp_ns=5)
    assert f["layout_id"] == lay.layout_id
    assert M.layout_from_msg(f) == lay
    f["layout_id"] += 1
    with pytest.raises(M.LayoutMismatch):
        M.layout_from_msg(f)
    assert M.layout_from_msg(f, check=False) == lay


def test_contributions_round_trip():
    lay = samples.layout()
    res = samples.frame_result(7, lay)
    f = M.contributions_to_fields(res)
    fr = M.contributions_from_msg(f, lay)
    for name in ("fz_right", "fz_left", "fz_total", "com_az", "fz_per_newton"):
        np.testing.assert_array_equal(getattr(fr, name), getattr(res, name), err_msg=name)
    np.testing.assert_array_equal([fr.total_fz_right, fr.total_fz_left, fr.total_fz_total],
                                  res.total)
    np.testing.assert_array_equal(
        [fr.measured_fz_right, fr.measured_fz_left, fr.measured_fz_total], res.measured)
    assert fr.closure_error == pytest.approx(res.closure_error)
    assert fr.closure_error_bw == pytest.approx(res.closure_error_bw)
    assert fr.enforced_points == res.enforced_points and fr.events == res.events
    assert fr.status == 1 and fr.stamp_ns == res.stamp_ns and fr.layout_id == lay.layout_id
    assert fr.by_group() == pytest.approx(res.by_group())
    assert fr.by_group(side="r") == pytest.approx(res.by_group(side="r"))
    # A frame that does not fit the layout is refused.
    other = samples.layout(n_muscles=10)
    with pytest.raises(M.LayoutMismatch):
        M.contributions_from_msg(f, other)


def test_rclpy_message_round_trip_and_cross_decoding():
    """fill_ros_msg -> rclpy serialize -> mcap_ros2 decode (and back) keeps every value."""
    from mcap_ros2._dynamic import generate_dynamic, serialize_dynamic
    from rclpy.serialization import deserialize_message, serialize_message

    from gait_support_msgs.msg import GaitState as GaitStateMsg
    from gait_support_msgs.msg import SupportContributions, SupportLayout

    st = samples.gait_state(11)
    msg = M.fill_ros_msg(GaitStateMsg(), M.state_to_fields(st))
    assert_states_equal(st, M.state_from_msg(msg), skip=())
    data = serialize_message(msg)
    dec = generate_dynamic(T.GAIT_STATE, M.schema_text(T.GAIT_STATE))[T.GAIT_STATE]
    assert_states_equal(st, M.state_from_msg(dec(data)), skip=())
    # mcap_ros2's bytes decoded by rclpy
    enc = serialize_dynamic(T.GAIT_STATE, M.schema_text(T.GAIT_STATE))[T.GAIT_STATE]
    back = deserialize_message(enc(M.state_to_fields(st)), GaitStateMsg)
    assert_states_equal(st, M.state_from_msg(back), skip=())

    lay = samples.layout()
    lmsg = M.fill_ros_msg(SupportLayout(), M.layout_to_fields(lay))
    assert M.layout_from_msg(deserialize_message(serialize_message(lmsg), SupportLayout)) == lay
    res = samples.frame_result(2, lay)
    cmsg = M.fill_ros_msg(SupportContributions(), M.contributions_to_fields(res))
    fr = M.contributions_from_msg(deserialize_message(serialize_message(cmsg),
                                                      SupportContributions), lay)
    np.testing.assert_array_equal(fr.fz_per_newton, res.fz_per_newton)  # NaNs included


def test_fill_ros_msg_accepts_numpy_and_rejects_unknown_fields():
    from gait_support_msgs.msg import ContactPoint, SupportLayout

    cp = M.fill_ros_msg(ContactPoint(), {"name": "x", "position": np.array([1.0, 2, 3]),
                                         "force": [4.0, 5.0, 6.0]})
    assert list(cp.force) == [4, 5, 6] and list(cp.position) == [1, 2, 3]
    with pytest.raises(AttributeError, match="nope"):
        M.fill_ros_msg(SupportLayout(), {"nope": 1})
    assert M.ros_class(T.SUPPORT_LAYOUT) is SupportLayout


# ---- the nodes' CDR fast paths -------------------------------------------------------------
def _rclpy_cdr():
    from rclpy.serialization import deserialize_message, serialize_message

    from gait_support_msgs.msg import GaitState as GaitStateMsg

    def to_cdr(st):
        return bytes(serialize_message(M.fill_ros_msg(GaitStateMsg(), M.state_to_fields(st))))

    def full(data):
        return M.state_from_msg(deserialize_message(data, GaitStateMsg))

    return to_cdr, full


def test_gait_state_cdr_decodes_as_rclpy_does():
    to_cdr, full = _rclpy_cdr()
    dec = M.GaitStateCdr(full)
    states = [samples.gait_state(i) for i in range(6)]
    got = [dec.decode(to_cdr(s)) for s in states]
    assert got[0] is None  # a new layout: learnt from its first state, decoded in full
    for s, g in zip(states[1:], got[1:]):
        assert g is not None
        assert_states_equal(s, g, skip=())
        g.validate()
    assert dec.fast == 5 and dec.slow == 1
    # the names are shared by every state of the layout (the engine's maps are cached by them)
    assert got[1].coordinate_names is got[2].coordinate_names


def test_gait_state_cdr_refuses_what_validate_would_and_learns_new_layouts():
    to_cdr, full = _rclpy_cdr()
    dec = M.GaitStateCdr(full)
    dec.decode(to_cdr(samples.gait_state(0)))
    ok = samples.gait_state(1)
    assert dec.decode(to_cdr(ok)) is not None
    for field, i in (("q", 3), ("qd", 0), ("muscle_forces", 5), ("contact_forces", 2)):
        bad = samples.gait_state(2)
        getattr(bad, field).reshape(-1)[i] = float("nan")
        assert dec.decode(to_cdr(bad)) is None, field
    bad = samples.gait_state(2)
    bad.time = float("inf")
    assert dec.decode(to_cdr(bad)) is None
    bad = samples.gait_state(2)
    bad.body_weight = -1.0
    assert dec.decode(to_cdr(bad)) is None
    unknown_bw = samples.gait_state(2)
    unknown_bw.body_weight = float("nan")  # allowed: unknown
    assert dec.decode(to_cdr(unknown_bw)) is not None
    # other names of the same lengths: another layout (decoded in full first, then fast)
    other = samples.gait_state(3)
    other.coordinate_names = tuple(n.upper() for n in other.coordinate_names)
    assert dec.decode(to_cdr(other)) is None
    back = dec.decode(to_cdr(other))
    assert back is not None and back.coordinate_names == other.coordinate_names
    assert dec.decode(to_cdr(samples.gait_state(4))) is not None  # the first layout still known
    # lengths that disagree with the names: never fast (validate says why)
    short = samples.gait_state(5)
    short.q = short.q[:-1]
    for _ in range(5):
        assert dec.decode(to_cdr(short)) is None
    # not CDR, truncated, empty
    data = to_cdr(samples.gait_state(6))
    for junk in (b"", b"\x00\x01\x00\x00", data[:-9], b"\x01\x00" + data[2:], bytes(len(data))):
        assert dec.decode(junk) is None


def test_support_cdr_writes_what_rclpy_decodes_to_the_same_values():
    from rclpy.serialization import deserialize_message

    from gait_support_msgs.msg import SupportContributions

    lay = samples.layout()
    enc = M.SupportCdr(lay)
    for i in range(5):
        res = samples.frame_result(i, lay)
        if i == 3:
            res.enforced_points, res.events = (), ()
        if i == 4:
            res.events = ("HS_r", "TO_l")
        msg = deserialize_message(enc.encode(res), SupportContributions)
        ref = M.fill_ros_msg(SupportContributions(), M.contributions_to_fields(res))
        for k in SupportContributions.get_fields_and_field_types():
            a, b = getattr(msg, k), getattr(ref, k)
            if k == "header":
                assert (a.stamp.sec, a.stamp.nanosec, a.frame_id) == (
                    b.stamp.sec, b.stamp.nanosec, b.frame_id)
            elif isinstance(b, (list, str, int)):
                assert a == b, k
            else:
                np.testing.assert_array_equal(np.asarray(a, float), np.asarray(b, float),
                                              err_msg=k)
        fr = M.contributions_from_msg(msg, lay)
        assert fr.layout_id == lay.layout_id and fr.status == res.status
    # the explicit stamp wins over the frame's
    msg = deserialize_message(enc.encode(samples.frame_result(0, lay), stamp_ns=7 * 10**9 + 5),
                              SupportContributions)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (7, 5)


def _assert_same_state(fast: GaitState, ref: GaitState):
    """Every attribute equal, of the same type, arrays of the same dtype and shape."""
    assert vars(fast).keys() == vars(ref).keys()
    for k, b in vars(ref).items():
        a = getattr(fast, k)
        if isinstance(b, np.ndarray):
            assert isinstance(a, np.ndarray) and a.dtype == b.dtype == np.float64, k
            assert a.shape == b.shape, k
            np.testing.assert_array_equal(a, b, err_msg=k)
        elif isinstance(b, float) and np.isnan(b):
            assert isinstance(a, float) and np.isnan(a), k
        else:
            assert type(a) is type(b) and a == b, k


@pytest.mark.parametrize("plates", [True, False])  # CDR of 8k + 4 bytes, of 8k bytes
def test_gait_state_cdr_fast_path_equals_the_full_decoder_across_layout_changes(plates):
    """A stream whose layout changes mid-stream (other names, other lengths) and back: every
    state the fast path takes equals the full decoder's, attribute by attribute."""
    to_cdr, full = _rclpy_cdr()
    dec = M.GaitStateCdr(full)

    def gait_state(i):
        return samples.gait_state(i, force_plates=plates)

    assert len(to_cdr(gait_state(0))) % 8 == (4 if plates else 0)
    renamed = [gait_state(i) for i in range(20, 24)]
    for s in renamed:
        s.coordinate_names = tuple(n + "_x" for n in s.coordinate_names)
    fewer = [gait_state(i) for i in range(30, 34)]
    for s in fewer:  # one contact point less: another message length
        s.contact_names, s.contact_feet = s.contact_names[:-1], s.contact_feet[:-1]
        s.contact_positions, s.contact_forces = s.contact_positions[:-1], s.contact_forces[:-1]
    unknown_bw = gait_state(40)
    unknown_bw.body_weight = float("nan")
    stream = ([gait_state(i) for i in range(4)] + renamed + fewer
              + [gait_state(i) for i in range(10, 13)] + [unknown_bw])
    fast = 0
    for s in stream:
        data = to_cdr(s)
        got = dec.decode(data)
        ref = full(data)
        if got is not None:
            fast += 1
            _assert_same_state(got, ref)
            got.validate()
    # each new layout's first state in full, every other one fast (the first layout comes
    # back known, as does its state with body_weight unknown)
    assert fast == len(stream) - 3 and dec.fast == fast and dec.slow == 3


def test_support_cdr_bytes_are_the_reference_encoders():
    """SupportCdr writes the bytes of the schema's own CDR encoder (mcap_ros2's, zero padding)
    for contributions_to_fields, including NaN totals, an unknown body weight and changing
    enforced points, events and status."""
    from gait_support import cdr

    ref = cdr.codec(T.SUPPORT_CONTRIBUTIONS, M.schema_text(T.SUPPORT_CONTRIBUTIONS))
    for lay in (samples.layout(), M.layout_from_msg(
            {**M.layout_to_fields(samples.layout()), "body_weight": float("nan"),
             "layout_id": 0}, check=False)):
        enc = M.SupportCdr(lay)
        for i in range(8):
            res = samples.frame_result(i, lay)
            if i == 2:
                res.measured_left = np.array([0.0, 0.0, np.nan])
            if i == 3:
                res.enforced_points, res.events = (), ()
            if i == 4:
                res.events = ("HS_r", "TO_l")
            if i == 5:
                res.fz_right = res.fz_right.copy()
                res.fz_right[0] = np.inf
            for stamp in (None, 7 * 10**9 + 5):
                want = ref.encode(M.contributions_to_fields(res, stamp))
                assert enc.encode(res, stamp) == want, (i, stamp)
