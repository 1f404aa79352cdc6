"""Engine: per-frame decomposition time of the default model (54 muscles, both feet down, all 10
points enforced), one core, median and p99 over many frames (issue 3: ≤ 200 µs; issue 7: ≤ 100 µs)."""
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import numpy as np  # noqa: E402


def states(n=200, seed=0):
    from gait_support.default_model import build_default_model, standing_pose
    from gait_support.state import GaitState
    m = build_default_model()
    rng = np.random.default_rng(seed)
    out = []
    q0 = standing_pose(m)
    for _ in range(n):
        q = q0 + rng.normal(0, 0.05, m.n)
        f = np.column_stack([rng.normal(0, 20, (10, 2)), rng.uniform(30, 150, 10)])
        out.append(GaitState(time=0.0, coordinate_names=m.coordinates, q=q,
                             qd=rng.normal(0, 1, m.n), qdd=rng.normal(0, 1, m.n),
                             muscle_names=m.muscle_names,
                             muscle_forces=rng.uniform(0, 500, len(m.muscles)),
                             actuator_names=m.actuator_names,
                             actuator_forces=rng.normal(0, 5, len(m.actuators)),
                             contact_names=m.contact_names, contact_positions=np.zeros((10, 3)),
                             contact_forces=f, body_weight=m.body_weight))
    return m, out


def main():
    from gait_support.decomposition import Decomposer
    m, sts = states()
    dec = Decomposer(m)
    for s in sts[:20]:
        dec.decompose(s)
    ts = []
    for _ in range(10):
        for s in sts:
            t0 = time.perf_counter()
            dec.decompose(s)
            ts.append(time.perf_counter() - t0)
    ts = np.array(ts) * 1e6
    return {"engine_frame_us_median": float(np.median(ts)),
            "engine_frame_us_p99": float(np.percentile(ts, 99)),
            "frames": len(ts), "muscles": len(m.muscles), "enforced_points": 10}


if __name__ == "__main__":
    print(main())
