"""The ``gait-support`` command line: batch tools around the core (no ROS graph needed) and
``run``/``demo``, which start the node suite.

A user error (bad file, bad field) prints one line naming the file and field and exits 2.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path


from .errors import InputError as UserError


DEFAULT_BAG = Path(__file__).resolve().parent.parent / "bags" / "normal_walk.mcap"


def _model(spec: str, actuators=None):
    from .model import load_model
    return load_model(spec, actuators)


class Progress:
    """A progress line on stderr for long inputs (only when stderr is a terminal or forced)."""

    def __init__(self, label: str, total: int | None = None, enabled: bool | None = None):
        self.label, self.total, self.n = label, total, 0
        self.t0 = self.last = time.perf_counter()
        self.enabled = sys.stderr.isatty() if enabled is None else enabled

    def step(self, k: int = 1):
        self.n += k
        now = time.perf_counter()
        if self.enabled and now - self.last > 0.5:
            self.last = now
            rate = self.n / max(now - self.t0, 1e-9)
            tot = f"/{self.total}" if self.total else ""
            sys.stderr.write(f"\r{self.label}: {self.n}{tot} frames, {rate:,.0f} frames/s")
            sys.stderr.flush()

    def done(self):
        if self.enabled:
            sys.stderr.write("\n")


# ------------------------------------------------------------------------------------------------
def cmd_decompose(a) -> int:
    from . import multi
    processes = getattr(a, "processes", 1)
    if multi.wants_batch(a):  # several inputs, a folder or a glob: gait_support.multi
        if processes != 1:
            raise UserError(f"--processes {processes}: for one input; a batch runs its trials in "
                            "parallel (--workers)")
        return multi.cmd_decompose_many(a)
    a.input = a.input[0]
    from .batch import Options, WorkerDied, decompose_bag

    if processes < 0:
        raise UserError(f"--processes {processes}: must be 0 (one per core) or more")
    opts = Options(model=a.model, actuators=a.actuators, contacts=a.contacts,
                   threshold_bw=a.threshold_bw,
                   regularization=a.regularization, contact_model=a.contact_model)
    prog = Progress(f"decompose {a.input}")

    def rejected(rj):
        print(f"{a.input}: state {rj.index} (t={rj.time:.4f} s) skipped: {rj.reason}",
              file=sys.stderr)

    try:
        stats = decompose_bag(a.input, a.output, opts, csv_path=a.csv, processes=processes,
                              on_reject=rejected, on_frames=prog.step)
    except WorkerDied as e:
        print(f"gait-support decompose: {e}", file=sys.stderr)
        return 1
    finally:
        prog.done()
    fps = stats.frames / stats.seconds if stats.seconds else float("nan")
    print(f"{a.output}: {stats.frames} frames decomposed ({fps:,.0f} frames/s), "
          f"{len(stats.rejected)} rejected, largest closure error {stats.max_closure_n:.3g} N "
          f"({stats.max_closure_bw:.3g} BW)")
    warn = stats.contact_warning(a.input)
    if warn:
        print(warn, file=sys.stderr)
    return 0 if stats.frames or not stats.rejected else 1


def _summarize(files, out_dir: Path, foot: str = "r") -> str:
    """Table and figure of a recording (its files in order: a split recording's parts)."""
    import itertools
    from . import bag, report, summary
    s = summary.collect(itertools.chain.from_iterable(bag.read_support(f) for f in files))
    png = out_dir / "summary.png"
    report.draw(s, png, foot=foot)
    return summary.format_table(s) + f"\nSummary figure: {png}"


def cmd_run(a) -> int:
    from .launcher import run_graph
    out = Path(a.output)
    r = run_graph(a.bag, out, model=a.model, rate=a.rate, rrd=not a.no_rrd,
                  rerun_connect=a.rerun_connect, contact_model=a.contact_model,
                  actuators=a.actuators, contacts=a.contacts,
                  domain_id=a.domain_id, loop=a.loop, quiet=a.quiet,
                  split_duration=a.split_duration, split_size=a.split_size)
    bad = {k: v for k, v in r.codes.items() if v not in (0,)}
    files = r.files
    where = (f"{files[0]} … {files[-1].name} ({len(files)} files)" if len(files) > 1
             else str(files[0] if files else r.mcap))
    print(f"{where}: {r.states} states replayed; exit codes {r.codes}")
    if r.rrd:
        print(f"Rerun recording: {r.rrd}  (view: .venv/bin/rerun {r.rrd})")
    if files:
        print(_summarize(files, out))
    return 1 if bad else 0


def cmd_demo(a) -> int:
    a.bag = a.bag or str(DEFAULT_BAG)
    if not Path(a.bag).exists():
        raise UserError(f"{a.bag}: the bundled simulated walk is missing "
                        "(make it with: gait-support simulate --output bags/normal_walk.mcap)")
    return cmd_run(a)


def cmd_report(a) -> int:
    from . import bag, report, summary
    s = summary.collect(bag.read_support(a.input))
    report.draw(s, a.output, foot=a.foot)
    print(summary.format_table(s))
    print(f"{a.output} written")
    return 0


def cmd_view(a) -> int:
    """A Rerun recording (.rrd) of a support MCAP: the seed's figures, events and the 3D view."""
    from . import bag
    from .rerun_view import TIME, CYCLE, record
    frames = list(bag.read_support(a.input))
    if not frames:
        raise UserError(f"{a.input}: no /gait_support/support frames with their layout")
    states = []
    if a.state_rate > 0:
        last = -float("inf")
        for st in bag.read_states(a.states or a.input):
            if st.time >= last + 1.0 / a.state_rate - 1e-9:
                states.append(st)
                last = st.time
        if not states and a.states:
            raise UserError(f"{a.states}: no /gait_support/state messages")
    model = _model(a.model) if states else None
    out = Path(a.output) if a.output else Path(a.input).with_suffix(".rrd")
    info = record(out, frames, states, model=model, foot=a.foot, state_rate=a.state_rate,
                  timeline=TIME if a.timeline == "time" else CYCLE, plot_rate=a.plot_rate or None)
    print(f"{out}: {info['frames']} frames, {info['states']} states in 3D, "
          f"{info['heel_strikes']} heel-strikes, {out.stat().st_size / 1e6:.1f} MB "
          f"({info['seconds']:.1f} s)" + ("" if states else "; no states: plots only (--states BAG)"))
    print(f"open it: .venv/bin/rerun {out}")
    return 0


def cmd_simulate(a) -> int:
    from .simulate import main_simulate
    main_simulate(a.output, duration=a.duration, rate=a.rate, speed=a.speed,
                  construction=a.construction)
    return 0


# ------------------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="gait-support", description="Which muscles hold a walking person up: decompose "
        "the vertical ground-reaction force (Anderson & Pandy 2003).")
    sub = p.add_subparsers(dest="command", required=True)

    d = sub.add_parser("decompose", help="decompose a bag of gait states (MCAP replay analysis)")
    d.add_argument("input", nargs="+", help="MCAP of gait_support_msgs/GaitState; several "
                   "files, a folder or a glob make a batch (run in parallel, see below)")
    d.add_argument("--output", "-o", required=True, help="MCAP of SupportContributions to write "
                   "(a batch: a folder for <stem>.support.mcap)")
    d.add_argument("--csv", help="also write the tidy CSV (one row per frame and contributor; "
                   "a batch: a folder for <stem>.csv)")
    d.add_argument("--model", default="default", help="'default' or an .osim file")
    d.add_argument("--actuators", help="with an .osim model: its CMC actuators (a *_CMC_Actuators"
                   ".xml or Actuation_force.sto) for the residuals and reserves of the states")
    d.add_argument("--contacts", help="a contacts file (JSON, e.g. from import-opensim "
                   "--contact points): the model's contact points")
    d.add_argument("--threshold-bw", type=float, default=0.01,
                   help="enforce contact points whose vertical force exceeds this × BW (seed: 0.01)")
    d.add_argument("--regularization", type=float, default=0.0,
                   help="δ of Eq. 6's ε = δ·λmax(A)² (0: the exact ε → 0⁺ limit)")
    d.add_argument("--contact-model", default="points", choices=("points", "rolling", "weld"),
                   help="points: the seed's spring points; rolling: OpenSim IAA's rolling "
                   "contact at the COP; weld: hindfoot welded in foot-flat")
    d.add_argument("--processes", "-j", type=int, default=1, metavar="N",
                   help="one input: decode, decompose and encode on N worker processes in "
                   "contiguous blocks, written in order (the same output as 1; 0: one per core; "
                   "default 1: in this process)")
    from .multi import add_batch_arguments
    add_batch_arguments(d)
    d.set_defaults(func=cmd_decompose)

    for name, helptext in (("run", "replay a bag through the node suite (three processes)"),
                           ("demo", "run the node suite on the bundled simulated walk")):
        r = sub.add_parser(name, help=helptext)
        if name == "run":
            r.add_argument("bag", help="MCAP of GaitState")
        else:
            r.add_argument("--bag", default=None, help=f"default: {DEFAULT_BAG}")
        r.add_argument("--output", "-o", default="out/run" if name == "run" else "out/demo",
                       help="folder for support.mcap, support.rrd, summary.png")
        r.add_argument("--model", default="default", help="'default' or an .osim file")
        r.add_argument("--actuators", help="with an .osim model: its CMC actuators (reserves)")
        r.add_argument("--contacts", help="a contacts file (JSON): the model's contact points")
        r.add_argument("--rate", type=float, default=1.0, help="factor on the recorded rate")
        r.add_argument("--loop", action="store_true", help="replay until Ctrl-C")
        r.add_argument("--contact-model", default="points", choices=("points", "rolling", "weld"))
        r.add_argument("--no-rrd", action="store_true", help="no Rerun file")
        r.add_argument("--rerun-connect", default="",
                       help="also stream to a Rerun viewer, e.g. rerun+http://127.0.0.1:9876/proxy")
        r.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (default: env or 0)")
        r.add_argument("--split-duration", type=float, default=0.0, metavar="S",
                       help="a new MCAP file every S s of log time (support_0.mcap, _1, …; "
                       "0: one file)")
        r.add_argument("--split-size", type=int, default=0, metavar="BYTES",
                       help="a new MCAP file when one reaches BYTES (0: no limit)")
        r.add_argument("--quiet", action="store_true", help="hide the nodes' logs")
        r.set_defaults(func=cmd_run if name == "run" else cmd_demo)

    im = sub.add_parser("import-opensim", help="an OpenSim model and trial to a bag of gait states")
    im.add_argument("model", help=".osim model")
    im.add_argument("--kinematics", required=True, help="coordinates: IK .mot or Kinematics_q.sto")
    im.add_argument("--speeds", help="Kinematics_u.sto (else q̇ by smoothing-spline derivative)")
    im.add_argument("--accelerations", help="Kinematics_dudt.sto")
    im.add_argument("--forces", help="CMC Actuation_force.sto (muscles, residuals, reserves)")
    im.add_argument("--grf", help="ExternalLoads .xml naming its GRF .mot")
    im.add_argument("--start", type=float, help="s")
    im.add_argument("--end", type=float, help="s")
    im.add_argument("--rate", type=float, help="resample to this rate (Hz)")
    im.add_argument("--output", "-o", required=True, help="MCAP of GaitState to write")
    im.add_argument("--contact", default="foot", choices=("foot", "points"),
                    help="foot: one load per foot at the COP (the force plates as they are); "
                    "points: five contact points per foot placed from the trial's own COP path and "
                    "each plate's load split over them (the seed's contact model; writes the points "
                    "to --contacts-out for decompose/estimate-forces --contacts)")
    im.add_argument("--contacts-out", help="with --contact points: the contacts file to write "
                    "(default: OUTPUT with .contacts.json)")
    im.set_defaults(func=lambda a: __import__("gait_support.opensim_import",
                                              fromlist=["main_import"]).main_import(a))

    so = sub.add_parser("estimate-forces",
                        help="muscle forces by static optimization for a bag of gait states")
    so.add_argument("input", help="MCAP of GaitState (kinematics and contact loads)")
    so.add_argument("--model", default="default", help="'default' or an .osim file")
    so.add_argument("--actuators", help="with an .osim model: its CMC actuators (reserves)")
    so.add_argument("--contacts", help="a contacts file (JSON): the model's contact points")
    so.add_argument("--output", "-o", required=True, help="MCAP of GaitState with forces")
    so.set_defaults(func=lambda a: __import__("gait_support.static_optimization",
                                              fromlist=["main_estimate"]).main_estimate(a))

    cf = sub.add_parser("check-findings",
                        help="check the seed's findings (Anderson & Pandy 2003) on a trial")
    cf.add_argument("input", help="MCAP with /gait_support/support and /gait_support/layout")
    cf.add_argument("--foot", default="r", choices=("r", "l"))
    cf.set_defaults(func=lambda a: __import__("gait_support.findings",
                                              fromlist=["main_findings"]).main_findings(a))

    rp = sub.add_parser("report", help="draw the seed's figures from a support MCAP")
    rp.add_argument("input", help="MCAP with /gait_support/support and /gait_support/layout")
    rp.add_argument("--output", "-o", default="report.png", help=".png or .pdf")
    rp.add_argument("--foot", default="r", choices=("r", "l"))
    rp.set_defaults(func=cmd_report)

    v = sub.add_parser("view", help="write a Rerun recording (.rrd) of a support MCAP")
    v.add_argument("input", help="MCAP with /gait_support/support and /gait_support/layout "
                   "(the logger's MCAP also has the states)")
    v.add_argument("--output", "-o", default=None, help=".rrd to write (default: input.rrd)")
    v.add_argument("--states", default=None,
                   help="MCAP of GaitState for the 3D view when the input has none "
                   "(e.g. the input of `gait-support decompose`)")
    v.add_argument("--model", default="default", help="'default' or an .osim file (skeleton)")
    v.add_argument("--foot", default="r", choices=("r", "l"), help="reference foot (gait cycle)")
    v.add_argument("--state-rate", type=float, default=50.0,
                   help="Hz of trial time of the 3D view (0: no 3D)")
    v.add_argument("--plot-rate", type=float, default=0.0,
                   help="Hz of trial time kept in the plots (0: every frame; 250 makes a 1 kHz "
                   "trial ~3x smaller)")
    v.add_argument("--timeline", default="cycle", choices=("cycle", "time"),
                   help="timeline the recording opens on")
    v.set_defaults(func=cmd_view)

    s = sub.add_parser("simulate", help="simulate normal walking on the default model")
    s.add_argument("--output", "-o", required=True, help="MCAP of GaitState to write")
    s.add_argument("--duration", type=float, default=None, help="s (default: one gait cycle)")
    s.add_argument("--rate", type=float, default=200.0, help="Hz")
    s.add_argument("--speed", type=float, default=None,
                   help="m/s (default and, for the optimized walk, only: 1.1)")
    s.add_argument("--construction", default="optimized",
                   choices=("optimized", "grf", "kinematics"),
                   help="optimized: the kinematics of one optimization over the cycle, stored "
                   "(the bundled walk); grf: the designed vertical GRF first, the stance legs by "
                   "IK; kinematics: the normative angles first, the GRF from the COM (see "
                   "gait_support/simulate.py)")
    s.set_defaults(func=cmd_simulate)

    cc = sub.add_parser("compare-contact", help="one trial decomposed with the three contact "
                        "models (points, rolling, weld), per group and stance phase")
    cc.add_argument("trial", nargs="?", default=str(DEFAULT_BAG),
                    help="MCAP of GaitState with per-point contact (default: the bundled "
                    "simulated walk), or 'opensim' / the OpenSim data folder (subject01's CMC "
                    "window, force plates split over five points per foot)")
    cc.add_argument("--output", "-o", default="out/compare_contact",
                    help="folder for <trial>_contact.csv and .png")
    cc.add_argument("--model", default="default", help="model of an MCAP's states")
    cc.add_argument("--foot", default="r", choices=("r", "l"), help="reference foot")
    cc.add_argument("--threshold-bw", type=float, default=0.01,
                    help="enforce contact points whose vertical force exceeds this × BW")
    cc.add_argument("--max-frames", type=int, default=None, help="only the first N states")
    cc.add_argument("--actuators", help="the model's residual and reserve actuators (as for "
                    "decompose)")
    cc.add_argument("--contacts", help="a contacts file (JSON, e.g. from import-opensim "
                    "--contact points): the points the states were made with")
    cc.set_defaults(func=lambda a: 0 if __import__(
        "gait_support.compare_contact", fromlist=["run"]).run(
        a.trial, a.output, a.model, a.foot, a.threshold_bw, a.max_frames,
        actuators=a.actuators, contacts=a.contacts) else 1)

    co = sub.add_parser("compare-opensim", help="our decomposition against OpenSim 4.6 "
                        "InducedAccelerations on subject01's CMC trial (runs OpenSim)")
    co.add_argument("--data", default=None, help="the OpenSim data folder (default: "
                    "$GAIT_SUPPORT_OPENSIM_DATA or ../shared/data/opensim_gait2354)")
    co.add_argument("--output", "-o", default="out/compare_opensim",
                    help="folder for compare_opensim.csv/.png/.json and OpenSim's run")
    co.add_argument("--kinematics", default="cmc", choices=("cmc", "ik"),
                    help="ours: CMC's q/u/udot (the states OpenSim reads) or IK + 6 Hz spline")
    co.add_argument("--frames", default="actuation", choices=("actuation", "all"),
                    help="OpenSim's frames: the 54 Actuation_force rows, or all 522 states rows")
    co.add_argument("--iaa-dir", default=None,
                    help="read an earlier OpenSim IAA results folder instead of running it")
    co.add_argument("--friction-coefficient", type=float, default=0.5,
                    help="RollingOnSurfaceConstraint's (OpenSim default 0.5)")
    co.add_argument("--contact-radius", type=float, default=0.01,
                    help="RollingOnSurfaceConstraint's, m (OpenSim default 0.01)")
    co.add_argument("--residuals", default="cmc", choices=("cmc", "coordinate"),
                    help="OpenSim's FX..MZ: CMC's point/torque actuators or coordinate actuators")
    co.add_argument("--repeat", type=int, default=5, help="timing repetitions of ours")
    co.set_defaults(func=lambda a: __import__(
        "gait_support.compare_opensim", fromlist=["main_compare"]).main_compare(a))
    return p


def main(argv=None) -> int:
    # per-frame work is small matrices: BLAS threads only contend (set before numpy loads)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (UserError, FileNotFoundError, IsADirectoryError, PermissionError) as e:
        print(f"gait-support {args.command}: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
