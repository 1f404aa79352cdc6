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


def _stream(path, frames, states, model, batch, max_latency_s=0.1, plot_rate=None):
    from gait_support.rerun_view import RerunSupport, blueprint, open_recording
    rec = open_recording(rrd=str(path), default_blueprint=blueprint(live=True))
    rs = RerunSupport(rec, batch=batch, model=model, max_latency_s=max_latency_s,
                      plot_rate=plot_rate)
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


CASES = (  # label, batch, max latency (s), 3D states, plot rate (Hz)
    ("viewer-style (batch 50, 0.1 s)", 50, 0.1, False, None),
    ("viewer-style (batch 50, 0.1 s), 3D 50 Hz", 50, 0.1, True, None),
    ("logger file (batch 500, 1 s), 3D 50 Hz", 500, 1.0, True, None),
    ("logger file, plots at 250 Hz, 3D 50 Hz", 500, 1.0, True, 250.0),
    ("gait-support view (batch 2000), 3D 50 Hz", 2000, None, True, None),
)


def main():
    res = {}
    n = int(SECONDS * 1000)
    model, frames, states = _inputs(n)
    per_min = 60.0 / SECONDS / 1e6
    with tempfile.TemporaryDirectory() as d:
        for i, (label, batch, lat, with_states, plot_rate) in enumerate(CASES):
            p = Path(d) / f"case{i}.rrd"
            fps, size = _stream(p, frames, states if with_states else None, model, batch,
                                max_latency_s=lat, plot_rate=plot_rate)
            res[f"{label}: frames/s"] = fps
            res[f"{label}: MB per minute of 1 kHz data"] = size * per_min
    return res


if __name__ == "__main__":
    for k, v in main().items():
        print(f"{k:70s} {v:10.1f}")
