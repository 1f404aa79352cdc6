"""Batch decomposition of a stream of gait states, and the tidy CSV of the results (no ROS).

:func:`decompose_bag` is ``gait-support decompose`` on one bag: read the states, decompose them,
write the support bag (and the CSV), streaming (memory does not grow with the bag). With
``processes`` > 1 the frames are cut into contiguous blocks that worker processes decode,
decompose and encode; the parent reads the bag, hands the blocks out (a bounded number in
flight) and writes their results in order. The output is the serial run's, byte for byte: each
block starts from the state the stream carries from frame to frame (:class:`Carry`: the last
accepted time, whether the previous state was dropped, and the gait-event detector's contact
roles), found by decomposing the block's two preceding states first and checked against the
previous block's end; a block whose start does not match is done again from the right state.
"""
from __future__ import annotations

import csv
import io
import itertools
import math
import os
import sys
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable, Iterable, Iterator

import numpy as np

from .decomposition import Decomposer, FrameResult
from .state import GaitState, StateError

CSV_COLUMNS = ("time_s", "contributor", "kind", "group", "side", "fz_right_N", "fz_left_N",
               "fz_total_N", "com_az_mps2")
BLOCK = 256  # frames per block of the parallel path
WARMUP = 2  # states before a block decomposed to find the state it starts from


@dataclass
class Rejected:
    """A state that could not be decomposed: its index, time and why."""
    index: int
    time: float
    reason: str


#: m: states whose loaded contact points lie farther than this from the model's are reported
CONTACT_OFFSET_WARN = 0.02


@dataclass
class BatchStats:
    frames: int = 0
    rejected: list = field(default_factory=list)
    max_closure_n: float = 0.0
    max_closure_bw: float = 0.0
    seconds: float = 0.0
    redone: int = 0  # parallel: blocks done again from the previous block's end state
    # the largest FrameResult.contact_offset (m; −inf: never checked), its time and point
    contact_offset: float = -math.inf
    contact_offset_at: tuple = ()

    def add(self, r: FrameResult):
        self.frames += 1
        e = closure(r)[6]
        if e > self.max_closure_n:
            self.max_closure_n, self.max_closure_bw = e, e / r.layout.body_weight
        if r.contact_offset > self.contact_offset:  # (NaN, not checked: never)
            self.contact_offset = r.contact_offset
            self.contact_offset_at = (r.time, r.contact_offset_point)

    def merge(self, other: "BatchStats"):
        """Add the stats of the frames that follow (a later block)."""
        self.frames += other.frames
        self.rejected.extend(other.rejected)
        if other.max_closure_n > self.max_closure_n:
            self.max_closure_n, self.max_closure_bw = other.max_closure_n, other.max_closure_bw
        if other.contact_offset > self.contact_offset:
            self.contact_offset, self.contact_offset_at = (other.contact_offset,
                                                           other.contact_offset_at)

    def contact_warning(self, source) -> str | None:
        """A line for the user when the states' contact positions lie off the model's points
        (more than CONTACT_OFFSET_WARN), else None."""
        if not self.contact_offset > CONTACT_OFFSET_WARN:
            return None
        t, name = self.contact_offset_at
        return (f"{source}: contact_positions: point {name} lies {100 * self.contact_offset:.1f} "
                f"cm from the model's at t = {t:.4f} s — the states were made with other contact "
                "points than the model's (decompose with the contacts file they were made with: "
                "--contacts)")


@dataclass
class Carry:
    """What the stream carries from one state to the next: the last accepted time, whether the
    previous state was dropped (the next frame is flagged STATUS_AFTER_GAP) and the gait-event
    detector's contact roles per foot."""
    last_t: float = -math.inf
    gap: bool = False
    roles: dict | None = None

    def apply(self, decomposer: Decomposer) -> None:
        if self.roles is None:
            decomposer.events.reset()
        else:
            decomposer.events.prev = dict(self.roles)

    @classmethod
    def of(cls, last_t: float, gap: bool, decomposer: Decomposer) -> "Carry":
        return cls(last_t, gap, dict(decomposer.events.prev))

    def same(self, other: "Carry") -> bool:
        mine = self.roles if self.roles is not None else {"r": frozenset(), "l": frozenset()}
        theirs = other.roles if other.roles is not None else {"r": frozenset(), "l": frozenset()}
        return self.last_t == other.last_t and self.gap == other.gap and mine == theirs


