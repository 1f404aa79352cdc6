"""Support contributions and kinematics as a Rerun recording that opens to the seed's figures.

Columnar and wide: each panel is one entity holding all its series, sent with ``rr.send_columns``
a batch of frames at a time (per-entity ``rr.log`` is far too slow at 1 kHz); the 3D scene is
decimated (default 50 Hz) and sent the same way.

Timelines
  ``time``                 trial time (duration, s)
  ``gait_cycle_pct_x100``  gait-cycle percent of the reference foot (default right) times 100, as a
                           sequence: #0 at its heel-strike, #10000 at the next (100 %), #15000 half
                           way through the second cycle. A batch recording (``record``) knows every
                           heel-strike and is exact; a live one estimates the cycle in progress from
                           the previous one (held at 99.99 % if it runs long; frames before the first
                           heel-strike are on ``time`` only).

Entities (fz in body weights, BW; COM acceleration in m/s²), per foot ``right`` / ``left``:
  /support/<foot>/grf             the input vertical GRF on that foot
  /support/<foot>/total           Σ of all contributions (equals the input when the state obeys Eq. 1)
  /support/<foot>/fig1            Inertial, Centrifugal, Gravity, Muscles+Ligaments, Other
                                  (actuators and unenforced contact): seed Fig. 1; they add up to total
  /support/<foot>/fig2            Muscles+Ligaments, Ipsi. Muscles+Ligaments, Contra. Muscles (Fig. 2)
  /support/<foot>/fig3/early|mid|late   the major ipsilateral muscle groups of each stance phase
                                  (Fig. 3 A: DF GMAX VAS GMEDP; B: GMEDA GMEDP; C: SOL GAS Ligaments)
  /support/<foot>/fig4            HAMS RF ADM ILPSO ERCSPN (Fig. 4)
  /support/<foot>/events          markers on the GRF at HS FF CTO HO CHS MO TO of that foot (one
                                  series, the marker shape tells the event: EVENT_LEGEND)
  /com/fig6a                      Muscles+Ligaments, Gravity, Total, Major Muscles (Fig. 6A)
  /com/fig6b                      ipsilateral and contralateral (C…) groups of the reference foot, LIG
  /com/events                     the reference foot's events at 0 m/s²
  /support/closure                max |Σ contributions - input| over right, left, total (BW)
  /events                         TextLog of every gait event
3D (with a model and states; z up, m):
  /world/skeleton/segments        line strips between joint centres (Pinocchio forward kinematics)
  /world/skeleton/joints          joint centres
  /world/contacts                 the state's contact points (orange when loaded above threshold)
  /world/grf/input                each foot's input GRF at its centre of pressure (0.5 m per BW)
  /world/grf/contributions        Σ contributions (vertical), beside the input arrow (+6 cm in x)
  /world/com                      the centre of mass
"""
from __future__ import annotations

import time as _time
from dataclasses import dataclass

import numpy as np

from .summary import leg_muscles

TIME = "time"
CYCLE = "gait_cycle_pct_x100"
FEET = {"r": "right", "l": "left"}
EVENT_ORDER = ("HS", "FF", "CTO", "HO", "CHS", "MO", "TO")
EVENT_TEXT = {"HS": "heel-strike", "FF": "foot-flat", "HO": "heel-off", "MO": "metatarsal-off",
              "TO": "toe-off"}
MAJOR_FIG6 = ("DF", "GMAX", "VAS", "GMEDA", "GMEDP", "SOL", "GAS")
FIG3 = {"early": ("DF", "GMAX", "VAS", "GMEDP"), "mid": ("GMEDA", "GMEDP"),
        "late": ("SOL", "GAS")}
FIG4 = ("HAMS", "RF", "ADM", "ILPSO", "ERCSPN")
ARROW_M_PER_BW = 0.5
CONTRIB_OFFSET = np.array([0.06, 0.0, 0.0])
DEFAULT_CYCLE_S = 1.1

_GRAY, _WHITE = (150, 150, 150), (235, 235, 235)
_PALETTE = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
            (140, 86, 75), (227, 119, 194), (188, 189, 34), (23, 190, 207), (127, 127, 127)]
_EVENT_MARKERS = {"HS": "Circle", "FF": "Diamond", "CTO": "Cross", "HO": "Up", "CHS": "Square",
                  "MO": "Down", "TO": "Asterisk"}
# ASCII only: the viewer (egui, Inter font) panics on glyphs it lacks
EVENT_LEGEND = "events: o HS, <> FF, x CTO, ^ HO, [] CHS, v MO, * TO"
_OWN, _CONTRA = (250, 220, 60), (80, 220, 230)


