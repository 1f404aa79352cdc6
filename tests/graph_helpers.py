"""Helpers for tests that start the nodes one by one (faults, restarts, load, network exposure).

* :func:`walk_bag`: a bag of the synthetic walk (tests/walk.py) on the default model;
* :class:`Graph`: start nodes as processes (``python -m gait_support.nodes.<name>``), logs to files,
  stop them by signal, kill them; only the processes it started;
* :func:`zombie_shm` / :func:`clean_zombie_shm`: Fast DDS shared-memory segments left by killed
  processes (``/dev/shm/fastdds_*``): only segments that appeared since a snapshot and whose lock
  file no process holds any more (what ``fastdds shm clean`` does, limited to our own);
* :func:`listening_sockets`: the sockets of a process that accept traffic from elsewhere.
"""
from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil

ROOT = Path(__file__).resolve().parent.parent
SHM = Path("/dev/shm")


def walk_states(duration=2.2, rate=200.0, **kw):
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from walk import walk_states as ws

    from gait_support.model import load_model
    return ws(load_model("default"), duration=duration, rate=rate, **kw)


def walk_bag(path, duration=2.2, rate=200.0, chunk_size=64 * 1024) -> int:
    from gait_support import bag
    return bag.write_states(path, walk_states(duration, rate), chunk_size=chunk_size)


# --------------------------------------------------------------------------------------------
# Shared memory left behind
# --------------------------------------------------------------------------------------------
def shm_snapshot() -> set[str]:
    try:
        return {p.name for p in SHM.glob("fastdds_*")}
    except OSError:
        return set()


def _lock_free(path: Path) -> bool:
    try:
        fd = os.open(path, os.O_RDWR)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        fcntl.flock(fd, fcntl.LOCK_UN)
        return True
    except OSError:
        return False
    finally:
        os.close(fd)


def zombie_shm(before: set[str]) -> list[Path]:
    """Segments (and their ``_el`` lock files) new since ``before`` that no process holds."""
    out = []
    for name in sorted(shm_snapshot() - before):
        if name.endswith("_el"):
            continue
        lock = SHM / f"{name}_el"
        if lock.exists() and _lock_free(lock):
            out += [SHM / name, lock]
    return out


def clean_zombie_shm(before: set[str]) -> list[str]:
    removed = []
    for p in zombie_shm(before):
        try:
            p.unlink()
            removed.append(p.name)
        except OSError:
            pass
    return removed


# --------------------------------------------------------------------------------------------
# Nodes as processes
# --------------------------------------------------------------------------------------------
def node_cmd(module: str, params: dict) -> list[str]:
    cmd = [sys.executable, "-m", f"gait_support.nodes.{module}", "--ros-args"]
    for k, v in params.items():
        if v == "":  # rcl rejects "-p name:=": leave the node's default
            continue
        if isinstance(v, bool):
            v = "true" if v else "false"
        cmd += ["-p", f"{k}:={v}"]
    return cmd


class Graph:
    """Nodes started by one test; each gets a log file; all are stopped at :meth:`close`."""

    def __init__(self, env: dict, log_dir: Path):
        self.env = dict(env)
        self.env.setdefault("OPENBLAS_NUM_THREADS", "1")
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.procs: dict[str, subprocess.Popen] = {}
        self.all: list[subprocess.Popen] = []
        self._n = 0
        self.shm_before = shm_snapshot()

    def start(self, name: str, module: str | None = None, **params) -> subprocess.Popen:
        self._n += 1
        log = open(self.log_dir / f"{self._n:02d}_{name}.log", "w")
        p = subprocess.Popen(node_cmd(module or name, params), env=self.env, cwd=str(ROOT),
                             stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        p.log_path = log.name  # type: ignore[attr-defined]
        log.close()
        self.procs[name] = p
        self.all.append(p)
        return p

    def log(self, name: str) -> str:
        return Path(self.procs[name].log_path).read_text(errors="replace")

    def wait_log(self, name: str, text: str, timeout: float = 60.0) -> bool:
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            if text in self.log(name):
                return True
            if self.procs[name].poll() is not None:
                return text in self.log(name)
            time.sleep(0.05)
        return False

    def stop(self, name: str, sig=signal.SIGINT, timeout: float = 20.0) -> int:
        p = self.procs[name]
        if p.poll() is None:
            p.send_signal(sig)
        try:
            return p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=10)
            raise

    def kill(self, name: str) -> int:
        p = self.procs[name]
        p.kill()
        return p.wait(timeout=10)

    def close(self) -> list[str]:
        for p in self.all:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in self.all:
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=10)
        return clean_zombie_shm(self.shm_before)


# --------------------------------------------------------------------------------------------
# Network exposure
# --------------------------------------------------------------------------------------------
LOOPBACK = ("127.", "::1", "::ffff:127.")


def sockets_of(pid: int) -> list:
    """psutil connections (TCP and UDP, IPv4 and IPv6) of one process."""
    try:
        return psutil.Process(pid).net_connections(kind="inet")
    except (psutil.NoSuchProcess, psutil.AccessDenied):
        return []


def exposed_sockets(pid: int) -> list[str]:
    """Sockets that would take traffic from other machines: a TCP socket listening, or a UDP socket
    bound, on an address that is not loopback (0.0.0.0 and :: included)."""
    out = []
    for c in sockets_of(pid):
        if not c.laddr:
            continue
        ip = c.laddr.ip
        listening = (c.type == psutil.socket.SOCK_STREAM and c.status == psutil.CONN_LISTEN) or \
            c.type == psutil.socket.SOCK_DGRAM
        if listening and not ip.startswith(LOOPBACK):
            kind = "tcp" if c.type == psutil.socket.SOCK_STREAM else "udp"
            out.append(f"{kind} {ip}:{c.laddr.port}")
    return out
