"""Soak: the whole graph (replay → decomposition → logger) at 1 kHz for a long time.

    scripts/ros_env.sh .venv/bin/python benchmarks/soak.py                 # 10 min, 1 kHz
    scripts/ros_env.sh .venv/bin/python benchmarks/soak.py --duration 30   # the short version
    options: --rate-hz 1000  --rrd (also write the Rerun .rrd)  --out out/soak  --json FILE
             --fastdds-profile XML (compare transports)  --domain-id N (default: a free one)
             experiments, not how the nodes run: --pin split|helpers (CPU affinity of the
             threads), --nice N (autogroup nice of the replay and the logger)

The states: bags/normal_walk.mcap resampled to --rate-hz (linear interpolation) if it is there,
else the synthetic walk of tests/walk.py generated at that rate; one gait cycle, replayed in a
loop (trial time keeps increasing). Every node is a process of its own, as `gait-support run`
starts them (replay with wait_for_subscribers, decomposition, logger to MCAP).

Measured and printed (and written as JSON): states published / received / decomposed /
recorded, dropped frames at each hop, frames flagged after a gap, resident memory of every node
(start after warm-up, end, growth, slope per minute), CPU per node (% of one core), end-to-end
latency (state stamp at the replay → support received by the logger: median, p99, max), and whether
the MCAP is complete (summary, index). Exit 0 when nothing was dropped and the MCAP is complete.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT))  # this checkout's package (the nodes run from it too: cwd=ROOT)

import numpy as np  # noqa: E402
import psutil  # noqa: E402

BUNDLED = ROOT / "bags" / "normal_walk.mcap"
WARMUP_S = 10.0  # memory before this is start-up (imports, model, first allocations)
LATENCY_WARMUP_S = 2.0  # s of trial time at the start of the stream left out of "steady" latency


# --------------------------------------------------------------------------------------------
# States at the rate asked
# --------------------------------------------------------------------------------------------
def resample(states, rate_hz: float):
    """Linear interpolation of every array of a stream of states (same names throughout)."""
    from gait_support.state import GaitState
    t = np.array([s.time for s in states])
    tt = np.arange(t[0], t[-1], 1.0 / rate_hz)
    fields = ("q", "qd", "qdd", "muscle_forces", "actuator_forces", "contact_positions",
              "contact_forces", "foot_forces", "foot_cops", "foot_torques")
    stacks = {f: np.stack([np.asarray(getattr(s, f), float) for s in states]) for f in fields}
    s0 = states[0]
    out = []
    for x in tt:
        i = min(max(int(np.searchsorted(t, x, side="right")) - 1, 0), len(t) - 2)
        w = (x - t[i]) / (t[i + 1] - t[i])
        kw = {f: (1 - w) * stacks[f][i] + w * stacks[f][i + 1] for f in fields}
        out.append(GaitState(time=float(x), coordinate_names=s0.coordinate_names,
                             muscle_names=s0.muscle_names, actuator_names=s0.actuator_names,
                             contact_names=s0.contact_names, contact_feet=s0.contact_feet,
                             foot_names=s0.foot_names, foot_bodies=s0.foot_bodies,
                             model=s0.model, body_weight=s0.body_weight, **kw))
    return out


def make_bag(path: Path, rate_hz: float) -> tuple[int, str]:
    from gait_support import bag
    if BUNDLED.exists():
        states = list(bag.read_states(BUNDLED))
        src = f"{BUNDLED.name} resampled to {rate_hz:g} Hz"
        cycle = states  # the whole bundled walk
        states = resample(cycle, rate_hz)
    else:
        from graph_helpers import walk_states
        states = walk_states(duration=1.1, rate=rate_hz)  # one gait cycle of tests/walk.py
        src = f"synthetic walk (tests/walk.py) at {rate_hz:g} Hz"
    return bag.write_states(path, states), src


# --------------------------------------------------------------------------------------------
# The graph
# --------------------------------------------------------------------------------------------
def node(name, params, env, log_dir, profile: Path | None = None):
    prof = ["-m", "cProfile", "-o", str(profile)] if profile else []
    cmd = [sys.executable, *prof, "-m", f"gait_support.nodes.{name}", "--ros-args"]
    for k, v in params.items():
        if v == "":
            continue
        cmd += ["-p", f"{k}:={('true' if v else 'false') if isinstance(v, bool) else v}"]
    log = open(log_dir / f"{name}.log", "w")
    p = subprocess.Popen(cmd, env=env, cwd=str(ROOT), stdout=log, stderr=subprocess.STDOUT,
                         start_new_session=True)
    p.log = log_dir / f"{name}.log"
    return p


def pin_threads(procs, mode: str = "split") -> str:
    """Experiment, CPU affinity of the graph's threads. ``split``: the decomposition's Python
    thread alone on the last CPU, every other thread of the graph (its DDS threads, the replay,
    the logger) on the others; ``helpers``: only those other threads on the first CPU, the
    decomposition's Python thread free to run on any."""
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        return "one CPU: nothing pinned"
    if mode == "helpers":
        hot, rest = set(cpus), {cpus[0]}
    else:
        hot, rest = {cpus[-1]}, set(cpus[:-1])
    for k, p in procs.items():
        for t in psutil.Process(p.pid).threads():
            os.sched_setaffinity(t.id, hot if (k == "decomposition" and t.id == p.pid) else rest)
    return (f"{mode}: the decomposition's Python thread on CPUs {sorted(hot)}, the other threads "
            f"of the graph on {sorted(rest)}")


