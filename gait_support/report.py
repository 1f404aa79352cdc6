"""Figures of a trial's support decomposition after the seed's Figs. 1–6 (matplotlib, Agg; no
display needed): one page, one foot, its first complete gait cycle on x (0 % at heel-strike,
100 % at the next), gait events marked, values in body weights.

Panels (axes titles start with the seed's figure number, so tests and readers can find them):
  Fig. 1   Inertial, Centrifugal, Gravity, Muscles+Ligaments against the GRF (thick gray) and their
           Total (thin black)
  Fig. 2   Ipsi. Muscles+Ligaments and Contra. Muscles, stacked (shaded: their sum, the
           Muscles+Ligaments curve of Fig. 1)
  Fig. 4   minor contributors (HAMS, RF, ADM, ILPSO, ERCSPN) over the shaded GRF
  Fig. 3A/B/C  major contributors of early stance (DF, GMAX, VAS, GMEDP), mid-stance (GMEDA, GMEDP)
           and late stance (SOL, GAS, Ligaments) over the shaded GRF
  Fig. 5A/B/C  potential: the total vertical GRF per newton of muscle force (mean over a group's
           muscles) of hip and knee extensors/flexors, hip abductors, plantarflexors
  Fig. 6A/B    vertical COM acceleration: Muscles+Ligaments, Gravity, Total, Major Muscles; and per
           muscle group of this leg and of the contralateral one (C…)
  closure  Σ contributions − input GRF per foot (the check that the decomposition adds up)
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .summary import Series, leg_muscles, stances

EVENT_NAMES = ("HS", "FF", "HO", "MO", "TO")
FIG3 = {"A": ("early stance", ("DF", "GMAX", "VAS", "GMEDP"), False),
        "B": ("mid-stance", ("GMEDA", "GMEDP"), False),
        "C": ("late stance", ("SOL", "GAS"), True)}
FIG4 = ("HAMS", "RF", "ADM", "ILPSO", "ERCSPN")
FIG5 = {"A": ("hip and knee extensors and flexors", ("GMAX", "VAS", "HAMS", "RF")),
        "B": ("hip abductors", ("GMEDA", "GMEDP")),
        "C": ("plantarflexors", ("SOL", "GAS"))}
MAJOR = ("DF", "GMAX", "VAS", "GMEDA", "GMEDP", "SOL", "GAS")
CONTRA_6B = ("DF", "SOL", "GAS", "GMAX", "VAS", "GMEDA", "GMEDP")


@dataclass
class Cycle:
    """The frames drawn: ``mask`` over the series, their gait-cycle percent ``x``."""
    mask: np.ndarray
    x: np.ndarray
    label: str
    t0: float
    t1: float | None


def cycle(s: Series, foot: str, index: int = 0) -> Cycle:
    """The ``index``-th complete gait cycle of ``foot`` (heel-strike to heel-strike); without two
    heel-strikes, every frame, scaled from the one heel-strike with the stance taken as 60 % of
    the cycle (or on time)."""
    hs = [t for t, ev in zip(s.time, s.events) if f"HS_{foot}" in ev]
    if len(hs) >= index + 2:
        a, b = hs[index], hs[index + 1]
        m = (s.time >= a) & (s.time <= b)
        return Cycle(m, (s.time[m] - a) / (b - a) * 100.0, "% gait cycle", a, b)
    m = np.ones(len(s.time), dtype=bool)
    if hs:
        st = stances(s, foot)
        T = (st[0]["TO"] - st[0]["HS"]) / 0.6 if st else None
        if T:
            return Cycle(m, (s.time - hs[0]) / T * 100.0,
                         "% gait cycle (cycle from stance = 60 %)", hs[0], None)
    return Cycle(m, s.time - s.time[0], "time (s)", float(s.time[0]), None)


def events_in(s: Series, c: Cycle, foot: str) -> list[tuple[float, str]]:
    """(x, label) of the gait events within the drawn frames: the foot's HS FF HO MO TO and the
    other foot's TO and HS as CTO and CHS (seed Fig. 1)."""
    other = "l" if foot == "r" else "r"
    names = {f"{e}_{foot}": e for e in EVENT_NAMES}
    names.update({f"TO_{other}": "CTO", f"HS_{other}": "CHS"})
    idx = np.nonzero(c.mask)[0]
    out = []
    for i, x in zip(idx, c.x):
        for e in s.events[i]:
            if e in names:
                out.append((float(x), names[e]))
    return out


