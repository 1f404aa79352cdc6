"""How long a restarted decomposition node takes to deliver frames again after a kill -9.

    scripts/ros_env.sh .venv/bin/python benchmarks/restart_delay.py              # 10 restarts
    options: --restarts N  --fastdds-profile XML (another Fast DDS profile)  --json FILE

The graph of tests/test_faults.py (logger, decomposition, replay of the synthetic walk at 200 Hz in
a loop); the decomposition is killed (SIGKILL) and started again N times, 3 s apart. Per restart:
the time from the new node's ready line ("contact model") to the first of its states (its "joined
the stream" gap line) and to its first frame recorded by the logger (MCAP log time). A node that
subscribes waits for the logger to match its output first (wait_for_output, at most 2 s).

This is what decided the transport of config/fastdds_localhost.xml: over UDP a restarted node
delivers within ~0.4-1.4 s; with shared-memory data the replay keeps writing into the killed
node's port until Fast DDS's port health check gives it up, and frames resumed after 1-10 s.
"""
from __future__ import annotations

import argparse
import bisect
import json
import re
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT))


def run(restarts: int = 10, fastdds_profile: str | None = None, gap_s: float = 3.0) -> dict:
    from conftest import claim_domain_id
    from graph_helpers import Graph, walk_bag

    from gait_support import bag, topics as T
    from gait_support.rosenv import child_environment

    tmp = Path(tempfile.mkdtemp(prefix="restart_delay_"))
    env = child_environment(domain_id=claim_domain_id(), log_dir=str(tmp / "ros_log"))
    if fastdds_profile:
        env["FASTDDS_DEFAULT_PROFILES_FILE"] = str(Path(fastdds_profile).resolve())
    g = Graph(env, tmp / "logs")
    walk = tmp / "walk.mcap"
    walk_bag(walk, duration=4.4, rate=200.0)
    out = tmp / "restarts.mcap"
    ready = []
    try:
        g.start("logger", "logger", output=str(out), rrd="", rerun_state_rate=0.0)
        if not g.wait_log("logger", "recording"):
            raise SystemExit(g.log("logger"))
        g.start("dec0", "decomposition", publish_groups=False)
        if not g.wait_log("dec0", "contact model"):
            raise SystemExit(g.log("dec0"))
        g.start("replay", "replay", bag=str(walk), rate=1.0, loop=True, wait_for_subscribers=2,
                wait_for_support_subscribers=1)
        if not g.wait_log("replay", "states,"):
            raise SystemExit(g.log("replay"))
        time.sleep(gap_s)
        for i in range(restarts):
            g.kill(f"dec{i}")
            name = f"dec{i + 1}"
            g.start(name, "decomposition", publish_groups=False)
            if not g.wait_log(name, "contact model"):
                raise SystemExit(g.log(name))
            ready.append(time.time_ns())
            time.sleep(gap_s)
        g.stop("replay")
        g.stop(f"dec{restarts}")
        g.stop("logger")
        first_state = []
        for i, t in enumerate(ready):
            m = re.search(r"\[(\d+\.\d+)\] \[gait_support_decomposition\]: gap: joined",
                          g.log(f"dec{i + 1}"))
            first_state.append(float(m.group(1)) - t / 1e9 if m else None)
    finally:
        removed = g.close()
    with bag.BagReader(out) as r:
        frames = sorted(m.log_time_ns for m in r.raw_messages([T.SUPPORT]))
    first_frame = []
    for t in ready:
        k = bisect.bisect_left(frames, t)
        first_frame.append((frames[k] - t) / 1e9 if k < len(frames) else None)
    done = [d for d in first_frame if d is not None]
    return {"restarts": restarts, "fastdds_profile": env["FASTDDS_DEFAULT_PROFILES_FILE"],
            "first_state_s": first_state, "first_frame_s": first_frame,
            "never": sum(d is None for d in first_frame),
            "median_s": sorted(done)[len(done) // 2] if done else None,
            "max_s": max(done) if done else None, "shm_files_removed": len(removed),
            "dir": str(tmp)}


def main(argv=None) -> int:
    a = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    a.add_argument("--restarts", type=int, default=10)
    a.add_argument("--fastdds-profile", default=None)
    a.add_argument("--json", default=None)
    args = a.parse_args(argv)
    r = run(args.restarts, args.fastdds_profile)
    fmt = (lambda xs: " ".join("never" if x is None else f"{x:.2f}" for x in xs))
    print(f"profile {r['fastdds_profile']}")
    print(f"  s from ready to the first state: {fmt(r['first_state_s'])}")
    print(f"  s from ready to the first frame recorded: {fmt(r['first_frame_s'])}")
    print(f"  median {r['median_s']:.2f} s, max {r['max_s']:.2f} s, never {r['never']} "
          f"of {r['restarts']}")
    if args.json:
        Path(args.json).write_text(json.dumps(r, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
