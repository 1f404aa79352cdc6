"""Many trials (gait_support.multi): a batch on a dask.distributed LocalCluster of 2 worker
processes on loopback. The orchestration (failures kept per trial, re-run skips, half-written
outputs, progress, summary tables) is tested with fake per-trial functions; the real decomposition
on small bags cut from the bundled simulated walk (tests/walk.py's synthetic walk while
bags/normal_walk.mcap is absent), against the single-input command."""
from __future__ import annotations

import csv
import math
import os
import re
import sys
import time
from pathlib import Path

import cloudpickle
import numpy as np
import psutil
import pytest

from gait_support import bag, multi, summary
from gait_support.cli import main as cli_main

# The fake trial functions below run on the workers: send them by value (the workers do not
# import this test module).
cloudpickle.register_pickle_by_value(sys.modules[__name__])

WALK = Path(__file__).resolve().parent.parent / "bags" / "normal_walk.mcap"


@pytest.fixture(scope="module")
def client():
    """The local cluster run_batch starts: 2 worker processes, one thread each, on 127.0.0.1."""
    with multi.cluster_client(workers=2, n_trials=2) as c:
        c.wait_for_workers(2, timeout=60)
        yield c


# ------------------------------------------------------------------------------------------------
# Fake trials: the input file holds a frame count; names choose a failure
# ------------------------------------------------------------------------------------------------
def _log(trial, what="call"):
    with open(Path(trial.mcap).parent.parent / "calls.log", "a") as f:
        f.write(f"{trial.stem} {what}\n")


def fake_trial(trial, params, mcap, csv_path, progress):
    _log(trial)
    name = Path(trial.path).name
    if name.startswith("bad"):
        raise multi.TrialError(f"{trial.input}: not a walk")
    if name.startswith("boom"):
        raise RuntimeError("boom\non two lines")
    n = int(Path(trial.path).read_text())
    Path(mcap).write_text("x" * n)
    if csv_path:
        Path(csv_path).write_text("csv\n")
    progress(n)
    return {"frames": n, "max_closure_N": 0.5, "max_closure_BW": 0.5 / 700.0}


def dying_trial(trial, params, mcap, csv_path, progress):
    """Writes half its output, then the worker process dies (kill -9 alike)."""
    if Path(trial.path).name.startswith("die"):
        with open(mcap, "w") as f:
            f.write("half")
            f.flush()
        os._exit(1)
    return fake_trial(trial, params, mcap, csv_path, progress)


def _inputs(folder: Path, spec: dict) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for name, n in spec.items():
        (folder / name).write_text(str(n))
    return folder


def _calls(tmp_path) -> list[str]:
    f = tmp_path / "calls.log"
    return sorted(f.read_text().split("\n")[:-1]) if f.exists() else []


def _by_input(rows):
    return {Path(r["input"]).name: r for r in rows}


# ------------------------------------------------------------------------------------------------
def test_the_local_cluster_listens_on_loopback_only(client):
    info = client.scheduler_info()
    assert info["address"].startswith("tcp://127.0.0.1:")
    assert len(info["workers"]) == 2
    assert all(w.startswith("tcp://127.0.0.1:") for w in info["workers"])

    def listening():
        p = psutil.Process()
        return sorted({(c.laddr.ip, c.laddr.port) for c in p.net_connections(kind="inet")
                       if c.status == psutil.CONN_LISTEN})

    socks = list(client.run(listening).values()) + list(client.run(listening, nanny=True).values())
    socks.append(client.run_on_scheduler(listening))
    ips = {ip for s in socks for ip, _ in s}
    assert ips == {"127.0.0.1"}, socks
    # one thread per worker process, and no dashboard
    assert all(w["nthreads"] == 1 for w in info["workers"].values())
    import urllib.error
    import urllib.request
    port = client.run_on_scheduler(lambda dask_scheduler: dask_scheduler.http_server.port)
    with pytest.raises(urllib.error.HTTPError) as e:
        urllib.request.urlopen(f"http://127.0.0.1:{port}/status", timeout=10)
    assert e.value.code == 404


def test_a_failed_trial_is_reported_and_the_others_complete(client, tmp_path):
    src = _inputs(tmp_path / "in", {"a.mcap": 30, "b.mcap": 20, "bad.mcap": 1, "boom.mcap": 1,
                                   "c.mcap": 10})
    out = tmp_path / "out"
    res = multi.run_batch([str(src)], out, client=client, trial_fn=fake_trial)
    rows = _by_input(res.rows)
    assert [Path(r["input"]).name for r in res.rows] == ["a.mcap", "b.mcap", "bad.mcap",
                                                         "boom.mcap", "c.mcap"]
    for name, n in (("a.mcap", 30), ("b.mcap", 20), ("c.mcap", 10)):
        r = rows[name]
        assert (r["status"], r["frames"], r["error"], r["reused"]) == ("done", n, "", False)
        assert (out / f"{Path(name).stem}.support.mcap").read_text() == "x" * n
        assert r["worker"].startswith("tcp://127.0.0.1:")
    assert rows["bad.mcap"]["status"] == "failed"
    assert rows["bad.mcap"]["error"].endswith("bad.mcap: not a walk")
    err = rows["boom.mcap"]["error"]
    assert "boom.mcap" in err and "RuntimeError: boom on two lines" in err and "\n" not in err
    for name in ("bad", "boom"):
        assert not (out / f"{name}.support.mcap").exists()
        assert not (out / f"{name}.done.json").exists()
    assert not (out / multi.PARTIAL_DIR).exists()
    assert (res.failed, res.frames) == (2, 60)
    table = multi.read_summary(out / "summary.csv")
    assert [r["input"] for r in table] == [r["input"] for r in res.rows]
    assert list(table[0]) == list(multi.COLUMNS)
    assert _by_input(table)["boom.mcap"]["error"] == err
    assert _by_input(table)["a.mcap"]["frames"] == 30


