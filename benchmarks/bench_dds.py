"""GaitState over DDS between two processes on loopback (the project's Fast DDS profile):
latency at 1 kHz and the highest rate received without loss, per executor."""
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from gait_support.rosenv import child_environment

HERE = Path(__file__).resolve().parent
SECONDS = 3.0


def run(kind, rate_hz, env):
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "lat.json"
        sub = subprocess.Popen([sys.executable, str(HERE / "dds_peer.py"), "sub", kind,
                                str(SECONDS + 6), str(out)], env=env)
        pub = subprocess.run([sys.executable, str(HERE / "dds_peer.py"), "pub", str(rate_hz),
                              str(SECONDS)], env=env, capture_output=True, text=True, timeout=120)
        sub.wait(timeout=120)
        sent = json.loads(pub.stdout.splitlines()[-1])
        lat = np.array(json.loads(out.read_text())) / 1e6
    return sent, lat


def main():
    env = child_environment(domain_id=101 + os.getpid() % 100,
                            log_dir=tempfile.mkdtemp(prefix="bench_ros_log_"))
    res = {}
    for kind in ("single", "events"):
        sent, lat = run(kind, 1000, env)
        res[f"{kind}: 1 kHz sent/received"] = f"{sent['sent']}/{len(lat)}"
        res[f"{kind}: 1 kHz latency median [ms]"] = float(np.median(lat))
        res[f"{kind}: 1 kHz latency p99 [ms]"] = float(np.percentile(lat, 99))
        sent, lat = run(kind, 0, env)
        res[f"{kind}: flat out sent [msg/s]"] = sent["sent"] / sent["seconds"]
        res[f"{kind}: flat out received [msg/s]"] = len(lat) / sent["seconds"]
        res[f"{kind}: flat out publish() failures (history full)"] = sent["failed"]
    return res
