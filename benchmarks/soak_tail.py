"""Where a soak's latency tail comes from: each support frame later than 2 ms, by cause.

    .venv/bin/python benchmarks/soak_tail.py out/soak/support.mcap [--threshold-ms 2]

From the soak's MCAP alone (benchmarks/soak.py writes it): a frame's latency is the logger's
reception time minus its state's stamp (the replay's publish time). A late frame is put in the
first class that fits: (a) its state came in a burst after the replay itself stalled > 2 ms (the
replay catches up: the states due meanwhile go out back to back); (b) its state was itself > 1 ms
on the way from the replay to the logger (a stall of the whole machine or of the transport);
(c) neither: the delay was made in the decomposition node (its queue). The first 2 s of trial
time are left out, as in the soak's own figures.
"""
import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import numpy as np  # noqa: E402


def classify(path, threshold_ms: float = 2.0) -> dict:
    import soak
    from gait_support import bag, topics as T
    state, sup = {}, []
    with bag.BagReader(path) as r:
        for m in r.raw_messages():
            if m.topic == T.STATE:
                state[round(soak._trial_time(m.data), 6)] = m.log_time_ns - m.publish_time_ns
            elif m.topic == T.SUPPORT:
                sup.append((round(soak._trial_time(m.data), 6), soak._stamp(m.data), m.log_time_ns))
    sup.sort()
    t = np.array([s[0] for s in sup])
    stamp = np.array([s[1] for s in sup], np.int64)
    lat = (np.array([s[2] for s in sup], np.int64) - stamp) / 1e6
    keep = t >= t.min() + soak.LATENCY_WARMUP_S
    t, stamp, lat = t[keep], stamp[keep], lat[keep]
    gap = np.r_[1.0, np.diff(stamp) / 1e6]  # ms since the replay's previous state
    head = np.empty_like(gap)  # the gap before the burst a state belongs to
    h = 0.0
    for i, g in enumerate(gap):
        h = g if g >= 0.3 else h
        head[i] = h
    transport = np.array([state.get(x, 0) / 1e6 for x in t])
    late = lat > threshold_ms
    a = late & (head > 2.0)
    b = late & ~a & (transport > 1.0)
    c = late & ~a & ~b
    return {"frames": int(len(lat)), "p99_ms": float(np.percentile(lat, 99)),
            "late": int(late.sum()), "after_replay_stall": int(a.sum()),
            "slow_transport": int(b.sum()), "in_decomposition": int(c.sum()),
            "p99_without_replay_bursts_ms": float(np.percentile(lat[~a], 99))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("mcap")
    ap.add_argument("--threshold-ms", type=float, default=2.0)
    a = ap.parse_args(argv)
    r = classify(a.mcap, a.threshold_ms)
    n = max(r["late"], 1)
    print(f"{r['frames']} frames, p99 {r['p99_ms']:.2f} ms; {r['late']} later than "
          f"{a.threshold_ms:g} ms: {r['after_replay_stall']} ({100 * r['after_replay_stall'] / n:.0f} %) "
          f"in a burst after a replay stall, {r['slow_transport']} "
          f"({100 * r['slow_transport'] / n:.0f} %) slow on the way replay → logger, "
          f"{r['in_decomposition']} ({100 * r['in_decomposition'] / n:.0f} %) delayed in the "
          f"decomposition node; p99 without the bursts {r['p99_without_replay_bursts_ms']:.2f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