def decompose_stream(states: Iterable[GaitState], decomposer: Decomposer,
                     stats: BatchStats | None = None, on_reject=None, *, start_index: int = 0,
                     carry: Carry | None = None, carry_out: list | None = None
                     ) -> Iterator[FrameResult]:
    """Decompose states in order. A bad state is reported (``on_reject``) and skipped; the next
    frame is flagged STATUS_AFTER_GAP. Time must increase strictly.

    ``start_index``: index of the first state (rejections are numbered from it); ``carry``: start
    from this state of the stream (a block of a longer stream), else from the beginning;
    ``carry_out``: a list that gets the stream's :class:`Carry` at the end."""
    last_t, gap = -np.inf, False
    if carry is not None:
        last_t, gap = carry.last_t, carry.gap
        carry.apply(decomposer)
    t0 = time.perf_counter()
    for i, st in enumerate(states, start_index):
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
    if carry_out is not None:
        carry_out.append(Carry.of(last_t, gap, decomposer))


# ------------------------------------------------------------------------------------------------
# Per-frame output: the SupportContributions fields and the CSV rows
# ------------------------------------------------------------------------------------------------
_LAYOUT_IDS: dict = {}


def layout_id(layout) -> int:
    """``layout.layout_id`` (a CRC-32 of every name, ~3 µs), computed once per Layout object."""
    hit = _LAYOUT_IDS.get(id(layout))
    if hit is not None and hit[0] is layout:
        return hit[1]
    if len(_LAYOUT_IDS) > 64:
        _LAYOUT_IDS.clear()
    lid = int(layout.layout_id)
    _LAYOUT_IDS[id(layout)] = (layout, lid)  # the Layout kept: its id is not reused meanwhile
    return lid


_LAST_CLOSURE: list = [None]  # (frame, its closure), one tuple: the stats and the writer ask in turn


def closure(r: FrameResult) -> tuple:
    """(Σ right, Σ left, Σ total, measured right, left, total, closure error) of a frame, as
    Python floats: FrameResult.total, .measured and .closure_error without the small arrays."""
    hit = _LAST_CLOSURE[0]  # (read once: threads may share the cache)
    if hit is not None and hit[0] is r:
        return hit[1]
    tr, tl, tt = float(r.fz_right.sum()), float(r.fz_left.sum()), float(r.fz_total.sum())
    mr = float(r.measured_right[2])
    ml = float(r.measured_left[2])
    mt = mr + ml
    d0, d1, d2 = abs(tr - mr), abs(tl - ml), abs(tt - mt)
    if d0 != d0 or d1 != d1 or d2 != d2:  # NaN: numpy's, bit for bit
        err = float(np.max(np.abs(r.total - r.measured)))
    else:
        err = max(d0, d1, d2)
    out = tr, tl, tt, mr, ml, mt, err
    _LAST_CLOSURE[0] = (r, out)
    return out


def support_fields(r: FrameResult, stamp_ns: int) -> dict:
    """messages.contributions_to_fields without its copies: the same values (numpy arrays stay
    numpy; gait_support.cdr encodes them to the same bytes)."""
    tr, tl, tt, mr, ml, mt, err = closure(r)
    bw = r.layout.body_weight
    ns = int(stamp_ns or 0)
    return {
        "header": {"stamp": {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000},
                   "frame_id": "ground"},
        "trial_time": float(r.time),
        "layout_id": layout_id(r.layout),
        "fz_right": r.fz_right,
        "fz_left": r.fz_left,
        "fz_total": r.fz_total,
        "com_az": r.com_az,
        "fz_per_newton": r.fz_per_newton,
        "total_fz_right": tr,
        "total_fz_left": tl,
        "total_fz_total": tt,
        "measured_fz_right": mr,
        "measured_fz_left": ml,
        "measured_fz_total": mt,
        "closure_error": err,
        "closure_error_bw": err / bw if bw and math.isfinite(bw) else float("nan"),
        "enforced_points": r.enforced_points,
        "events": r.events,
        "status": int(r.status),
    }