def _mark(ax, evs):
    """Dotted lines at the events, labelled inside the top of the axes (staggered when close)."""
    lo, hi = ax.get_xlim()
    span = max(hi - lo, 1e-9)
    last, level = -np.inf, 0
    for x, name in sorted(evs):
        if not lo <= x <= hi:
            continue
        ax.axvline(x, color="0.55", lw=0.6, ls=":", zorder=0)
        level = level + 1 if (x - last) / span < 0.06 else 0
        last = x
        ha = "left" if (x - lo) / span < 0.02 else "right" if (hi - x) / span < 0.02 else "center"
        ax.text(x, 0.995 - 0.045 * (level % 3), name, transform=ax.get_xaxis_transform(),
                fontsize=6.5, ha=ha, va="top", color="0.25", clip_on=True,
                bbox=dict(boxstyle="square,pad=0.1", fc="white", ec="none", alpha=0.7))


def _group(s: Series, foot, sel, values="fz", **kw):
    m = s.layout.mask(**kw)
    arr = s.fz(foot) if values == "fz" else s.com_az
    return arr[sel][:, m].sum(axis=1)


def draw(s: Series, path=None, foot: str = "r", title: str | None = None, cycle_index: int = 0):
    """Figs. 1, 2, 3A–C, 4, 5A–C, 6A–B and the closure error for one foot into ``path`` (.png or
    .pdf; None: not saved). Returns the matplotlib Figure (closed: inspect, don't show)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    L = s.layout
    bw = L.body_weight
    c = cycle(s, foot, cycle_index)
    sel, X = c.mask, c.x
    evs = events_in(s, c, foot)
    other = "l" if foot == "r" else "r"
    side = {"r": "right", "l": "left"}[foot]
    y = lambda v: v / bw  # noqa: E731
    meas = s.measured[sel, 0 if foot == "r" else 1]
    grf = y(meas)
    to = [x for x, n in evs if n == "TO"]
    stance_end = min(100.0, to[0] + 4.0) if (to and c.label.startswith("%")) else None

    fig, axes = plt.subplots(4, 3, figsize=(15, 17), constrained_layout=True)
    fig.suptitle(title or f"Support decomposition, {side} foot: contributions to the vertical "
                 f"ground-reaction force (BW = {bw:.0f} N; {L.model}; "
                 f"t = {c.t0:.3f}–{c.t1 if c.t1 is not None else s.time[-1]:.3f} s)",
                 fontsize=12)

    def grf_shade(ax):
        ax.stackplot(X, grf, colors=["0.86"], labels=["GRF"], zorder=0)

    # Fig. 1
    ax = axes[0, 0]
    ax.plot(X, grf, color="0.6", lw=4, label="GRF (input)", zorder=1)
    ml = _group(s, foot, sel, kind={"muscle", "ligament"})
    for lab, v in (("Inertial", _group(s, foot, sel, kind="inertial")),
                   ("Centrifugal", _group(s, foot, sel, kind="velocity")),
                   ("Gravity", _group(s, foot, sel, kind="gravity")),
                   ("Muscles+Ligaments", ml)):
        ax.plot(X, y(v), lw=1.6, label=lab)
    ax.plot(X, y(s.fz(foot)[sel].sum(axis=1)), "k", lw=0.8, label="Total")
    ax.set_title("Fig. 1: components of the vertical GRF")
    # Fig. 2: stacked ipsi + contra = muscles+ligaments
    ax = axes[0, 1]
    # contra: the other leg's muscles; ipsi: every other muscle (trunk too) and the ligaments
    cm = leg_muscles(s.layout, other)
    contra = s.fz(foot)[sel][:, cm].sum(axis=1)
    ipsi = _group(s, foot, sel, kind={"muscle", "ligament"}) - contra
    ax.stackplot(X, y(ipsi), y(contra), colors=["0.80", "0.90"],
                 labels=["Muscles+Ligaments: ipsi. share", "Muscles+Ligaments: contra. share"], zorder=0)
    ax.plot(X, y(ipsi), lw=1.6, label="Ipsi. Muscles+Ligaments")
    ax.plot(X, y(contra), lw=1.6, label="Contra. Muscles")
    ax.set_title("Fig. 2: ipsilateral and contralateral muscles")
    # Fig. 4
    ax = axes[0, 2]
    grf_shade(ax)
    for g in FIG4:
        sd = foot if g != "ERCSPN" else None
        if L.mask(kind="muscle", group=g, side=sd).any():
            ax.plot(X, y(_group(s, foot, sel, kind="muscle", group=g, side=sd)), lw=1.4, label=g)
    ax.set_title("Fig. 4: minor contributors")
    # Fig. 3 A, B, C
    for j, (letter, (phase, groups, lig)) in enumerate(FIG3.items()):
        ax = axes[1, j]
        grf_shade(ax)
        for g in groups:
            if L.mask(kind="muscle", group=g, side=foot).any():
                ax.plot(X, y(_group(s, foot, sel, kind="muscle", group=g, side=foot)), lw=1.6,
                        label=g)
        if lig:
            ax.plot(X, y(_group(s, foot, sel, kind="ligament")), lw=1.4, ls="--",
                    label="Ligaments")
        ax.set_title(f"Fig. 3{letter}: major contributors, {phase}")
    # Fig. 5 A, B, C: potential
    for j, (letter, (what, groups)) in enumerate(FIG5.items()):
        ax = axes[2, j]
        for g in groups:
            m = L.mask(kind="muscle", group=g, side=foot)
            if m.any():
                with np.errstate(all="ignore"):
                    pot = np.nanmean(s.fz_per_newton[sel][:, m], axis=1)
                ax.plot(X, pot, lw=1.6, label=g)
        ax.axhline(0, color="0.7", lw=0.6)
        ax.set_title(f"Fig. 5{letter}: potential, {what}")
        ax.set_ylabel("N of vertical GRF per N of force")
    # Fig. 6 A, B: COM acceleration
    ax = axes[3, 0]
    ca = s.com_az[sel]
    ax.plot(X, ca[:, L.mask(kind={"muscle", "ligament"})].sum(axis=1), "k", lw=2.2,
            label="Muscles+Ligaments")
    ax.plot(X, ca[:, L.mask(kind="gravity")].sum(axis=1), lw=1.6, label="Gravity")
    ax.plot(X, ca.sum(axis=1), "k", lw=0.8, label="Total")
    ax.plot(X, ca[:, L.mask(kind="muscle", group=set(MAJOR))].sum(axis=1), color="0.5", ls=":",
            lw=1.6, label="Major Muscles")
    ax.set_title("Fig. 6A: vertical acceleration of the centre of mass")
    ax = axes[3, 1]
    for g in MAJOR:
        if L.mask(kind="muscle", group=g, side={foot, ""}).any():
            ax.plot(X, _group(s, foot, sel, "com", kind="muscle", group=g, side={foot, ""}),
                    lw=1.4, label=g)
    for g in CONTRA_6B:
        if L.mask(kind="muscle", group=g, side=other).any():
            ax.plot(X, _group(s, foot, sel, "com", kind="muscle", group=g, side=other), lw=1.0,
                    ls="--", label="C" + g)
    if L.mask(kind="ligament").any():
        ax.plot(X, _group(s, foot, sel, "com", kind="ligament"), lw=1.0, ls="-.", label="LIG")
    ax.set_title("Fig. 6B: COM acceleration by muscle group")
    for ax in axes[3, :2]:
        ax.set_ylabel("m/s²")
    # closure
    ax = axes[3, 2]
    for f, col in (("r", 0), ("l", 1)):
        ax.plot(X, y(s.fz(f)[sel].sum(axis=1) - s.measured[sel, col]), lw=1.2,
                label=f"{'right' if f == 'r' else 'left'} foot")
    ax.set_title("closure: Σ contributions − input GRF")
    if stance_end is not None:
        for ax in list(axes[:3].flat):
            ax.set_xlim(0, stance_end)
        for ax in axes[3]:
            ax.set_xlim(0, 100)
    for ax in axes.flat:
        ax.margins(y=0.12)
        ax.autoscale_view()
        _mark(ax, evs)
        ax.set_xlabel(c.label)
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="best", framealpha=0.8)
        if not ax.get_lines() or all(ln.get_label().startswith("_") for ln in ax.get_lines()):
            ax.text(0.5, 0.5, "(no such muscles in this model)", transform=ax.transAxes,
                    ha="center", va="center", fontsize=8, color="0.4")
        ax.axhline(0, color="0.75", lw=0.5, zorder=0)
    for ax in list(axes[0]) + list(axes[1]) + [axes[3, 2]]:
        ax.set_ylabel("BW")
    if path is not None:
        fig.savefig(str(path), dpi=110)
    plt.close(fig)
    return fig
