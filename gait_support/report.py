"""Figures of a trial's support decomposition, after the seed's Figs. 1, 2, 3, 5 and 6 (matplotlib,
Agg; no display needed)."""
from __future__ import annotations

import numpy as np

from .summary import MAJOR, Series, stances

EVENT_NAMES = ("HS", "FF", "HO", "MO", "TO")


def _cycle(s: Series, foot: str):
    """Gait-cycle percent for ``foot`` (0 at its first heel strike, 100 at the next), or None."""
    hs = [t for t, ev in zip(s.time, s.events) if f"HS_{foot}" in ev]
    if len(hs) >= 2:
        return lambda t: (t - hs[0]) / (hs[1] - hs[0]) * 100.0, "% gait cycle"
    if len(hs) == 1:
        st = stances(s, foot)
        T = (st[0]["TO"] - st[0]["HS"]) / 0.6 if st else (s.time[-1] - s.time[0])
        return lambda t: (t - hs[0]) / T * 100.0, "% gait cycle (cycle from stance = 60 %)"
    return lambda t: t, "time (s)"


def _events(ax, s: Series, x, foot):
    other = "l" if foot == "r" else "r"
    names = {f"{e}_{foot}": e for e in EVENT_NAMES}
    names.update({f"TO_{other}": "CTO", f"HS_{other}": "CHS"})
    for t, ev in zip(s.time, s.events):
        for e in ev:
            if e in names:
                ax.axvline(x(t), color="0.6", lw=0.6, ls=":")
                ax.text(x(t), 1.0, names[e], transform=ax.get_xaxis_transform(), fontsize=6,
                        ha="center", va="bottom", color="0.3")


def draw(s: Series, path, foot: str = "r", title: str | None = None):
    """Figs. 1, 2, 3 (three stance windows), 5 and 6 for one foot into ``path`` (.png or .pdf)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    L = s.layout
    bw = L.body_weight
    x, xlabel = _cycle(s, foot)
    X = x(s.time)
    y = lambda v: v / bw  # noqa: E731
    fz = s.fz(foot)
    other = "l" if foot == "r" else "r"
    meas = s.measured[:, 0 if foot == "r" else 1]
    fig, axes = plt.subplots(3, 2, figsize=(11, 11), constrained_layout=True)
    fig.suptitle(title or f"Support decomposition, {'right' if foot == 'r' else 'left'} foot "
                 f"(BW = {bw:.0f} N)")
    # Fig. 1
    ax = axes[0, 0]
    ml = s.group(foot, kind={"muscle", "ligament"})
    ax.plot(X, y(meas), color="0.6", lw=4, label="GRF (input)")
    for lab, v in (("Inertial", s.group(foot, kind="inertial")),
                   ("Centrifugal", s.group(foot, kind="velocity")),
                   ("Gravity", s.group(foot, kind="gravity")), ("Muscles+Ligaments", ml)):
        ax.plot(X, y(v), label=lab)
    ax.plot(X, y(fz.sum(axis=1)), "k", lw=0.8, label="Total")
    ax.set_title("Fig. 1: components of the vertical GRF")
    # Fig. 2
    ax = axes[0, 1]
    ipsi = s.group(foot, kind="muscle", side={foot, ""}) + s.group(foot, kind="ligament")
    contra = s.group(foot, kind="muscle", side=other)
    ax.fill_between(X, 0, y(ml), color="0.85", label="Muscles+Ligaments")
    ax.plot(X, y(ipsi), label="Ipsi. Muscles+Ligaments")
    ax.plot(X, y(contra), label="Contra. Muscles")
    ax.set_title("Fig. 2: ipsilateral and contralateral muscles")
    # Fig. 3
    ax = axes[1, 0]
    ax.fill_between(X, 0, y(meas), color="0.88", label="GRF")
    for g in ("DF", "GMAX", "VAS", "GMEDA", "GMEDP", "SOL", "GAS"):
        ax.plot(X, y(s.group(foot, kind="muscle", group=g, side=foot)), label=g)
    ax.plot(X, y(s.group(foot, kind="ligament")), label="Ligaments", ls="--")
    ax.set_title("Fig. 3: major contributors")
    # Fig. 4
    ax = axes[1, 1]
    ax.fill_between(X, 0, y(meas), color="0.88", label="GRF")
    for g in ("HAMS", "RF", "ADM", "ILPSO", "ERCSPN"):
        ax.plot(X, y(s.group(foot, kind="muscle", group=g, side=foot if g != "ERCSPN" else None)),
                label=g)
    ax.set_title("Fig. 4: minor contributors")
    # Fig. 5: potential (N of fz on this foot per N of force)
    ax = axes[2, 0]
    for g in ("GMAX", "VAS", "GMEDP", "SOL", "GAS", "HAMS"):
        m = L.mask(kind="muscle", group=g, side=foot)
        if m.any():
            pot = np.nanmean(s.fz_per_newton[:, m], axis=1)
            ax.plot(X, np.where(np.isfinite(pot), pot, np.nan), label=g)
    ax.set_title("Fig. 5: potential (fz_total per N of muscle force)")
    ax.set_ylabel("N/N")
    # Fig. 6: COM acceleration
    ax = axes[2, 1]
    ca = s.com_az
    ax.plot(X, ca[:, L.mask(kind={"muscle", "ligament"})].sum(axis=1), "k", lw=2,
            label="Muscles+Ligaments")
    ax.plot(X, ca[:, L.mask(kind="gravity")].sum(axis=1), label="Gravity")
    ax.plot(X, ca.sum(axis=1), "k", lw=0.8, label="Total")
    ax.set_title("Fig. 6A: vertical COM acceleration")
    ax.set_ylabel("m/s²")
    for ax in axes.flat:
        _events(ax, s, x, foot)
        ax.set_xlabel(xlabel)
        ax.legend(fontsize=7, loc="upper right")
        ax.grid(alpha=0.3)
        if ax not in (axes[2, 0], axes[2, 1]):
            ax.set_ylabel("BW")
    fig.savefig(str(path), dpi=110)
    plt.close(fig)
    return path