def _log_time(r: FrameResult) -> int:
    return r.stamp_ns if r.stamp_ns is not None else int(round(r.time * 1e9))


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


_TIME_MARK = "\x00T"


class _CsvTemplate:
    """The CSV text of a frame in one ``%`` formatting: the layout's fixed columns are written
    (quoted as csv would) once; the same text as csv.writer on :func:`csv_rows`."""

    def __init__(self, layout):
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\x01")
        rows = list(zip(layout.names, layout.kinds, layout.groups, layout.sides))
        rows += [("total", "total", "TOTAL", ""), ("measured", "measured", "MEASURED", "")]
        w.writerows(rows)
        prefixes = buf.getvalue().split("\x01")[:-1]
        self.ok = not any("\x00" in p for p in prefixes)
        self.text = "".join(f"{_TIME_MARK},{p.replace('%', '%%')},%.6g,%.6g,%.6g,%.6g\r\n"
                            for p in prefixes)

    def format(self, r: FrameResult) -> str:
        vals = np.column_stack((r.fz_right, r.fz_left, r.fz_total, r.com_az)).ravel().tolist()
        tr, tl, tt, mr, ml, mt, _ = closure(r)
        vals += [tr, tl, tt, r.com_az.sum(), mr, ml, mt, mt / r.mass - r.g]
        return self.text.replace(_TIME_MARK, f"{r.time:.6f}") % tuple(vals)


class CsvFormat:
    """The CSV rows of frames as text (a template per layout)."""

    def __init__(self):
        self._templates: dict = {}

    def text(self, r: FrameResult) -> str:
        """The CSV rows of a frame as text."""
        lid = layout_id(r.layout)
        tpl = self._templates.get(lid)
        if tpl is None:
            if len(self._templates) > 16:
                self._templates.clear()
            tpl = self._templates[lid] = _CsvTemplate(r.layout)
        if not tpl.ok:
            buf = io.StringIO()
            csv.writer(buf).writerows(csv_rows(r))
            return buf.getvalue()
        return tpl.format(r)


class CsvWriter:
    def __init__(self, path):
        self.path = str(path)
        self.fh = sys.stdout if self.path == "-" else open(self.path, "w", newline="")
        self.w = csv.writer(self.fh)
        self.w.writerow(CSV_COLUMNS)
        self.format = CsvFormat()

    def write(self, r: FrameResult):
        self.fh.write(self.format.text(r))

    def write_text(self, text: str):
        self.fh.write(text)

    def close(self):
        if self.fh is not sys.stdout:
            self.fh.close()
        else:
            self.fh.flush()


def write_support(results: Iterable[FrameResult], out, csv: "CsvWriter | None" = None,
                  each=None) -> None:
    """Write results to an open bag.BagWriter: /gait_support/layout whenever the layout changes,
    /gait_support/support per frame (log and publish time: the state's stamp, else its time);
    and to ``csv``; ``each(result)`` after every frame."""
    from .messages import layout_to_fields
    from .topics import LAYOUT, SUPPORT
    out.add_topic(LAYOUT)
    out.add_topic(SUPPORT)
    layout_written = None
    for r in results:
        t_ns = _log_time(r)
        lid = layout_id(r.layout)
        if layout_written != lid:
            out.write(LAYOUT, layout_to_fields(r.layout, t_ns), t_ns, t_ns)
            layout_written = lid
        out.write(SUPPORT, support_fields(r, t_ns), t_ns, t_ns)
        if csv is not None:
            csv.write(r)
        if each is not None:
            each(r)