def test_a_rerun_skips_complete_trials_and_force_redoes_them(client, tmp_path):
    src = _inputs(tmp_path / "in", {"a.mcap": 3, "b.mcap": 4, "bad.mcap": 1})
    out = tmp_path / "out"
    res = multi.run_batch([str(src / "*.mcap")], out, client=client, trial_fn=fake_trial)
    assert _calls(tmp_path) == ["a call", "b call", "bad call"], [r["error"] for r in res.rows]
    stamp = (out / "a.support.mcap").stat().st_mtime_ns

    res = multi.run_batch([str(src / "*.mcap")], out, client=client, trial_fn=fake_trial)
    rows = _by_input(res.rows)
    assert _calls(tmp_path) == ["a call", "b call", "bad call", "bad call"]  # only the failed one
    assert rows["a.mcap"]["reused"] and rows["b.mcap"]["reused"]
    assert (rows["a.mcap"]["status"], rows["a.mcap"]["frames"]) == ("done", 3)
    assert rows["bad.mcap"]["status"] == "failed" and not rows["bad.mcap"]["reused"]
    assert (out / "a.support.mcap").stat().st_mtime_ns == stamp
    assert res.frames == 0 and res.reused == 2

    multi.run_batch([str(src / "*.mcap")], out, client=client, trial_fn=fake_trial, force=True)
    assert _calls(tmp_path).count("a call") == 2 and _calls(tmp_path).count("b call") == 2


def test_a_rerun_redoes_changed_inputs_parameters_and_damaged_outputs(client, tmp_path):
    src = _inputs(tmp_path / "in", {f"{k}.mcap": 5 for k in "abcdef"})
    old = time.time_ns() - 100 * 10**9
    for f in src.iterdir():
        os.utime(f, ns=(old, old))
    out = tmp_path / "out"
    args = dict(client=client, trial_fn=fake_trial)
    multi.run_batch([str(src)], out, **args)
    (src / "a.mcap").write_text("7")  # new content
    os.utime(src / "b.mcap", ns=(old, old + 50 * 10**9))  # same content, newer (still past)
    (out / "c.support.mcap").write_text("xx")  # an output damaged (size differs)
    (out / "d.done.json").unlink()  # no completion mark
    (out / "e.done.json").write_text('{"version": 1, "params"')  # a sidecar written half
    res = multi.run_batch([str(src)], out, **args)
    rows = _by_input(res.rows)
    assert {k for k, r in rows.items() if not r["reused"]} == {"a.mcap", "b.mcap", "c.mcap",
                                                                "d.mcap", "e.mcap"}
    assert rows["a.mcap"]["frames"] == 7 and (out / "a.support.mcap").read_text() == "x" * 7
    assert (out / "c.support.mcap").read_text() == "x" * 5
    # other parameters: every trial again; asking for CSVs too: the ones without them again
    res = multi.run_batch([str(src)], out, multi.Params(threshold_bw=0.02), **args)
    assert not any(r["reused"] for r in res.rows)
    res = multi.run_batch([str(src)], out, multi.Params(threshold_bw=0.02), csv_dir=out, **args)
    assert not any(r["reused"] for r in res.rows)
    assert (out / "f.csv").read_text() == "csv\n"
    res = multi.run_batch([str(src)], out, multi.Params(threshold_bw=0.02), csv_dir=out, **args)
    assert all(r["reused"] for r in res.rows)
    (out / "f.csv").write_text("")  # a CSV emptied
    res = multi.run_batch([str(src)], out, multi.Params(threshold_bw=0.02), csv_dir=out, **args)
    assert [Path(r["input"]).name for r in res.rows if not r["reused"]] == ["f.mcap"]


