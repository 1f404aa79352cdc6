"""The engine's CPU per frame when frames come with gaps between them, as in a stream.

    .venv/bin/python benchmarks/bench_engine_gaps.py [--repeat 8]

The bundled walk's 251 frames decomposed back to back ("none": the engine benchmark's case) and
with, before each frame, a sleep of 0.5 ms (a node at 1 kHz waits ~0.5 ms for its next state), a
busy wait of 0.5 or 0.1 ms, or a sched_yield. CPU time (thread_time) of the decompose calls alone;
the modes alternate within each repetition, medians and minima over the repetitions, µs.

What it shows on this machine: after a sleep the same frame takes about twice the CPU (the caches
and predictors it had are gone when the thread comes back), which is why the decomposition node
spends ~330 µs of CPU per state in the 1 kHz soak against ~150 µs here back to back.
"""
import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402


def _spin(dt: float) -> None:
    t_end = time.perf_counter() + dt
    while time.perf_counter() < t_end:
        pass


GAPS = {
    "none": None,
    "sleep 0.5 ms": lambda: time.sleep(0.0005),
    "busy wait 0.5 ms": lambda: _spin(0.0005),
    "busy wait 0.1 ms": lambda: _spin(0.0001),
    "sched_yield": os.sched_yield,
}


def run(repeat: int = 8) -> dict:
    from gait_support import bag
    from gait_support.decomposition import Decomposer
    from gait_support.model import load_model
    states = list(bag.read_states(ROOT / "bags" / "normal_walk.mcap"))
    dec = Decomposer(load_model("default"))
    for s in states:
        dec.decompose(s)
    per = {k: [] for k in GAPS}
    for _ in range(repeat):
        for k, gap in GAPS.items():
            cpu = 0.0
            for s in states:
                if gap is not None:
                    gap()
                c0 = time.thread_time()
                dec.decompose(s)
                cpu += time.thread_time() - c0
            per[k].append(1e6 * cpu / len(states))
    return {k: {"median_us": float(np.median(v)), "min_us": float(np.min(v))}
            for k, v in per.items()}


def main(argv=None) -> int:
    a = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    a.add_argument("--repeat", type=int, default=8)
    args = a.parse_args(argv)
    res = run(args.repeat)
    print(f"engine CPU per frame, bundled walk, {args.repeat} repetitions (µs):")
    for k, v in res.items():
        print(f"  gap before each frame: {k:17s} median {v['median_us']:6.1f}   "
              f"min {v['min_us']:6.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