# ------------------------------------------------------------------------------------------------
# One bag, end to end: serial or on worker processes
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Options:
    """What the decomposition of a bag depends on besides its states."""
    model: str = "default"
    actuators: str | None = None
    contacts: str | None = None  # a contacts file (model.read_contacts)
    threshold_bw: float = 0.01
    regularization: float = 0.0
    contact_model: str = "points"

    def decomposer(self) -> Decomposer:
        from .multi import get_model
        return Decomposer(get_model(self.model, self.actuators, self.contacts),
                          threshold_bw=self.threshold_bw,
                          regularization=self.regularization, contact_model=self.contact_model)


def cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def decompose_bag(input_path, output_path, options: Options | None = None, *, csv_path=None,
                  processes: int = 1, block: int = BLOCK, on_reject: Callable | None = None,
                  on_frames: Callable[[int], None] | None = None) -> BatchStats:
    """``gait-support decompose INPUT -o OUTPUT [--csv CSV]``: every GaitState of the input's
    /gait_support/state decomposed into /gait_support/layout + /gait_support/support of the
    output (and the tidy CSV). ``processes``: worker processes (1: in this process; 0: one per
    core). ``on_reject(Rejected)`` per dropped state, ``on_frames(k)`` after k frames are written.
    Returns the stats (frames, rejected, largest closure error, seconds)."""
    options = options or Options()
    n = cores() if not processes or processes < 0 else int(processes)
    t0 = time.perf_counter()
    if n <= 1:
        stats = _serial(input_path, output_path, options, csv_path, on_reject, on_frames)
    else:
        stats = _parallel(input_path, output_path, options, csv_path, n, max(1, int(block)),
                          on_reject, on_frames)
    stats.seconds = time.perf_counter() - t0
    return stats


def _serial(input_path, output_path, options, csv_path, on_reject, on_frames) -> BatchStats:
    from . import bag
    dec = options.decomposer()
    stats = BatchStats()
    rej = None
    if on_reject is not None:
        def rej(i, st, e):
            on_reject(Rejected(i, float(st.time), str(e)))
    each = None
    if on_frames is not None:
        def each(r):
            on_frames(1)
    out = bag.BagWriter(output_path)
    csvw = CsvWriter(csv_path) if csv_path else None
    try:
        with bag.BagReader(input_path) as reader:
            write_support(decompose_stream(reader.states(), dec, stats, rej), out, csvw, each)
    finally:
        out.close()
        if csvw:
            csvw.close()
    return stats


class WorkerDied(RuntimeError):
    """A worker process of the parallel run ended without returning its block."""


# -- worker side ---------------------------------------------------------------------------------
_WORKER: dict = {}


def _worker_init(options: Options, path: str, with_csv: bool, output: str):
    import signal
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C: the parent stops the workers
    _WORKER.clear()
    _WORKER["output"] = output
    try:
        _worker_setup(options, path, with_csv)
    except Exception as e:  # noqa: BLE001  raised by the first block, with its message
        _WORKER["error"] = e


def _worker_setup(options: Options, path: str, with_csv: bool):
    from . import cdr
    from .messages import schema_text
    from .topics import SUPPORT_CONTRIBUTIONS
    _WORKER["dec"] = options.decomposer()
    _WORKER["decoders"] = {}
    _WORKER["support"] = cdr.codec(SUPPORT_CONTRIBUTIONS, schema_text(SUPPORT_CONTRIBUTIONS))
    _WORKER["path"] = path
    _WORKER["csv"] = CsvFormat() if with_csv else None


def _decoded_states(raws, times, schema):
    """GaitStates of raw messages of one schema (name, text), as BagReader.states gives them."""
    from . import bag
    from .topics import STATE
    decode = _WORKER["decoders"].get(schema)
    if decode is None:
        fast = bag._fast_codec(*schema)
        slow = bag._LazyMcapDecoder(*schema)
        decode = slow if fast is None else bag._FastDecoder(fast, slow)
        if len(_WORKER["decoders"]) > 8:
            _WORKER["decoders"].clear()
        _WORKER["decoders"][schema] = decode
    for data, t in zip(raws, times):
        try:
            msg = decode(data)
        except Exception as e:  # noqa: BLE001  as BagReader.states says it
            raise bag.BagError(f"{_WORKER['path']}: cannot decode a {schema[0]} on "
                               f"{STATE} at log time {t}: {e}") from None
        yield bag.gait_state(msg)


