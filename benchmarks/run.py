"""Run every benchmarks/bench_*.py (each has main() -> dict) and print/save the numbers.

    .venv/bin/python benchmarks/run.py [NAME ...]     # e.g. engine, opensim, bag, dds, batch
    make bench                                        # all of them

Every bench_*.py is found by its name; bench_batch (`gait-support decompose` end to end on 1- and
10-minute bags, 1 and 2 processes, peak RSS) takes GS_BENCH_BATCH_MINUTES (default "1,10") and
GS_BENCH_BATCH_REPEAT (default 3) from the environment (about 10 minutes with the defaults).
Results go to out/bench/results.json, and a table with the machine, the date and the command to
benchmarks/RESULTS.md (one section per benchmark, replaced when it is run again).
"""
import importlib.util
import json
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
import gait_support  # noqa: E402,F401  (one BLAS thread before numpy loads)
OUT = HERE.parent / "out" / "bench"


def main(argv):
    names = argv[1:]
    files = sorted(HERE.glob("bench_*.py"))
    if names:
        files = [f for f in files if f.stem[len("bench_"):] in names]
    results = {}
    for f in files:
        spec = importlib.util.spec_from_file_location(f.stem, f)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        t0 = time.perf_counter()
        print(f"== {f.stem}", flush=True)
        res = mod.main()
        for k, v in res.items():
            print(f"  {k:50s} {v:12.3f}" if isinstance(v, float) else f"  {k:50s} {v}")
        results[f.stem] = res
        print(f"   ({time.perf_counter() - t0:.1f} s)", flush=True)
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "results.json").write_text(json.dumps(results, indent=2))
    write_results_md(results, argv)
    return 0


def machine() -> str:
    import os
    import platform
    cpu = ""
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return (f"{platform.node()}: {os.cpu_count()} cores ({cpu}), Python {platform.python_version()}"
            f", load average {load:.2f} at the start")


def write_results_md(results: dict, argv) -> None:
    """Each benchmark's numbers as a section of benchmarks/RESULTS.md (kept across runs)."""
    path = HERE / "RESULTS.md"
    sections = {}
    if path.exists():
        cur = None
        for line in path.read_text().splitlines():
            if line.startswith("## "):
                cur = line[3:].strip()
                sections[cur] = []
            elif cur is not None:
                sections[cur].append(line)
        for lines in sections.values():  # (the blank lines between sections are written anew)
            while lines and not lines[-1].strip():
                lines.pop()
    stamp = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    for name, res in results.items():
        lines = ["", f"`.venv/bin/python benchmarks/run.py {name[len('bench_'):]}` — {stamp}",
                 f"({machine()})", "", "| quantity | value |", "|---|---|"]
        for k, v in res.items():
            lines.append(f"| {k} | {v:.4g} |" if isinstance(v, float) else f"| {k} | {v} |")
        sections[name] = lines
    out = ["# Benchmark results", "",
           "Written by `benchmarks/run.py` (`make bench`); the machine is shared, so ratios measured",
           "in one run count more than absolute times."]
    for name in sorted(sections):
        out += ["", f"## {name}"] + [x for x in sections[name] if x is not None]
    path.write_text("\n".join(out).rstrip() + "\n")


if __name__ == "__main__":
    sys.exit(main(sys.argv))