def test_a_worker_dying_mid_trial_leaves_no_output_that_counts(tmp_path):
    import dask
    src = _inputs(tmp_path / "in", {"a.mcap": 3, "die.mcap": 2, "b.mcap": 4})
    out = tmp_path / "out"
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}):
        with multi.cluster_client(workers=2, n_trials=2) as c:
            res = multi.run_batch([str(src)], out, client=c, trial_fn=dying_trial)
            rows = _by_input(res.rows)
            assert rows["die.mcap"]["status"] == "failed"
            assert "worker failed" in rows["die.mcap"]["error"]
            assert "die.mcap" in rows["die.mcap"]["error"]
            assert [rows[k]["status"] for k in ("a.mcap", "b.mcap")] == ["done", "done"]
            assert not (out / "die.support.mcap").exists()
            assert not (out / "die.done.json").exists()
            # the half-written file is not taken for an output: the re-run tries again
            res = multi.run_batch([str(src)], out, client=c, trial_fn=fake_trial)
            rows = _by_input(res.rows)
            assert not rows["die.mcap"]["reused"] and rows["die.mcap"]["status"] == "done"
            assert rows["a.mcap"]["reused"] and rows["b.mcap"]["reused"]


def test_progress_tells_trials_done_of_total_and_frames_per_second(client, tmp_path):
    import io
    src = _inputs(tmp_path / "in", {"a.mcap": 30, "b.mcap": 20, "bad.mcap": 1})
    err = io.StringIO()
    res = multi.run_batch([str(src)], tmp_path / "out", client=client, trial_fn=fake_trial,
                          stream=err)
    lines = err.getvalue().splitlines()
    assert len(lines) == 3
    assert [ln.split("]")[0] for ln in lines] == ["[1/3", "[2/3", "[3/3"]
    assert all("frames/s" in ln for ln in lines)
    assert "3/3 trials done, 1 failed, 50 frames" in lines[-1]
    assert "bad.mcap: failed" in err.getvalue()
    assert "3 trials: 2 done, 1 failed" in res.describe()
    err = io.StringIO()
    multi.run_batch([str(src)], tmp_path / "out", client=client, trial_fn=fake_trial, stream=err)
    assert err.getvalue().startswith("2 of 3 trials up to date")


def test_the_summary_as_parquet_equals_the_csv(client, tmp_path):
    src = _inputs(tmp_path / "in", {"a.mcap": 3, "bad.mcap": 1})
    res = multi.run_batch([str(src)], tmp_path / "out", client=client, trial_fn=fake_trial,
                          summary=tmp_path / "s.parquet")
    multi.write_summary(res.rows, tmp_path / "s.csv")
    import pyarrow.parquet as pq
    t = pq.read_table(tmp_path / "s.parquet")
    assert t.column_names == list(multi.COLUMNS) and t.num_rows == 2
    assert str(t.schema.field("frames").type) == "int64"
    assert str(t.schema.field("peak_right_SOL_late_N").type) == "double"
    assert str(t.schema.field("reused").type) == "bool"
    a, b = multi.read_summary(tmp_path / "s.parquet"), multi.read_summary(tmp_path / "s.csv")
    for ra, rb, r in zip(a, b, res.rows):
        for c in multi.COLUMNS:
            for v in (ra[c], rb[c]):
                assert v == r[c] or (math.isnan(v) and math.isnan(r[c])), c


def test_inputs_folders_globs_and_names(tmp_path):
    src = _inputs(tmp_path / "in", {"b.mcap": 1, "a.mcap": 1, "a.support.mcap": 1, "x.txt": 1})
    (tmp_path / "in" / "sub").mkdir()
    (tmp_path / "in" / "sub" / "c.mcap").write_text("1")
    names = [Path(p).name for p in multi.expand_inputs([str(src)])]
    assert names == ["a.mcap", "b.mcap"]  # sorted, no outputs, not recursive
    names = [Path(p).name for p in multi.expand_inputs([str(src / "**" / "*.mcap"), str(src)])]
    assert names == ["a.mcap", "a.support.mcap", "b.mcap", "c.mcap"]  # a glob takes what it says
    with pytest.raises(multi.BatchError, match="no file matches"):
        multi.expand_inputs([str(src / "*.nothing")])
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "a.mcap").write_text("1")
    with pytest.raises(multi.BatchError, match="same name 'a'"):
        multi.plan(multi.expand_inputs([str(src), str(tmp_path / "other")]), tmp_path / "out")
    with pytest.raises(multi.BatchError, match="is a folder"):
        multi.run_batch([str(src)], tmp_path / "out.mcap")
    with pytest.raises(multi.BatchError, match="--csv .* is a folder"):
        multi.run_batch([str(src)], tmp_path / "out", csv_dir=tmp_path / "x.csv")


def test_which_command_lines_make_a_batch(tmp_path):
    from gait_support.cli import build_parser
    f = tmp_path / "a.mcap"
    f.write_text("1")
    p = build_parser()

    def batch(*argv):
        return multi.wants_batch(p.parse_args(["decompose", *argv]))

    assert not batch(str(f), "-o", "x.mcap")
    assert not batch(str(tmp_path / "missing.mcap"), "-o", "x.mcap")  # today's error, as before
    assert batch(str(f), str(f), "-o", "out")
    assert batch(str(tmp_path), "-o", "out")
    assert batch(str(tmp_path / "*.mcap"), "-o", "out")
    assert batch(str(f), "-o", "out", "--force")
    assert batch(str(f), "-o", "out", "--scheduler", "tcp://127.0.0.1:8786")


