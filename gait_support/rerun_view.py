"""Support contributions as a Rerun recording: time series laid out like the seed's figures.

Columnar and wide: each panel is one entity holding all its series, sent with ``rr.send_columns``
a batch of frames at a time (per-entity ``rr.log`` is far too slow at 1 kHz).

Entities, per foot (``right`` / ``left``):
  /support/<foot>/fig1    inertial, centrifugal (velocity), gravity, muscles+ligaments, total, measured (N)
  /support/<foot>/groups  the ipsilateral major muscle groups (seed Fig. 3) and ligaments (N)
  /support/<foot>/contra  the contralateral muscles' share (seed Fig. 2) (N)
and /com/az (muscles+ligaments, gravity, total: seed Fig. 6A, m/s²), /support/closure (N).
Timelines: ``time`` (trial time, s).
"""
from __future__ import annotations

import numpy as np

MAJOR = ("DF", "GMAX", "VAS", "GMEDA", "GMEDP", "SOL", "GAS", "HAMS", "RF", "ADM", "ILPSO",
         "ERCSPN")
FOOT_SIDE = {"right": "r", "left": "l"}


def panels(layout) -> dict:
    """Entity path → (series names, matrix S (n_series × k), which fz: 'right'/'left'/'total'/'com')."""
    k = len(layout.names)
    kinds, groups, sides = (np.array(x) for x in (layout.kinds, layout.groups, layout.sides))

    def row(mask):
        return mask.astype(float)

    out = {}
    for foot, side in FOOT_SIDE.items():
        other = "l" if side == "r" else "r"
        musc_lig = (kinds == "muscle") | (kinds == "ligament")
        rows = [row(kinds == "inertial"), row(kinds == "velocity"), row(kinds == "gravity"),
                row(musc_lig), row(kinds == "actuator") + row(kinds == "contact"), np.ones(k)]
        out[f"/support/{foot}/fig1"] = (
            ["inertial", "centrifugal", "gravity", "muscles+ligaments", "actuators+other", "total"],
            np.array(rows), foot)
        names, rows = [], []
        for g in MAJOR:
            m = (kinds == "muscle") & (groups == g) & (sides == side)
            if m.any():
                names.append(g)
                rows.append(row(m))
        names.append("ligaments")
        rows.append(row(kinds == "ligament"))
        out[f"/support/{foot}/groups"] = (names, np.array(rows), foot)
        out[f"/support/{foot}/contra"] = (
            ["ipsilateral muscles+ligaments", "contralateral muscles"],
            np.array([row(((kinds == "muscle") & (sides != other)) | (kinds == "ligament")),
                      row((kinds == "muscle") & (sides == other))]), foot)
    musc_lig = (kinds == "muscle") | (kinds == "ligament")
    out["/com/az"] = (["muscles+ligaments", "gravity", "total"],
                      np.array([row(musc_lig), row(kinds == "gravity"), np.ones(k)]), "com")
    return out


class RerunSupport:
    """Buffers frames and sends them to a Rerun recording stream in columns."""

    def __init__(self, rec, batch: int = 50):
        import rerun as rr
        self.rr, self.rec, self.batch = rr, rec, batch
        self.layout_id = None
        self.panels = {}
        self._t, self._vals, self._meas, self._closure = [], {}, [], []

    def _set_layout(self, layout):
        rr = self.rr
        self.flush()
        self.layout_id = layout.layout_id
        self.panels = panels(layout)
        self._vals = {p: [] for p in self.panels}
        for path, (names, _, _) in self.panels.items():
            rr.log(path, rr.SeriesLines(names=names), static=True, recording=self.rec)
        rr.log("/support/measured", rr.SeriesLines(names=["right", "left", "total"]), static=True,
               recording=self.rec)
        rr.log("/support/closure", rr.SeriesLines(names=["closure error"]), static=True,
               recording=self.rec)

    def add(self, layout, time_s: float, fz_right, fz_left, fz_total, com_az, measured,
            closure: float):
        if layout.layout_id != self.layout_id:
            self._set_layout(layout)
        src = {"right": fz_right, "left": fz_left, "total": fz_total, "com": com_az}
        for path, (_, S, which) in self.panels.items():
            self._vals[path].append(S @ np.asarray(src[which]))
        self._t.append(time_s)
        self._meas.append(measured)
        self._closure.append(closure)
        if len(self._t) >= self.batch:
            self.flush()

    def add_frame(self, frame):
        """A FrameResult (core) or a SupportFrame (decoded message) with its layout."""
        lay = frame.layout
        if hasattr(frame, "measured_fz_total"):
            meas = (frame.measured_fz_right, frame.measured_fz_left, frame.measured_fz_total)
            clo = frame.closure_error
        else:
            meas, clo = tuple(frame.measured), frame.closure_error
        self.add(lay, frame.time, frame.fz_right, frame.fz_left, frame.fz_total, frame.com_az,
                 meas, clo)

    def flush(self):
        if not self._t:
            return
        rr = self.rr
        idx = [rr.TimeColumn("time", duration=np.asarray(self._t))]
        n = len(self._t)
        for path, vals in self._vals.items():
            arr = np.asarray(vals)
            rr.send_columns(path, indexes=idx,
                            columns=rr.Scalars.columns(scalars=arr.reshape(-1)).partition(
                                [arr.shape[1]] * n), recording=self.rec)
        meas = np.asarray(self._meas)
        rr.send_columns("/support/measured", indexes=idx,
                        columns=rr.Scalars.columns(scalars=meas.reshape(-1)).partition([3] * n),
                        recording=self.rec)
        rr.send_columns("/support/closure", indexes=idx,
                        columns=rr.Scalars.columns(scalars=np.asarray(self._closure)),
                        recording=self.rec)
        self._t, self._meas, self._closure = [], [], []
        self._vals = {p: [] for p in self.panels}


def open_recording(app_id: str = "gait_support", rrd: str | None = None,
                   connect: str | None = None, recording_id: str | None = None):
    """A RecordingStream writing to an .rrd file and/or a viewer's gRPC address (loopback)."""
    import rerun as rr
    rec = rr.RecordingStream(app_id, recording_id=recording_id)
    sinks = []
    if rrd:
        sinks.append(rr.FileSink(str(rrd)))
    if connect:
        sinks.append(rr.GrpcSink(connect))
    if len(sinks) == 1 and rrd:
        rec.save(str(rrd))
    elif len(sinks) == 1:
        rec.connect_grpc(connect)
    elif sinks:
        rec.set_sinks(*sinks)
    return rec
