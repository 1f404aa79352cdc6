"""Stance phases from gait events, and the peak contribution of each major group in each phase
(seed Fig. 3: early stance HS→CTO, mid-stance CTO→HO, late stance HO→TO). Pure Python."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InputError

MAJOR = ("DF", "GMAX", "VAS", "GMEDA", "GMEDP", "SOL", "GAS", "HAMS", "RF", "ADM", "ILPSO",
         "ERCSPN")
# trunk muscles (back and abdominal): a sided one (gait2354's ercspn_l, intobl_l, ...) is not a
# muscle of that leg
TRUNK_GROUPS = frozenset({"ERCSPN", "EO", "IO", "EXTOBL", "INTOBL"})
OTHERS = {"gravity": "gravity", "velocity": "velocity", "ligament": "ligaments",
          "inertial": "inertial"}
PHASES = ("early", "mid", "late")
FOOT_NAME = {"r": "right", "l": "left"}


@dataclass
class Series:
    """A trial's support contributions as arrays: frames × contributors."""
    layout: object
    time: np.ndarray
    fz_right: np.ndarray
    fz_left: np.ndarray
    fz_total: np.ndarray
    com_az: np.ndarray
    fz_per_newton: np.ndarray
    measured: np.ndarray  # frames × 3: right, left, total
    closure: np.ndarray
    events: list

    def fz(self, side: str) -> np.ndarray:
        return self.fz_right if side == "r" else self.fz_left

    def group(self, side_foot: str, *, kind=None, group=None, side=None) -> np.ndarray:
        m = self.layout.mask(kind=kind, group=group, side=side)
        return self.fz(side_foot)[:, m].sum(axis=1)

    def leg_groups(self, side: str) -> set:
        """The muscle groups of leg ``side`` (its sided muscles less the trunk's)."""
        m = leg_muscles(self.layout, side)
        return {g for g, x in zip(self.layout.groups, m) if x}


def leg_muscles(layout, side: str) -> np.ndarray:
    """Mask of the muscles of leg ``side``: the muscles of that side less the trunk's (a back or
    abdominal muscle with a side, e.g. gait2354's ercspn_l, is not a muscle of the leg)."""
    return np.array([k == "muscle" and sd == side and g not in TRUNK_GROUPS
                     for k, g, sd in zip(layout.kinds, layout.groups, layout.sides)], dtype=bool)


def collect(frames) -> Series:
    """Series from an iterable of (layout, frame) (bag.read_support) or of FrameResults."""
    rows = []
    layout = None
    for item in frames:
        lay, fr = item if isinstance(item, tuple) else (item.layout, item)
        if layout is None:
            layout = lay
        elif lay.layout_id != layout.layout_id:
            continue  # one layout per series
        if hasattr(fr, "measured_fz_total"):
            meas = (fr.measured_fz_right, fr.measured_fz_left, fr.measured_fz_total)
        else:
            meas = tuple(fr.measured)
        rows.append((fr.time, fr.fz_right, fr.fz_left, fr.fz_total, fr.com_az, fr.fz_per_newton,
                     meas, fr.closure_error, tuple(fr.events)))
    if not rows:
        raise InputError("no support frames (no /gait_support/support messages with their "
                         "/gait_support/layout)")
    t, fr_, fl, ft, ca, pn, me, cl, ev = zip(*rows)
    return Series(layout, np.array(t), np.array(fr_), np.array(fl), np.array(ft), np.array(ca),
                  np.array(pn), np.array(me), np.array(cl), list(ev))


class StanceTracker:
    """:func:`stances` of one foot, a frame at a time (``feed``); the complete ones in ``out``."""

    def __init__(self, foot: str):
        self.foot, self.other = foot, ("l" if foot == "r" else "r")
        self.out: list[dict] = []
        self.cur: dict | None = None

    def feed(self, t: float, ev) -> None:
        if f"HS_{self.foot}" in ev:
            self.cur = {"HS": t}
        cur = self.cur
        if cur is None:
            return
        if f"TO_{self.other}" in ev and "CTO" not in cur:
            cur["CTO"] = t
        if f"HO_{self.foot}" in ev and "HO" not in cur:
            cur["HO"] = t
        if f"TO_{self.foot}" in ev:
            cur["TO"] = t
            if "CTO" in cur and "HO" in cur:
                self.out.append(cur)
            self.cur = None


