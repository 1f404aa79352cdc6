"""The short soak: the graph at 1 kHz for 30 s (benchmarks/soak.py; the long one: 10 min).

Always, whatever the machine's load: the MCAP is complete; the logger recorded every state the
replay published and every frame the decomposition published; no frame is invented or doubled;
every state without a frame is one the decomposition knows it missed (counted by DDS sequence
number) and the frame after each gap is flagged; every node exits 0; resident memory is flat.

No dropped frame at all: asserted unless the decomposition node used (nearly) a whole core or the
machine had less than 15 % of its CPU left (too slow or too busy for 1 kHz — other users' jobs
count): then the test reports the numbers and xfails. GAIT_SUPPORT_SOAK_HZ / _S change rate and
duration.
"""
import os
import sys
from pathlib import Path

import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

RATE = float(os.environ.get("GAIT_SUPPORT_SOAK_HZ", "1000"))
DURATION = float(os.environ.get("GAIT_SUPPORT_SOAK_S", "30"))


def test_short_soak(tmp_path):
    import soak
    r = soak.run(DURATION, RATE, tmp_path / "soak", quiet=True)
    soak.print_report(r)
    m, d = r["mcap"], r["dropped"]
    assert r["exit_codes"] == {"replay": 0, "decomposition": 0, "logger": 0}
    assert m["complete"], m["report"]
    assert d["replay_to_logger"] == 0 and d["decomposition_to_logger"] == 0, d
    assert m["duplicate_supports"] == 0 and m["supports_without_state"] == 0
    assert m["states_in_order"]
    assert r["decomposition_rejected"] == 0
    # what the decomposition did not get, it knows it did not get (and says so on the frames)
    assert d["replay_to_decomposition"] == r["decomposition_missed"] == m["states_without_support"]
    assert m["supports_flagged_after_gap"] == r["decomposition_gaps"]
    for name, v in r["nodes"].items():
        # after warm-up: a few MB of allocator noise at most, not a leak
        assert v["rss_growth_mb"] < 15, (name, v)
    if d["replay_to_decomposition"]:
        cpu = r["nodes"]["decomposition"]["cpu_percent"]
        idle = r["machine_idle_percent"]
        if cpu >= 90 or idle < 15:
            pytest.xfail(f"{d['replay_to_decomposition']} of {r['replay_published']} states not "
                         f"decomposed at {RATE:g} Hz: the decomposition node used {cpu:.0f} % of "
                         f"a core, the machine was {idle:.0f} % idle (too slow or too busy); "
                         "every one was detected and the next frame flagged")
        pytest.fail(f"states dropped with CPU to spare (node {cpu:.0f} %, machine {idle:.0f} % "
                    f"idle): {d}")
