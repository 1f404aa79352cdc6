"""Rerun streaming (gait_support.rerun_view.RerunSupport): frames/s of the columnar path and .rrd
size per minute of 1 kHz data, for the default model's layout (65 contributors) and 3D states
decimated to 50 Hz.

    .venv/bin/python benchmarks/run.py rerun
"""
import tempfile
import time
from pathlib import Path

import numpy as np

from gait_support import samples

SECONDS = 20.0  # of 1 kHz data per case; sizes are scaled to one minute


def _inputs(n):
    from gait_support.decomposition import Decomposer
    from gait_support.model import load_model
    from gait_support.state import GaitState

    model = load_model("default")
    lay = Decomposer(model).layout
    frames = []
    k = len(lay.names)
    rng = np.random.default_rng(1)
    amp, freq, ph = rng.uniform(1, 200, (3, k)), rng.uniform(0.5, 4, (3, k)), rng.uniform(0, 6, (3, k))
    for i in range(n):
        fr = samples.frame_result(i, lay)
        t = i * 1e-3
        # smooth signals (what compression sees in real data), not white noise
        fr.fz_right, fr.fz_left, fr.com_az = amp * np.sin(2 * np.pi * freq * t + ph)
        fr.com_az = fr.com_az / 70.0
        fr.fz_total = fr.fz_right + fr.fz_left
        fr.events = ("HS_r",) if i % 1100 == 80 else ()
        frames.append(fr)
    rng = np.random.default_rng(0)
    q0 = np.zeros(model.n)
    q0[model.coordinate_index["pelvis_tz"]] = 0.95
    nc = len(model.contacts)
    states = [GaitState(time=i * 1e-3, coordinate_names=model.coordinates,
                        q=q0 + rng.normal(0, 0.05, model.n), qd=np.zeros(model.n),
                        qdd=np.zeros(model.n), contact_names=model.contact_names,
                        contact_feet=tuple(c.foot for c in model.contacts),
                        contact_positions=rng.normal(0, 0.1, (nc, 3)),
                        contact_forces=np.abs(rng.normal(0, 100, (nc, 3))),
                        body_weight=model.body_weight)
              for i in range(n)]
    return model, frames, states


def _stream(path, frames, states, model, batch, max_latency_s=0.1):
    from gait_support.rerun_view import RerunSupport, blueprint, open_recording
    rec = open_recording(rrd=str(path), default_blueprint=blueprint(live=True))
    rs = RerunSupport(rec, batch=batch, model=model, max_latency_s=max_latency_s)
    t0 = time.perf_counter()
    if states is None:
        for fr in frames:
            rs.add_frame(fr)
    else:
        for st, fr in zip(states, frames):
            if rs.wants_state(st.time):  # the logger decodes only these
                rs.add_state(st)
            rs.add_frame(fr)
    rs.flush()
    dt = time.perf_counter() - t0
    rec.flush()
    rec.disconnect()
    return len(frames) / dt, path.stat().st_size


def main():
    res = {}
    n = int(SECONDS * 1000)
    model, frames, states = _inputs(n)
    per_min = 60.0 / SECONDS / 1e6
    with tempfile.TemporaryDirectory() as d:
        for label, batch, with_states in (("live, batch 50", 50, False),
                                          ("live, batch 50, 3D at 50 Hz", 50, True),
                                          ("batch 2000, 3D at 50 Hz", 2000, True)):
            p = Path(d) / f"{batch}_{with_states}.rrd"
            fps, size = _stream(p, frames, states if with_states else None, model, batch,
                                max_latency_s=None if batch > 50 else 0.1)
            res[f"{label}: frames/s"] = fps
            res[f"{label}: MB per minute at 1 kHz"] = size * per_min
            if batch == 50 and with_states:
                import subprocess
                import sys
                exe = Path(sys.executable).parent / "rerun"
                out = Path(d) / "opt.rrd"
                t0 = time.perf_counter()
                r = subprocess.run([str(exe), "rrd", "optimize", str(p), "-o", str(out)],
                                   capture_output=True, text=True)
                if r.returncode == 0 and out.exists():
                    res[f"{label}, after `rerun rrd optimize`: MB per minute"] = \
                        out.stat().st_size * per_min
                    res["rerun rrd optimize: s per minute of data"] = \
                        (time.perf_counter() - t0) * 60.0 / SECONDS
    return res


if __name__ == "__main__":
    for k, v in main().items():
        print(f"{k:60s} {v:12.3f}")