# --------------------------------------------------------------------------------------------
# Panels: each entity's series as a matrix over a frame's contributor vector
# --------------------------------------------------------------------------------------------
@dataclass
class Panel:
    """Series of one entity: ``values = scale · W @ [x_1 … x_k, measured]`` for the source vector
    (``source``: 'r'/'l'/'total' fz, or 'com' com_az). W is n_series × (k + 1)."""
    path: str
    names: list
    W: np.ndarray
    source: str
    scale: float
    colors: list
    widths: list


def panels(layout, foot: str = "r") -> dict:
    """Entity path → Panel for a layout. ``foot``: the reference foot of the COM panels."""
    k = len(layout.names)
    kinds, groups, sides = (np.array(x) for x in (layout.kinds, layout.groups, layout.sides))
    bw = _bw(layout)

    def row(mask, measured=0.0):
        return np.append(np.asarray(mask, dtype=float), measured)

    musc, lig = kinds == "muscle", kinds == "ligament"
    ml = musc | lig
    other_kind = (kinds == "actuator") | (kinds == "contact")
    out = {}

    def add(path, items, source, scale, styles=None):
        items = [(n, r) for n, r in items if r is not None]
        if not items:
            return
        names = [n for n, _ in items]
        colors = [s[0] for s in styles] if styles else [_PALETTE[i % 10] for i in range(len(items))]
        widths = [s[1] for s in styles] if styles else [1.5] * len(items)
        out[path] = Panel(path, names, np.array([r for _, r in items]), source, scale, colors,
                          widths)

    def group_rows(gs, side, prefix=""):
        rows = []
        for g in gs:
            m = musc & (groups == g) & (np.isin(sides, list(side)))
            if m.any():
                rows.append((prefix + g, row(m)))
        return rows

    for f, name in FEET.items():
        o = "l" if f == "r" else "r"
        base = f"/support/{name}"
        contra = leg_muscles(layout, o)  # the other leg's muscles (sided trunk muscles not)
        ipsi = (musc & ~contra) | lig
        add(f"{base}/grf", [("GRF (input)", row(np.zeros(k), 1.0))], f, 1 / bw,
            [(_GRAY, 5.0)])
        add(f"{base}/total", [("Total", row(np.ones(k)))], f, 1 / bw, [(_WHITE, 1.0)])
        add(f"{base}/fig1", [("Inertial", row(kinds == "inertial")),
                             ("Centrifugal", row(kinds == "velocity")),
                             ("Gravity", row(kinds == "gravity")),
                             ("Muscles+Ligaments", row(ml)),
                             ("Other (actuators, unenforced contact)", row(other_kind))], f, 1 / bw,
            [(_PALETTE[0], 2.0), (_PALETTE[1], 2.0), (_PALETTE[2], 2.0), (_PALETTE[3], 3.0),
             (_PALETTE[7], 1.0)])
        add(f"{base}/fig2", [("Muscles+Ligaments", row(ml)), ("Ipsi. Muscles+Ligaments", row(ipsi)),
                             ("Contra. Muscles", row(contra))], f, 1 / bw,
            [((190, 150, 90), 6.0), (_PALETTE[0], 2.0), (_PALETTE[1], 2.0)])
        for ph, gs in FIG3.items():
            rows = group_rows(gs, {f})
            if ph == "late" and lig.any():
                rows.append(("Ligaments", row(lig)))
            add(f"{base}/fig3/{ph}", rows, f, 1 / bw)
        rows = group_rows(FIG4[:-1], {f}) + group_rows(FIG4[-1:], {f, o, ""})
        add(f"{base}/fig4", rows, f, 1 / bw)
    o = "l" if foot == "r" else "r"
    major = musc & np.isin(groups, MAJOR_FIG6)
    add("/com/fig6a", [("Muscles+Ligaments", row(ml)), ("Gravity", row(kinds == "gravity")),
                       ("Total", row(np.ones(k))), ("Major Muscles", row(major))], "com", 1.0,
        [(_WHITE, 4.0), (_PALETTE[2], 2.0), ((200, 200, 200), 1.0), (_GRAY, 1.5)])
    rows = group_rows(MAJOR_FIG6, {foot, ""}) + group_rows(
        ("DF", "SOL", "GAS", "GMAX", "VAS", "GMEDA", "GMEDP"), {o}, prefix="C")
    if lig.any():
        rows.append(("LIG", row(lig)))
    add("/com/fig6b", rows, "com", 1.0)
    return out


def _bw(layout) -> float:
    bw = float(layout.body_weight)
    return bw if np.isfinite(bw) and bw > 0 else 1.0


