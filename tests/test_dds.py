"""(a) A GaitState crosses real DDS between two processes, whole, on loopback only."""
import json
import os
import pickle

import numpy as np
import pytest

from gait_support import samples

pytestmark = pytest.mark.ros


def assert_states_equal(a, b, skip=("stamp_ns",)):
    for name in a.__dataclass_fields__:
        if name in skip:
            continue
        va, vb = getattr(a, name), getattr(b, name)
        if isinstance(va, np.ndarray):
            assert va.shape == vb.shape, name
            np.testing.assert_array_equal(va, vb, err_msg=name)
        elif isinstance(va, float) and np.isnan(va):
            assert np.isnan(vb), name
        else:
            assert va == vb, name


def udp_bindings(pid: int) -> list[str]:
    """Local addresses of the UDP sockets a process holds (from /proc)."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            link = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if link.startswith("socket:["):
            inodes.add(link[8:-1])
    out = []
    for table in ("udp", "udp6"):
        with open(f"/proc/{pid}/net/{table}") as f:
            for line in f.readlines()[1:]:
                cols = line.split()
                if cols[9] in inodes:
                    out.append(cols[1])
    return out


def test_gait_state_crosses_processes(run_script, tmp_path):
    out = tmp_path / "got.pkl"
    sub = run_script("sub_state.py", out, 40)
    pub = run_script("pub_state.py", 42, 8)
    # Once matched (the participant exists) and while it publishes: every UDP socket of the
    # publisher is bound to 127.0.0.1 (hex 0100007F).
    first = pub.stdout.readline()
    assert "matched_after_s" in first, (first, pub.stderr.read() if pub.poll() is not None else "")
    binds = udp_bindings(pub.pid)
    assert binds, "publisher holds no UDP socket"
    assert all(b.split(":")[0] == "0100007F" for b in binds), binds
    assert sub.wait(timeout=60) == 0, sub.stderr.read()
    pub.kill()
    pub.wait(timeout=10)
    pub_out = pub.stdout.read()  # not communicate(): it would skip what readline() buffered
    lines = [json.loads(first)] + [json.loads(x) for x in pub_out.splitlines() if x.strip()]
    stamps = {x["stamp_ns"] for x in lines[1:] if "stamp_ns" in x}
    got = pickle.loads(out.read_bytes())
    st = got["state"]
    want = samples.gait_state(42)
    assert_states_equal(want, st)
    assert st.stamp_ns in stamps
    latency_ms = (got["recv_ns"] - st.stamp_ns) / 1e6
    assert 0 <= latency_ms < 2000
    print(f"discovery {lines[0]['matched_after_s']:.3f} s, first-message latency {latency_ms:.2f} ms")
