"""``gait-support run``: the three nodes as separate processes, started and stopped together.

The replay waits until the decomposition node and the logger are subscribed, publishes the bag,
and exits; the decomposition node and the logger stop by themselves once they have handled every
state (``stop_after``), so nothing is cut off. Ctrl-C (or SIGTERM) stops all three cleanly.
Each child inherits the whole environment plus the project's loopback-only DDS settings.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from . import rosenv
from .errors import InputError


@dataclass
class RunResult:
    mcap: Path
    rrd: Path | None
    states: int
    codes: dict
    # why the nodes were stopped, or None when every one finished by itself: "drain" (still
    # running drain_s after the replay ended), "timeout", "signal" (Ctrl-C), "failure" (one failed)
    stopped: str | None = None
    split: bool = False  # the logger wrote mcap's stem _0, _1, … (split_duration / split_size)

    @property
    def files(self) -> list[Path]:
        """The recording's MCAP files in order (a split recording's parts, else the one file
        if it was written)."""
        if self.split:
            from .bag import split_paths
            return split_paths(self.mcap)
        return [self.mcap] if self.mcap.exists() else []


def count_states(bag_path) -> int:
    """The number of /gait_support/state messages that can be read (a truncated bag: those of its
    complete chunks); InputError for a file that is no MCAP or a state topic of another type."""
    from . import bag
    from .messages import normalize_type
    from .topics import GAIT_STATE, STATE
    want = normalize_type(GAIT_STATE)
    n = 0
    try:
        with bag.BagReader(bag_path) as r:
            for m in r.raw_messages([STATE]):
                if m.msgtype != want:
                    raise InputError(f"{bag_path}: {STATE} holds {m.msgtype or 'no schema'}, "
                                     f"not {want}")
                n += 1
    except bag.BagError as e:
        raise InputError(str(e)) from None
    return n


def _param(name, value) -> list[str]:
    if isinstance(value, bool):
        value = "true" if value else "false"
    return ["-p", f"{name}:={value}"]


def _cmd(module: str, params: dict) -> list[str]:
    """The node's command: its YAML file from config/ first, then the overrides."""
    args = [sys.executable, "-m", f"gait_support.nodes.{module}", "--ros-args"]
    try:
        args += ["--params-file", str(rosenv.find_config(f"{module}.yaml"))]
    except (FileNotFoundError, LookupError, OSError):
        pass
    for k, v in params.items():
        if v != "":  # rcl rejects "-p name:=" (empty): leave the node's default
            args += _param(k, v)
    return args


def run_graph(bag_path, out_dir, *, model="default", rate=1.0, rrd=True, rerun_connect="",
              contact_model="points", domain_id=None, loop=False, timeout_s=None, actuators=None,
              contacts=None, quiet=False, drain_s=10.0, split_duration=0.0,
              split_size=0) -> RunResult:
    """Run the graph on a bag; returns when every node has exited.

    ``split_duration`` (s of log time) / ``split_size`` (bytes): the logger starts a new file
    (support_0.mcap, support_1.mcap, …) when the current one reaches either (0: no limit).

    ``drain_s``: once the replay has exited, the others get this long to finish by themselves
    (they stop after handling every state); then they are stopped with SIGINT (their files are
    closed and indexed) — so a node that lost states does not keep the run waiting."""
    bag_path, out_dir = Path(bag_path), Path(out_dir)
    if split_duration < 0 or split_size < 0:
        raise InputError(f"split_duration {split_duration:g} s / split_size {split_size} bytes: "
                         "must be ≥ 0 (0: no limit)")
    if not bag_path.is_file():
        raise InputError(f"{bag_path}: no such bag")
    n = count_states(bag_path)
    if n == 0:
        raise InputError(f"{bag_path}: no gait states on /gait_support/state")
    out_dir.mkdir(parents=True, exist_ok=True)
    mcap = out_dir / "support.mcap"
    rrd_path = out_dir / "support.rrd" if rrd else None
    env = dict(os.environ)
    env.update(rosenv.ros_environment(domain_id=domain_id,
                                      log_dir=str(out_dir / "ros_log")))
    # small matrices: BLAS threads only contend (2 cores, three processes)
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    env.setdefault("OMP_NUM_THREADS", "1")
    stop = 0 if loop else n
    procs = {
        "logger": _cmd("logger", {"output": str(mcap), "rrd": str(rrd_path or ""),
                                  "rerun_connect": rerun_connect, "stop_after": stop,
                                  "model": model, "split_duration": float(split_duration),
                                  "split_size": int(split_size)}),
        "decomposition": _cmd("decomposition", {"model": model, "actuators": actuators or "",
                                                "contacts": str(Path(contacts).resolve())
                                                if contacts else "",
                                                "contact_model": contact_model,
                                                "stop_after": stop}),
        "replay": _cmd("replay", {"bag": str(bag_path.resolve()), "rate": rate, "loop": loop,
                                  "wait_for_subscribers": 2,
                                  "wait_for_support_subscribers": 1, "linger": 0.5}),
    }
    out = subprocess.DEVNULL if quiet else None
    running: dict[str, subprocess.Popen] = {}
    stopping = {"flag": False}

    def on_signal(signum, frame):
        stopping["flag"] = True

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    codes = {}
    why = None
    try:
        for name in ("logger", "decomposition", "replay"):
            running[name] = subprocess.Popen(procs[name], env=env, stdout=out, stderr=out,
                                             start_new_session=True)
        limit = timeout_s if timeout_s is not None else 60.0 + 3.0 * n / 100.0 / max(rate, 0.05)
        t0 = time.monotonic()
        replay_done = None
        while running and not stopping["flag"]:
            for name, p in list(running.items()):
                if p.poll() is not None:
                    codes[name] = p.returncode
                    del running[name]
                    if p.returncode != 0:  # one failed: stop the others
                        stopping["flag"] = True
                        why = why or "failure"
                    elif name == "replay":
                        replay_done = time.monotonic()
            if replay_done is not None and running and time.monotonic() - replay_done > drain_s:
                print(f"gait-support run: {', '.join(running)} still running {drain_s:g} s after "
                      "the replay ended (states lost or rejected?); stopping", file=sys.stderr)
                stopping["flag"] = True
                why = "drain"
            if not loop and time.monotonic() - t0 > limit:
                print(f"gait-support run: still running after {limit:.0f} s; stopping",
                      file=sys.stderr)
                stopping["flag"] = True
                why = "timeout"
            time.sleep(0.05)
        if stopping["flag"] and why is None:
            why = "signal"
    finally:
        # replay first, then the decomposition, then the logger (it must see the last frames)
        for name in ("replay", "decomposition", "logger"):
            p = running.get(name)
            if p is None:
                continue
            if p.poll() is None:
                if name == "logger":
                    time.sleep(0.5)  # let it take what the others sent last
                p.send_signal(signal.SIGINT)
            try:
                codes[name] = p.wait(timeout=20 if name == "logger" else 10)  # Rerun: ≤ 2 + 5 s
            except subprocess.TimeoutExpired:
                p.kill()
                codes[name] = p.wait()
        for s, h in old.items():
            signal.signal(s, h)
    return RunResult(mcap, rrd_path, n, codes, why, split=bool(split_duration or split_size))
