"""Property-based tests (hypothesis): message <-> state conversions keep every value, and the file
parsers turn any input — random bytes, random mutations of a valid file — into a clean result or
one of the project's input errors, never into another exception.

The project's input errors: gait_support.errors.InputError and its subclasses (StateError,
DataError, ModelError), and gait_support.bag.BagError (the bag module's one-line error).
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings, strategies as st

from gait_support import bag, messages as M, topics as T
from gait_support.errors import InputError
from gait_support.state import GaitState, StateError

PROJECT_ERRORS = (InputError, bag.BagError)
DATA = Path(__file__).resolve().parents[1].parent / "shared/data/opensim_gait2354"
FUZZ = settings(max_examples=60, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


# --------------------------------------------------------------------------------------------
# Strategies
# --------------------------------------------------------------------------------------------
# ROS strings are UTF-8 and NUL-terminated in CDR: any text without NUL and lone surrogates
names_text = st.text(st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"),
                     max_size=12)
any_float = st.floats(allow_nan=True, allow_infinity=True, width=64)
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


def farr(n):
    return st.lists(any_float, min_size=n, max_size=n).map(lambda v: np.array(v, dtype=float))


def farr3(n):
    return st.lists(st.lists(any_float, min_size=3, max_size=3), min_size=n, max_size=n).map(
        lambda v: np.array(v, dtype=float).reshape(-1, 3))


@st.composite
def gait_states(draw, consistent: bool | None = None):
    """Any GaitState a message can carry. Arrays of q/qd/qdd/forces may disagree with the names
    (a bad message) unless ``consistent``; contacts and foot loads come as their messages do
    (one entry each), feet and bodies may be all empty (absent)."""
    cons = draw(st.booleans()) if consistent is None else consistent
    nq = draw(st.integers(0, 6))
    coords = draw(st.lists(names_text, min_size=nq, max_size=nq))

    def n_of(k):
        return k if cons else draw(st.integers(0, 6))

    nm = draw(st.integers(0, 5))
    na = draw(st.integers(0, 3))
    nc = draw(st.integers(0, 4))
    nf = draw(st.integers(0, 2))
    feet = draw(st.one_of(st.just(()), st.lists(names_text, min_size=nc, max_size=nc)))
    bodies = draw(st.one_of(st.just(()), st.lists(names_text, min_size=nf, max_size=nf)))
    return GaitState(
        time=draw(any_float),
        coordinate_names=coords,
        q=draw(farr(n_of(nq))), qd=draw(farr(n_of(nq))), qdd=draw(farr(n_of(nq))),
        muscle_names=draw(st.lists(names_text, min_size=nm, max_size=nm)),
        muscle_forces=draw(farr(n_of(nm))),
        actuator_names=draw(st.lists(names_text, min_size=na, max_size=na)),
        actuator_forces=draw(farr(n_of(na))),
        contact_names=draw(st.lists(names_text, min_size=nc, max_size=nc)),
        contact_feet=feet, contact_positions=draw(farr3(nc)), contact_forces=draw(farr3(nc)),
        foot_names=draw(st.lists(names_text, min_size=nf, max_size=nf)), foot_bodies=bodies,
        foot_forces=draw(farr3(nf)), foot_cops=draw(farr3(nf)), foot_torques=draw(farr3(nf)),
        model=draw(names_text), body_weight=draw(any_float),
        stamp_ns=draw(st.one_of(st.none(), st.integers(0, (2**31 - 1) * 10**9 + 999_999_999))),
    )


def assert_same_state(a: GaitState, b: GaitState):
    """b is a after a trip through a message (absent feet/bodies and stamps written as ''/0)."""
    def same(x, y):
        x, y = np.asarray(x, float), np.asarray(y, float)
        assert x.shape == y.shape
        # bit for bit, NaN included (-0.0 stays -0.0)
        assert np.array_equal(x.view(np.uint64), y.view(np.uint64)), (x, y)

    assert math.isnan(a.time) and math.isnan(b.time) or a.time == b.time
    for f in ("coordinate_names", "muscle_names", "actuator_names", "contact_names",
              "foot_names", "model"):
        assert getattr(a, f) == getattr(b, f), f
    for f in ("q", "qd", "qdd", "muscle_forces", "actuator_forces", "contact_positions",
              "contact_forces", "foot_forces", "foot_cops", "foot_torques"):
        same(getattr(a, f), getattr(b, f))
    same([a.body_weight], [b.body_weight])
    assert (a.contact_feet if any(a.contact_feet) else ()) == b.contact_feet
    assert (a.foot_bodies if any(a.foot_bodies) else ()) == b.foot_bodies
    assert (a.stamp_ns or 0) == b.stamp_ns


# --------------------------------------------------------------------------------------------
# Message <-> state
# --------------------------------------------------------------------------------------------
@settings(max_examples=300, deadline=None)
@given(gait_states())
def test_state_fields_round_trip(s):
    assert_same_state(s, M.state_from_msg(M.state_to_fields(s)))


@pytest.fixture(scope="module")
def cdr():
    from mcap_ros2._dynamic import generate_dynamic, serialize_dynamic
    schema = M.schema_text(T.GAIT_STATE)
    return (serialize_dynamic(T.GAIT_STATE, schema)[T.GAIT_STATE],
            generate_dynamic(T.GAIT_STATE, schema)[T.GAIT_STATE])


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(gait_states())
def test_state_round_trip_through_mcap_ros2_cdr(cdr, s):
    encode, decode = cdr
    assert_same_state(s, M.state_from_msg(decode(encode(M.state_to_fields(s)))))


@pytest.fixture(scope="module")
def rclpy_types():
    pytest.importorskip("rclpy")
    from rclpy.serialization import deserialize_message, serialize_message
    from gait_support_msgs.msg import GaitState as RosGaitState
    return RosGaitState, serialize_message, deserialize_message


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(gait_states())
def test_state_round_trip_through_rclpy_and_across_encoders(rclpy_types, cdr, s):
    Ros, ser, deser = rclpy_types
    _, decode = cdr
    data = ser(M.fill_ros_msg(Ros(), M.state_to_fields(s)))
    assert_same_state(s, M.state_from_msg(deser(data, Ros)))
    assert_same_state(s, M.state_from_msg(decode(data)))  # rclpy bytes, mcap_ros2 decoder


@settings(max_examples=300, deadline=None)
@given(gait_states())
def test_validate_raises_only_state_error(s):
    try:
        s.validate()
    except StateError:
        return
    # a state that passes is consistent and finite
    assert len(s.q) == len(s.qd) == len(s.qdd) == len(s.coordinate_names)
    assert np.isfinite(s.q).all() and np.isfinite(s.muscle_forces).all()


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(gait_states())
def test_state_round_trip_through_a_bag_file(tmp_path_factory, s):
    # write_states takes the log time from the stamp, else from trial_time (which may be NaN)
    s.stamp_ns = s.stamp_ns or 0
    p = tmp_path_factory.mktemp("prop") / "one.mcap"
    assert bag.write_states(p, [s]) == 1
    (back,) = list(bag.read_states(p))
    assert_same_state(s, back)


@pytest.fixture(scope="module")
def decomposer():
    from gait_support.decomposition import Decomposer
    from gait_support.model import load_model
    return Decomposer(load_model("default"))


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.data())
def test_decompose_gives_a_frame_or_an_input_error(decomposer, data):
    """The model's own names with arbitrary values (huge, tiny, NaN, inf): a finite result or
    an InputError — what the decomposition node relies on to drop a frame and go on."""
    m = decomposer.model
    vals = st.one_of(finite, st.sampled_from([1e300, -1e300, 1e-300, 0.0, math.nan, math.inf]))

    def arr(n):
        return np.array(data.draw(st.lists(vals, min_size=n, max_size=n)), dtype=float)

    nc = len(m.contact_names)
    s = GaitState(time=data.draw(finite), coordinate_names=m.coordinates, q=arr(m.n),
                  qd=arr(m.n), qdd=arr(m.n), muscle_names=m.muscle_names,
                  muscle_forces=arr(len(m.muscles)), actuator_names=m.actuator_names,
                  actuator_forces=arr(len(m.actuators)), contact_names=m.contact_names,
                  contact_positions=arr(3 * nc).reshape(-1, 3),
                  contact_forces=arr(3 * nc).reshape(-1, 3), body_weight=m.body_weight)
    try:
        r = decomposer.decompose(s)
    except InputError as e:
        assert str(e) and "\n" not in str(e)
        return
    # a state that passes the checks gives finite contributions (no overflow, no NaN)
    for f in ("fz_right", "fz_left", "fz_total", "com_az", "force_right", "force_left",
              "point_forces"):
        assert np.all(np.isfinite(getattr(r, f))), f
    assert np.all(np.isfinite(r.fz_per_newton[decomposer.cols.muscles]))


# --------------------------------------------------------------------------------------------
# Mutations of a valid file
# --------------------------------------------------------------------------------------------
SNIPPETS = [b"", b"0", b"-1", b"nan", b"inf", b"-1e999", b"1e308", b"\x00", b"\xff\xfe", b"<", b">",
            b"</", b"&", b"\"", b"=", b"\n", b"\t", b"endheader", b"time", b"<Body>", b"/>",
            b"]]>", b"<!--", b"\x89MCAP0\r\n", b"\x01" * 9, b"\xff" * 9]


@st.composite
def mutations(draw):
    """A list of edits at relative positions: truncate, delete, insert, replace, flip, repeat."""
    ops = []
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["truncate", "delete", "insert", "replace", "flip", "repeat"]))
        pos = draw(st.floats(0, 1))
        size = draw(st.integers(1, 64))
        blob = draw(st.one_of(st.sampled_from(SNIPPETS), st.binary(max_size=16)))
        ops.append((kind, pos, size, blob, draw(st.integers(1, 255))))
    return ops


def mutate(data: bytes, ops) -> bytes:
    b = bytearray(data)
    for kind, pos, size, blob, x in ops:
        i = min(int(pos * len(b)), max(len(b) - 1, 0))
        if kind == "truncate":
            del b[i:]
        elif kind == "delete":
            del b[i:i + size]
        elif kind == "insert":
            b[i:i] = blob
        elif kind == "replace":
            b[i:i + len(blob)] = blob
        elif kind == "flip" and b:
            b[i] ^= x
        elif kind == "repeat":
            b[i:i] = b[i:i + size]
    return bytes(b)


def mutate_after_declaration(text: bytes, ops) -> bytes:
    """Mutate an XML document but not its ``<?xml ...?>`` declaration (a mutated encoding name is
    a known defect of the XML reader: test_xml_encoding_*)."""
    decl = text.index(b"?>") + 2 if text.startswith(b"<?xml") else 0
    return text[:decl] + mutate(text[decl:], ops)


def only_project_errors(fn, *args, **kw):
    """Run a parser: a clean result or a project error with a one-line message is fine."""
    try:
        return fn(*args, **kw)
    except PROJECT_ERRORS as e:
        msg = str(e)
        assert msg and "\n" not in msg.strip(), repr(msg)
        return None


# -- MCAP --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def valid_bag(tmp_path_factory):
    from gait_support import samples
    p = tmp_path_factory.mktemp("bag") / "valid.mcap"
    bag.write_states(p, [samples.gait_state(i, n_coords=4, n_muscles=4, n_contacts_per_foot=1)
                         for i in range(12)], chunk_size=2048)
    return p.read_bytes()


def _read_bag(path):
    return list(bag.read_states(path))


def _replay_load(path):
    from gait_support.nodes.replay import load_states
    return load_states(path)


@FUZZ
@given(st.binary(max_size=400))
def test_random_bytes_are_no_bag(tmp_path, data):
    p = tmp_path / "random.mcap"
    p.write_bytes(data)
    only_project_errors(_read_bag, p)
    p.write_bytes(bag.MAGIC + data)  # past the magic: records of random bytes
    only_project_errors(_read_bag, p)
    only_project_errors(_replay_load, p)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(mutations())
def test_mutated_bag_reads_cleanly_or_fails_with_a_bag_error(tmp_path, valid_bag, ops):
    p = tmp_path / "mutated.mcap"
    p.write_bytes(mutate(valid_bag, ops))
    only_project_errors(_replay_load, p)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(mutations())
def test_mutated_bag_through_the_bag_module(tmp_path, valid_bag, ops):
    p = tmp_path / "mutated.mcap"
    p.write_bytes(mutate(valid_bag, ops))
    only_project_errors(_read_bag, p)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.integers(0, 10**9))
def test_truncated_bag_yields_a_prefix_of_its_states(tmp_path, valid_bag, cut):
    p = tmp_path / "cut.mcap"
    p.write_bytes(valid_bag[:cut % (len(valid_bag) + 1)])
    full = tmp_path / "full.mcap"
    full.write_bytes(valid_bag)
    want = [s.time for s in bag.read_states(full)]
    got = only_project_errors(_read_bag, p)
    if got is not None:
        assert [s.time for s in got] == want[:len(got)]


# -- .mot / .sto ------------------------------------------------------------------------------
def small_mot() -> bytes:
    labels = ["time"] + [f"{p}ground_force_{k}{a}" for p in ("", "1_") for k in ("v", "p")
                         for a in "xyz"] + [f"{p}ground_torque_{a}" for p in ("", "1_")
                                            for a in "xyz"]
    rows = []
    for i in range(8):
        rows.append("\t".join([f"{i * 0.01:.4f}"] + [f"{(i + 1) * (j + 1) * 1.5:.6g}"
                                                      for j in range(len(labels) - 1)]))
    text = (f"grf\nversion=1\nnRows={len(rows)}\nnColumns={len(labels)}\ninDegrees=no\nendheader\n"
            + "\t".join(labels) + "\n" + "\n".join(rows) + "\n")
    return text.encode()


@FUZZ
@given(st.binary(max_size=300))
def test_random_bytes_are_no_storage(tmp_path, data):
    from gait_support.opensim_data import read_storage
    p = tmp_path / "random.mot"
    p.write_bytes(data)
    only_project_errors(read_storage, p)
    p.write_bytes(b"version=1\nendheader\ntime\t" + data)
    only_project_errors(read_storage, p)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(mutations())
def test_mutated_storage(tmp_path, ops):
    from gait_support.opensim_data import read_storage
    p = tmp_path / "mutated.mot"
    p.write_bytes(mutate(small_mot(), ops))
    only_project_errors(read_storage, p)


# -- ExternalLoads .xml -----------------------------------------------------------------------
def small_loads_xml() -> bytes:
    forces = "".join(f"""
      <ExternalForce name="{side}">
        <isDisabled>false</isDisabled>
        <applied_to_body>calcn_{side[0]}</applied_to_body>
        <force_expressed_in_body>ground</force_expressed_in_body>
        <point_expressed_in_body>ground</point_expressed_in_body>
        <force_identifier>{pre}ground_force_v</force_identifier>
        <point_identifier>{pre}ground_force_p</point_identifier>
        <torque_identifier>{pre}ground_torque_</torque_identifier>
      </ExternalForce>""" for side, pre in (("right", ""), ("left", "1_")))
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n<OpenSimDocument Version="40000">\n'
            f'  <ExternalLoads name="loads">\n    <objects>{forces}\n    </objects>\n'
            f'    <datafile>grf.mot</datafile>\n  </ExternalLoads>\n</OpenSimDocument>\n').encode()


def test_small_loads_xml_is_valid(tmp_path):
    from gait_support.opensim_data import read_external_loads
    (tmp_path / "grf.mot").write_bytes(small_mot())
    (tmp_path / "loads.xml").write_bytes(small_loads_xml())
    loads = read_external_loads(tmp_path / "loads.xml")
    assert len(loads.forces) == 2


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(mutations(), st.booleans())
def test_mutated_external_loads(tmp_path, ops, mutate_data_too):
    from gait_support.opensim_data import read_external_loads
    (tmp_path / "grf.mot").write_bytes(mutate(small_mot(), ops) if mutate_data_too
                                       else small_mot())
    (tmp_path / "loads.xml").write_bytes(mutate_after_declaration(small_loads_xml(), ops))
    only_project_errors(read_external_loads, tmp_path / "loads.xml")


# -- .osim ------------------------------------------------------------------------------------
_OSIM: dict = {}


class _Texts(list):
    def __repr__(self):  # a failing example prints its fixtures: not 400 kB of XML
        return f"<{len(self)} .osim texts: {', '.join(n for n, _ in self)}>"


@pytest.fixture(scope="module")
def osim_texts():
    texts = _Texts()
    if (DATA / "gait2354_simbody.osim").exists():
        texts.append(("gait2354", (DATA / "gait2354_simbody.osim").read_bytes()))
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    try:
        from test_opensim_import import synthetic_osim
        texts.append(("synthetic", synthetic_osim().encode()))
    except Exception:  # noqa: BLE001 - opensim not importable: the shared model only
        pass
    if not texts:
        pytest.skip("no valid .osim to mutate")
    return texts


@FUZZ
@given(st.binary(max_size=300))
def test_random_bytes_are_no_osim(tmp_path, data):
    from gait_support.opensim_model import load_osim
    p = tmp_path / "random.osim"
    p.write_bytes(data)
    only_project_errors(load_osim, p)
    p.write_bytes(b"<OpenSimDocument><Model>" + data + b"</Model></OpenSimDocument>")
    only_project_errors(load_osim, p)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.data(), mutations())
def test_mutated_osim(tmp_path, osim_texts, data, ops):
    from gait_support.opensim_model import load_osim
    name, text = osim_texts[data.draw(st.integers(0, len(osim_texts) - 1), label="model")]
    p = tmp_path / f"{name}.osim"
    p.write_bytes(mutate_after_declaration(text, ops))
    only_project_errors(load_osim, p)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.data())
def test_osim_with_a_number_replaced(tmp_path, osim_texts, data):
    """Change one number of a valid model into another value (a typo, NaN, 0, huge, negative):
    the places a random byte seldom hits."""
    import re
    from gait_support.opensim_model import load_osim
    name, text = osim_texts[data.draw(st.integers(0, len(osim_texts) - 1), label="model")]
    decl = text.index(b"?>") + 2 if text.startswith(b"<?xml") else 0  # see test_xml_encoding_*
    nums = [m.span() for m in re.finditer(rb"-?\d+(\.\d+)?(e-?\d+)?", text) if m.start() >= decl]
    assume(nums)
    for _ in range(data.draw(st.integers(1, 3))):
        a, b = nums[data.draw(st.integers(0, len(nums) - 1), label="number")]
        new = data.draw(st.sampled_from([b"0", b"-1", b"nan", b"inf", b"1e300", b"-0", b"1 2",
                                          b"", b"x", b"1e-300", b"-1e5"]))
        text = text[:a] + new + text[b:]
        nums = [m.span() for m in re.finditer(rb"-?\d+(\.\d+)?(e-?\d+)?", text)
                if m.start() >= decl]
    p = tmp_path / f"{name}.osim"
    p.write_bytes(text)
    only_project_errors(load_osim, p)


# --------------------------------------------------------------------------------------------
# Defects the tests above found in other modules, one example each (fixed)
# --------------------------------------------------------------------------------------------
def test_corrupt_header_record_is_a_bag_error(tmp_path, valid_bag):
    p = tmp_path / "m.mcap"
    p.write_bytes(mutate(valid_bag, [("repeat", 0.0, 29, b"", 1)]))
    with pytest.raises(bag.BagError, match=r"m\.mcap: corrupt header record") as e:
        _read_bag(p)
    assert "\n" not in str(e.value)


def test_bag_error_is_an_input_error():
    assert issubclass(bag.BagError, InputError)


def test_read_states_of_a_wrong_type_bag_is_a_bag_error(tmp_path):
    p = tmp_path / "wrong.mcap"
    with bag.BagWriter(p) as w:
        w.add_topic(T.STATE, "std_msgs/msg/Float64")
        w.write(T.STATE, {"data": 1.0}, 1)
    with pytest.raises(bag.BagError, match=r"wrong\.mcap: /gait_support/state holds "
                       r"std_msgs/msg/Float64, not gait_support_msgs/msg/GaitState"):
        _read_bag(p)


def test_xml_encoding_unknown_is_an_input_error(tmp_path):
    from gait_support.opensim_data import read_external_loads
    (tmp_path / "grf.mot").write_bytes(small_mot())
    p = tmp_path / "loads.xml"
    p.write_bytes(small_loads_xml().replace(b"UTF-8", b"UTF0", 1))
    with pytest.raises(InputError, match=r"loads\.xml: cannot parse: unknown encoding"):
        read_external_loads(p)


def test_write_states_of_a_state_with_nan_time(tmp_path):
    from gait_support import samples
    s = samples.gait_state(0)
    s.time, s.stamp_ns = math.nan, None
    with pytest.raises(bag.BagError, match=r"x\.mcap: state 0: time nan s cannot be a log time"):
        bag.write_states(tmp_path / "x.mcap", [s])
