"""The seed's findings (Anderson & Pandy 2003, §3–4), checked on a decomposed trial.

``gait-support check-findings SUPPORT.mcap`` prints each statement with its number and whether it
holds for the trial, for the first complete stance of the chosen foot. The windows are the
seed's: HS→FF (before foot-flat), FF→CTO (the first peak), CTO→HO (mid-stance), HO→TO (late
stance, the second peak); a foot is flat between FF and HO.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .summary import MAJOR, Series, stances


@dataclass
class Finding:
    statement: str
    value: str
    met: bool

    def line(self) -> str:
        return f"[{'met' if self.met else 'NOT met'}] {self.statement}: {self.value}"


def _events_of(s: Series, foot: str):
    st = stances(s, foot)
    if not st:
        return None
    st = st[0]
    ff = next((t for t, ev in zip(s.time, s.events) if f"FF_{foot}" in ev and st["HS"] <= t
               <= st["TO"]), None)
    return {**st, "FF": ff if ff is not None else st["HS"]}


def check(s: Series, foot: str = "r") -> list[Finding]:
    ev = _events_of(s, foot)
    if ev is None:
        other = "l" if foot == "r" else "r"
        seen = sorted({e for evs in s.events for e in evs if e.endswith(("_" + foot, "_" + other))})
        why = f"none found (events in the trial: {', '.join(seen) or 'none'})"
        if f"HS_{foot}" in seen and f"TO_{foot}" in seen and f"HO_{foot}" not in seen:
            why += ("; no heel off: the contact is one force per foot (force plates), so heel and "
                    "forefoot loads are not told apart — decompose with contact points (the seed's "
                    "model; benchmarks/findings_opensim.py splits the plates over five points)")
        return [Finding("a complete stance (HS, CTO, HO, TO) of the foot", why, False)]
    bw = s.layout.body_weight
    other = "l" if foot == "r" else "r"
    t = s.time
    grf = s.measured[:, 0 if foot == "r" else 1]

    def g(group):
        return s.group(foot, kind="muscle", group=group, side=foot)

    def win(a, b):
        return (t >= a) & (t <= b)

    out = []
    # 1. before foot-flat, the dorsiflexors give most of the muscles' support
    w = win(ev["HS"], ev["FF"])
    if w.sum() >= 2:
        means = {k: g(k)[w].mean() for k in MAJOR}
        best = max(means, key=means.get)
        out.append(Finding("HS→FF: the dorsiflexors (DF) give most support", f"largest group "
                           f"{best} ({means[best] / bw:.3f} BW mean; DF {means['DF'] / bw:.3f} BW)",
                           best == "DF"))
    else:
        out.append(Finding("HS→FF: the dorsiflexors give most support",
                           "foot-flat follows heel strike within one frame", False))
    # 2. FF→CTO: GMAX, VAS and GMEDP make the first peak
    w = win(ev["FF"], ev["CTO"] + 0.05)
    i1 = np.nonzero(w)[0][np.argmax(grf[w])]
    ranked = sorted(MAJOR, key=lambda k: -g(k)[i1])
    top3 = ranked[:3]
    share = sum(g(k)[i1] for k in ("GMAX", "VAS", "GMEDP")) / max(grf[i1], 1e-9)
    # a named group outside the top three: its rank and how far below the third it is
    behind = "".join(f"; {k} {ranked.index(k) + 1}th, {g(k)[i1] / bw:.2f} BW against "
                     f"{top3[2]} {g(top3[2])[i1] / bw:.2f}" for k in ("GMAX", "VAS")
                     if k not in top3)
    out.append(Finding("First peak: gluteus maximus, vasti and posterior gluteus medius make it",
                       f"at t = {t[i1]:.3f} s GRF {grf[i1] / bw:.2f} BW; GMAX+VAS+GMEDP "
                       f"{share:.0%} of it; top groups {', '.join(top3)}{behind}",
                       set(top3) >= {"GMAX", "VAS"} and share >= 0.4))
    # 3. mid-stance: gluteus medius, with gravity
    w = win(ev["CTO"], ev["HO"])
    gmed = (g("GMEDA") + g("GMEDP"))[w].mean()
    grav = s.group(foot, kind="gravity")[w].mean()
    others = {k: g(k)[w].mean() for k in MAJOR if k not in ("GMEDA", "GMEDP")}
    best_other = max(others, key=others.get)
    out.append(Finding("CTO→HO: gluteus medius with gravity carry mid-stance",
                       f"GMED {gmed / bw:.2f} BW, gravity {grav / bw:.2f} BW, next group "
                       f"{best_other} {others[best_other] / bw:.2f} BW",
                       gmed > others[best_other] and gmed + grav > 0.5 * grf[w].mean()))
    # 4. the plantarflexors make the second peak; soleus about twice gastrocnemius
    w = win(ev["HO"] - 0.05, ev["TO"])
    i2 = np.nonzero(w)[0][np.argmax(grf[w])]
    pf = (g("SOL") + g("GAS"))[i2] / max(grf[i2], 1e-9)
    rest = {k: g(k)[i2] for k in MAJOR if k not in ("SOL", "GAS")}
    top_rest = max(rest, key=rest.get)
    lig2 = s.group(foot, kind="ligament")[i2] / max(grf[i2], 1e-9)
    out.append(Finding("Second peak: the plantarflexors (SOL+GAS) make it",
                       f"at t = {t[i2]:.3f} s GRF {grf[i2] / bw:.2f} BW; SOL+GAS {pf:.0%} of it "
                       f"(next: {top_rest} {rest[top_rest] / max(grf[i2], 1e-9):.0%}, "
                       f"ligaments {lig2:.0%})", pf >= 0.5))
    wl = win(ev["HO"], ev["TO"])
    sol, gas = g("SOL")[wl].sum(), g("GAS")[wl].sum()
    ratio = sol / gas if gas > 0 else np.inf
    nl = max(int(wl.sum()), 1)
    out.append(Finding("Late stance: soleus gives about twice the support of gastrocnemius",
                       f"SOL/GAS = {ratio:.2f} (HO→TO; means SOL {sol / nl / bw:.2f} BW, "
                       f"GAS {gas / nl / bw:.2f} BW)", 1.3 <= ratio <= 3.0))
    # 5. gravity below 1/2 BW throughout stance and below 0.1 BW when the foot is not flat
    ws = win(ev["HS"], ev["TO"])
    gr = s.group(foot, kind="gravity")
    out.append(Finding("Gravity's share stays below 0.5 BW in stance",
                       f"max {gr[ws].max() / bw:.2f} BW", gr[ws].max() < 0.5 * bw))
    # the FF event is the first frame with the forefoot loaded: the foot is flat from that frame,
    # so "before FF" is HS ≤ t < FF (the flat-foot frame itself is not "not flat")
    before, after = (t >= ev["HS"]) & (t < ev["FF"]), win(ev["HO"] + 0.02, ev["TO"])
    notflat = before | after
    gmax_nf = gr[notflat].max() if notflat.any() else 0.0
    parts = []
    for name, w_ in (("before FF", before), ("after HO", after)):
        if w_.any():
            j = np.nonzero(w_)[0][np.argmax(gr[w_])]
            parts.append(f"{name} {gr[j] / bw:.2f} BW at t = {t[j]:.3f} s")
    out.append(Finding("... and below 0.1 BW when the foot is not flat (before FF, after HO)",
                       f"max {gmax_nf / bw:.2f} BW ({'; '.join(parts)})", gmax_nf < 0.1 * bw))
    # 6. centrifugal forces are small and reduce the GRF
    v = s.group(foot, kind="velocity")[ws]
    out.append(Finding("Centrifugal (velocity) forces are small and reduce the GRF",
                       f"mean {v.mean() / bw:+.3f} BW, largest |.| {np.abs(v).max() / bw:.3f} BW",
                       v.mean() <= 0 and np.abs(v).max() < 0.15 * bw))
    # 7. the muscles of the contralateral leg give at most 15 % (sided trunk muscles excluded)
    leg = s.leg_groups(other)
    contra = s.group(foot, kind="muscle", group=leg, side=other)[ws]
    loaded = grf[ws] > 0.2 * bw
    frac = np.abs(contra[loaded]) / grf[ws][loaded]
    j = np.nonzero(ws)[0][np.nonzero(loaded)[0][np.argmax(frac)]]
    # the other leg's group that gives most (by magnitude) at that frame: which muscle is it
    cg = {g_: s.group(foot, kind="muscle", group=g_, side=other)[j] for g_ in sorted(leg)}
    top_c = max(cg, key=lambda k_: abs(cg[k_])) if cg else "-"
    cj = s.group(foot, kind="muscle", group=leg, side=other)[j]
    out.append(Finding("Contralateral (leg) muscles give at most 15 % of the vertical GRF",
                       f"max {frac.max():.0%} at t = {t[j]:.3f} s ({cj / bw:+.2f} BW, most "
                       f"{top_c}_{other} {cg.get(top_c, 0.0) / bw:+.2f} BW; stance frames with "
                       f"GRF > 0.2 BW)", frac.max() <= 0.15))
    # 8. muscles give 50–95 % of the vertical GRF in stance
    ml = s.group(foot, kind={"muscle", "ligament"})[ws][loaded] / grf[ws][loaded]
    lo, hi = np.percentile(ml, [10, 90])
    mo = s.group(foot, kind="muscle")[ws][loaded] / grf[ws][loaded]
    mlo, mhi = np.percentile(mo, [10, 90])
    out.append(Finding("Muscles (+ligaments) give 50–95 % of the vertical GRF in stance",
                       f"10th–90th percentile {lo:.0%}–{hi:.0%} (muscles alone {mlo:.0%}–{mhi:.0%})",
                       lo >= 0.45 and hi <= 1.0))
    return out


def format_findings(s: Series, foot: str = "r") -> str:
    lines = [f"The seed's findings on this trial ({'right' if foot == 'r' else 'left'} foot):"]
    fs = check(s, foot)
    lines += ["  " + f.line() for f in fs]
    lines.append(f"  {sum(f.met for f in fs)} of {len(fs)} met")
    return "\n".join(lines)


def main_findings(a) -> int:
    from . import bag
    from .summary import collect
    s = collect(bag.read_support(a.input))
    print(format_findings(s, a.foot))
    return 0