# --------------------------------------------------------------------------------------------
# Gait cycle clock
# --------------------------------------------------------------------------------------------
class CycleClock:
    """Gait-cycle percent of the reference foot at a trial time.

    ``from_events`` (batch): exact between heel-strikes, extrapolated with the first (last) cycle
    before the first (after the last) heel-strike. Live (``update`` with each frame's events): the
    cycle in progress is scaled by the previous cycle's duration (``DEFAULT_CYCLE_S`` for the first),
    held below 100 % until the next heel-strike; None before the first heel-strike.
    """

    def __init__(self, foot: str = "r", heel_strikes=None):
        self.foot = foot
        self.hs = None if heel_strikes is None else np.asarray(sorted(heel_strikes), float)
        self._live_hs: list[float] = []

    @classmethod
    def from_events(cls, times, events, foot: str = "r") -> "CycleClock":
        tag = f"HS_{foot}"
        return cls(foot, [t for t, ev in zip(times, events) if tag in ev])

    def update(self, t: float, events) -> None:
        if self.hs is None and f"HS_{self.foot}" in events:
            self._live_hs.append(float(t))

    def pct(self, t: float) -> float | None:
        if self.hs is not None:
            return float(self.pct_array(np.array([t]))[0]) if len(self.hs) else None
        hs = self._live_hs
        if not hs:
            return None
        T = hs[-1] - hs[-2] if len(hs) >= 2 else DEFAULT_CYCLE_S
        within = min((t - hs[-1]) / T * 100.0, 99.99)
        return 100.0 * (len(hs) - 1) + within

    def pct_array(self, t: np.ndarray) -> np.ndarray:
        """Batch: gait-cycle percent of each time (NaN if there is no heel-strike at all)."""
        hs = self.hs
        t = np.asarray(t, float)
        if hs is None or not len(hs):
            return np.full(t.shape, np.nan)
        if len(hs) == 1:
            return (t - hs[0]) / DEFAULT_CYCLE_S * 100.0
        c = np.clip(np.searchsorted(hs, t, side="right") - 1, 0, len(hs) - 2)
        return 100.0 * c + (t - hs[c]) / (hs[c + 1] - hs[c]) * 100.0


def cycle_index(pct) -> np.ndarray:
    """The gait_cycle_pct_x100 sequence value of gait-cycle percents."""
    return np.round(np.asarray(pct, float) * 100.0).astype(np.int64)


# --------------------------------------------------------------------------------------------
# Kinematics for the 3D view
# --------------------------------------------------------------------------------------------
class Skeleton:
    """Joint centres, segments and centre of mass of a model's pose (Pinocchio FK)."""

    def __init__(self, model):
        import pinocchio as pin
        self.pin = pin
        self.model = model
        pm = model.pin_model
        self.pm, self.data = pm, pm.createData()
        self.joints = list(range(1, pm.njoints))
        jb = {b.joint_id: n for n, b in model.bodies.items() if b.joint_id > 0}
        self.joint_body = [jb.get(j, pm.names[j]) for j in self.joints]
        # segments: parent joint centre → joint centre, then a tip for each leaf joint (2 × its
        # body's centre of mass in the joint frame: toes, torso/head)
        self.segments = [(pm.parents[j], j) for j in self.joints if pm.parents[j] > 0]
        has_child = {pm.parents[j] for j in self.joints}
        self.tips = []
        for j in self.joints:
            com = np.asarray(pm.inertias[j].lever, float)
            if j not in has_child and np.linalg.norm(com) > 0.01:
                self.tips.append((j, 2.0 * com))
        self.cmap = model.coordinate_map
        self._qmaps: dict = {}
        self.n_strips = len(self.segments) + len(self.tips)

        def side(name):
            return "r" if name.endswith("_r") else "l" if name.endswith("_l") else ""
        col = {"r": (230, 90, 70), "l": (80, 140, 230), "": (210, 210, 210)}
        self.strip_colors = ([col[side(self.joint_body[j - 1])] for _, j in self.segments]
                             + [col[side(self.joint_body[j - 1])] for j, _ in self.tips])
        self.joint_colors = [col[side(n)] for n in self.joint_body]

    def _q(self, st) -> np.ndarray:
        key = st.coordinate_names
        idx = self._qmaps.get(key)
        if idx is None:
            pos = {n: i for i, n in enumerate(st.coordinate_names)}
            missing = [c for c in self.model.coordinates if c not in pos]
            if missing:
                raise ValueError(f"state lacks coordinates of model {self.model.name}: "
                                 f"{missing[:5]}")
            idx = np.array([pos[c] for c in self.model.coordinates], dtype=int)
            self._qmaps[key] = idx
        return np.asarray(st.q, float)[idx]

    def pose(self, st):
        """(joint centres (nj, 3), strips (n_strips, 2, 3), com (3,)) of a GaitState."""
        pin, pm, data = self.pin, self.pm, self.data
        q = self._q(st)
        qf, _, _, _ = self.cmap.full(q, np.zeros_like(q))
        com = pin.centerOfMass(pm, data, qf)  # also runs forward kinematics
        P = np.array([data.oMi[j].translation for j in self.joints])
        strips = [(data.oMi[a].translation if a > 0 else P[0], data.oMi[b].translation)
                  for a, b in self.segments]
        strips += [(data.oMi[j].translation, data.oMi[j].act(tip)) for j, tip in self.tips]
        return P, np.array(strips, float).reshape(-1, 2, 3), np.asarray(com, float).copy()


