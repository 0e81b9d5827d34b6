"""Gear-ratio design: the best achievable score of a race format vs the chain ratio i12.

For each ratio the car is ``params.replace(i12=...)`` and the strong baseline of the format
(agents.baselines: the best of the tuned constant / traction / pulse-and-glide controllers)
is tuned for that car, so every ratio is driven as well as the tuner can; with
``with_optimum`` the reference optimum (agents.optimal.solve) is solved per ratio as well.

    >>> res = gear_sweep("Sprint", ratios=[3, 4, 5, 6, 8])
    >>> res["best_i12"], res["rows"]

    python evaluate.py --gear-sweep --format Sprint --ratios 3:10:0.5
    python -m agents gear --format Sprint --ratios 3:10:0.5          # the same, in this process
    python -m agents sweep --gear-sweep --formats Sprint --gears 3 4 5 6 8   # each ratio a trial
    python -m agents sweep --gear-sweep --formats Sprint --gears 3 4 5 6 8 --serial   # no Ray

Tunings are cached under the output folder (one entry per car hash), so re-running a sweep,
or extending its range, only tunes the new ratios. Through agents.experiments.sweep
(``trials``: ``python -m agents sweep --gear-sweep``) every ratio is a trial with its own
folder and cache under ``<out>/trials/``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from agents.drivers.policy import ObsDecoder, SchedulePolicy
from agents.drivers.rollout import rollout
from agents.drivers.tuned import TUNED, tuned_entry
from agents.optimal import solve
from mvm_env import CarParams

#: A smaller tuning budget than the cached baselines: a sweep tunes once per ratio.
SWEEP_BUDGET = {"popsize": 5, "maxiter": 4, "grid": (17, 9), "refine": True}


def parse_ratios(text) -> list:
    """'3:10:0.5' (lo:hi:step, inclusive) or '3,4,6,8' -> a list of ratios."""
    if isinstance(text, (list, tuple)):
        return [float(r) for r in text]
    s = str(text)
    try:
        if ":" in s:
            lo, hi, step = (float(v) for v in s.split(":"))
            if step <= 0 or hi < lo:
                raise ValueError
            return [round(v, 10) for v in np.arange(lo, hi + step / 2, step)]
        return [float(v) for v in s.split(",") if v.strip()]
    except ValueError:
        raise ValueError(f"ratios = {text!r}: must be lo:hi:step with step > 0 and hi >= lo, "
                         "or a comma list like 3,4,6,8") from None


def gear_sweep(fmt: str, params=None, ratios=(3, 4, 5, 6, 7, 8, 9, 10), *, out_dir=None,
               with_optimum: bool = False, plot: bool = True, budget=None,
               config: dict | None = None, trials=None) -> dict:
    """Score of the tuned strong baseline (and optionally the optimum) for each i12.

    trials: None (here, one ratio after another) or a function that runs the ratios as
    trials elsewhere and returns the same rows (agents.experiments.sweep.gear_trials: each
    ratio a trial on Ray, local or on a cluster; ``python -m agents sweep --gear-sweep``).
    """
    params = params or CarParams()
    out = Path(out_dir) if out_dir is not None else None
    cache_dir = out / "cache" if out is not None else None
    budget = budget or SWEEP_BUDGET
    if trials is None:            # in this process, one ratio after another
        rows = [gear_row(fmt, params, i12, cache_dir=cache_dir, budget=budget, config=config,
                         with_optimum=with_optimum) for i12 in ratios]
    else:
        rows = trials(fmt, ratios, out if out is not None else Path("logs/gear"),
                      params=params, budget=budget, config=config, with_optimum=with_optimum)
    fin = [r for r in rows if np.isfinite(r["return"])]
    best_row = max(fin, key=lambda r: r["return"])
    res = {"format": fmt, "rows": rows, "best_i12": best_row["i12"], "best": best_row,
           "table": format_sweep(fmt, rows)}
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "gear_sweep.json").write_text(json.dumps(
            {k: v for k, v in res.items() if k != "table"}, indent=1, default=float))
        (out / "gear_sweep.md").write_text(res["table"] + "\n")
        if plot:
            res["plot"] = str(plot_sweep(fmt, rows, out / "gear_sweep.png"))
    return res


def gear_row(fmt, params, i12, *, cache_dir=None, budget=None, config=None,
             with_optimum=False) -> dict:
    """One ratio: the best tuned controller of the format for the car with this i12."""
    car = params.replace(i12=float(i12))
    best = None
    for fam in TUNED[fmt]:
        e = tuned_entry(fam, fmt, car, config, cache_dir=cache_dir,
                        save=cache_dir is not None, budget=budget or SWEEP_BUDGET)
        if best is None or e["return"] > best[1]["return"]:
            best = (fam, e)
    fam, e = best
    row = {"i12": float(i12), "controller": fam, "return": e["return"],
           "time": e["race"]["time"], "distance": e["race"]["distance"],
           "energy_Wh": e["race"]["energy_Wh"], "finished": e["race"]["finished"],
           "params": e["params"]}
    if with_optimum:
        row["optimum_return"] = _optimum_return(fmt, car)
    print(f"i12 = {float(i12):g}: {fam} return {e['return']:.5f} race {e['race']}", flush=True)
    return row


def _optimum_return(fmt, car):
    """The optimum's env return for this car (solved now: minutes per ratio)."""
    r = solve(fmt, car, save=False, verbose=False, grid_check=False)
    cfg = {"format": fmt, "car": car}
    pol = SchedulePolicy(r["V"], r["M_brake"], r["control_dt"], ObsDecoder(cfg), "optimal")
    return float(rollout(pol, cfg, seeds=[0])["return"][0])


def format_sweep(fmt, rows) -> str:
    what = {"Sprint": ("time", "time s"), "Eco": ("energy_Wh", "energy Wh")}.get(
        fmt, ("distance", "distance m"))
    opt = any("optimum_return" in r for r in rows)
    head = f"| i12 | controller | return | {what[1]} | finished |" + (" optimum |" if opt else "")
    lines = [f"{fmt}: best achievable score vs gear ratio (tuned strong baseline)", "", head,
             "|" + "---|" * (5 + opt)]
    for r in rows:
        line = (f"| {r['i12']:g} | {r['controller']} | {r['return']:.5f} | {r[what[0]]:.3f} | "
                f"{'yes' if r['finished'] else 'no'} |")
        if opt:
            line += f" {r.get('optimum_return', math.nan):.5f} |"
        lines.append(line)
    return "\n".join(lines)


def plot_sweep(fmt, rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    i12 = [r["i12"] for r in rows]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(i12, [r["return"] for r in rows], "o-", label="tuned strong baseline")
    if any("optimum_return" in r for r in rows):
        ax.plot(i12, [r.get("optimum_return", math.nan) for r in rows], "s--", label="optimum")
    b = max(rows, key=lambda r: r["return"])
    ax.axvline(b["i12"], color="gray", ls=":", label=f"best i12 = {b['i12']:g}")
    ax.set_xlabel("gear ratio i12 [-]")
    ax.set_ylabel(f"{fmt} return [-]")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
