"""Many trials: ``gait-support decompose`` on several inputs, in parallel on a Dask cluster.

A batch is several input files, a folder (its ``*.mcap``, less the ``*.support.mcap`` outputs) or a
glob. Each trial runs on a ``dask.distributed`` worker: on this machine by default (a LocalCluster of
worker processes, one thread each, one per core, everything bound to 127.0.0.1, no dashboard), or
on an existing cluster given by its scheduler's address (``--scheduler tcp://host:8786``; the
workers then need gait_support installed, and the inputs and the output folder at the same paths:
a shared file system).

Per trial, in the output folder: ``<stem>.support.mcap`` (what the single-input command writes),
optionally ``<stem>.csv`` (in the ``--csv`` folder), and the sidecar ``<stem>.done.json``, written
last. The outputs are written under ``.partial/`` and moved into place when whole, so a trial cut
short leaves no output that looks complete. The sidecar records the input's size and mtime, the
parameters, the outputs' sizes and the trial's summary row; a re-run skips a trial whose sidecar
matches all of them (and whose outputs are newer than its input); ``--force`` redoes every trial.

The summary table has one row per trial (:data:`COLUMNS`): CSV, or Parquet if its path ends with
``.parquet``. A trial that fails (no such file, not an MCAP, no GaitState messages, every state
rejected, a worker that died) gets status ``failed`` and its one-line error; the other trials go on.
A truncated or partly corrupt input is decomposed as far as it can be read (as the single-input
command does) and gets status ``partial`` with the read problem as its error.

The model is built once per worker process, not once per trial: :func:`get_model` caches it by its
spec (for an .osim file: path, size and mtime). Progress for the whole batch (trials done / total,
frames per second) goes to stderr; workers report frame counts through Dask's event topics.

Nothing here imports dask at import time: the single-input command does not pay for it.
"""
from __future__ import annotations

import csv
import glob
import json
import logging
import math
import os
import sys
import threading
import time
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable

from . import __version__
from .errors import InputError
from .summary import MAJOR, PHASES

log = logging.getLogger("gait_support.multi")

OUT_SUFFIX = ".support.mcap"
DONE_SUFFIX = ".done.json"
PARTIAL_DIR = ".partial"
SIDECAR_VERSION = 1
PROGRESS_TOPIC = "gait_support.progress"
FEET = ("right", "left")

BASE_COLUMNS = ("input", "status", "frames", "rejected", "max_closure_N", "max_closure_BW",
                "seconds")
PEAK_COLUMNS = tuple(f"peak_{foot}_{g}_{ph}_N" for foot in FEET for g in MAJOR for ph in PHASES)
TAIL_COLUMNS = ("error", "note", "reused", "output", "worker")
COLUMNS = BASE_COLUMNS + PEAK_COLUMNS + TAIL_COLUMNS
_INT_COLUMNS = ("frames", "rejected")
_STR_COLUMNS = ("input", "status", "error", "note", "output", "worker")


class BatchError(InputError):
    """A batch cannot start (bad inputs, output folder, scheduler): one line, exit 2."""


class TrialError(InputError):
    """One trial failed; the message is one line and names the input."""


# ------------------------------------------------------------------------------------------------
# Command line
# ------------------------------------------------------------------------------------------------
def add_batch_arguments(p) -> None:
    """The batch options of ``decompose`` (cli.build_parser calls this)."""
    g = p.add_argument_group("several inputs (a batch, in parallel with dask.distributed)")
    g.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="run on an existing Dask cluster, e.g. tcp://host:8786 (default: a local "
                   "cluster of worker processes on 127.0.0.1, one per core)")
    g.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local cluster: number of worker processes (default: one per core)")
    g.add_argument("--summary", default=None, metavar="PATH",
                   help="summary table, one row per trial: .csv or .parquet "
                   "(default: OUTPUT/summary.csv)")
    g.add_argument("--force", action="store_true",
                   help="redo every trial, also those whose outputs are complete and up to date")


_BATCH_OPTIONS = ("scheduler", "workers", "summary", "force")