def test_the_model_cache_builds_once_per_spec():
    before = multi.model_builds()
    m1 = multi.get_model("default")
    m2 = multi.get_model("default")
    assert m1 is m2
    assert multi.model_builds() - before <= 1


# ------------------------------------------------------------------------------------------------
# The real decomposition, on small bags made from the simulated walk
# ------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def trials(tmp_path_factory):
    """A folder of small trials (three good ones, a cut one, three bad ones) and the
    single-input command's outputs for the ones it can read."""
    if WALK.exists():
        states = list(bag.read_states(WALK))
    else:  # until the bundled walk is committed (test_graph fails on its absence)
        from walk import walk_states
        from gait_support.model import load_model
        states = walk_states(load_model("default"), duration=2.4)
    n = len(states)
    assert n >= 60
    root = tmp_path_factory.mktemp("multi")
    src = root / "in"
    src.mkdir()
    bag.write_states(src / "walk_a.mcap", states, chunk_size=32 * 1024)
    bag.write_states(src / "walk_b.mcap", states[: 2 * n // 3])
    bag.write_states(src / "walk_c.mcap", states[n // 3:])
    data = (src / "walk_a.mcap").read_bytes()
    (src / "cut.mcap").write_bytes(data[: int(len(data) * 0.6)])  # a recorder killed
    (src / "not_mcap.mcap").write_bytes(b"PK\x03\x04 a zip, say" * 10)
    (src / "empty.mcap").write_bytes(b"")
    single = root / "single"
    single.mkdir()
    for stem in ("walk_a", "walk_b", "walk_c", "cut"):
        assert cli_main(["decompose", str(src / f"{stem}.mcap"), "-o",
                         str(single / f"{stem}.support.mcap"), "--csv",
                         str(single / f"{stem}.csv")]) == 0
    # a bag of another message type: the support stream the single command wrote
    (src / "wrong_type.mcap").write_bytes((single / "walk_b.support.mcap").read_bytes())
    return src, single


def _support(path):
    return [(lay.names, fr) for lay, fr in bag.read_support(path)]


@pytest.mark.slow
def test_a_batch_gives_the_single_input_commands_numbers(client, trials, tmp_path):
    src, single = trials
    out = tmp_path / "out"
    res = multi.run_batch([str(src)], out, csv_dir=out, client=client,
                          summary=out / "summary.parquet")
    rows = _by_input(res.rows)
    assert {k: r["status"] for k, r in rows.items()} == {
        "walk_a.mcap": "done", "walk_b.mcap": "done", "walk_c.mcap": "done", "cut.mcap": "partial",
        "not_mcap.mcap": "failed", "empty.mcap": "failed", "wrong_type.mcap": "failed"}
    assert "not an MCAP file" in rows["not_mcap.mcap"]["error"]
    assert "empty file" in rows["empty.mcap"]["error"]
    assert "no /gait_support/state messages" in rows["wrong_type.mcap"]["error"]
    assert "/gait_support/support" in rows["wrong_type.mcap"]["error"]
    assert "cut short" in rows["cut.mcap"]["error"]
    for r in rows.values():
        assert "\n" not in r["error"] and Path(r["input"]).name in r["error"] or not r["error"]

    for stem in ("walk_a", "walk_b", "walk_c", "cut"):
        r = rows[f"{stem}.mcap"]
        # the CSV byte for byte, the MCAP's contributions value for value
        assert (out / f"{stem}.csv").read_bytes() == (single / f"{stem}.csv").read_bytes()
        got, want = _support(out / f"{stem}.support.mcap"), _support(single / f"{stem}.support.mcap")
        assert len(got) == len(want) == r["frames"]
        for (ng, g), (nw, w) in zip(got, want):
            assert ng == nw and g.trial_time == w.trial_time and g.events == w.events
            for k in ("fz_right", "fz_left", "fz_total", "com_az", "fz_per_newton"):
                np.testing.assert_array_equal(getattr(g, k), getattr(w, k))
        # the row from the single command's output, through gait_support.summary
        s = summary.collect(bag.read_support(single / f"{stem}.support.mcap"))
        assert r["frames"] == len(s.time) and r["rejected"] == 0
        assert r["max_closure_N"] == pytest.approx(float(s.closure.max()), rel=1e-12, abs=1e-12)
        assert r["max_closure_BW"] == pytest.approx(float(s.closure.max()) / s.layout.body_weight,
                                                    rel=1e-9)
        peaks = {(p["foot"], p["contributor"]): p for p in summary.peak_table(s)}
        for foot in multi.FEET:
            for g in summary.MAJOR:
                for ph in summary.PHASES:
                    v = r[f"peak_{foot}_{g}_{ph}_N"]
                    p = peaks.get((foot, g))
                    if p is None or math.isnan(p[ph]):
                        assert math.isnan(v)
                    else:
                        assert v == pytest.approx(p[ph], rel=1e-12, abs=1e-9)
    full = rows["walk_a.mcap"]
    assert any(not math.isnan(full[c]) for c in multi.PEAK_COLUMNS), "a whole walk has stances"
    assert rows["cut.mcap"]["frames"] < full["frames"]
    for stem in ("not_mcap", "empty", "wrong_type"):
        assert not (out / f"{stem}.support.mcap").exists() and not (out / f"{stem}.csv").exists()
    table = multi.read_summary(out / "summary.parquet")
    assert [r["input"] for r in table] == [r["input"] for r in res.rows]
    # each worker built the model once, not once per trial
    builds = client.run(multi.model_builds)
    assert all(v <= 1 for v in builds.values()) and sum(builds.values()) >= 1, builds

    res2 = multi.run_batch([str(src)], out, csv_dir=out, client=client,
                           summary=out / "summary.parquet")
    rows2 = _by_input(res2.rows)
    assert {k for k, r in rows2.items() if r["reused"]} == {"walk_a.mcap", "walk_b.mcap",
                                                             "walk_c.mcap", "cut.mcap"}
    for k in ("walk_a.mcap", "cut.mcap"):
        for c in multi.COLUMNS:
            if c != "reused":
                a, b = rows[k][c], rows2[k][c]
                assert a == b or (isinstance(a, float) and math.isnan(a) and math.isnan(b)), c


@pytest.mark.slow
def test_the_command_line_runs_a_batch_with_progress(trials, tmp_path, capsys):
    src, single = trials
    out = tmp_path / "out"
    argv = ["decompose", str(src / "walk_*.mcap"), str(src / "not_mcap.mcap"), "-o", str(out),
            "--workers", "2"]
    assert cli_main(argv) == 1  # one trial failed
    cap = capsys.readouterr()
    assert "4/4 trials done, 1 failed" in cap.err and "frames/s" in cap.err
    assert "4 trials: 3 done, 1 failed" in cap.out
    with open(out / "summary.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [Path(r["input"]).name for r in rows] == ["walk_a.mcap", "walk_b.mcap", "walk_c.mcap",
                                                     "not_mcap.mcap"]
    assert (out / "walk_b.support.mcap").exists() and not (out / "walk_b.csv").exists()
    assert cli_main(argv) == 1
    cap = capsys.readouterr()
    assert "3 of 4 trials up to date" in cap.err
    # one input is today's command: --output is the MCAP itself
    one = tmp_path / "one.support.mcap"
    assert cli_main(["decompose", str(src / "walk_b.mcap"), "-o", str(one)]) == 0
    got, want = _support(one), _support(out / "walk_b.support.mcap")
    assert len(got) == len(want)
    for (ng, g), (nw, w) in zip(got, want):
        assert ng == nw and g.trial_time == w.trial_time
        np.testing.assert_array_equal(g.fz_total, w.fz_total)


def test_a_batch_on_an_existing_cluster_by_its_address(client, tmp_path):
    src = _inputs(tmp_path / "in", {"a.mcap": 3, "bad.mcap": 1})
    address = client.scheduler_info()["address"]
    res = multi.run_batch([str(src)], tmp_path / "out", scheduler=address, trial_fn=fake_trial)
    rows = _by_input(res.rows)
    assert (rows["a.mcap"]["status"], rows["bad.mcap"]["status"]) == ("done", "failed")
    assert res.workers == 2
    assert client.scheduler_info()["address"] == address  # the cluster is still there


def test_an_interrupted_batch_leaves_a_summary_of_what_was_done(client, tmp_path):
    class Stop(multi.BatchProgress):
        def trial_done(self, row):
            super().trial_done(row)
            raise KeyboardInterrupt  # Ctrl-C after the first trial

    import io
    src = _inputs(tmp_path / "in", {"a.mcap": 900, "b.mcap": 2, "c.mcap": 2, "d.mcap": 2})
    out = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt):
        multi.run_batch([str(src)], out, client=client, trial_fn=fake_trial,
                        progress=Stop(4, stream=io.StringIO()))
    rows = multi.read_summary(out / "summary.csv")
    assert len(rows) == 4
    done = [r for r in rows if r["status"] == "done"]
    assert len(done) >= 1
    assert all(r["error"].endswith("not run (batch interrupted)") for r in rows
               if r["status"] != "done")
    res = multi.run_batch([str(src)], out, client=client, trial_fn=fake_trial)  # goes on
    assert sum(r["reused"] for r in res.rows) >= len(done)  # trials that ran on count too
    assert all(r["status"] == "done" for r in res.rows)


# ------------------------------------------------------------------------------------------------
# One bag on several processes (batch.decompose_bag, `decompose --processes N`)
# ------------------------------------------------------------------------------------------------
def _walk_states():
    if WALK.exists():
        return list(bag.read_states(WALK))
    from walk import walk_states
    from gait_support.model import load_model
    return walk_states(load_model("default"), duration=2.4)


def _stamped(states, t0=0.0):
    import dataclasses
    out = []
    for s in states:
        t = t0 + s.time
        out.append(dataclasses.replace(s, time=t, stamp_ns=int(round(t * 1e9))))
    return out


def _decompose_both(src, tmp_path, processes=2, block=7):
    from gait_support.batch import Options, decompose_bag
    runs = {}
    for p in (1, processes):
        d = tmp_path / f"p{p}"
        d.mkdir()
        rej = []
        stats = decompose_bag(src, d / "support.mcap", Options(), csv_path=d / "support.csv",
                              processes=p, block=block, on_reject=rej.append)
        runs[p] = (stats, rej, (d / "support.mcap").read_bytes(), (d / "support.csv").read_bytes())
    return runs


def test_one_bag_on_two_processes_equals_the_serial_run_byte_for_byte(tmp_path):
    states = _walk_states()
    # two cycles back to back: events (heel strikes, toe-offs...) fall on many block boundaries
    two = _stamped(states[:-1]) + _stamped(states[:-1], t0=states[-1].time)
    src = tmp_path / "walk2.mcap"
    bag.write_states(src, two)
    runs = _decompose_both(src, tmp_path, block=7)
    (s1, r1, m1, c1), (s2, r2, m2, c2) = runs[1], runs[2]
    assert s1.frames == s2.frames == len(two) and not r1 and not r2
    assert m1 == m2 and c1 == c2  # the same bag and CSV, byte for byte
    assert s2.redone == 0  # the warm-up found every block's start state
    assert (s1.max_closure_n, s1.max_closure_bw) == (s2.max_closure_n, s2.max_closure_bw)
    events = [ev for _, fr in bag.read_support(tmp_path / "p2" / "support.mcap")
              for ev in fr.events]
    assert len(events) >= 10


def test_rejected_states_at_block_boundaries_give_the_serial_output(tmp_path):
    """Bad states on, before and after block boundaries (block of 5): NaNs, time going back,
    two in a row (the warm-up then cannot find the start state: the block is redone)."""
    import dataclasses
    states = _stamped(_walk_states()[:80])
    bad = list(states)

    def nan(i):
        q = bad[i].q.copy()
        q[3] = np.nan
        bad[i] = dataclasses.replace(bad[i], q=q)

    for i in (4, 5, 10, 13, 14, 19, 20, 21, 33):
        nan(i)
    for i in (44, 45):  # back in time over a boundary: rejected by the order check
        bad[i] = dataclasses.replace(bad[i], time=bad[40].time - 1e-3, stamp_ns=bad[i].stamp_ns)
    bad[60] = dataclasses.replace(bad[60], time=bad[59].time)  # not increasing
    src = tmp_path / "bad.mcap"
    bag.write_states(src, bad)
    runs = _decompose_both(src, tmp_path, block=5)
    (s1, r1, m1, c1), (s2, r2, m2, c2) = runs[1], runs[2]
    assert [(r.index, r.time, r.reason) for r in r1] == [(r.index, r.time, r.reason) for r in r2]
    assert [r.index for r in r1] == [4, 5, 10, 13, 14, 19, 20, 21, 33, 44, 45, 60]
    assert m1 == m2 and c1 == c2
    assert s1.frames == s2.frames == 68
    assert s2.redone >= 1  # 13, 14: block 15's two warm-up states were both rejected
    flagged = [fr.status for _, fr in bag.read_support(tmp_path / "p2" / "support.mcap")]
    assert flagged.count(1) == 7  # STATUS_AFTER_GAP after each run of dropped states


def test_the_csv_template_writes_what_csv_rows_gives(tmp_path):
    import csv as csvmod
    import io
    from gait_support import samples
    from gait_support.batch import CsvFormat, csv_rows
    lay = samples.layout()
    fmt = CsvFormat()
    for i in range(20):
        r = samples.frame_result(i, lay)
        r.fz_right[0] = [np.nan, np.inf, -0.0, 1e-300][i % 4]
        buf = io.StringIO()
        csvmod.writer(buf).writerows(csv_rows(r))
        assert fmt.text(r) == buf.getvalue()
    # names that need quoting or hold % still come out as csv.writer writes them
    import dataclasses
    odd = dataclasses.replace(lay, names=("a,b", 'q"x', "50%") + lay.names[3:])
    r = samples.frame_result(1, odd)
    buf = io.StringIO()
    csvmod.writer(buf).writerows(csv_rows(r))
    assert CsvFormat().text(r) == buf.getvalue()


def test_the_command_line_takes_processes(tmp_path, capsys):
    states = _stamped(_walk_states()[:40])
    src = tmp_path / "w.mcap"
    bag.write_states(src, states)
    assert cli_main(["decompose", str(src), "-o", str(tmp_path / "a" / "o.mcap"), "-j", "2"]) == 0
    assert cli_main(["decompose", str(src), "-o", str(tmp_path / "b" / "o.mcap")]) == 0
    assert (tmp_path / "a" / "o.mcap").read_bytes() == (tmp_path / "b" / "o.mcap").read_bytes()
    out = capsys.readouterr().out
    assert out.count("40 frames decomposed") == 2
    assert cli_main(["decompose", str(src), "-o", str(tmp_path / "c.mcap"), "-j", "-1"]) == 2
    assert "--processes -1" in capsys.readouterr().err


def test_an_unreadable_state_stops_both_runs_at_the_same_frame(tmp_path):
    """A state that cannot be decoded is a BagError: both runs write every frame before it (the
    parallel one too, from the block it is in) and say the same thing."""
    from gait_support import messages as M, topics as T
    from gait_support.batch import Options, decompose_bag
    states = _stamped(_walk_states()[:40])
    src = tmp_path / "cut_state.mcap"
    with bag.BagWriter(src) as w:
        for i, st in enumerate(states):
            data = w.encode(T.STATE, M.state_to_fields(st))
            w.write(T.STATE, data[:300] if i == 23 else data, st.stamp_ns)
    got = {}
    for p in (1, 2):
        d = tmp_path / f"p{p}"
        d.mkdir()
        with pytest.raises(bag.BagError) as e:
            decompose_bag(src, d / "o.mcap", Options(), csv_path=d / "o.csv", processes=p,
                          block=5)
        got[p] = (str(e.value), (d / "o.mcap").read_bytes(), (d / "o.csv").read_bytes())
    assert "cannot decode" in got[1][0] and "GaitState." in got[1][0]
    assert got[1] == got[2]
    assert len([1 for _ in bag.read_support(tmp_path / "p2" / "o.mcap")]) == 23


def test_a_bag_that_cannot_be_read_further_stops_both_runs_at_the_same_frame(tmp_path,
                                                                             monkeypatch):
    """The reader fails after 13 states (as on a corrupt record or a state topic that changes
    type): both runs write those 13 frames and raise the reader's error."""
    from gait_support.batch import Options, decompose_bag
    states = _stamped(_walk_states()[:40])
    src = tmp_path / "w.mcap"
    bag.write_states(src, states)
    real = bag.BagReader.raw_state_messages

    def failing(self):
        for i, m in enumerate(real(self)):
            if i == 13:
                raise bag.BagError(f"{self.path}: corrupt message record (test)")
            yield m
    monkeypatch.setattr(bag.BagReader, "raw_state_messages", failing)
    got = {}
    for p in (1, 2):
        d = tmp_path / f"p{p}"
        d.mkdir()
        with pytest.raises(bag.BagError, match="corrupt message record") as e:
            decompose_bag(src, d / "o.mcap", Options(), csv_path=d / "o.csv", processes=p,
                          block=4)
        got[p] = (str(e.value), (d / "o.mcap").read_bytes(), (d / "o.csv").read_bytes())
    assert got[1] == got[2]
    assert len(list(bag.read_support(tmp_path / "p2" / "o.mcap"))) == 13
    # and a missing input: the same (empty, complete) output bag
    for p in (1, 2):
        with pytest.raises(bag.BagError, match="no such file"):
            decompose_bag(tmp_path / "missing.mcap", tmp_path / f"m{p}" / "o.mcap", Options(),
                          processes=p)
    assert (tmp_path / "m1" / "o.mcap").read_bytes() == (tmp_path / "m2" / "o.mcap").read_bytes()


def test_a_worker_that_dies_stops_the_parallel_run_with_an_error_not_a_hang(tmp_path,
                                                                         monkeypatch):
    """A worker killed mid-run (SIGKILL, as the OOM killer does) ends the run with an error that
    names the input and the block; the output is a readable bag of the frames before that block.
    (multiprocessing.Pool waited for the lost block forever.)"""
    import signal
    from gait_support import batch
    from gait_support.batch import Options, WorkerDied, decompose_bag
    states = _stamped(_walk_states()[:40])
    src = tmp_path / "w.mcap"
    bag.write_states(src, states)
    parent, real = os.getpid(), batch._decoded_states

    def dying(raws, times, schema):
        if os.getpid() != parent and times[0] == states[20].stamp_ns:
            os.kill(os.getpid(), signal.SIGKILL)
        return real(raws, times, schema)
    monkeypatch.setattr(batch, "_decoded_states", dying)
    died = r"w\.mcap: a worker process died .* from state \d+;"
    with pytest.raises(WorkerDied, match=died) as e:
        decompose_bag(src, tmp_path / "o.mcap", Options(), processes=2, block=5)
    at = int(re.search(r"from state (\d+);", str(e.value)).group(1))
    assert at <= 20 and at % 5 == 0
    got = [f for f in bag.read_support(tmp_path / "o.mcap")]
    assert len(got) == at and f"the {at} frames before it" in str(e.value)


def test_a_worker_that_dies_before_the_next_block_is_handed_out_is_the_same_error(tmp_path,
                                                                                 monkeypatch):
    """The pool can break between two hand-outs (a loaded machine: CI once): the next submit
    raises BrokenProcessPool. That is still the named error with the frames before the lost
    block written, not the executor's exception."""
    import concurrent.futures
    import signal
    from concurrent.futures import ProcessPoolExecutor
    from gait_support import batch
    from gait_support.batch import Options, WorkerDied, decompose_bag
    states = _stamped(_walk_states()[:40])
    src = tmp_path / "w.mcap"
    bag.write_states(src, states)
    parent, real = os.getpid(), batch._decoded_states
    submitted = []

    def dying(raws, times, schema):
        if os.getpid() != parent and times[0] == states[10].stamp_ns:
            os.kill(os.getpid(), signal.SIGKILL)
        return real(raws, times, schema)

    class SlowHandOut(ProcessPoolExecutor):
        def submit(self, fn, /, *args, **kwargs):
            if submitted and submitted[-1] == 10:  # the dying block is out: let it die first
                deadline = time.monotonic() + 20
                while not self._broken and time.monotonic() < deadline:  # (the executor's flag)
                    time.sleep(0.01)
                assert self._broken, "the worker did not die"
            fut = super().submit(fn, *args, **kwargs)
            submitted.append(args[0])
            return fut
    monkeypatch.setattr(batch, "_decoded_states", dying)
    monkeypatch.setattr(concurrent.futures, "ProcessPoolExecutor", SlowHandOut)  # batch's import
    with pytest.raises(WorkerDied, match=r"w\.mcap: a worker process died .* from state \d+;") as e:
        decompose_bag(src, tmp_path / "o.mcap", Options(), processes=2, block=5)
    assert submitted[-1] == 10  # no block was handed out after the break
    at = int(re.search(r"from state (\d+);", str(e.value)).group(1))
    assert at <= 10 and at % 5 == 0
    got = [f for f in bag.read_support(tmp_path / "o.mcap")]
    assert len(got) == at and f"the {at} frames before it" in str(e.value)


def test_the_summary_keeps_only_the_frames_its_peaks_need():
    """The many-trial summary's peaks (each foot's first complete stance) from a bounded set of
    frames equal those from every frame; a three-cycle walk keeps about one cycle."""
    from gait_support.batch import decompose_stream
    from gait_support.decomposition import Decomposer
    from gait_support.model import load_model
    m = load_model("default")
    states = list(bag.read_states(Path(__file__).parents[1] / "bags" / "normal_walk.mcap"))
    period = states[-1].time - states[0].time + (states[1].time - states[0].time)
    walk = []
    for k in range(3):  # the periodic cycle, three times
        for st in states:
            s = type(st)(**{**st.__dict__, "time": st.time + k * period, "stamp_ns": None})
            walk.append(s)
    frames = [(r.layout, r) for r in decompose_stream(iter(walk), Decomposer(m))]
    keep = summary.FirstStances()
    for lay, r in frames:
        if not keep.add(lay, r):
            break
    assert keep.done and len(keep.frames) < len(frames) / 2
    full, kept = summary.peak_table(summary.collect(frames)), summary.peak_table(
        summary.collect(keep.frames))
    assert kept and kept == full


SHARED = Path(__file__).resolve().parents[1].parent / "shared/data/opensim_gait2354"


@pytest.mark.skipif(not (SHARED / "reference_cmc").is_dir(),
                    reason=f"shared OpenSim data not found at {SHARED}")
def test_a_batch_with_an_osim_model_keeps_its_actuators_and_contacts(tmp_path, capsys):
    """Several inputs with ``--model X.osim --actuators … --contacts …``: every trial decomposes
    (the batch used to rebuild its parameters positionally, so the actuators file became the
    threshold, 0.01, and every trial failed with "'float' object is not iterable")."""
    from gait_support.compare_contact import plate_contacts, split_states
    from gait_support.model import write_contacts
    from gait_support.opensim_import import import_trial
    from gait_support.opensim_model import with_contacts
    osim = SHARED / "subject01_simbody_adjusted.osim"
    act = SHARED / "reference_cmc/subject01_walk1_Actuation_force.sto"
    model, states = import_trial(osim, SHARED / "subject01_walk1_ik.mot",
                                 grf=SHARED / "subject01_walk1_grf.xml")  # (a whole stance)
    inp = tmp_path / "in"
    inp.mkdir()
    bag.write_states(inp / "plates.mcap", states)  # one load per foot
    pts = plate_contacts(model, states)
    write_contacts(tmp_path / "c.json", pts)
    bag.write_states(inp / "points.mcap", split_states(with_contacts(model, pts), states))
    out = tmp_path / "out"
    rc = cli_main(["decompose", str(inp / "plates.mcap"), str(inp / "points.mcap"), "-o", str(out),
                   "--model", str(osim), "--actuators", str(act), "--contacts",
                   str(tmp_path / "c.json"), "--workers", "1"])
    printed = capsys.readouterr()
    assert rc == 0, printed.out + printed.err
    rows = {Path(r["input"]).stem: r for r in multi.read_summary(out / "summary.csv")}
    assert {k: r["status"] for k, r in rows.items()} == {"plates": "done", "points": "done"}
    assert all(int(r["frames"]) == len(states) for r in rows.values())
