"""The README's Python examples ("From Python") run as written and print what they say: the core
on the bundled walk, a support MCAP read back, and a plain rclpy subscriber of a running graph
(in its own process, the decomposition node and the replay in theirs)."""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from gait_support import bag
from gait_support.decomposition import Decomposer
from gait_support.model import load_model
from graph_helpers import Graph

ROOT = Path(__file__).resolve().parent.parent
WALK = ROOT / "bags" / "normal_walk.mcap"


def _examples() -> list[str]:
    text = (ROOT / "README.md").read_text()
    section = text[text.index("## From Python"):text.index("## Topics and messages")]
    return re.findall(r"```python\n(.*?)```", section, re.S)


@pytest.fixture(scope="module")
def soleus():
    """The right soleus's share of the right foot's vertical GRF (N) at each trial time."""
    dec = Decomposer(load_model("default"))
    out = {}
    for st in bag.read_states(WALK):
        r = dec.decompose(st)
        out[round(st.time, 3)] = (r.fz_right[r.layout.index("soleus_r")], r.measured_right[2])
    return out


def _run(code: str, cwd: Path, env=None, timeout=120) -> str:
    p = subprocess.run([sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True,
                       text=True, timeout=timeout)
    assert p.returncode == 0, p.stderr[-3000:]
    return p.stdout


def test_the_readme_has_its_three_examples():
    ex = _examples()
    assert len(ex) == 3
    assert "Decomposer" in ex[0] and "read_support" in ex[1] and "rclpy" in ex[2]


def test_the_core_example(tmp_path):
    (tmp_path / "bags").symlink_to(ROOT / "bags")
    lines = _run(_examples()[0], tmp_path).splitlines()
    assert [x.split()[0] for x in lines] == ["0.165", "0.575"], lines
    nums = [dict(zip(("VAS", "SOL", "closure"), map(float, re.findall(
        r"VAS (\S+) N  SOL (\S+) N  closure (\S+) N", x)[0]))) for x in lines]
    first, second = nums
    # seed §3: the vasti carry the first peak, the plantarflexors (soleus) the second
    assert first["VAS"] > 5 * max(first["SOL"], 1.0) and second["SOL"] > 100
    assert max(first["closure"], second["closure"]) < 1e-6


def test_the_mcap_example(tmp_path, soleus):
    out = tmp_path / "out" / "demo"
    out.mkdir(parents=True)
    r = subprocess.run([str(Path(sys.executable).parent / "gait-support"), "decompose", str(WALK),
                        "-o", str(out / "support.mcap")], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    line = _run(_examples()[1], tmp_path).strip()
    got, of = map(float, re.fullmatch(r"soleus_r (\S+) N of (\S+) N", line).groups())
    want, measured = soleus[0.575]
    assert got == pytest.approx(want, abs=0.051) and of == pytest.approx(measured, abs=0.051)


@pytest.mark.ros
def test_the_rclpy_example_against_a_running_graph(child_env, tmp_path, soleus):
    g = Graph(child_env, tmp_path / "logs")
    sub = None
    try:
        g.start("decomposition", model="default")
        sub = subprocess.Popen([sys.executable, "-c", _examples()[2]], env=child_env,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        # the replay waits for the decomposition and for the example's support subscription
        g.start("replay", bag=str(WALK), rate=1.0, wait_for_subscribers=1,
                wait_for_support_subscribers=1)
        out, err = sub.communicate(timeout=120)
        assert sub.returncode == 0, err[-3000:]
    finally:
        if sub is not None and sub.poll() is None:
            sub.kill()
        g.close()
    lines = out.splitlines()
    assert len(lines) == 100, lines[-5:]
    times = []
    for x in lines:
        t, v = map(float, re.fullmatch(r"(\S+) s  soleus_r (\S+) N", x).groups())
        times.append(t)
        assert v == pytest.approx(soleus[round(t, 3)][0], abs=0.051), x
    assert times == sorted(times) and len(set(times)) == 100  # in order, none twice
