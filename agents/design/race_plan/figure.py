"""docs/figures/race_plan_lap.png: speed, supply voltage, current, elevation and corners
against lap distance, the paper's car (NLP) and the freewheel car (DP), laps 2-10 solid, lap 1
(from rest) dashed, lap 11 (free finish) dotted."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from agents.design.race_plan.plans import DRIVE

COLORS = {"paper": "tab:blue", "freewheel": "tab:red"}


def _steps(plan, y):
    """Per-step values as a staircase over the nodes (x, y) for plotting."""
    return np.repeat(plan.x, 2)[1:-1], np.repeat(y, 2)


def plot_lap(plans: dict, track, corners, path) -> Path:
    """plans: {"paper": {"flying", "lap1"}, "freewheel": {...}} of LapPlan."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(4, 1, figsize=(11, 10), sharex=True,
                           gridspec_kw=dict(height_ratios=[3, 2, 2, 1.5]))
    for car, pl in plans.items():
        for key, lw, ls in (("flying", 1.6, "-"), ("lap1", 0.8, "--"), ("lap11", 0.8, ":")):
            p = pl[key]
            lab = f"{'paper car (NLP)' if car == 'paper' else 'freewheel car (DP)'}, {p.lap}"
            lab += f": {p.Wh:.2f} Wh"
            ax[0].plot(p.x, 3.6 * p.v, color=COLORS[car], lw=lw, ls=ls, label=lab)
            on = p.action == DRIVE
            ax[1].plot(*_steps(p, np.where(on, p.V, np.nan)), color=COLORS[car], lw=lw, ls=ls)
            ax[2].plot(*_steps(p, np.where(on, p.I, np.nan)), color=COLORS[car], lw=lw, ls=ls)
    s = np.asarray(track.s)
    ax[3].plot(s, track.z, color="k", lw=1.2)
    for n, c in enumerate(corners):
        for a in ax:
            a.axvspan(c.s_in, c.s_out, color="0.88", zorder=0)
        close = n > 0 and c.s_apex - corners[n - 1].s_apex < 60.0   # labels would overlap
        ax[3].text(c.s_apex + (25.0 if close else 0.0), float(np.max(track.z)) + 0.1,
                   f"{c.name}\nR{c.radius:.0f}", ha="center", va="bottom", fontsize=8)
    ax[0].set_ylim(0, 45)
    ax[0].set_ylabel("speed [km/h]")
    ax[0].legend(fontsize=8, loc="lower center", ncol=2)
    ax[0].set_title("Silesia Ring, one lap of the 11-lap race (190.9 s a lap): the optimum "
                    "(grey: corners, label: tightest radius [m])",
                    fontsize=9)
    ax[1].set_ylabel("supply voltage [V]\n(drive only)")
    ax[2].set_ylabel("motor current [A]\n(drive only)")
    ax[3].set_ylabel("elevation [m]")
    ax[3].set_ylim(float(np.min(track.z)) - 0.3, float(np.max(track.z)) + 1.3)
    ax[3].set_xlabel("lap distance from the line [m]")
    for a in ax:
        a.grid(alpha=0.3)
    ax[3].set_xlim(0, float(s[-1]))
    return _save(fig, path)


def plot_gears(res: dict, path) -> Path:
    """J* of the 11-lap race against i12, both cars (coarse sweep and fine points)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for key, lab in (("paper", "paper car"), ("freewheel", "freewheel car")):
        for part, mk, ls in (("coarse", "o", "-"), ("fine", ".", "")):
            rows = [r for r in res[key][part] if r["ok"]]
            ax.plot([r["i12"] for r in rows], [r["J"] / 3600 for r in rows], marker=mk, ls=ls,
                    color=COLORS[key], label=f"{lab}, DP ({part} grid)")
        b = res[key]["best"]
        ax.axvline(b["i12"], color=COLORS[key], ls=":", lw=1)
    if "nlp" in res["paper"]:
        pts = res["paper"]["nlp"]["points"]
        ax.plot([c["i12"] for c in pts], [c["J"] / 3600 for c in pts], "k^", label="paper car, NLP")
    ax.set_xlabel("chain ratio i12 [-] (default 8)")
    ax.set_ylabel("11-lap race J* [Wh]")
    ax.set_title("Silesia Ring, 11 laps in 2100 s: energy vs gear ratio", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def _save(fig, path) -> Path:
    """Lay out, write (making the folder) and close a figure."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