def foot_loads(st) -> dict:
    """foot → (centre of pressure (3,), force (3,)) of a GaitState (points or force plates)."""
    out = {}
    if len(st.contact_names):
        feet = np.array(st.contact_feet) if st.contact_feet else np.array(
            [n[-1] if n[-2:-1] == "_" else "" for n in st.contact_names])
        P, F = np.asarray(st.contact_positions), np.asarray(st.contact_forces)
        for f in ("r", "l"):
            sel = feet == f
            if not sel.any():
                continue
            Ff = F[sel]
            fz = np.clip(Ff[:, 2], 0, None)
            cop = (P[sel] * fz[:, None]).sum(axis=0) / fz.sum() if fz.sum() > 0 else P[sel].mean(
                axis=0)
            out[f] = (cop, Ff.sum(axis=0))
    else:
        for f, cop, F in zip(st.foot_names, st.foot_cops, st.foot_forces):
            out[f] = (np.asarray(cop, float), np.asarray(F, float))
    return out


# --------------------------------------------------------------------------------------------
# The streamer
# --------------------------------------------------------------------------------------------
def _frame_arrays(frame):
    if hasattr(frame, "measured_fz_total"):
        meas = (frame.measured_fz_right, frame.measured_fz_left, frame.measured_fz_total)
    else:
        meas = tuple(frame.measured)
    return meas, float(frame.closure_error)