def nice_helpers(procs, nice: int) -> str:
    """Experiment: the replay's and the logger's scheduling groups (each node is a session of its
    own, so an autogroup of its own) get this nice value: they yield to the decomposition."""
    done = []
    for k in ("replay", "logger"):
        try:
            Path(f"/proc/{procs[k].pid}/autogroup").write_text(str(int(nice)))
            done.append(k)
        except OSError as e:
            return f"autogroup nice not set: {e}"
    return f"autogroup nice {nice} for {', '.join(done)}"


def realtime(procs, priority: int, nodes=("decomposition",)) -> str:
    """Experiment: every thread of these nodes under SCHED_FIFO (as ``chrt -a -f -p``; needs
    CAP_SYS_NICE): the decomposition at ``priority``, the replay one above, the logger one below.
    The kernel's RT throttling still leaves other processes 5 % of each CPU."""
    offset = {"replay": 1, "decomposition": 0, "logger": -1}
    done = []
    for k in nodes:
        pid = procs[k].pid
        tids = sorted(int(t) for t in os.listdir(f"/proc/{pid}/task"))
        prio = max(1, min(99, priority + offset[k]))
        try:
            for t in tids:
                os.sched_setscheduler(t, os.SCHED_FIFO, os.sched_param(prio))
        except OSError as e:
            return f"SCHED_FIFO not set: {e}"
        done.append(f"{k} {prio} ({len(tids)} threads)")
    return "SCHED_FIFO: " + ", ".join(done)


def wait_log(p, text, timeout=120.0):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if text in p.log.read_text(errors="replace"):
            return True
        if p.poll() is not None:
            return False
        time.sleep(0.1)
    return False


def stop(p, timeout=30.0) -> int:
    if p.poll() is None:
        p.send_signal(signal.SIGINT)
    try:
        return p.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        p.kill()
        return p.wait()