def _work_block(first: int, warm: tuple | None, raws: list, times: list, schema: tuple,
                carry: Carry | None) -> dict:
    """Decode, decompose and encode one block (raw states, their log times, their schema).
    ``warm`` (raw states, log times, schema) precede the block: decomposed first (outputs
    dropped) to find the stream's state at the block's start, unless ``carry`` gives it."""
    if "error" in _WORKER:
        raise _WORKER["error"]
    from . import bag, cdr
    from .topics import SUPPORT, SUPPORT_CONTRIBUTIONS
    dec = _WORKER["dec"]
    entry = carry
    if carry is None:
        got: list = []
        try:
            for _ in decompose_stream(_decoded_states(*warm), dec, None, carry=Carry(),
                                      carry_out=got):
                pass
            entry = got[0]
        except Exception:  # noqa: BLE001  a bad state before the block: its own block says it
            entry = Carry(math.nan)
    stats = BatchStats()
    out_t, out_b, out_l, layouts = [], [], [], {}
    enc = _WORKER["support"].encode
    csvw = _WORKER["csv"]
    texts = []
    exit_: list = []
    error = None
    try:
        for r in decompose_stream(_decoded_states(raws, times, schema), dec, stats,
                                  start_index=first, carry=entry, carry_out=exit_):
            t_ns = _log_time(r)
            lid = layout_id(r.layout)
            if lid not in layouts:
                layouts[lid] = r.layout
            try:
                data = enc(support_fields(r, t_ns))
            except cdr.CdrError as e:  # as BagWriter.encode says it
                raise bag.BagError(f"{_WORKER['output']}: cannot encode a "
                                   f"{SUPPORT_CONTRIBUTIONS} for {SUPPORT}: {e}") from None
            out_t.append(t_ns)
            out_l.append(lid)
            out_b.append(data)
            if csvw is not None:
                texts.append(csvw.text(r))
    except bag.BagError as e:  # a message that cannot be read: the frames before it count
        error = e
    stats.seconds = 0.0
    return {"entry": entry, "exit": exit_[0] if exit_ else None, "stats": stats, "t": out_t,
            "data": out_b, "layout_ids": out_l, "layouts": layouts, "csv": "".join(texts),
            "error": error}


# -- parent side ---------------------------------------------------------------------------------
class _InProcess:
    """The executor's one call, run here (a bag of one block)."""

    class _Done:
        def __init__(self, value):
            self.value = value

        def result(self):
            return self.value

    def __init__(self, init):
        _WORKER.clear()
        _WORKER["output"] = init[3]
        _worker_setup(*init[:3])

    def submit(self, fn, *args):
        return self._Done(fn(*args))

    def shutdown(self, wait=True, cancel_futures=False):
        pass


