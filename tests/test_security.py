"""Nothing listens beyond loopback, and inputs are data, never code.

* The graph (replay, decomposition, logger writing an .rrd) runs; every socket of every node is
  bound to 127.0.0.1 / ::1 (Fast DDS: the profile in config/ — UDPv4 on 127.0.0.1; no TCP
  server at all, no Rerun server: the logger writes a file or connects out to a viewer).
* The same holds for a node started without the project's DDS variables in its environment
  (run_node fills them in).
* No module of the package unpickles, evals or execs anything, or loads YAML unsafely (grep).
"""
import os
import re
import time
from pathlib import Path

import pytest

from gait_support import topics as T
from graph_helpers import Graph, exposed_sockets, sockets_of, walk_bag
from conftest import rerun_cli_env

PKG = Path(__file__).resolve().parent.parent / "gait_support"


@pytest.fixture
def graph(child_env, tmp_path):
    g = Graph(child_env, tmp_path / "logs")
    yield g
    g.close()


def _summary(pid):
    return sorted({f"{'tcp' if c.type == 1 else 'udp'} {c.laddr.ip}:{c.laddr.port} {c.status}"
                   for c in sockets_of(pid) if c.laddr})


@pytest.mark.ros
@pytest.mark.slow
def test_the_running_graph_listens_on_loopback_only(graph, tmp_path):
    walk = tmp_path / "walk.mcap"
    walk_bag(walk, duration=1.1, rate=200.0)
    out = tmp_path / "support.mcap"
    # a viewer address with no viewer behind it: the SDK connects out (and retries), never listens
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    graph.start("logger", output=str(out), rrd=str(tmp_path / "support.rrd"),
                rerun_connect=f"rerun+http://127.0.0.1:{port}/proxy")
    graph.start("decomposition")
    graph.start("replay", bag=str(walk), loop=True, wait_for_subscribers=2,
                wait_for_support_subscribers=1)
    assert graph.wait_log("replay", "states,", 60), graph.log("replay")
    assert graph.wait_log("logger", "recording", 60), graph.log("logger")
    time.sleep(3.0)  # discovery done, data flowing, Rerun recording open
    for name, p in graph.procs.items():
        assert p.poll() is None, graph.log(name)
        socks = sockets_of(p.pid)
        print(name, _summary(p.pid))
        assert any(c.laddr and c.laddr.ip == "127.0.0.1" for c in socks), (name, _summary(p.pid))
        assert exposed_sockets(p.pid) == [], (name, _summary(p.pid))
        assert not any(c.type == 1 and c.status == "LISTEN" for c in socks), (name,
                                                                           _summary(p.pid))
    assert out.exists()
    # and an unreachable viewer does not hold the logger at shutdown (Rerun flush is bounded)
    graph.stop("replay")
    t0 = time.monotonic()
    assert graph.stop("logger", timeout=20) == 0, graph.log("logger")
    print(f"logger stopped in {time.monotonic() - t0:.1f} s with an unreachable viewer")


@pytest.mark.ros
def test_a_node_without_the_project_environment_still_stays_on_loopback(child_env, tmp_path):
    env = {k: v for k, v in child_env.items()
           if k not in ("FASTDDS_DEFAULT_PROFILES_FILE", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
    g = Graph(env, tmp_path / "logs")
    try:
        p = g.start("logger", output=str(tmp_path / "x.mcap"), topics=[T.STATUS])
        assert g.wait_log("logger", "recording", 60), g.log("logger")
        time.sleep(1.0)
        assert any(c.laddr and c.laddr.ip == "127.0.0.1" for c in sockets_of(p.pid))
        assert exposed_sockets(p.pid) == [], _summary(p.pid)
    finally:
        g.close()


UNSAFE = {
    "pickle / cloudpickle / dill": re.compile(r"^\s*(import|from)\s+(c?pickle|cloudpickle|dill)\b"
                                              r"|\b(c?pickle|dill)\.loads?\("),
    "eval / exec": re.compile(r"(?<![\w.])(eval|exec)\s*\("),
    "yaml.load (unsafe)": re.compile(r"\byaml\.(load|unsafe_load|full_load)\s*\("),
    "marshal / shelve": re.compile(r"^\s*(import|from)\s+(marshal|shelve)\b"),
    "numpy allow_pickle": re.compile(r"allow_pickle\s*=\s*True"),
    "compile() of text": re.compile(r"(?<![\w.])compile\s*\("),
    "__import__ of a computed name": re.compile(r"__import__\s*\(\s*[^\s\"'(]"),
}


def test_no_module_turns_input_into_code():
    hits = []
    files = sorted(PKG.rglob("*.py"))
    assert len(files) > 10
    for f in files:
        for i, line in enumerate(f.read_text().splitlines(), 1):
            code = line.split("#", 1)[0]
            for what, rx in UNSAFE.items():
                if rx.search(code):
                    hits.append(f"{f.relative_to(PKG.parent)}:{i}: {what}: {line.strip()}")
    assert hits == []


def test_the_fastdds_profile_names_loopback_only():
    """The profile every node gets: no builtin transports, UDP allowlist 127.0.0.1, unicast
    locators and initial peers on 127.0.0.1, no multicast."""
    from gait_support.rosenv import fastdds_profile
    text = fastdds_profile().read_text()
    assert "<useBuiltinTransports>false</useBuiltinTransports>" in text
    assert "<avoid_builtin_multicast>true</avoid_builtin_multicast>" in text
    addrs = set(re.findall(r"<address>([^<]*)</address>", text))
    assert addrs == {"127.0.0.1"}, addrs
    assert "multicastLocatorList" not in text and "239." not in text
    assert os.path.basename(str(fastdds_profile())) == "fastdds_localhost.xml"


def test_the_documented_viewer_command_listens_on_loopback_only(tmp_path):
    """`rerun --bind 127.0.0.1 --serve-web ...` (README): gRPC and web viewer on 127.0.0.1 only
    (without --bind the Rerun CLI listens on every interface)."""
    import socket
    import subprocess
    import psutil
    import rerun_cli
    exe = Path(rerun_cli.__file__).parent / "rerun"
    if not exe.exists():
        pytest.skip("no rerun CLI in the venv")
    ports = []
    for _ in range(2):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            ports.append(s.getsockname()[1])
    env = rerun_cli_env()  # a HOME of its own, analytics disabled
    p = subprocess.Popen([str(exe), "--bind", "127.0.0.1", "--serve-web", "--web-viewer-port",
                          str(ports[0]), "--port", str(ports[1])], env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        listening = []
        for _ in range(100):
            listening = [c for c in psutil.Process(p.pid).net_connections("inet")
                         if c.status == psutil.CONN_LISTEN]
            if len(listening) >= 2:
                break
            time.sleep(0.1)
        assert {c.laddr.port for c in listening} >= set(ports), listening
        assert all(c.laddr.ip in ("127.0.0.1", "::1") for c in listening), listening
        remote = [c for c in psutil.Process(p.pid).net_connections("inet")
                  if c.raddr and not c.raddr.ip.startswith(("127.", "::1"))]
        assert not remote, remote  # nothing connects out
    finally:
        p.kill()
        p.wait(timeout=10)
