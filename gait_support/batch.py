"""Batch decomposition of a stream of gait states, and the tidy CSV of the results (no ROS)."""
from __future__ import annotations

import csv
import sys
import time
from dataclasses import dataclass, field
from typing import Iterable, Iterator

import numpy as np

from .decomposition import Decomposer, FrameResult
from .state import GaitState, StateError

CSV_COLUMNS = ("time_s", "contributor", "kind", "group", "side", "fz_right_N", "fz_left_N",
               "fz_total_N", "com_az_mps2")


@dataclass
class Rejected:
    """A state that could not be decomposed: its index, time and why."""
    index: int
    time: float
    reason: str


@dataclass
class BatchStats:
    frames: int = 0
    rejected: list = field(default_factory=list)
    max_closure_n: float = 0.0
    max_closure_bw: float = 0.0
    seconds: float = 0.0

    def add(self, r: FrameResult):
        self.frames += 1
        e = r.closure_error
        if e > self.max_closure_n:
            self.max_closure_n, self.max_closure_bw = e, r.closure_error_bw


def decompose_stream(states: Iterable[GaitState], decomposer: Decomposer,
                     stats: BatchStats | None = None, on_reject=None) -> Iterator[FrameResult]:
    """Decompose states in order. A bad state is reported (``on_reject``) and skipped; the next
    frame is flagged STATUS_AFTER_GAP. Time must increase strictly."""
    last_t = -np.inf
    gap = False
    t0 = time.perf_counter()
    for i, st in enumerate(states):
        try:
            if not st.time > last_t:
                raise StateError(f"time: {st.time:.6f} s does not increase (previous {last_t:.6f} s)")
            r = decomposer.decompose(st, status=1 if gap else 0)
        except StateError as e:
            gap = True
            if stats is not None:
                stats.rejected.append(Rejected(i, float(st.time), str(e)))
            if on_reject is not None:
                on_reject(i, st, e)
            continue
        gap = False
        last_t = st.time
        if stats is not None:
            stats.add(r)
        yield r
    if stats is not None:
        stats.seconds = time.perf_counter() - t0


def csv_rows(r: FrameResult) -> Iterator[tuple]:
    """Tidy rows of one frame: each contributor, then ``total`` and ``measured``."""
    L = r.layout
    t = f"{r.time:.6f}"
    for i in range(len(L.names)):
        yield (t, L.names[i], L.kinds[i], L.groups[i], L.sides[i], _f(r.fz_right[i]),
               _f(r.fz_left[i]), _f(r.fz_total[i]), _f(r.com_az[i]))
    tot = r.total
    m = r.measured
    yield (t, "total", "total", "TOTAL", "", _f(tot[0]), _f(tot[1]), _f(tot[2]),
           _f(r.com_az.sum()))
    yield (t, "measured", "measured", "MEASURED", "", _f(m[0]), _f(m[1]), _f(m[2]),
           _f(m[2] / r.mass - r.g))


def _f(x: float) -> str:
    return f"{x:.6g}"


class CsvWriter:
    def __init__(self, path):
        self.path = str(path)
        self.fh = sys.stdout if self.path == "-" else open(self.path, "w", newline="")
        self.w = csv.writer(self.fh)
        self.w.writerow(CSV_COLUMNS)

    def write(self, r: FrameResult):
        self.w.writerows(csv_rows(r))

    def close(self):
        if self.fh is not sys.stdout:
            self.fh.close()


def write_support(results: Iterable[FrameResult], out, csv: "CsvWriter | None" = None,
                  each=None) -> None:
    """Write results to an open bag.BagWriter: /gait_support/layout whenever the layout changes,
    /gait_support/support per frame (log and publish time: the state's stamp, else its time);
    and to ``csv``; ``each(result)`` after every frame."""
    from .messages import contributions_to_fields, layout_to_fields
    from .topics import LAYOUT, SUPPORT
    out.add_topic(LAYOUT)
    out.add_topic(SUPPORT)
    layout_written = None
    for r in results:
        t_ns = r.stamp_ns if r.stamp_ns is not None else int(round(r.time * 1e9))
        if layout_written != r.layout.layout_id:
            out.write(LAYOUT, layout_to_fields(r.layout, t_ns), t_ns, t_ns)
            layout_written = r.layout.layout_id
        out.write(SUPPORT, contributions_to_fields(r, t_ns), t_ns, t_ns)
        if csv is not None:
            csv.write(r)
        if each is not None:
            each(r)
