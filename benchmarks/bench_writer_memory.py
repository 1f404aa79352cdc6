"""The MCAP writer's memory over a long recording: one file vs a file a minute (SplitBagWriter).

A state (1.8 kB) and a support frame (2.4 kB) every ms of log time, incompressible bytes, as the
logger writes them (512 KiB chunks, closed at least every 1 s), with no ROS and no sleeping: the
process's RSS growth after each minute of log time.

    .venv/bin/python benchmarks/bench_writer_memory.py --minutes 5
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile

import psutil

from gait_support import bag, topics as T


def run(minutes: int, split_s: float) -> list[float]:
    proc = psutil.Process()
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "x.mcap")
        args = dict(chunk_size=512 * 1024, max_chunk_duration_s=1.0)
        w = bag.SplitBagWriter(path, split_s, **args) if split_s else bag.BagWriter(path, **args)
        for t in (T.STATE, T.SUPPORT, T.LAYOUT, T.STATUS):
            w.add_topic(t)
        state, support = os.urandom(1800), os.urandom(2400)
        rss0, out = proc.memory_info().rss, []
        for m in range(minutes):
            for k in range(60_000):
                ns = (m * 60_000 + k) * 1_000_000
                w.write(T.STATE, state, ns, ns)
                w.write(T.SUPPORT, support, ns, ns)
            out.append((proc.memory_info().rss - rss0) / 1e6)
        w.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=int, default=5)
    ap.add_argument("--split", type=float, default=None, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.split is not None:  # one case, in a process of its own (freed memory is not reused)
        print(" ".join(f"{x:.2f}" for x in run(a.minutes, a.split)))
        return
    for name, split_s in (("one file", 0.0), ("a file a minute", 60.0)):
        r = subprocess.run([sys.executable, __file__, "--minutes", str(a.minutes), "--split",
                            str(split_s)], capture_output=True, text=True, check=True)
        print(f"{name:16s} RSS growth after each minute [MB]: {r.stdout.strip()}")


if __name__ == "__main__":
    main()