class RerunSupport:
    """Buffers frames (and states) and sends them to a Rerun recording stream in columns.

    ``add_frame(frame)``: a FrameResult or a SupportFrame with its layout. ``add_state(state)``: a
    GaitState for the 3D view (needs ``model``; decimated to ``state_rate`` Hz of trial time; add
    a state before the support frame of the same time so that the Σ-contributions arrow is drawn
    at its centre of pressure). ``flush()`` sends what is buffered; it also happens every ``batch``
    frames and, with ``max_latency_s``, when a frame arrives that long after the last send.
    ``plot_rate``: keep one frame per 1/plot_rate s of trial time in the plots (and every frame
    with an event); None: every frame. ``cycle``: a CycleClock (``CycleClock.from_events`` for an exact batch recording); default a
    live clock of ``foot``.
    """

    def __init__(self, rec, batch: int = 50, model=None, state_rate: float = 50.0,
                 foot: str = "r", cycle: CycleClock | None = None,
                 max_latency_s: float | None = 0.1, threshold_bw: float = 0.01,
                 plot_rate: float | None = None):
        import rerun as rr
        self.rr, self.rec, self.batch = rr, rec, int(batch)
        self.foot = foot
        self.cycle = cycle if cycle is not None else CycleClock(foot)
        self.max_latency_s = max_latency_s
        self.layout_id = None
        self.layout = None
        self.panels: dict = {}
        self.model = model
        self.skeleton = None
        self.state_dt = 1.0 / state_rate if state_rate and state_rate > 0 else 0.0
        self.threshold_bw = threshold_bw
        self._last_state_t = -np.inf
        self.plot_dt = 1.0 / plot_rate if plot_rate and plot_rate > 0 else 0.0
        self.batch_3d = max(1, int(round(0.1 / self.state_dt))) if self.state_dt else 1
        self._last_plot_t = -np.inf
        self._cop: dict = {}  # trial time (ns) → COP per foot of the states logged
        self._static_3d = False
        self._last_send = _time.perf_counter()
        self.frames = 0
        self.states = 0
        self._reset()
        self._reset_3d()

    # -- buffers ---------------------------------------------------------------------------
    def _reset(self):
        self._t, self._pct = [], []
        self._src = {"r": [], "l": [], "total": [], "com": []}
        self._meas, self._closure = [], []
        self._events = []  # (t, pct, tag, grf right, grf left)
        self._contrib = []  # (t, pct, origins (2, 3), vectors (2, 3))

    def _reset_3d(self):
        self._st_t, self._st_pct = [], []
        self._joints, self._strips, self._com = [], [], []
        self._cp, self._cp_col, self._cp_rad = [], [], []
        self._grf_o, self._grf_v = [], []

    def _static(self):
        rr, rec = self.rr, self.rec
        for path, p in self.panels.items():
            rr.log(path, rr.SeriesLines(names=p.names, colors=p.colors, widths=p.widths),
                   static=True, recording=rec)
        rr.log("/support/closure", rr.SeriesLines(names=["closure error |Σ - input| (BW)"],
                                                  colors=[(200, 60, 60)]),
               static=True, recording=rec)
        for base in [f"/support/{n}" for n in FEET.values()] + ["/com"]:
            rr.log(f"{base}/events", rr.SeriesPoints(names=[EVENT_LEGEND], colors=[_OWN],
                                                     marker_sizes=[5.0]),
                   static=True, recording=rec)

    def _set_layout(self, layout):
        self.flush()
        self.layout_id = layout.layout_id
        self.layout = layout
        self.panels = panels(layout, self.foot)
        self._static()

    # -- input -----------------------------------------------------------------------------
    def add_frame(self, frame):
        """A FrameResult (core) or a SupportFrame (decoded message) with its layout."""
        lay = frame.layout
        if lay is None:
            raise ValueError("add_frame: the frame has no layout")
        if lay.layout_id != self.layout_id:
            self._set_layout(lay)
        t = float(frame.time)
        events = tuple(frame.events)
        self.cycle.update(t, events)
        pct = self.cycle.pct(t)
        meas, clo = _frame_arrays(frame)
        bw = _bw(lay)
        for e in events:  # marker heights: the input GRF of each foot (BW)
            self._events.append((t, pct, e, meas[0] / bw, meas[1] / bw))
        cop = self._cop.pop(int(round(t * 1e9)), None)
        if cop is not None:
            sr, sl = float(np.sum(frame.fz_right)), float(np.sum(frame.fz_left))
            s = ARROW_M_PER_BW / bw
            self._contrib.append((t, pct, np.array([cop["r"], cop["l"]]) + CONTRIB_OFFSET,
                                  np.array([[0, 0, sr * s], [0, 0, sl * s]])))
        self.frames += 1
        if events or t >= self._last_plot_t + self.plot_dt - 1e-9 or t < self._last_plot_t:
            self._last_plot_t = t
            self._t.append(t)
            self._pct.append(np.nan if pct is None else pct)
            self._src["r"].append(frame.fz_right)
            self._src["l"].append(frame.fz_left)
            self._src["total"].append(frame.fz_total)
            self._src["com"].append(frame.com_az)
            self._meas.append(meas)
            self._closure.append(clo)
        if len(self._t) >= self.batch or (
                self.max_latency_s is not None
                and _time.perf_counter() - self._last_send > self.max_latency_s):
            self.flush(states=len(self._st_t) >= self.batch_3d)

    def add(self, layout, time_s, fz_right, fz_left, fz_total, com_az, measured, closure,
            events=()):
        """The fields of a frame without a frame object."""
        from types import SimpleNamespace
        self.add_frame(SimpleNamespace(layout=layout, time=time_s, fz_right=fz_right,
                                       fz_left=fz_left, fz_total=fz_total, com_az=com_az,
                                       measured=measured, closure_error=closure, events=events))

    def wants_state(self, t: float) -> bool:
        """Whether a state at trial time ``t`` would be drawn (the decimation), before decoding."""
        return self.model is not None and t >= self._last_state_t + self.state_dt - 1e-9

    def add_state(self, st) -> bool:
        """A GaitState for the 3D view; returns whether it was kept (decimation)."""
        if self.model is None:
            return False
        t = float(st.time)
        if not self.wants_state(t):
            return False
        if self.skeleton is None:
            self.skeleton = Skeleton(self.model)
        joints, strips, com = self.skeleton.pose(st)
        self._last_state_t = t
        pct = self.cycle.pct(t)
        loads = foot_loads(st)
        bw = st.body_weight if np.isfinite(st.body_weight) and st.body_weight > 0 else \
            self.model.body_weight
        s = ARROW_M_PER_BW / bw
        cop = {f: loads[f][0] if f in loads else np.full(3, np.nan) for f in ("r", "l")}
        self._cop[int(round(t * 1e9))] = cop
        if len(self._cop) > 256:  # frames that never came
            for key in sorted(self._cop)[:128]:
                del self._cop[key]
        self._st_t.append(t)
        self._st_pct.append(np.nan if pct is None else pct)
        self._joints.append(joints)
        self._strips.append(strips)
        self._com.append(com)
        P = np.asarray(st.contact_positions, float).reshape(-1, 3)
        fz = np.asarray(st.contact_forces, float).reshape(-1, 3)[:, 2] if len(P) else np.zeros(0)
        loaded = fz > self.threshold_bw * bw
        self._cp.append(P)
        self._cp_col.append(np.where(loaded[:, None], [[255, 150, 40]], [[130, 130, 130]]))
        self._cp_rad.append(np.where(loaded, 0.012, 0.007))
        self._grf_o.append(np.array([cop["r"], cop["l"]]))
        self._grf_v.append(np.array([loads[f][1] * s if f in loads else np.zeros(3)
                                     for f in ("r", "l")]))
        self.states += 1
        return True

    # -- output ----------------------------------------------------------------------------
    def _index_groups(self, t, pct):
        """[(row mask, index columns)]: both timelines where the gait cycle is known, time only
        elsewhere. Built once per flush (a TimeColumn costs more than a small send)."""
        rr = self.rr
        t = np.asarray(t, float)
        pct = np.asarray(pct, float)
        has = np.isfinite(pct)
        ns = np.round(t * 1e9).astype(np.int64).astype("timedelta64[ns]")
        out = []
        for mask, cyc in ((has, True), (~has, False)):
            if not mask.any():
                continue
            idx = [rr.TimeColumn(TIME, duration=ns[mask])]
            if cyc:
                idx.append(rr.TimeColumn(CYCLE, sequence=cycle_index(pct[mask])))
            out.append((mask, idx))
        return out

    def _send(self, path, groups, columns_fn):
        """send_columns for each index group; columns_fn(mask) → the columns of those rows."""
        for mask, idx in groups:
            self.rr.send_columns(path, indexes=idx, columns=columns_fn(mask), recording=self.rec)

    def flush(self, states: bool = True):
        """Send everything buffered (``states``: the 3D scene too; the automatic flushes send it
        once ``batch_3d`` states are buffered: each send costs ~0.2 ms whatever its size)."""
        rr = self.rr
        self._last_send = _time.perf_counter()
        if self._t:
            t, pct = np.asarray(self._t), np.asarray(self._pct, float)
            meas = np.asarray(self._meas, float)
            X = {key: np.column_stack([np.asarray(self._src[key], float), meas[:, col]])
                 for key, col in (("r", 0), ("l", 1), ("total", 2))}
            X["com"] = np.column_stack([np.asarray(self._src["com"], float), np.zeros(len(t))])
            groups = self._index_groups(t, pct)
            for path, p in self.panels.items():
                v = (X[p.source] @ p.W.T) * p.scale  # (n, n_series)
                m = v.shape[1]
                self._send(path, groups, lambda mask, v=v, m=m: rr.Scalars.columns(
                    scalars=v[mask].reshape(-1)).partition([m] * int(mask.sum())))
            clo = np.asarray(self._closure, float) / _bw(self.layout)
            self._send("/support/closure", groups,
                       lambda mask: rr.Scalars.columns(scalars=clo[mask]))
        if self._events:
            self._send_events()
        if self._contrib:
            ct = np.array([c[0] for c in self._contrib])
            cp = np.array([np.nan if c[1] is None else c[1] for c in self._contrib], float)
            o = np.array([c[2] for c in self._contrib])  # (n, 2, 3)
            vv = np.array([c[3] for c in self._contrib])
            self._send("/world/grf/contributions", self._index_groups(ct, cp),
                       lambda mask: rr.Arrows3D.columns(
                           origins=o[mask].reshape(-1, 3), vectors=vv[mask].reshape(-1, 3)
                       ).partition([2] * int(mask.sum())))
        self._reset()
        if states and self._st_t:
            self._flush_3d()

    def _send_events(self):
        rr = self.rr
        rows = {}
        texts, tt, tp = [], [], []
        for te, pe, tag, gr, gl in self._events:
            ev, _, f = tag.partition("_")
            if f not in FEET:
                continue
            texts.append(f"{tag}: {EVENT_TEXT.get(ev, ev)}, {FEET[f]} foot")
            tt.append(te)
            tp.append(np.nan if pe is None else pe)
            for foot in FEET:
                o = "l" if foot == "r" else "r"
                label = ev if f == foot else {"TO": "CTO", "HS": "CHS"}.get(ev) if f == o else None
                if label is None:
                    continue
                y = gr if foot == "r" else gl
                rows.setdefault(f"/support/{FEET[foot]}/events", []).append((te, pe, y, label))
                if foot == self.foot:
                    rows.setdefault("/com/events", []).append((te, pe, 0.0, label))
        for path, r in rows.items():
            et = np.array([x[0] for x in r])
            ep = np.array([np.nan if x[1] is None else x[1] for x in r], float)
            ey = np.array([x[2] for x in r])
            mk = np.array([_EVENT_MARKERS[x[3]] for x in r], dtype=object)
            col = np.array([_CONTRA if x[3] in ("CTO", "CHS") else _OWN for x in r], np.uint8)
            self._send(path, self._index_groups(et, ep),
                       lambda m, ey=ey, mk=mk, col=col: [
                           *rr.SeriesPoints.columns(markers=list(mk[m]), colors=col[m]).partition(
                               [1] * int(m.sum())),
                           *rr.Scalars.columns(scalars=ey[m])])
        if texts:
            tx = np.array(texts, dtype=object)
            self._send("/events", self._index_groups(np.array(tt), np.array(tp, float)),
                       lambda mask: rr.TextLog.columns(text=list(tx[mask]),
                                                       level=["INFO"] * int(mask.sum())))

    def _flush_3d(self):
        rr, rec = self.rr, self.rec
        sk = self.skeleton
        if not self._static_3d:
            rr.log("/world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True, recording=rec)
            rr.log("/world/skeleton/segments", rr.LineStrips3D.from_fields(
                colors=sk.strip_colors, radii=[0.012]), static=True, recording=rec)
            rr.log("/world/skeleton/joints", rr.Points3D.from_fields(
                colors=sk.joint_colors, radii=[0.022]), static=True, recording=rec)
            rr.log("/world/grf/input", rr.Arrows3D.from_fields(
                colors=[(200, 200, 200), (200, 200, 200)], radii=[0.014]),
                static=True, recording=rec)
            rr.log("/world/grf/contributions", rr.Arrows3D.from_fields(
                colors=[(60, 220, 90), (60, 220, 90)], radii=[0.014]), static=True, recording=rec)
            rr.log("/world/com", rr.Points3D.from_fields(colors=[(250, 220, 60)], radii=[0.035],
                                                         labels=["COM"]), static=True,
                   recording=rec)
            self._static_3d = True
        t, pct = np.asarray(self._st_t), np.asarray(self._st_pct, float)
        n = len(t)
        J = np.asarray(self._joints)
        S = np.asarray(self._strips)
        C = np.asarray(self._com)
        G0, GV = np.asarray(self._grf_o), np.asarray(self._grf_v)
        ns, nj = S.shape[1], J.shape[1]
        g = self._index_groups(t, pct)
        self._send("/world/skeleton/segments", g, lambda m: rr.LineStrips3D.columns(
            strips=S[m].reshape(-1, 2, 3)).partition([ns] * int(m.sum())))
        self._send("/world/skeleton/joints", g, lambda m: rr.Points3D.columns(
            positions=J[m].reshape(-1, 3)).partition([nj] * int(m.sum())))
        self._send("/world/com", g, lambda m: rr.Points3D.columns(positions=C[m]))
        self._send("/world/grf/input", g, lambda m: rr.Arrows3D.columns(
            origins=G0[m].reshape(-1, 3), vectors=GV[m].reshape(-1, 3)).partition(
            [2] * int(m.sum())))
        counts = np.array([len(p) for p in self._cp])
        if counts.sum():
            P = np.concatenate(self._cp)
            col = np.concatenate(self._cp_col).astype(np.uint8)
            rad = np.concatenate(self._cp_rad)
            starts = np.concatenate([[0], np.cumsum(counts)[:-1]])

            def cp_cols(m):
                sel = np.concatenate([np.arange(s, s + c) for s, c in zip(starts[m], counts[m])])
                return rr.Points3D.columns(positions=P[sel], colors=col[sel],
                                           radii=rad[sel]).partition(list(counts[m]))
            self._send("/world/contacts", g, cp_cols)
        self._reset_3d()


# --------------------------------------------------------------------------------------------
# Blueprint, recording, batch
# --------------------------------------------------------------------------------------------
def blueprint(foot: str = "r", timeline: str = CYCLE, live: bool = False, with_3d: bool = True,
              tab: int = 0):
    """The recording's layout: 3D scene and event log on the left, the seed's figures on the
    right (a tab per foot and one with Figs. 2, 4 and the closure error; ``tab``: the one shown)."""
    import rerun.blueprint as rrb
    from rerun.components import Plane3D

    # linked axes follow the global range (a window around the cursor); a batch recording shows
    # the whole trial in every plot instead
    axis = rrb.TimeAxis(link=rrb.components.LinkAxis.LinkToGlobal) if live else rrb.TimeAxis(
        link=rrb.components.LinkAxis.Independent,
        view_range=rrb.TimeRange(start=rrb.TimeRangeBoundary.infinite(),
                                 end=rrb.TimeRangeBoundary.infinite()))
    ranges = None
    if live:
        ranges = [rrb.VisibleTimeRange(TIME, start=rrb.TimeRangeBoundary.cursor_relative(
            seconds=-4.0), end=rrb.TimeRangeBoundary.cursor_relative(seconds=0.2))]

    def plot(name, *contents):
        return rrb.TimeSeriesView(origin="/", contents=list(contents), name=name, axis_x=axis,
                                  time_ranges=ranges, plot_legend=rrb.Corner2D.RightTop)

    def foot_tab(f):
        n = FEET[f]
        b = f"/support/{n}"
        ev = f"{b}/events"
        return rrb.Vertical(
            rrb.Horizontal(
                plot(f"Fig. 1 {n}: GRF components (BW)", f"{b}/grf", f"{b}/total", f"{b}/fig1", ev),
                plot("Fig. 6A: vertical COM acceleration (m/s²)", "/com/fig6a", "/com/events")),
            rrb.Horizontal(
                plot(f"Fig. 3A {n}: early stance (BW)", f"{b}/grf", f"{b}/fig3/early", ev),
                plot(f"Fig. 3B {n}: mid-stance (BW)", f"{b}/grf", f"{b}/fig3/mid", ev),
                plot(f"Fig. 3C {n}: late stance (BW)", f"{b}/grf", f"{b}/fig3/late", ev)),
            rrb.Horizontal(
                plot("Fig. 6B: COM acceleration by muscle group (m/s²)", "/com/fig6b",
                     "/com/events")),
            row_shares=[1.2, 1.0, 0.8], name=f"{n} foot")

    extras = rrb.Vertical(
        rrb.Horizontal(*[plot(f"Fig. 2 {FEET[f]}: ipsi- and contralateral (BW)",
                              f"/support/{FEET[f]}/grf", f"/support/{FEET[f]}/fig2",
                              f"/support/{FEET[f]}/events") for f in ("r", "l")]),
        rrb.Horizontal(*[plot(f"Fig. 4 {FEET[f]}: minor contributors (BW)",
                              f"/support/{FEET[f]}/grf", f"/support/{FEET[f]}/fig4",
                              f"/support/{FEET[f]}/events") for f in ("r", "l")]),
        plot("closure error |Σ contributions - input| (BW)", "/support/closure"),
        name="Figs. 2, 4, closure")
    other = "l" if foot == "r" else "r"
    tabs = rrb.Tabs(foot_tab(foot), foot_tab(other), extras, name="figures", active_tab=tab)
    left = [rrb.TextLogView(origin="/events", name="gait events")]
    if with_3d:
        eye = rrb.EyeControls3D(kind=rrb.components.Eye3DKind.Orbital, position=(0.9, -2.6, 1.2),
                                look_target=(0.3, 0.0, 0.75), eye_up=(0, 0, 1),
                                tracking_entity="/world/com")
        left.insert(0, rrb.Spatial3DView(
            origin="/world", name="skeleton, contacts, GRF (gray: input, green: Σ contributions)",
            line_grid=rrb.LineGrid3D(visible=True, spacing=0.5, plane=Plane3D.XY),
            eye_controls=eye))
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Vertical(*left, row_shares=[3, 1] if with_3d else None), tabs,
                       column_shares=[1, 2]),
        rrb.TimePanel(timeline=timeline, state="collapsed"),
        rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"))


