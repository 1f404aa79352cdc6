"""Run every benchmarks/bench_*.py (each has main() -> dict) and print/save the numbers.

    .venv/bin/python benchmarks/run.py [NAME ...]     # e.g. bag, dds
Results go to out/bench/results.json as well.
"""
import importlib.util
import json
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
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
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