def _parallel(input_path, output_path, options, csv_path, n, block, on_reject,
              on_frames) -> BatchStats:
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    from . import bag
    from .messages import layout_to_fields
    from .topics import LAYOUT, SUPPORT

    from .multi import get_model

    stats = BatchStats()
    get_model(options.model, options.actuators, options.contacts)  # errors before the workers; forked, they share it
    runner = reader = None
    # opened in the serial run's order (the same files when the input cannot be read)
    out = bag.BagWriter(output_path)
    csvw = None
    try:
        csvw = CsvWriter(csv_path) if csv_path else None
        reader = bag.BagReader(input_path)
        out.add_topic(LAYOUT)
        out.add_topic(SUPPORT)
        msgs = reader.raw_state_messages()
        first = next(msgs, None)
        if first is None:
            return stats
        init = (options, str(reader.path), csv_path is not None, str(out.path))
        schemas: dict = {}

        def schema_of(m) -> tuple:
            s = schemas.get(m.channel_id)
            if s is None:
                sch = reader.schemas[reader.channels[m.channel_id].schema_id]
                s = schemas[m.channel_id] = (sch.name, sch.data.decode())
            return s
        state = {"carry": Carry(), "layout": None}
        pending: deque = deque()

        def died(idx):
            return WorkerDied(f"{input_path}: a worker process died (killed, or out of "
                              f"memory?) in the block from state {idx}; the output holds "
                              f"the {stats.frames} frames before it")

        def finish(item):
            idx, raws, times, schema, ar = item
            try:
                res = ar.result()
                if idx and not res["entry"].same(state["carry"]):
                    # the block did not start where the previous one ended: redo it from there
                    res = runner.submit(_work_block, idx, None, raws, times, schema,
                                        state["carry"]).result()
                    stats.redone += 1
            except BrokenProcessPool:
                raise died(idx) from None
            state["carry"] = res["exit"]
            layouts = res["layouts"]
            for t_ns, lid, data in zip(res["t"], res["layout_ids"], res["data"]):
                if state["layout"] != lid:
                    out.write(LAYOUT, layout_to_fields(layouts[lid], t_ns), t_ns, t_ns)
                    state["layout"] = lid
                out.write(SUPPORT, data, t_ns, t_ns)
            if csvw is not None and res["csv"]:
                csvw.write_text(res["csv"])
            s = res["stats"]
            stats.merge(s)
            if on_reject is not None:
                for rj in s.rejected:
                    on_reject(rj)
            if on_frames is not None and s.frames:
                on_frames(s.frames)
            if res["error"] is not None:
                raise res["error"]

        read_error: list = []

        def blocks():
            """(first index, raw states, log times, schema): contiguous, one schema each. A bag
            that cannot be read further: the states before that point, then the error is kept
            (raised once they are written, as the serial run does)."""
            idx, raws, times, schema = 0, [first.data], [first.log_time_ns], schema_of(first)
            try:
                for m in msgs:
                    s = schema_of(m)
                    if len(raws) == block or s != schema:
                        yield idx, raws, times, schema
                        idx += len(raws)
                        raws, times, schema = [], [], s
                    raws.append(m.data)
                    times.append(m.log_time_ns)
            except bag.BagError as e:
                read_error.append(e)
            if raws:
                yield idx, raws, times, schema

        it = blocks()
        head = [next(it)]
        head += [b for b in [next(it, None)] if b is not None]
        if len(head) == 1:  # one block: in this process (no worker start-up for a short bag)
            runner = _InProcess(init)
        else:
            # not multiprocessing.Pool: its terminate() can kill a worker that holds the result
            # queue's lock and then wait for that lock forever; the executor is shut down by
            # letting the running blocks finish, and a worker that dies breaks it with an error
            methods = mp.get_all_start_methods()
            ctx = mp.get_context("fork" if "fork" in methods else "spawn")
            runner = ProcessPoolExecutor(n, mp_context=ctx, initializer=_worker_init,
                                         initargs=init)
        prev = None
        for idx, raws, times, schema in itertools.chain(head, it):
            warm = None if prev is None else (prev[0][-WARMUP:], prev[1][-WARMUP:], prev[2])
            carry = Carry() if idx == 0 else None
            try:
                ar = runner.submit(_work_block, idx, warm, raws, times, schema, carry)
            except BrokenProcessPool:
                # a worker died before this block was handed out: the blocks before it are
                # written (the first lost one raises, naming itself), else this one is named
                while pending:
                    finish(pending.popleft())
                raise died(idx) from None
            pending.append((idx, raws, times, schema, ar))
            prev = (raws, times, schema)
            while len(pending) > 2 * n:
                finish(pending.popleft())
        while pending:
            finish(pending.popleft())
        if read_error:
            raise read_error[0]
        return stats
    finally:
        if runner is not None:  # the blocks not started are dropped, the running ones finish
            runner.shutdown(wait=True, cancel_futures=True)
        if reader is not None:
            reader.close()
        out.close()
        if csvw is not None:
            csvw.close()
