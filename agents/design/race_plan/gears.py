"""The chain ratio i12 for Silesia: the 11-lap race's J* against i12, with and without a
freewheel.

The sweep is the DP of the whole race (``dp.DP``, standing start, 2100 s) per ratio on a
coarse grid, then on the table's grid around each car's best; the paper car's best is checked
with the NLP (``circuit``) at the best and its neighbours (a parabola through the three).
A ratio is infeasible when the car's parameters reject it or no schedule finishes in time.
"""

from __future__ import annotations

import math

import numpy as np

from agents.design.race_plan.plans import DP_x, solve_nlp
from agents.optimal.circuit_spec import SPEC_TABLE_CASES
from agents.optimal.dp import DP
from agents.optimal.quasi_steady import QSCar
from mvm_env import CarParams
from mvm_env.tasks import WH


def race_dp(i12, freewheel, grid, params=None, spec=None) -> dict:
    """One ratio: the DP race optimum (J [J], T, top speed) or the reason it is infeasible."""
    spec = spec or SPEC_TABLE_CASES["race"]
    params = params or CarParams()
    try:
        car = QSCar.from_params(params.replace(i12=float(i12)), freewheel=freewheel)
        r = DP(spec, car, dv=grid[0], ds=grid[1]).solve()
    except Exception as e:          # ParameterError, CircuitSpecError: infeasible ratio
        return dict(i12=float(i12), ok=False, J=math.nan, T=math.nan, v_max=math.nan,
                    note=str(e).split(":")[-1].strip()[:80])
    return dict(i12=float(i12), ok=bool(r.T <= spec.time_limit + 1e-6), J=r.E, T=r.T,
                v_max=float(r.v.max()), note="", grid=tuple(grid), v=r.v, I=r.I, x=r.x)


def best_row(rows):
    ok = [r for r in rows if r["ok"]]
    return min(ok, key=lambda r: r["J"]) if ok else None


def sweep(ratios, freewheel, grid, params=None, log=print) -> list:
    rows = []
    for i12 in ratios:
        r = race_dp(i12, freewheel, grid, params)
        log(f"  i12 = {i12:g} {'freewheel' if freewheel else 'paper'} {grid}: "
            + (f"{r['J'] / WH:.2f} Wh, T {r['T']:.1f} s, top {3.6 * r['v_max']:.1f} km/h"
               if r["ok"] else f"infeasible ({r['note']})"))
        rows.append(r)
    return rows


def parabola_min(xs, ys):
    """Vertex of the parabola through three points (x of the minimum, y there)."""
    a, b, c = np.polyfit(xs, ys, 2)
    if a <= 0:
        i = int(np.argmin(ys))
        return float(xs[i]), float(ys[i])
    x = -b / (2 * a)
    return float(x), float(np.polyval([a, b, c], x))


def nlp_check(i12s, ds, grid, params=None, log=print) -> list:
    """The paper car's race NLP (ds) at the ratios, warm-started from their DP on grid."""
    spec = SPEC_TABLE_CASES["race"]
    params = params or CarParams()
    out = []
    for i12 in i12s:
        d = race_dp(i12, False, grid, params)
        car = QSCar.from_params(params.replace(i12=float(i12)))
        r = solve_nlp(spec, car, ds, dict(x=DP_x(spec, grid), v=d["v"], I=d["I"]), log=log)
        out.append(dict(i12=float(i12), J=r["J"], T=r["T"], J_dp=d["J"]))
    return out


def study(coarse, grid_coarse, grid_fine, fine_offsets=(-0.5, -0.25, 0.25, 0.5), nlp_ds=4.0,
          params=None, log=print) -> dict:
    """Coarse sweep of both cars, the fine grid around each best (the best and
    ``fine_offsets`` around it), and the NLP check of the paper car (None: skipped)."""
    res = {}
    for fw in (False, True):
        key = "freewheel" if fw else "paper"
        rows = sweep(coarse, fw, grid_coarse, params, log)
        b = best_row(rows)
        fine = sweep([b["i12"] + o for o in (0.0, *fine_offsets)], fw, grid_fine, params, log)
        res[key] = dict(coarse=rows, fine=sorted(fine, key=lambda r: r["i12"]),
                        best=best_row(fine), best_coarse=b)
    if nlp_ds:
        b = res["paper"]["best"]["i12"]
        chk = nlp_check([b - 0.5, b, b + 0.5], nlp_ds, grid_fine, params, log)
        xv, yv = parabola_min([c["i12"] for c in chk], [c["J"] for c in chk])
        res["paper"]["nlp"] = dict(points=chk, i12_min=xv, J_min=yv)
    return res


def markdown(res: dict, default_i12: float) -> str:
    L = ["| i12 | paper car J* [Wh] | vs i12 = 8 | top speed [km/h] | freewheel car J* [Wh] | "
         "vs i12 = 8 | top speed [km/h] |", "|---|---|---|---|---|---|---|"]
    p, f = res["paper"]["coarse"], res["freewheel"]["coarse"]
    ref = {k: next((r["J"] for r in rows if r["i12"] == default_i12 and r["ok"]), math.nan)
           for k, rows in (("p", p), ("f", f))}

    def cell(r, J0):
        if not r["ok"]:
            return f"infeasible ({r['note']}) | | "
        return f"{r['J'] / WH:.2f} | {100 * (r['J'] / J0 - 1):+.1f} % | {3.6 * r['v_max']:.1f}"
    for rp, rf in zip(p, f):
        L.append(f"| {rp['i12']:g} | {cell(rp, ref['p'])} | {cell(rf, ref['f'])} |")
    L += ["", "Around each best, on the fine grid:", "",
          "| car | i12 | J* [Wh] | T [s] |", "|---|---|---|---|"]
    for key in ("paper", "freewheel"):
        for r in res[key]["fine"]:
            star = " **best**" if r is res[key]["best"] else ""
            L.append(f"| {key} | {r['i12']:g}{star} | {r['J'] / WH:.3f} | {r['T']:.1f} |")
    if "nlp" in res["paper"]:
        n = res["paper"]["nlp"]
        L += ["", "The paper car's best with the race NLP:", "",
              "| i12 | NLP J* [Wh] | DP J [Wh] | T [s] |", "|---|---|---|---|"]
        for c in n["points"]:
            L.append(f"| {c['i12']:g} | {c['J'] / WH:.3f} | {c['J_dp'] / WH:.3f} | "
                     f"{c['T']:.1f} |")
        L.append(f"\nNLP parabola: best i12 = {n['i12_min']:.2f}, J* = {n['J_min'] / WH:.3f} Wh")
    return "\n".join(L) + "\n"