def stances(s: Series, foot: str) -> list[dict]:
    """Each complete stance of ``foot``: times of HS, CTO, HO, TO (CTO = the other foot's TO)."""
    tr = StanceTracker(foot)
    for t, ev in zip(s.time, s.events):
        tr.feed(t, ev)
    return tr.out


class FirstStances:
    """Keeps (layout, frame) pairs until both feet have a complete stance: all that
    :func:`peak_table` reads (it uses each foot's first stance), so a long trial's summary holds a
    bounded number of frames. ``add`` returns False once nothing more is needed."""

    def __init__(self):
        self.frames: list = []
        self._feet = (StanceTracker("r"), StanceTracker("l"))
        self._layout_id = None

    @property
    def done(self) -> bool:
        return all(tr.out for tr in self._feet)

    def add(self, layout, frame) -> bool:
        if self.done:
            return False
        self.frames.append((layout, frame))
        if self._layout_id is None:
            self._layout_id = layout.layout_id
        if layout.layout_id == self._layout_id:  # collect() keeps the first layout only
            for tr in self._feet:
                tr.feed(frame.time, tuple(frame.events))
        if len(self.frames) % 512 == 0:
            self._prune()
        return not self.done

    def _prune(self):
        """Drops frames no first stance can need: before every foot's first complete stance (or,
        for a foot without one yet, before its current heel strike)."""
        starts = []
        for tr in self._feet:
            if tr.out:
                starts.append(tr.out[0]["HS"])
            elif tr.cur is not None:
                starts.append(tr.cur["HS"])
            else:
                starts.append(float("inf"))  # no stance begun: nothing before now is needed
        t0 = min(starts)
        self.frames = [(lay, f) for lay, f in self.frames if f.time >= t0]


def phase_windows(st: dict) -> dict:
    return {"early": (st["HS"], st["CTO"]), "mid": (st["CTO"], st["HO"]),
            "late": (st["HO"], st["TO"])}


def peak_table(s: Series) -> list[dict]:
    """Rows: foot, contributor, and its peak vertical GRF on that foot (N) in each phase of the
    first complete stance of each foot. Muscle groups are the ipsilateral ones."""
    rows = []
    for foot in ("r", "l"):
        st = stances(s, foot)
        if not st:
            continue
        win = phase_windows(st[0])
        series = [(g, s.group(foot, kind="muscle", group=g, side=foot)) for g in MAJOR]
        series += [(name, s.group(foot, kind=kind)) for kind, name in OTHERS.items()]
        series.append(("measured", s.measured[:, 0 if foot == "r" else 1]))
        for name, y in series:
            row = {"foot": FOOT_NAME[foot], "contributor": name}
            for ph, (a, b) in win.items():
                sel = (s.time >= a) & (s.time <= b)
                row[ph] = float(y[sel].max()) if sel.any() else float("nan")
            rows.append(row)
    return rows


def format_table(s: Series) -> str:
    rows = peak_table(s)
    bw = s.layout.body_weight
    lines = [f"Peak vertical-GRF contribution per stance phase (N; BW = {bw:.1f} N)",
             f"{'foot':<6} {'contributor':<12} " + " ".join(f"{p:>9}" for p in PHASES)]
    for r in rows:
        lines.append(f"{r['foot']:<6} {r['contributor']:<12} "
                     + " ".join(f"{r[p]:9.1f}" for p in PHASES))
    if not rows:
        lines.append("(no complete stance with HS, CTO, HO and TO in this trial)")
    i = int(np.argmax(s.closure))
    lines.append(f"Largest closure error |Σ contributions − measured|: {s.closure[i]:.3g} N "
                 f"({s.closure[i] / bw:.3g} BW) at t = {s.time[i]:.3f} s, over {len(s.time)} frames")
    return "\n".join(lines)