def open_recording(app_id: str = "gait_support", rrd: str | None = None,
                   connect: str | None = None, recording_id: str | None = None,
                   default_blueprint=None):
    """A RecordingStream writing to an .rrd file and/or a viewer's gRPC address (loopback), with
    ``default_blueprint`` (default: :func:`blueprint` for live use)."""
    import rerun as rr
    rec = rr.RecordingStream(app_id, recording_id=recording_id)
    bp = default_blueprint if default_blueprint is not None else blueprint(live=True,
                                                                          timeline=TIME)
    if rrd and connect:
        rec.set_sinks(rr.FileSink(str(rrd)), rr.GrpcSink(connect))
        rec.send_blueprint(bp, make_active=True, make_default=True)
    elif rrd:
        rec.save(str(rrd), default_blueprint=bp)
    elif connect:
        rec.connect_grpc(connect, default_blueprint=bp)
    return rec


def record(path, frames, states=(), model=None, foot: str = "r", state_rate: float = 50.0,
           timeline: str = CYCLE, batch: int = 2000, recording_id: str | None = None,
           app_id: str = "gait_support", plot_rate: float | None = None, tab: int = 0) -> dict:
    """Write a batch recording: ``frames`` (FrameResults or (layout, SupportFrame) pairs),
    ``states`` (GaitStates for the 3D view; needs ``model``) → ``path`` (.rrd). Exact gait cycle
    (every heel-strike known). Returns counts and timings."""
    import rerun as rr
    t0 = _time.perf_counter()
    frames = [fr if not isinstance(fr, tuple) else _with_layout(*fr) for fr in frames]
    times = [float(fr.time) for fr in frames]
    clock = CycleClock.from_events(times, [tuple(fr.events) for fr in frames], foot)
    with_3d = model is not None
    bp = blueprint(foot=foot, timeline=timeline if len(clock.hs) else TIME, live=False,
                   with_3d=with_3d, tab=tab)
    rec = rr.RecordingStream(app_id, recording_id=recording_id)
    rec.save(str(path), default_blueprint=bp)
    rs = RerunSupport(rec, batch=batch, model=model, state_rate=state_rate, foot=foot,
                      cycle=clock, max_latency_s=None, plot_rate=plot_rate)
    # states first at each time (the Σ arrow needs the state's centre of pressure)
    st_iter = iter(states if with_3d else ())
    pending = next(st_iter, None)
    for fr in frames:
        while pending is not None and pending.time <= fr.time + 1e-12:
            rs.add_state(pending)
            pending = next(st_iter, None)
        rs.add_frame(fr)
    while pending is not None:
        rs.add_state(pending)
        pending = next(st_iter, None)
    rs.flush()
    rec.flush()
    try:
        rec.disconnect()
    except Exception:  # noqa: BLE001 - older SDKs
        pass
    return {"frames": rs.frames, "states": rs.states, "heel_strikes": len(clock.hs),
            "seconds": _time.perf_counter() - t0}


def _with_layout(layout, frame):
    if getattr(frame, "layout", None) is None:
        frame.layout = layout
    return frame
