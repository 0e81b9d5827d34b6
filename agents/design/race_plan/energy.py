"""Energy per lap of the 11-lap race (Silesia Ring, 2100 s), with and without a freewheel.

Two readings, both from the optimum: (1) the 11-lap optimum itself (paper's car: the NLP of the
whole race, warm-started from its DP; freewheel car: the DP of the whole race), split at the
lap line; (2) the plan a driver follows, lap 1 from rest, 9 flying laps and the last lap (free
finish), T/11 each (``plans``). (2) - (1) is what the equal lap times cost.
"""

from __future__ import annotations

import numpy as np

from agents.design.race_plan.plans import DP_x, dp_warm, plan_from_dp, solve_nlp
from agents.optimal.circuit_spec import SPEC_TABLE_CASES
from agents.optimal.quasi_steady import QSCar
from mvm_env.tasks import WH


def split_laps(x, t, E_step, lap_length, laps) -> list:
    """Per lap (energy [J], time [s]) of a race on nodes x (lap lines are nodes)."""
    out = []
    for n in range(laps):
        i0 = int(np.argmin(np.abs(x - n * lap_length)))
        i1 = int(np.argmin(np.abs(x - (n + 1) * lap_length)))
        out.append((float(np.sum(E_step[i0:i1])), float(t[i1] - t[i0])))
    return out


def race_paper(ds=2.0, dp_grid=(0.1, 2.0), params=None, log=print) -> dict:
    """The paper's car: the NLP of the 11-lap race (free end speed), per lap."""
    spec = SPEC_TABLE_CASES["race"]
    car = QSCar.from_params(params)
    _, run, J_dp = dp_warm(spec, car, dp_grid)
    out = solve_nlp(spec, car, ds, dict(x=DP_x(spec, dp_grid), v=run["v"], I=run["I"]), log=log)
    E = np.where(out["I"] > 1.0, out["E"], 0.0)
    return dict(solver=f"NLP (ds {ds} m)", J=float(E.sum()), T=out["T"], J_dp=J_dp,
                laps=split_laps(out["x"], out["t"], E, spec.lap_length, spec.laps))


def race_dp(freewheel=True, dp_grid=(0.1, 2.0), params=None, log=print) -> dict:
    """The DP of the 11-lap race, per lap (freewheel: spin-ups included)."""
    spec = SPEC_TABLE_CASES["race"]
    car = QSCar.from_params(params, freewheel=freewheel)
    kind = "freewheel" if freewheel else "paper"
    dp, run, J = dp_warm(spec, car, dp_grid)
    p = plan_from_dp(dp, run, kind, "race", J)
    log(f"[{spec.name}, {kind}] DP {dp_grid}: {J / WH:.3f} Wh, {p.info['spin_ups']} pulses")
    return dict(solver=f"DP (dv {dp_grid[0]} m/s, ds {dp_grid[1]} m)", J=J, T=p.T,
                J_run=p.J, laps=split_laps(p.x, p.t, p.E, spec.lap_length, spec.laps))


def plan_total(pl: dict, laps=11) -> float:
    """[J] of the lap-by-lap plan: lap 1, laps - 2 flying laps, the last lap."""
    return pl["lap1"].J + (laps - 2) * pl["flying"].J + pl["lap11"].J


def markdown(paper: dict, free: dict, plan_paper, plan_free) -> str:
    """The per-lap table and the summary against the plan (lap 1 + 10 flying laps)."""
    L = ["| lap | paper car [Wh] | lap time [s] | freewheel car [Wh] | lap time [s] | "
         "freewheel saves |", "|---|---|---|---|---|---|"]
    for n, ((Ep, Tp), (Ef, Tf)) in enumerate(zip(paper["laps"], free["laps"]), 1):
        L.append(f"| {n} | {Ep / WH:.2f} | {Tp:.1f} | {Ef / WH:.2f} | {Tf:.1f} | "
                 f"{100 * (1 - Ef / Ep):.1f} % |")
    L.append(f"| **race** | **{paper['J'] / WH:.2f}** | {paper['T']:.1f} | "
             f"**{free['J'] / WH:.2f}** | {free['T']:.1f} | "
             f"**{100 * (1 - free['J'] / paper['J']):.1f} %** |")
    L += ["", f"Solvers: paper car {paper['solver']}, freewheel car {free['solver']}.", "",
          "| | paper car [Wh] | freewheel car [Wh] |", "|---|---|---|"]
    def mean(r, a, b):
        return np.mean([e for e, _ in r["laps"][a:b]]) / WH
    L.append(f"| lap 1 (from rest), race optimum | {paper['laps'][0][0] / WH:.2f} | "
             f"{free['laps'][0][0] / WH:.2f} |")
    L.append(f"| laps 2-10, mean, race optimum | {mean(paper, 1, 10):.2f} | "
             f"{mean(free, 1, 10):.2f} |")
    L.append(f"| lap 11 (free finish), race optimum | {paper['laps'][10][0] / WH:.2f} | "
             f"{free['laps'][10][0] / WH:.2f} |")
    for tag, key in (("lap 1 plan (rest to the flying v0, T/11)", "lap1"),
                     ("flying lap plan (laps 2-10, T/11)", "flying"),
                     ("lap 11 plan (from v0, free finish, T/11)", "lap11")):
        L.append(f"| {tag} | {plan_paper[key].Wh:.2f} | {plan_free[key].Wh:.2f} |")
    Jp, Jf = plan_total(plan_paper), plan_total(plan_free)
    L.append(f"| plan, 11 laps (lap 1 + 9 flying + lap 11) | {Jp / WH:.2f} "
             f"({100 * (Jp / paper['J'] - 1):+.2f} % vs the race optimum) | {Jf / WH:.2f} "
             f"({100 * (Jf / free['J'] - 1):+.2f} %) |")
    return "\n".join(L) + "\n"