def wants_batch(a) -> bool:
    """Several inputs, a folder, a glob, or a batch option: the batch path. One existing file (or
    one path that is not a pattern) with no batch option: today's single-input command."""
    inputs = list(a.input) if isinstance(a.input, (list, tuple)) else [a.input]
    if len(inputs) != 1:
        return True
    x = inputs[0]
    if Path(x).is_dir() or (glob.has_magic(x) and not Path(x).exists()):
        return True
    return any(getattr(a, k, None) for k in _BATCH_OPTIONS)


def expand_inputs(args) -> list[str]:
    """Input paths, in order, without repeats: a folder gives its ``*.mcap`` (sorted, not
    ``*.support.mcap``), a pattern its matching files (sorted; ``**`` recurses), a path itself
    (a missing file becomes a failed trial)."""
    out, seen = [], set()

    def add(p: str):
        k = os.path.realpath(p)
        if k not in seen:
            seen.add(k)
            out.append(p)

    for x in args:
        x = str(x)
        if Path(x).is_dir():
            found = sorted(str(p) for p in Path(x).glob("*.mcap")
                           if p.is_file() and not p.name.endswith(OUT_SUFFIX))
            if not found:
                raise BatchError(f"{x}: folder has no .mcap files")
            for p in found:
                add(p)
        elif glob.has_magic(x) and not Path(x).exists():
            found = sorted(p for p in glob.glob(x, recursive=True) if Path(p).is_file())
            if not found:
                raise BatchError(f"{x}: no file matches")
            for p in found:
                add(p)
        else:
            add(x)
    return out


def cmd_decompose_many(a) -> int:
    """``gait-support decompose`` with several inputs (the branch cli.cmd_decompose takes)."""
    params = Params(model=a.model, actuators=getattr(a, "actuators", None),
                    contacts=getattr(a, "contacts", None),
                    threshold_bw=a.threshold_bw, regularization=a.regularization,
                    contact_model=a.contact_model)
    res = run_batch(a.input, a.output, params, csv_dir=a.csv, summary=a.summary, force=a.force,
                    scheduler=a.scheduler, workers=a.workers)
    print(res.describe())
    return 1 if res.failed else 0


# ------------------------------------------------------------------------------------------------
# Trials
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Params:
    """What a trial's result depends on besides its input."""
    model: str = "default"
    actuators: str | None = None  # an .osim model's CMC actuators (residuals, reserves)
    contacts: str | None = None  # a contacts file (model.read_contacts)
    threshold_bw: float = 0.01
    regularization: float = 0.0
    contact_model: str = "points"

    def key(self) -> dict:
        """The parameters as the sidecar records them (an .osim model also by size and mtime)."""
        d = asdict(self)
        d["gait_support"] = __version__
        d["model_file"] = list(_model_key(self.model)[1:])
        if self.contacts:
            d["contacts_file"] = list(_model_key(self.contacts)[1:])
        return json.loads(json.dumps(d))  # as it reads back from the sidecar


@dataclass(frozen=True)
class Trial:
    input: str  # as given (the summary's input column)
    path: str  # absolute
    stem: str
    mcap: str  # absolute output paths
    done: str
    csv: str | None = None


def plan(inputs: list[str], out_dir, csv_dir=None) -> list[Trial]:
    """A Trial per input; names come from the input's stem, which must be unique."""
    out_dir = Path(out_dir).absolute()
    csv_dir = Path(csv_dir).absolute() if csv_dir else None
    trials, by_stem = [], {}
    for x in inputs:
        p = Path(x)
        stem = p.name[:-len(".mcap")] if p.name.endswith(".mcap") else p.name
        if stem in by_stem:
            raise BatchError(f"{by_stem[stem]} and {x}: same name {stem!r}, so the same outputs "
                             f"({stem}{OUT_SUFFIX}); rename one or run them separately")
        by_stem[stem] = x
        trials.append(Trial(input=x, path=str(p.absolute()), stem=stem,
                            mcap=str(out_dir / f"{stem}{OUT_SUFFIX}"),
                            done=str(out_dir / f"{stem}{DONE_SUFFIX}"),
                            csv=str(csv_dir / f"{stem}.csv") if csv_dir else None))
    return trials


def empty_row(trial: Trial) -> dict:
    row = {c: math.nan for c in COLUMNS}
    row.update(input=trial.input, status="", frames=0, rejected=0, error="", note="",
               reused=False, output=trial.mcap, worker="")
    return row


