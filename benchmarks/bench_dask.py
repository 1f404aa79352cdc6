"""Batch decomposition on a Dask LocalCluster: speed-up from 1 to N workers (benchmarks/DASK.md).

    .venv/bin/python benchmarks/bench_dask.py [--copies 8] [--workers 1 2] [--repeat 3]
                                              [--walk bags/normal_walk.mcap]
    .venv/bin/python benchmarks/run.py dask          # the same with the defaults

K copies of the walk are decomposed: once with the single-input command in a loop in this
process (one model build; today's path), then as a batch (gait_support.multi, --force) on a new
LocalCluster of 1, then 2, ... worker processes. Times: cluster start (processes spawned, imports),
the batch on the running cluster (model built once per worker, inside), and both together (what
the command line costs). Also the round trip of an empty task (scheduler overhead).
"""
from __future__ import annotations

import argparse
import math
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
WALK = ROOT / "bags" / "normal_walk.mcap"


def _noop(x):
    return x


def _stat() -> tuple[float, float]:
    """Machine-wide busy and steal CPU seconds so far (/proc/stat; 0, 0 elsewhere)."""
    try:
        f = [int(x) for x in open("/proc/stat").readline().split()[1:]]
    except OSError:
        return 0.0, 0.0
    hz = os.sysconf("SC_CLK_TCK")
    user, nice, system, idle, iowait, irq, softirq, steal = (f + [0] * 8)[:8]
    return (user + nice + system + irq + softirq) / hz, steal / hz


def _cpu() -> float:
    """CPU seconds (user + system) of this process so far."""
    t = os.times()
    return t.user + t.system


def serial(inputs, out: Path) -> None:
    """Today's path: the single-input command for each input, one after the other."""
    from gait_support.cli import main as cli_main
    import contextlib
    import io
    for p in inputs:
        with contextlib.redirect_stdout(io.StringIO()):
            assert cli_main(["decompose", str(p), "-o", str(out / f"{p.stem}.support.mcap")]) == 0


def batch(src: Path, out: Path, workers: int) -> dict:
    from gait_support import multi
    t0 = time.perf_counter()
    with multi.cluster_client(workers=workers, n_trials=workers) as c:
        c.wait_for_workers(workers, timeout=120)
        t1 = time.perf_counter()
        t = time.perf_counter()
        for _ in range(20):
            c.submit(_noop, 1, pure=False).result()
        rtt = (time.perf_counter() - t) / 20
        import io
        cpu0 = sum(c.run(_cpu).values())
        me0 = _cpu()
        busy0, steal0 = _stat()
        res = multi.run_batch([str(src)], out, client=c, force=True, stream=io.StringIO())
        t2 = time.perf_counter()
        cpu = sum(c.run(_cpu).values()) - cpu0
        me = _cpu() - me0
        busy, steal = (a - b for a, b in zip(_stat(), (busy0, steal0)))
    t3 = time.perf_counter()
    assert not res.failed, [r["error"] for r in res.rows if r["error"]]
    secs = [r["seconds"] for r in res.rows]
    return {"start_s": t1 - t0, "batch_s": t2 - t1, "total_s": t3 - t0, "rtt_ms": rtt * 1e3,
            "trial_s": statistics.median(secs), "frames": res.frames,
            "fps": res.frames / (t2 - t1), "worker_cpu_s": cpu, "client_cpu_s": me,
            "others_cpu_s": busy - cpu - me, "steal_s": steal, "load": os.getloadavg()[0]}


def run(copies: int = 8, workers=(1, 2), walk: Path = WALK, repeat: int = 1) -> dict:
    if not Path(walk).exists():
        raise SystemExit(f"{walk}: missing (make it with: gait-support simulate -o {walk})")
    res = {"cores": len(os.sched_getaffinity(0)), "copies": copies,
           "load average at start": os.getloadavg()[0]}
    with tempfile.TemporaryDirectory() as d:
        src = Path(d) / "in"
        src.mkdir()
        for i in range(copies):
            shutil.copy(walk, src / f"walk_{i:02d}.mcap")
        inputs = sorted(src.glob("*.mcap"))
        (Path(d) / "serial").mkdir()
        base = None
        best = {}
        for _ in range(repeat):  # interleaved, the fastest of each kept: others share the machine
            c0, t0 = _cpu(), time.perf_counter()
            serial(inputs, Path(d) / "serial")
            t = time.perf_counter() - t0
            if t < res.get("serial single-input loop [s]", math.inf):
                res["serial single-input loop [s]"] = t
                res["serial single-input loop CPU [s]"] = _cpu() - c0
            for n in workers:
                b = batch(src, Path(d) / f"out{n}", n)
                if n not in best or b["total_s"] < best[n]["total_s"]:
                    best[n] = b
        res["repeats (fastest kept)"] = repeat
        for n in workers:
            b = best[n]
            res[f"{n} workers: cluster start [s]"] = b["start_s"]
            res[f"{n} workers: batch on running cluster [s]"] = b["batch_s"]
            res[f"{n} workers: command total [s]"] = b["total_s"]
            res[f"{n} workers: median trial [s]"] = b["trial_s"]
            res[f"{n} workers: frames/s"] = b["fps"]
            res[f"{n} workers: empty-task round trip [ms]"] = b["rtt_ms"]
            res[f"{n} workers: workers' CPU in the batch [s]"] = b["worker_cpu_s"]
            res[f"{n} workers: client+scheduler CPU in the batch [s]"] = b["client_cpu_s"]
            res[f"{n} workers: other processes' CPU in the batch [s]"] = b["others_cpu_s"]
            res[f"{n} workers: CPU stolen by the hypervisor [s]"] = b["steal_s"]
            res[f"{n} workers: load average after"] = b["load"]
            res["frames per trial"] = b["frames"] // copies
            if base is None:
                base = b
            else:
                res[f"speed-up 1->{n} workers, batch"] = base["batch_s"] / b["batch_s"]
                res[f"speed-up 1->{n} workers, command total"] = base["total_s"] / b["total_s"]
    return res


def main() -> dict:
    return run()


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--copies", type=int, default=8)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--walk", default=str(WALK))
    ap.add_argument("--repeat", type=int, default=1)
    a = ap.parse_args()
    for k, v in run(a.copies, a.workers, Path(a.walk), a.repeat).items():
        print(f"  {k:50s} {v:12.3f}" if isinstance(v, float) else f"  {k:50s} {v}")
    sys.exit(0)