class Sampler:
    """RSS and CPU time of each node, once a second."""

    def __init__(self, procs: dict):
        self.ps = {k: psutil.Process(p.pid) for k, p in procs.items()}
        self.rows = []  # (t, {name: (rss, cpu_s)})

    def sample(self):
        row = {}
        for k, p in self.ps.items():
            try:
                ct = p.cpu_times()
                main = next((t.user_time + t.system_time for t in p.threads() if t.id == p.pid),
                            float("nan"))  # the Python thread (the rest: DDS, logging threads)
                row[k] = (p.memory_info().rss, ct.user + ct.system, main)
            except psutil.NoSuchProcess:
                pass
        self.rows.append((time.monotonic(), row))

    def report(self, t_start: float) -> dict:
        out = {}
        for k in self.ps:
            pts = [(t - t_start, r[k]) for t, r in self.rows if k in r]
            if len(pts) < 3:
                continue
            t = np.array([x for x, _ in pts])
            rss = np.array([v[0] for _, v in pts]) / 2**20
            cpu = np.array([v[1] for _, v in pts])
            cpu_main = np.array([v[2] for _, v in pts])
            warm = t >= min(WARMUP_S, t[-1] / 3)
            tw, rw = t[warm], rss[warm]
            slope = float(np.polyfit(tw / 60.0, rw, 1)[0]) if len(tw) > 2 else float("nan")
            n = max(1, len(tw) // 10)
            out[k] = {
                "rss_start_mb": float(np.median(rw[:n])), "rss_end_mb": float(np.median(rw[-n:])),
                "rss_growth_mb": float(np.median(rw[-n:]) - np.median(rw[:n])),
                "rss_max_mb": float(rss.max()), "rss_slope_mb_per_min": slope,
                "cpu_percent": float(100 * (cpu[warm][-1] - cpu[warm][0]) / (tw[-1] - tw[0])),
                "cpu_main_thread_percent": float(100 * (cpu_main[warm][-1] - cpu_main[warm][0])
                                                 / (tw[-1] - tw[0])),
            }
        return out


# --------------------------------------------------------------------------------------------
# What the MCAP holds
# --------------------------------------------------------------------------------------------
def _stamp(data: bytes) -> int:
    sec, nsec = struct.unpack_from("<iI", data, 4)  # after the 4-byte CDR encapsulation header
    return sec * 1_000_000_000 + nsec


def _trial_time(data: bytes) -> float:
    # header: stamp (8) + frame_id (uint32 length incl. NUL + bytes), then float64 aligned to 8
    (n,) = struct.unpack_from("<I", data, 12)
    off = 8 + 4 + n
    off += (-off) % 8
    return struct.unpack_from("<d", data, 4 + off)[0]


def _support_status(data: bytes) -> int:
    """The status byte of a SupportContributions in CDR (parsed forward; offsets from byte 4)."""
    mv, o = memoryview(data)[4:], 0

    def align(o, n):
        return o + (-o) % n

    def u32(o):
        o = align(o, 4)
        return struct.unpack_from("<I", mv, o)[0], o + 4

    o = 8  # stamp
    n, o = u32(o)
    o += n  # frame_id
    o = align(o, 8) + 8  # trial_time
    _, o = u32(o)  # layout_id
    for _ in range(5):  # fz_right, fz_left, fz_total, com_az, fz_per_newton
        n, o = u32(o)
        if n:
            o = align(o, 8) + 8 * n
    o = align(o, 8) + 8 * 8  # totals, measured, closure errors
    for _ in range(2):  # enforced_points, events
        n, o = u32(o)
        for _ in range(n):
            k, o = u32(o)
            o += k
    return mv[o]


def check_mcap(path: Path) -> dict:
    from gait_support import bag, topics as T
    counts, lat, lat_pub, status_after_gap = {}, [], [], 0
    state_times, support_times = [], []
    with bag.BagReader(path) as r:
        for m in r.raw_messages():
            counts[m.topic] = counts.get(m.topic, 0) + 1
            if m.topic == T.SUPPORT:
                lat.append(m.log_time_ns - _stamp(m.data))
                # publish time: the DDS source timestamp of the support message (the logger
                # records it): state sampled -> its contribution sent by the decomposition node
                lat_pub.append(m.publish_time_ns - _stamp(m.data))
                support_times.append(_trial_time(m.data))
                status_after_gap += _support_status(m.data) == 1
            elif m.topic == T.STATE:
                state_times.append(_trial_time(m.data))
        rep = r.report
    lat_ms = np.array(lat) / 1e6
    lat_pub_ms = np.array(lat_pub) / 1e6
    # steady state: without the first LATENCY_WARMUP_S s of the stream (start-up: first frames,
    # the layout, endpoints still matching)
    st_arr = np.array(support_times)
    steady = st_arr >= (st_arr.min() + LATENCY_WARMUP_S) if len(st_arr) else st_arr.astype(bool)
    st, su = np.array(state_times), np.array(support_times)
    return {
        "complete": bool(rep.complete and not rep.problems), "report": str(rep),
        "states": counts.get(T.STATE, 0), "supports": counts.get(T.SUPPORT, 0),
        "layouts": counts.get(T.LAYOUT, 0), "statuses": counts.get(T.STATUS, 0),
        "supports_flagged_after_gap": int(status_after_gap),
        "states_without_support": int(len(np.setdiff1d(st, su))),
        "supports_without_state": int(len(np.setdiff1d(su, st))),
        "duplicate_supports": int(len(su) - len(np.unique(su))),
        "states_in_order": bool(np.all(np.diff(st) > 0)) if len(st) > 1 else True,
        "latency_ms_median": float(np.median(lat_ms)) if len(lat_ms) else float("nan"),
        "latency_ms_p99": float(np.percentile(lat_ms, 99)) if len(lat_ms) else float("nan"),
        "latency_ms_max": float(lat_ms.max()) if len(lat_ms) else float("nan"),
        "output_latency_ms_median": float(np.median(lat_pub_ms)) if len(lat_pub_ms) else
        float("nan"),
        "output_latency_ms_p99": float(np.percentile(lat_pub_ms, 99)) if len(lat_pub_ms) else
        float("nan"),
        "output_latency_ms_max": float(lat_pub_ms.max()) if len(lat_pub_ms) else float("nan"),
        "steady_latency_ms_p99": float(np.percentile(lat_ms[steady], 99)) if steady.any() else
        float("nan"),
        "steady_output_latency_ms_p99": float(np.percentile(lat_pub_ms[steady], 99))
        if steady.any() else float("nan"),
        "mcap_mb": path.stat().st_size / 2**20,
    }


def udp_counters() -> dict:
    """The machine's UDP counters (Linux /proc/net/snmp): RcvbufErrors are datagrams dropped
    because a socket's receive buffer was full (DDS over UDP then repairs them, late)."""
    try:
        lines = [ln.split() for ln in Path("/proc/net/snmp").read_text().splitlines()
                 if ln.startswith("Udp:")]
        return {k: int(v) for k, v in zip(lines[0][1:], lines[1][1:])}
    except (OSError, IndexError, ValueError):
        return {}


def socket_drops(pids) -> dict:
    """Per process: UDP datagrams its own sockets dropped (receive buffer full), from
    /proc/net/udp's ``drops`` of the socket inodes the process holds (Linux)."""
    try:
        drops = {}
        for ln in Path("/proc/net/udp").read_text().splitlines()[1:]:
            f = ln.split()
            drops[f[9]] = int(f[12])
    except (OSError, IndexError, ValueError):
        return {}
    out = {}
    for name, pid in pids.items():
        n = 0
        try:
            for fd in Path(f"/proc/{pid}/fd").iterdir():
                try:
                    target = os.readlink(fd)
                except OSError:
                    continue
                if target.startswith("socket:["):
                    n += drops.get(target[8:-1], 0)
        except OSError:
            continue
        out[name] = n
    return out


def _counts_from_logs(log_dir: Path) -> dict:
    import re
    out = {}
    txt = (log_dir / "replay.log").read_text(errors="replace")
    m = re.findall(r"(\d+) states published", txt)
    out["replay_published"] = int(m[-1]) if m else None
    txt = (log_dir / "decomposition.log").read_text(errors="replace")
    m = re.findall(r"(\d+) states received, (\d+) frames published, (\d+) rejected, (\d+) gaps, "
                   r"(\d+) states missed", txt)
    if m:
        r, p, j, g, x = map(int, m[-1])
        out.update(decomposition_received=r, decomposition_published=p,
                   decomposition_rejected=j, decomposition_gaps=g, decomposition_missed=x)
    return out


# --------------------------------------------------------------------------------------------
def run(duration: float, rate_hz: float = 1000.0, out_dir: Path = ROOT / "out" / "soak",
        rrd: bool = False, domain_id: int | None = None, quiet: bool = False,
        profile: tuple = (), fastdds_profile: str | None = None, pin: str | None = None,
        nice: int = 0, logger_compression: str = "", rt_priority: int = 0,
        rt_nodes=("decomposition",)) -> dict:
    from gait_support.rosenv import child_environment
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    log_dir = out_dir / "logs"
    log_dir.mkdir(exist_ok=True)
    say = (lambda *a: None) if quiet else (lambda *a: print(*a, flush=True))
    bag_path = out_dir / f"walk_{rate_hz:g}hz.mcap"
    n_states, src = make_bag(bag_path, rate_hz)
    say(f"soak: {src}: {n_states} states per loop, {duration:g} s at {rate_hz:g} Hz")
    if domain_id is None:
        # the tests' lock: a domain no other run uses (not $ROS_DOMAIN_ID: scripts/ros_env.sh
        # sets 0, which a demo, a test or another soak on this machine may be using too)
        from conftest import claim_domain_id
        domain_id = claim_domain_id()
    env = child_environment(domain_id=domain_id, log_dir=str(out_dir / "ros_log"))
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    if fastdds_profile:  # another Fast DDS profile (to compare transports); the nodes keep it
        env["FASTDDS_DEFAULT_PROFILES_FILE"] = str(Path(fastdds_profile).resolve())
    mcap = out_dir / "support.mcap"
    procs = {}
    prof = {k: (out_dir / f"{k}.prof" if k in profile else None)
            for k in ("logger", "decomposition", "replay")}
    procs["logger"] = node("logger", {"output": str(mcap), "rrd": str(out_dir / "support.rrd")
                                      if rrd else "", "compression": logger_compression},
                           env, log_dir, prof["logger"])
    procs["decomposition"] = node("decomposition", {}, env, log_dir, prof["decomposition"])
    for k in ("logger", "decomposition"):
        if not wait_log(procs[k], "recording" if k == "logger" else "contact model"):
            raise SystemExit(f"soak: {k} did not start:\n{procs[k].log.read_text()}")
    procs["replay"] = node("replay", {"bag": str(bag_path), "rate": 1.0, "loop": True,
                                      "wait_for_subscribers": 2,
                                      "wait_for_support_subscribers": 1}, env, log_dir,
                                 prof["replay"])
    if not wait_log(procs["replay"], "states,"):
        raise SystemExit(f"soak: replay did not start:\n{procs['replay'].log.read_text()}")
    if pin:
        say("soak: pinned: " + pin_threads(procs, pin))
    if nice:
        say("soak: " + nice_helpers(procs, nice))
    if rt_priority:
        say("soak: " + realtime(procs, rt_priority, rt_nodes))
    sampler = Sampler(procs)
    t0 = time.monotonic()
    load0 = os.getloadavg()
    cpu0 = psutil.cpu_times()
    udp0 = udp_counters()
    next_print = t0 + 60
    try:
        while time.monotonic() - t0 < duration:
            sampler.sample()
            for k, p in procs.items():
                if p.poll() is not None:
                    raise SystemExit(f"soak: {k} exited with {p.returncode}:\n"
                                     f"{p.log.read_text()[-3000:]}")
            if time.monotonic() >= next_print:
                rows = sampler.rows[-1][1]
                say(f"  {time.monotonic() - t0:5.0f} s  " + "  ".join(
                    f"{k} {v[0] / 2**20:.0f} MB" for k, v in rows.items()))
                next_print += 60
            time.sleep(1.0)
        sampler.sample()
        cpu1 = psutil.cpu_times()
        udp1 = udp_counters()
        drops = socket_drops({k: p.pid for k, p in procs.items()})
    finally:
        codes = {"replay": stop(procs["replay"])}
        time.sleep(2.0)  # the decomposition and the logger take what is in flight
        codes["decomposition"] = stop(procs["decomposition"])
        time.sleep(1.0)
        codes["logger"] = stop(procs["logger"], timeout=60)
    busy = sum(cpu1) - sum(cpu0)
    res = {"duration_s": duration, "rate_hz": rate_hz, "source": src, "exit_codes": codes,
           "realtime_priority": rt_priority, "realtime_nodes": list(rt_nodes) if rt_priority
           else [],
           "domain_id": int(env["ROS_DOMAIN_ID"]),
           "fastdds_profile": env["FASTDDS_DEFAULT_PROFILES_FILE"],
           "nodes": sampler.report(t0), "cpus": psutil.cpu_count(),
           # the whole machine (other users' jobs too): how much of its CPU was left
           "machine_idle_percent": 100.0 * (cpu1.idle - cpu0.idle) / busy if busy else 0.0,
           "load_average_start": load0, "load_average": os.getloadavg(),
           # the whole machine: UDP datagrams received and dropped (receive buffer full)
           "udp": {k: udp1.get(k, 0) - udp0.get(k, 0) for k in ("InDatagrams", "RcvbufErrors")},
           # of those, the datagrams the graph's own sockets dropped (since each node started)
           "udp_drops_by_node": drops}
    res.update(_counts_from_logs(log_dir))
    res["mcap"] = check_mcap(mcap)
    pub = res.get("replay_published") or 0
    m = res["mcap"]
    res["dropped"] = {
        "replay_to_decomposition": pub - res.get("decomposition_received", 0),
        "decomposition_to_logger": res.get("decomposition_published", 0) - m["supports"],
        "replay_to_logger": pub - m["states"],
        "states_without_support": m["states_without_support"],
    }
    res["ok"] = (all(v == 0 for v in res["dropped"].values()) and m["complete"]
                 and res.get("decomposition_rejected", 1) == 0 and m["duplicate_supports"] == 0
                 and m["supports_without_state"] == 0 and all(c == 0 for c in codes.values()))
    return res


def print_report(r: dict):
    print(f"\nsoak {r['duration_s']:g} s at {r['rate_hz']:g} Hz ({r['source']}): "
          f"{'OK' if r['ok'] else 'PROBLEMS'}")
    print(f"  states published {r.get('replay_published')}, decomposition received "
          f"{r.get('decomposition_received')}, decomposed {r.get('decomposition_published')}, "
          f"rejected {r.get('decomposition_rejected')}, gaps {r.get('decomposition_gaps')}, "
          f"missed {r.get('decomposition_missed')}")
    m = r["mcap"]
    print(f"  MCAP: {m['states']} states, {m['supports']} supports, complete={m['complete']}, "
          f"{m['mcap_mb']:.0f} MB; flagged after gap {m['supports_flagged_after_gap']}")
    print(f"  dropped: {r['dropped']}")
    print(f"  latency state→support recorded: median {m['latency_ms_median']:.2f} ms, "
          f"p99 {m['latency_ms_p99']:.2f} ms, max {m['latency_ms_max']:.1f} ms")
    print(f"  latency state→support sent (decomposition output): median "
          f"{m['output_latency_ms_median']:.2f} ms, p99 {m['output_latency_ms_p99']:.2f} ms, "
          f"max {m['output_latency_ms_max']:.1f} ms")
    print(f"  after the first {LATENCY_WARMUP_S:g} s: p99 recorded "
          f"{m['steady_latency_ms_p99']:.2f} ms, p99 sent "
          f"{m['steady_output_latency_ms_p99']:.2f} ms")
    for k, v in r["nodes"].items():
        print(f"  {k:14s} CPU {v['cpu_percent']:5.1f} % (Python thread "
              f"{v.get('cpu_main_thread_percent', float('nan')):4.1f} %)  RSS {v['rss_start_mb']:.1f} → "
              f"{v['rss_end_mb']:.1f} MB (growth {v['rss_growth_mb']:+.1f} MB, "
              f"{v['rss_slope_mb_per_min']:+.2f} MB/min, max {v['rss_max_mb']:.1f})")
    print(f"  machine: {r['cpus']} CPUs, {r['machine_idle_percent']:.0f} % idle during the run, "
          f"load average {' '.join(f'{x:.1f}' for x in r.get('load_average_start', ()))} at the "
          f"start, {' '.join(f'{x:.1f}' for x in r['load_average'])} at the end; UDP datagrams "
          f"received {r['udp'].get('InDatagrams', 0)}, dropped (receive buffer full) "
          f"{r['udp'].get('RcvbufErrors', 0)}, by the graph's own sockets "
          f"{r.get('udp_drops_by_node', {})}")
    print(f"  exit codes {r['exit_codes']}; ROS domain {r.get('domain_id')}, Fast DDS profile "
          f"{r.get('fastdds_profile')}")


def main(argv=None) -> int:
    a = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    a.add_argument("--duration", type=float, default=600.0, help="s (default 600)")
    a.add_argument("--rate-hz", type=float, default=1000.0)
    a.add_argument("--rrd", action="store_true", help="the logger also writes the Rerun .rrd")
    a.add_argument("--out", default=str(ROOT / "out" / "soak"))
    a.add_argument("--json", default=None, help="write the numbers here (default OUT/soak.json)")
    a.add_argument("--domain-id", type=int, default=None)
    a.add_argument("--profile", nargs="*", default=(),
                   choices=("logger", "decomposition", "replay"),
                   help="run these nodes under cProfile (OUT/NODE.prof; slows them down)")
    a.add_argument("--pin", choices=("split", "helpers"), default=None,
                   help="experiment, CPU affinity: split (the decomposition's Python thread alone "
                   "on one CPU, the rest on the other) or helpers (only the rest on one CPU)")
    a.add_argument("--nice", type=int, default=0,
                   help="experiment: this autogroup nice value for the replay and the logger")
    a.add_argument("--realtime", type=int, default=0, metavar="PRIORITY",
                   help="experiment: the decomposition node's threads under SCHED_FIFO at this "
                   "priority (1-99; needs CAP_SYS_NICE)")
    a.add_argument("--realtime-nodes", nargs="+", default=["decomposition"],
                   choices=("replay", "decomposition", "logger"),
                   help="with --realtime: these nodes (the replay one priority above, the logger "
                   "one below)")
    a.add_argument("--logger-compression", default="", choices=("", "zstd", "lz4", "none"),
                   help="the logger's chunk compression (default: the logger's own, zstd)")
    a.add_argument("--fastdds-profile", default=None,
                   help="a Fast DDS XML profile instead of config/fastdds_localhost.xml")
    args = a.parse_args(argv)
    r = run(args.duration, args.rate_hz, Path(args.out), rrd=args.rrd, domain_id=args.domain_id,
            profile=tuple(args.profile), fastdds_profile=args.fastdds_profile, pin=args.pin,
            nice=args.nice, logger_compression=args.logger_compression,
            rt_priority=args.realtime, rt_nodes=tuple(args.realtime_nodes))
    print_report(r)
    Path(args.json or Path(args.out) / "soak.json").write_text(json.dumps(r, indent=2))
    return 0 if r["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