def completed_row(trial: Trial, params: Params) -> dict | None:
    """The summary row of a previous run of this trial if its outputs are complete and up to date
    (sidecar present and matching the input, the parameters and the outputs); else None."""
    try:
        side = json.loads(Path(trial.done).read_text())
        st = os.stat(trial.path)
    except (OSError, ValueError):
        return None
    try:
        if side.get("version") != SIDECAR_VERSION or side.get("params") != params.key():
            return None
        if side["input"] != {"path": trial.path, "size": st.st_size, "mtime_ns": st.st_mtime_ns}:
            return None
        wanted = [trial.mcap] + ([trial.csv] if trial.csv else [])
        outs = side["outputs"]
        for path in wanted:
            rec = outs.get(path)
            if rec is None:
                return None
            o = os.stat(path)
            if o.st_size != rec["size"] or o.st_mtime_ns < st.st_mtime_ns:
                return None
        row = dict(side["row"])
    except (OSError, KeyError, TypeError, AttributeError):
        return None
    if set(row) != set(COLUMNS):
        return None
    for c in COLUMNS:
        if row[c] is None and c not in _STR_COLUMNS:
            row[c] = math.nan
    row["input"] = trial.input
    row["reused"] = True
    return row


def _write_sidecar(trial: Trial, params: Params, st: os.stat_result, row: dict) -> None:
    outs = {}
    for path in [trial.mcap] + ([trial.csv] if trial.csv else []):
        o = os.stat(path)
        outs[path] = {"size": o.st_size, "mtime_ns": o.st_mtime_ns}
    rejected = row.pop("_rejected", [])
    side = {"version": SIDECAR_VERSION, "params": params.key(),
            "input": {"path": trial.path, "size": st.st_size, "mtime_ns": st.st_mtime_ns},
            "outputs": outs, "row": {k: _json_safe(v) for k, v in row.items()},
            "rejected": rejected}
    tmp = Path(trial.done).with_name(Path(trial.done).name + ".tmp")
    tmp.write_text(json.dumps(side, indent=1, allow_nan=True))
    os.replace(tmp, trial.done)


