"""How much each race-day condition moves J*: dJ*/J* at the ends of the env's ranges.

Conditions (mvm_env.config.RANDOMIZE_RANGES, mvm_env.conditions.WIND_RANGES): a steady wind of
2 and 4 m/s from each of ``n_dirs`` bearings (the worst bearing, and the mean over the bearings:
a wind of unknown direction); the tyre's peak friction c1; roll_scale; the driver's mass; the
battery EMF V_batt (factor of the car's). Gusts are left out (the reduced model is steady).

Measured per condition: the 11-lap race with the DP (both cars, the same grid as nominal, so
the grid's bias cancels in the ratio) and, for the paper car, the flying lap with the NLP
(warm-started from the nominal optimum; converged, no grid bias).
"""

from __future__ import annotations

import numpy as np

from agents.design.race_plan.plans import DP_x, dp_warm, solve_nlp
from agents.optimal.circuit_spec import SPEC_TABLE_CASES
from agents.optimal.dp import DP
from agents.optimal.quasi_steady import QSCar
from mvm_env import CarParams
from mvm_env.conditions import WIND_RANGES
from mvm_env.config import RANDOMIZE_RANGES
from mvm_env.tasks import WH


def param_conditions(base: CarParams) -> list:
    """(label, CarParams) at both ends of each randomised car range (the wind is separate)."""
    out = []
    for name, (lo, hi) in RANDOMIZE_RANGES.items():
        if name == "v_wind":
            continue                     # the directional wind below replaces the scalar one
        for v in (lo, hi):
            if name == "V_batt_factor":
                out.append((f"V_batt x {v:g} ({v * base.battery.V_batt:.1f} V)",
                            base.replace(V_batt=v * base.battery.V_batt)))
            else:
                out.append((f"{name} = {v:g}", base.replace(**{name: v})))
    return out


def wind_speeds(quick=False):
    hi = WIND_RANGES["speed"][1]
    return (hi,) if quick else (0.5 * hi, hi)


class Evaluator:
    """J* of one condition: the race DP of both cars, the paper car's flying-lap NLP."""

    def __init__(self, grid, nlp_ds, base: CarParams | None = None, log=print):
        self.grid, self.nlp_ds, self.base, self.log = grid, nlp_ds, base or CarParams(), log
        self.warm = None

    def race(self, params, freewheel, wind=None) -> float:
        spec = SPEC_TABLE_CASES["race"]
        if wind:
            spec = spec.with_(wind_speed=wind[0], wind_from_deg=wind[1])
        return DP(spec, QSCar.from_params(params, freewheel=freewheel), dv=self.grid[0],
                  ds=self.grid[1]).solve().E

    def flying_nlp(self, params, wind=None) -> float:
        spec = SPEC_TABLE_CASES["flying"]
        if wind:
            spec = spec.with_(wind_speed=wind[0], wind_from_deg=wind[1])
        car = QSCar.from_params(params)
        if self.warm is None:
            _, run, _ = dp_warm(SPEC_TABLE_CASES["flying"], QSCar.from_params(self.base),
                                 self.grid)
            self.warm = dict(x=DP_x(SPEC_TABLE_CASES["flying"], self.grid), v=run["v"],
                             I=run["I"])
        return solve_nlp(spec, car, self.nlp_ds, self.warm, log=lambda *_: None)["J"]

    def all(self, params, wind=None) -> dict:
        out = dict(paper_race=self.race(params, False, wind),
                   free_race=self.race(params, True, wind))
        if self.nlp_ds:
            out["paper_flying"] = self.flying_nlp(params, wind)
        return out


KEYS = ("paper_race", "paper_flying", "free_race")


def study(grid=(0.1, 2.0), nlp_ds=2.0, n_dirs=8, quick=False, log=print) -> dict:
    base = CarParams()
    ev = Evaluator(grid, nlp_ds, base, log)
    nominal = ev.all(base)
    log("  nominal: " + ", ".join(f"{k} {v / WH:.3f} Wh" for k, v in nominal.items()))
    rows = []
    conds = param_conditions(base)
    if quick:
        conds = conds[2:4]              # c1 at both ends
    for label, p in conds:
        r = ev.all(p)
        rows.append(dict(condition=label, **r))
        log(f"  {label}: " + ", ".join(f"{k} {100 * (v / nominal[k] - 1):+.2f} %"
                                       for k, v in r.items()))
    dirs = np.arange(n_dirs) * 360.0 / n_dirs
    for w in wind_speeds(quick):
        per = [ev.all(base, (w, float(d))) for d in dirs]
        worst = {k: max(range(n_dirs), key=lambda i, k=k: per[i][k]) for k in nominal}
        rows.append(dict(condition=f"wind {w:g} m/s, worst bearing", **{
            k: per[worst[k]][k] for k in nominal}, bearing={k: float(dirs[worst[k]])
                                                       for k in nominal}))
        rows.append(dict(condition=f"wind {w:g} m/s, mean over {n_dirs} bearings",
                         **{k: float(np.mean([q[k] for q in per])) for k in nominal}))
        rows.append(dict(condition=f"wind {w:g} m/s, best bearing",
                         **{k: min(q[k] for q in per) for k in nominal}))
        log(f"  wind {w:g} m/s: worst " + ", ".join(
            f"{k} {100 * (per[worst[k]][k] / nominal[k] - 1):+.2f} % from "
            f"{dirs[worst[k]]:.0f} deg" for k in nominal))
    return dict(nominal=nominal, rows=rows, grid=grid, nlp_ds=nlp_ds, n_dirs=n_dirs)


def markdown(res: dict) -> str:
    nom = res["nominal"]
    keys = [k for k in KEYS if k in nom]
    head = {"paper_race": "paper car, race (DP)", "paper_flying": "paper car, flying lap (NLP)",
            "free_race": "freewheel car, race (DP)"}
    L = ["| condition | " + " | ".join(head[k] for k in keys) + " |",
         "|---|" + "---|" * len(keys),
         "| nominal J* | " + " | ".join(f"{nom[k] / WH:.2f} Wh" for k in keys) + " |"]
    for r in res["rows"]:
        cells = []
        for k in keys:
            c = f"{100 * (r[k] / nom[k] - 1):+.2f} %"
            if "bearing" in r:
                c += f" (from {r['bearing'][k]:.0f} deg)"
            cells.append(c)
        L.append(f"| {r['condition']} | " + " | ".join(cells) + " |")
    return "\n".join(L) + "\n"
