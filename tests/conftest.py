"""Shared test set-up: each test session gets its own ROS_DOMAIN_ID and ROS log dir.

The machine is shared (other engineers' and CI's test runs): a session takes a domain id in 1..100,
starting from one derived from its pid, and holds an exclusive lock file for it while it runs, so
two concurrent sessions never share a domain. The ROS variables (loopback-only Fast DDS profile,
domain, log dir) are put into os.environ, so every child process inherits them together with the rest
of the environment (the ROS wheels' bootstrap needs the environment whole).
"""
from __future__ import annotations

import fcntl
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

def pytest_configure(config):
    config.addinivalue_line("markers", "slow: takes more than 10 s (deselect with -m 'not slow')")
    config.addinivalue_line("markers", "ros: starts ROS 2 processes (DDS on loopback)")


ROOT = Path(__file__).resolve().parent.parent
SCRIPTS = Path(__file__).resolve().parent / "ros_scripts"
DOMAIN_RANGE = range(1, 101)
LOCK_DIR = Path(tempfile.gettempdir()) / "gait_support_ros_domains"

_lock_files = []  # kept open (and locked) for the whole session


def claim_domain_id(seed: int | None = None) -> int:
    """A ROS domain id in 1..100 that no other running session holds (lock held until exit)."""
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    n = len(DOMAIN_RANGE)
    start = (os.getpid() if seed is None else seed) % n
    for k in range(n):
        dom = DOMAIN_RANGE[(start + k) % n]
        f = open(LOCK_DIR / f"{dom}.lock", "w")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        f.write(f"{os.getpid()}\n")
        f.flush()
        _lock_files.append(f)
        return dom
    raise RuntimeError(f"all ROS domain ids {DOMAIN_RANGE.start}..{DOMAIN_RANGE.stop - 1} in use")


_RERUN_HOME: list = []


def rerun_cli_env(**extra) -> dict:
    """The environment for the Rerun CLI or viewer in a test: a HOME of its own whose Rerun
    config has the viewer's usage analytics (on by default) disabled, so that no test sends
    anything off the machine."""
    if not _RERUN_HOME:
        import rerun_cli
        home = tempfile.mkdtemp(prefix="gait_support_rerun_home_")
        subprocess.run([str(Path(rerun_cli.__file__).parent / "rerun"), "analytics", "disable"],
                       env=dict(os.environ, HOME=home, RERUN_ANALYTICS="false"), timeout=60,
                       check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        _RERUN_HOME.append(home)
    return {**os.environ, "HOME": _RERUN_HOME[0], "RERUN_ANALYTICS": "false", **extra}


@pytest.fixture(scope="session", autouse=True)
def ros_session_env(tmp_path_factory):
    """The session's ROS variables, also set in os.environ for this process and its children."""
    from gait_support.rosenv import ros_environment

    domain = int(os.environ["GAIT_SUPPORT_TEST_DOMAIN_ID"]) if os.environ.get(
        "GAIT_SUPPORT_TEST_DOMAIN_ID") else claim_domain_id()
    log_dir = tmp_path_factory.mktemp("ros_log")
    env = ros_environment(domain_id=domain, log_dir=log_dir)
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    yield env
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


@pytest.fixture(autouse=True)
def ros_library_path_guard():
    """Keep os.environ usable for ROS children: ``import opensim`` (in any test) overwrites
    LD_LIBRARY_PATH, and children inheriting that with the bootstrap mark cannot load librcl*.so."""
    from gait_support.rosenv import repair_environ

    repair_environ()
    yield
    repair_environ()


@pytest.fixture
def child_env(ros_session_env):
    """A whole environment for a child process (os.environ + the session's ROS variables)."""
    from gait_support.rosenv import child_environment

    return child_environment(domain_id=int(ros_session_env["ROS_DOMAIN_ID"]),
                             log_dir=ros_session_env["ROS_LOG_DIR"])


@pytest.fixture
def run_script(child_env):
    """Start one of tests/ros_scripts/*.py with the venv's python: Popen(name, *args)."""
    procs = []

    def start(name: str, *args, **kw) -> subprocess.Popen:
        p = subprocess.Popen([sys.executable, str(SCRIPTS / name), *map(str, args)],
                             env=kw.pop("env", child_env), cwd=str(ROOT),
                             stdout=kw.pop("stdout", subprocess.PIPE),
                             stderr=kw.pop("stderr", subprocess.PIPE), text=True, **kw)
        procs.append(p)
        return p

    yield start
    for p in procs:  # only the processes this test started
        if p.poll() is None:
            p.kill()
            p.wait(timeout=10)
