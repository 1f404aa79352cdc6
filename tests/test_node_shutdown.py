"""run_node: SIGINT and SIGTERM while callbacks run stop a node cleanly with exit code 0."""
import signal
import time

import pytest

pytestmark = [pytest.mark.ros]


def start_and_signal(run_script, sig, executor="single"):
    p = run_script("trivial_node.py", "--executor", executor)
    t0 = time.monotonic()
    line = p.stdout.readline()  # "ready": publishing at 1 kHz and receiving its own messages
    assert line.strip() == "ready", (line, p.stderr.read() if p.poll() is not None else "")
    time.sleep(0.05)
    p.send_signal(sig)
    try:
        rc = p.wait(timeout=20)
    except Exception:
        p.kill()
        raise
    out, err = p.stdout.read(), p.stderr.read()  # not communicate(): readline() buffered some
    return rc, out, err, time.monotonic() - t0


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_ten_times_exit_zero(run_script, sig):
    codes = []
    for _ in range(10):
        rc, out, err, dt = start_and_signal(run_script, sig)
        codes.append(rc)
        assert rc == 0, f"exit {rc}\nstdout: {out}\nstderr: {err}"
        assert "received" in out  # on_shutdown ran
        assert "Traceback" not in err and "context is invalid" not in err, err
    assert codes == [0] * 10


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_events_executor_stops_cleanly(run_script, sig):
    for _ in range(2):
        rc, out, err, _ = start_and_signal(run_script, sig, executor="events")
        assert rc == 0, f"exit {rc}\nstdout: {out}\nstderr: {err}"
        assert "Traceback" not in err, err


def test_node_can_finish_by_itself_and_set_exit_code(tmp_path, child_env):
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from rclpy.node import Node\n"
        "from gait_support.nodes.common import run_node\n"
        "class N(Node):\n"
        "    def __init__(self, argv):\n"
        "        super().__init__('finisher')\n"
        "        self.argv = argv\n"
        "        self.create_timer(0.01, self.tick)\n"
        "    def tick(self):\n"
        "        self.finished = True\n"
        "        self.exit_code = int(self.argv[0])\n"
        "sys.exit(run_node(N, [sys.argv[0], sys.argv[1], '--ros-args', '-r', '__node:=x']))\n")
    for want in (0, 4):
        r = subprocess.run([sys.executable, "-c", code, str(want)], env=child_env,
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == want, r.stderr


def test_failing_node_exits_one(child_env):
    import subprocess
    import sys

    code = ("import sys\nfrom gait_support.nodes.common import run_node\n"
            "def factory(argv):\n    raise RuntimeError('boom')\n"
            "sys.exit(run_node(factory, ['x']))\n")
    r = subprocess.run([sys.executable, "-c", code], env=child_env, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 1 and "boom" in r.stderr