def _json_safe(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None if math.isnan(v) else v
    return v


def _unlink(*paths) -> None:
    for p in paths:
        if p:
            try:
                os.unlink(p)
            except FileNotFoundError:
                pass


def _partial(path: str, tag: str) -> str:
    """Where this attempt writes ``path`` until it is whole: ``.partial/<tag>/`` beside it (a
    folder per attempt: a trial still running from an interrupted batch never shares it)."""
    p = Path(path)
    d = p.parent / PARTIAL_DIR / tag
    for attempt in range(5):  # the client may remove an empty .partial at the end of a batch
        try:
            d.mkdir(parents=True, exist_ok=True)
            break
        except FileNotFoundError:
            if attempt == 4:
                raise
    return str(d / p.name)


def _drop_partial(*paths) -> None:
    """Remove an attempt's files and its folder (not .partial itself: other trials use it)."""
    for p in paths:
        if p:
            _unlink(p)
            try:
                Path(p).parent.rmdir()
            except OSError:
                pass


def _one_line(e: BaseException, trial: Trial) -> str:
    msg = " ".join(str(e).split()) or type(e).__name__
    if not isinstance(e, InputError) and "BagError" != type(e).__name__:
        msg = f"{type(e).__name__}: {msg}"
    if trial.input not in msg and trial.path not in msg:
        msg = f"{trial.input}: {msg}"
    return msg[:500]


def run_trial(trial: Trial, params: Params, fn: Callable | None = None) -> dict:
    """One trial on a worker: drop the old outputs and sidecar, run ``fn`` into ``.partial/``,
    move the outputs into place, write the sidecar. Never raises: a failure is a row with status
    ``failed`` and the error. ``fn(trial, params, mcap_path, csv_path, progress)`` returns the row's
    values (default: :func:`decompose_trial`)."""
    fn = fn or decompose_trial
    t0 = time.perf_counter()
    row = empty_row(trial)
    row["worker"] = _worker_address()
    pm = pc = None
    try:
        try:
            st = os.stat(trial.path)
        except FileNotFoundError:
            raise TrialError(f"{trial.input}: no such file") from None
        if not os.path.isfile(trial.path):
            raise TrialError(f"{trial.input}: not a file")
        _unlink(trial.done, trial.mcap, trial.csv)
        tag = f"{trial.stem}-{os.getpid()}-{os.urandom(4).hex()}"
        pm = _partial(trial.mcap, tag)
        pc = _partial(trial.csv, tag) if trial.csv else None
        res = fn(trial, params, pm, pc, _Reporter(trial.input))
        row.update(res)
        if not row["status"]:
            row["status"] = "done"
        row["seconds"] = time.perf_counter() - t0
        os.replace(pm, trial.mcap)
        if pc:
            os.replace(pc, trial.csv)
        _drop_partial(pm, pc)
        pm = pc = None
        _write_sidecar(trial, params, st, row)
    except Exception as e:  # noqa: BLE001  every failure of one trial is that trial's row
        row = empty_row(trial)
        row.update(status="failed", error=_one_line(e, trial), output="",
                   worker=_worker_address(), seconds=time.perf_counter() - t0)
        _drop_partial(pm, pc)
        _unlink(trial.mcap, trial.csv, trial.done)
    row.pop("_rejected", None)
    return row


# ------------------------------------------------------------------------------------------------
# The per-trial work: the single-input command's loop, plus the summary row
# ------------------------------------------------------------------------------------------------
_MODELS: dict = {}
_MODEL_LOCK = threading.Lock()
MODEL_BUILDS = 0  # how many models this process has built (tests read it on each worker)


def _model_key(spec: str) -> tuple:
    if spec in ("default", "", None):
        return ("default",)
    p = os.path.abspath(spec)
    try:
        st = os.stat(p)
        return (p, st.st_size, st.st_mtime_ns)
    except OSError:
        return (p,)


def get_model(spec: str, actuators: str | None = None, contacts: str | None = None):
    """The model of ``spec``, built once per process (per worker) and kept."""
    global MODEL_BUILDS
    key = (_model_key(spec), actuators, _model_key(contacts) if contacts else None)
    with _MODEL_LOCK:
        m = _MODELS.get(key)
        if m is None:
            from .model import load_model
            m = load_model(spec, actuators, contacts)
            _MODELS[key] = m
            MODEL_BUILDS += 1
    return m


def model_builds() -> int:
    return MODEL_BUILDS


class _Light:
    """What summary.collect needs of a frame (a FrameResult keeps much more)."""
    __slots__ = ("time", "fz_right", "fz_left", "fz_total", "com_az", "fz_per_newton", "measured",
                 "closure_error", "events")

    def __init__(self, r):
        self.time, self.fz_right, self.fz_left, self.fz_total = r.time, r.fz_right, r.fz_left, r.fz_total
        self.com_az, self.fz_per_newton, self.measured = r.com_az, r.fz_per_newton, r.measured
        self.closure_error, self.events = r.closure_error, tuple(r.events)


def peak_columns(series) -> dict:
    """peak_<foot>_<group>_<phase>_N from summary.peak_table (NaN where a foot has no stance)."""
    from .summary import peak_table
    out = {c: math.nan for c in PEAK_COLUMNS}
    for r in peak_table(series):
        if r["contributor"] in MAJOR:
            for ph in PHASES:
                out[f"peak_{r['foot']}_{r['contributor']}_{ph}_N"] = float(r[ph])
    return out


def _states(reader, trial: Trial):
    """GaitStates of /gait_support/state (bag.BagReader.states); a bad bag is this trial's error."""
    from .bag import BagError
    try:
        yield from reader.states()
    except BagError as e:
        raise TrialError(str(e)) from None


def decompose_trial(trial: Trial, params: Params, mcap_path: str, csv_path: str | None,
                    progress: Callable[[int], None]) -> dict:
    """Decompose one input into ``mcap_path`` (and ``csv_path``) exactly as the single-input
    command does (cli.cmd_decompose's loop); return the summary row's values."""
    from . import bag, summary
    from .batch import BatchStats, CsvWriter, decompose_stream, write_support
    from .decomposition import Decomposer
    from .topics import STATE

    model = get_model(params.model, params.actuators, params.contacts)
    dec = Decomposer(model, threshold_bw=params.threshold_bw,
                     regularization=params.regularization, contact_model=params.contact_model)
    stats = BatchStats()
    frames = summary.FirstStances()  # the frames the summary's peaks need (bounded memory)
    quiet = _Quiet(trial.path)  # the reader's warning about a cut input: the row says it
    logging.getLogger("gait_support.bag").addFilter(quiet)
    try:
        with bag.BagReader(trial.path) as reader:
            out = bag.BagWriter(mcap_path)
            csvw = CsvWriter(csv_path) if csv_path else None
            try:
                def each(r):
                    if not frames.done:
                        frames.add(r.layout, _Light(r))
                    progress(1)
                write_support(decompose_stream(_states(reader, trial), dec, stats), out, csvw,
                              each)
            finally:
                out.close()
                if csvw:
                    csvw.close()
            report = reader.report
            topics = sorted({c.topic for c in reader.channels.values()})
    finally:
        logging.getLogger("gait_support.bag").removeFilter(quiet)
    progress(0, final=True)
    cut = ""
    if not report.complete or report.problems:
        cut = " ".join(str(report).split()).removeprefix(f"{report.path}: ")
    if not stats.frames:
        if stats.rejected:
            f = stats.rejected[0]
            raise TrialError(f"{trial.input}: all {len(stats.rejected)} states rejected; first "
                             f"(t={f.time:.4f} s): {f.reason}")
        raise TrialError(f"{trial.input}: no {STATE} messages (topics: "
                         f"{', '.join(topics) or 'none'})" + (f"; {cut}" if cut else ""))
    row = {"status": "partial" if cut else "done",
           "error": f"{trial.input}: input cut short or corrupt: {cut}" if cut else "",
           "frames": stats.frames, "rejected": len(stats.rejected),
           "max_closure_N": stats.max_closure_n, "max_closure_BW": stats.max_closure_bw}
    if stats.rejected:
        f = stats.rejected[0]
        row["note"] = (f"{len(stats.rejected)} states rejected; first: state {f.index} "
                       f"(t={f.time:.4f} s): {f.reason}")[:500]
        row["_rejected"] = [asdict(x) for x in stats.rejected[:1000]]
    warn = stats.contact_warning(trial.input)
    if warn:
        row["note"] = "; ".join(x for x in (row.get("note", ""), warn) if x)[:500]
    row.update(peak_columns(summary.collect(frames.frames)))
    return row


class _Quiet(logging.Filter):
    """Drops log records about one input."""

    def __init__(self, path: str):
        super().__init__()
        self.path = str(path)

    def filter(self, record) -> bool:
        return self.path not in record.getMessage()


# ------------------------------------------------------------------------------------------------
# Progress
# ------------------------------------------------------------------------------------------------
def _worker():
    try:
        from distributed import get_worker
        return get_worker()
    except (ImportError, ValueError):
        return None


def _worker_address() -> str:
    w = _worker()
    return str(w.address) if w is not None else ""


class _Reporter:
    """Per-trial frame counter on a worker: sends the count to the client every 0.5 s."""

    def __init__(self, trial: str, every_s: float = 0.5):
        self.trial, self.n, self.every = trial, 0, every_s
        self.last = time.perf_counter()
        self.worker = _worker()

    def __call__(self, k: int = 1, final: bool = False):
        self.n += k
        now = time.perf_counter()
        if self.worker is not None and (final or now - self.last >= self.every):
            self.last = now
            try:
                self.worker.log_event(PROGRESS_TOPIC, {"trial": self.trial, "frames": self.n})
            except Exception:  # noqa: BLE001  progress is best effort
                pass


class BatchProgress:
    """Whole-batch progress on stderr: trials done / total, frames, frames per second.
    A terminal gets a line rewritten in place; a log gets a line per finished trial."""

    def __init__(self, total: int, reused: int = 0, stream=None, tty: bool | None = None):
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty() if tty is None else tty
        self.total, self.done, self.reused, self.failed = total, reused, reused, 0
        self.frames_done = 0
        self.live: dict[str, int] = {}
        self.t0 = time.perf_counter()
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self._ticker = None

    def start(self):
        self.t0 = time.perf_counter()
        if self.reused:
            self._line(f"{self.reused} of {self.total} trials up to date (skipped; --force redoes)")
        if self.tty:
            self._ticker = threading.Thread(target=self._tick, daemon=True)
            self._ticker.start()

    def frames(self) -> int:
        return self.frames_done + sum(self.live.values())

    def status(self) -> str:
        dt = max(time.perf_counter() - self.t0, 1e-9)
        n = self.frames()
        failed = f", {self.failed} failed" if self.failed else ""
        return (f"decompose: {self.done}/{self.total} trials done{failed}, {n:,} frames, "
                f"{n / dt:,.0f} frames/s")

    def on_event(self, event):
        _, msg = event
        try:
            with self.lock:
                k = str(msg["trial"])
                self.live[k] = max(self.live.get(k, 0), int(msg["frames"]))
        except (KeyError, TypeError, ValueError):
            pass

    def trial_done(self, row: dict):
        with self.lock:
            self.live.pop(str(row["input"]), None)
            self.done += 1
            if row["status"] == "failed":
                self.failed += 1
            else:
                self.frames_done += int(row["frames"])
            what = row["status"] + (f": {row['error']}" if row["error"] else "")
            secs = row["seconds"]
            self._line(f"[{self.done}/{self.total}] {row['input']}: {what}; {row['frames']} frames"
                       + (f" in {secs:.1f} s" if isinstance(secs, float) and secs == secs else "")
                       + f" ({self.status()})")

    def _line(self, text: str):
        if self.tty:
            self.stream.write("\r\x1b[K" + text + "\n")
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def _tick(self):
        while not self._stop.wait(0.5):
            with self.lock:
                self.stream.write("\r\x1b[K" + self.status())
                self.stream.flush()

    def close(self):
        self._stop.set()
        if self._ticker is not None:
            self._ticker.join(timeout=2)
            self.stream.write("\r\x1b[K")
            self.stream.flush()


# ------------------------------------------------------------------------------------------------
# Summary table
# ------------------------------------------------------------------------------------------------
def write_summary(rows: list[dict], path) -> Path:
    """One row per trial: Parquet if ``path`` ends with .parquet, else CSV (NaN as empty)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    if path.suffix.lower() == ".parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq
        types = {c: (pa.int64() if c in _INT_COLUMNS else pa.string() if c in _STR_COLUMNS
                     else pa.bool_() if c == "reused" else pa.float64()) for c in COLUMNS}
        cols = {}
        for c in COLUMNS:
            vals = [r.get(c) for r in rows]
            if types[c] == pa.float64():
                vals = [math.nan if v is None else float(v) for v in vals]
            cols[c] = pa.array(vals, type=types[c])
        pq.write_table(pa.table(cols), tmp)
    else:
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(COLUMNS)
            for r in rows:
                w.writerow(["" if _missing(r.get(c)) else r.get(c) for c in COLUMNS])
    os.replace(tmp, path)
    return path


def _missing(v) -> bool:
    return v is None or (isinstance(v, float) and math.isnan(v))


def read_summary(path) -> list[dict]:
    """The rows of a summary table (CSV or Parquet), typed as :func:`write_summary` wrote them."""
    path = Path(path)
    if path.suffix.lower() == ".parquet":
        import pyarrow.parquet as pq
        return pq.read_table(path).to_pylist()
    rows = []
    with open(path, newline="") as fh:
        for r in csv.DictReader(fh):
            for c in COLUMNS:
                v = r.get(c, "")
                if c in _INT_COLUMNS:
                    r[c] = int(v) if v != "" else 0
                elif c == "reused":
                    r[c] = v == "True"
                elif c not in _STR_COLUMNS:
                    r[c] = float(v) if v != "" else math.nan
            rows.append(r)
    return rows


# ------------------------------------------------------------------------------------------------
# The batch
# ------------------------------------------------------------------------------------------------
@dataclass
class BatchResult:
    rows: list
    summary: Path
    seconds: float
    workers: int
    frames: int = 0
    failed: int = 0
    reused: int = 0
    counts: dict = field(default_factory=dict)

    def describe(self) -> str:
        c = self.counts
        fps = self.frames / self.seconds if self.seconds > 0 else math.nan
        parts = [f"{c.get(k, 0)} {k}" for k in ("done", "partial", "failed") if c.get(k)]
        reused = f"; {self.reused} of them up to date from a previous run" if self.reused else ""
        on = f" on {self.workers} workers" if self.workers else ""
        return (f"{self.summary}: {len(self.rows)} trials: {', '.join(parts)}{reused}; "
                f"{self.frames:,} frames decomposed in {self.seconds:.1f} s "
                f"({fps:,.0f} frames/s{on})")


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


@contextmanager
def cluster_client(client=None, scheduler: str | None = None, workers: int | None = None,
             n_trials: int = 1):
    """A dask.distributed Client: the one given, one connected to ``scheduler``, or one on a new
    LocalCluster (processes, one thread each, on 127.0.0.1, no dashboard)."""
    if client is not None:
        yield client
        return
    from distributed import Client, LocalCluster
    if scheduler:
        try:
            c = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError, ValueError) as e:
            raise BatchError(f"--scheduler {scheduler}: cannot connect: "
                             f"{' '.join(str(e).split())}") from None
        try:
            try:
                c.wait_for_workers(1, timeout=60)
            except TimeoutError:
                raise BatchError(f"--scheduler {scheduler}: no workers after 60 s") from None
            _check_workers(c, scheduler)
            yield c
        finally:
            c.close()
        return
    if workers is not None and workers < 1:
        raise BatchError(f"--workers {workers}: must be at least 1")
    n = max(1, min(workers or _cores(), n_trials))
    # Dashboard off; the scheduler's own HTTP server (health, metrics) on a free loopback port
    # rather than the well-known 8787 of someone else's dashboard.
    # Worker saturation 1: a worker holds only the trial it runs, so a worker that dies takes no
    # queued trial down with it, and a free worker always gets the next trial.
    import dask
    with dask.config.set({"distributed.scheduler.worker-saturation": 1.0}):
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address=None,
                               worker_dashboard_address=None,
                               scheduler_kwargs={"dashboard": False,
                                                 "dashboard_address": "127.0.0.1:0"})
    try:
        c = Client(cluster)
        try:
            yield c
        finally:
            c.close()
    finally:
        cluster.close()


def _worker_versions():
    import gait_support
    return gait_support.__version__


def _check_workers(client, scheduler: str) -> None:
    try:
        got = client.run(_worker_versions)
    except Exception as e:  # noqa: BLE001  e.g. ModuleNotFoundError on the workers
        raise BatchError(f"--scheduler {scheduler}: the workers cannot run gait_support "
                         f"({type(e).__name__}: {' '.join(str(e).split())}); install it on every "
                         "worker") from None
    bad = {w: v for w, v in got.items() if v != __version__}
    if bad:
        raise BatchError(f"--scheduler {scheduler}: workers run gait_support "
                         f"{sorted(set(bad.values()))}, this client {__version__}")


def _n_workers(client) -> int:
    try:
        return len(client.scheduler_info(n_workers=-1)["workers"])
    except Exception:  # noqa: BLE001
        try:
            return len(client.scheduler_info()["workers"])
        except Exception:  # noqa: BLE001
            return 0


def run_batch(inputs, output, params: Params | None = None, *, csv_dir=None, summary=None,
              force: bool = False, scheduler: str | None = None, workers: int | None = None,
              client=None, trial_fn: Callable | None = None, progress: BatchProgress | None = None,
              stream=None) -> BatchResult:
    """Decompose every input on a Dask cluster; write the outputs and the summary table.

    ``client``: an existing dask.distributed Client (kept open); else ``scheduler`` (an address)
    or a LocalCluster of ``workers`` processes. ``trial_fn`` replaces :func:`decompose_trial`
    (tests)."""
    params = params or Params()
    out_dir = Path(output)
    if out_dir.suffix.lower() == ".mcap" or (out_dir.exists() and not out_dir.is_dir()):
        raise BatchError(f"--output {output}: with several inputs (a batch) --output is a folder "
                         f"for <stem>{OUT_SUFFIX} files, not a file")
    if csv_dir and (Path(csv_dir).suffix.lower() == ".csv" or
                    (Path(csv_dir).exists() and not Path(csv_dir).is_dir())):
        raise BatchError(f"--csv {csv_dir}: with several inputs --csv is a folder for <stem>.csv "
                         "files (it may be the --output folder), not a file")
    if params.model not in ("default", "", None) and str(params.model).endswith(".osim"):
        if not Path(params.model).is_file():
            raise BatchError(f"--model {params.model}: no such file")
        params = replace(params, model=str(Path(params.model).absolute()))
    for opt, path in (("actuators", params.actuators), ("contacts", params.contacts)):
        if path:  # (the workers may run elsewhere: absolute paths; a missing file named here)
            if not Path(path).is_file():
                raise BatchError(f"--{opt} {path}: no such file")
            params = replace(params, **{opt: str(Path(path).absolute())})
    names = list(inputs) if isinstance(inputs, (list, tuple)) else [inputs]
    trials = plan(expand_inputs(names), out_dir, csv_dir)
    if not trials:
        raise BatchError("no inputs")
    for d in {out_dir, Path(csv_dir) if csv_dir else out_dir}:
        try:
            d.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise BatchError(f"{d}: cannot create the output folder: {e.strerror}") from None
    summary_path = Path(summary) if summary else out_dir / "summary.csv"

    rows: list = [None] * len(trials)
    todo = []
    for i, t in enumerate(trials):
        r = None if force else completed_row(t, params)
        if r is None:
            todo.append(i)
        else:
            rows[i] = r
    prog = progress or BatchProgress(len(trials), reused=len(trials) - len(todo), stream=stream)
    prog.start()
    t0 = time.perf_counter()
    n_workers = 0
    started = False

    def finish():
        for i, t in enumerate(trials):
            if rows[i] is None:
                rows[i] = empty_row(t)
                rows[i].update(status="failed", output="",
                               error=f"{t.input}: not run (batch interrupted)")
        write_summary(rows, summary_path)
        _rmdir_partial(out_dir, csv_dir)

    try:
        if todo:
            with cluster_client(client, scheduler, workers, len(todo)) as cl:
                started = True
                n_workers = _n_workers(cl)
                _run_on(cl, trials, todo, params, trial_fn, rows, prog)
    except BaseException:
        # interrupted (Ctrl-C): the summary of what was done; no cluster: nothing to summarize
        if started:
            finish()
        else:
            _rmdir_partial(out_dir, csv_dir)
        raise
    finally:
        prog.close()
    seconds = time.perf_counter() - t0
    finish()
    res = BatchResult(rows=rows, summary=summary_path, seconds=seconds, workers=n_workers)
    for r in rows:
        res.counts[r["status"]] = res.counts.get(r["status"], 0) + 1
        if r["reused"]:
            res.reused += 1
        elif r["status"] != "failed":
            res.frames += int(r["frames"])
    res.failed = res.counts.get("failed", 0)
    return res


def _rmdir_partial(out_dir, csv_dir) -> None:
    for d in {Path(out_dir), Path(csv_dir) if csv_dir else Path(out_dir)}:
        try:
            (d / PARTIAL_DIR).rmdir()
        except OSError:
            pass


def _run_on(client, trials, todo, params, trial_fn, rows, prog) -> None:
    from distributed import as_completed
    try:
        client.subscribe_topic(PROGRESS_TOPIC, prog.on_event)
        subscribed = True
    except Exception:  # noqa: BLE001  progress per trial only
        subscribed = False
    def size(i):
        try:
            return os.path.getsize(trials[i].path)
        except OSError:
            return 0

    # The largest trials first: the batch ends sooner when the long ones start early.
    order = sorted(todo, key=size, reverse=True)
    futs = {}
    try:
        for i in order:
            t = trials[i]
            f = client.submit(run_trial, t, params, trial_fn, key=f"gait-trial-{i}-{t.stem}-"
                              f"{os.urandom(4).hex()}", pure=False, priority=size(i), retries=0)
            futs[f] = i
        for f in as_completed(list(futs)):
            i = futs[f]
            t = trials[i]
            try:
                row = f.result()
            except Exception as e:  # noqa: BLE001  e.g. KilledWorker: the worker died on it
                row = empty_row(t)
                row.update(status="failed", output="",
                           error=f"{t.input}: worker failed: {type(e).__name__}: "
                                 f"{' '.join(str(e).split())}"[:500])
            if row["status"] != "failed" and not os.path.exists(t.mcap):
                row["note"] = (row["note"] + "; " if row["note"] else "") + (
                    f"output written on worker {row['worker']} but not visible here "
                    "(the workers need the output folder at the same path)")
            rows[i] = row
            prog.trial_done(row)
    except BaseException:
        client.cancel(list(futs))
        raise
    finally:
        if subscribed:
            try:
                client.unsubscribe_topic(PROGRESS_TOPIC)
            except Exception:  # noqa: BLE001
                pass
