"""Solve the reference optimum of a format: the horizon, the starts, IPOPT, the margin
corrections and the checks (integrator dt/2, control grid control_dt/2)."""

from __future__ import annotations

import datetime
import math
import time
from dataclasses import asdict, dataclass, replace

import numpy as np

from agents.cache import params_hash
from agents.optimal.shooting import ShootingNLP, segments
from agents.optimal.spec import DISTANCE_MARGIN, ENERGY_MARGIN, RaceSpec, race_spec, replay
from agents.optimal.straight_cache import save_optimum
from agents.optimal.warm import heuristic, start_schedules
from mvm_env import CarParams, simulate
from mvm_env.physics import DEFAULT_DT
from mvm_env.physics import layout as PL

_OK = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


def _feasible_objective(spec, race):
    """Replayed objective if the race is valid for the format (finished; for a budget race
    without a cut-out of the supply), else None."""
    if not race.get("finished") or (spec.energy_budget is not None and race["battery_cut"]):
        return None
    return race["objective"]


def _better(spec, a, b):
    if a is None:
        return False
    if b is None:
        return True
    return a < b if spec.objective in ("min_time", "min_energy") else a > b


def solve(fmt, params: CarParams | None = None, *, control_dt=None, n_ctrl=None, jit=True,
          hessian="limited-memory", max_wall=600.0, max_iter=1000, starts=None, preroll=0,
          grid_check=True, save=True, verbose=True, seg_opts=None, rounds=1,
          warm_schedule=None, **spec_overrides) -> dict:
    """Best schedule for a race format; replayed through mvm_env.simulate; cached as JSON.

    fmt: a format name or a RaceSpec; params: the car (default CarParams()); control_dt: the
    control period [s] (default: the format's); n_ctrl: number of full periods (min_time:
    chosen from the full-voltage run and adjusted); starts: names of heuristic warm starts
    (default per objective); preroll: periods fixed at full voltage at the start; seg_opts:
    keyword arguments of ``segments`` (fine_control, fine_integrator, block, dt_coarse);
    rounds: IPOPT runs of max_wall seconds each, continuing from the last iterate;
    warm_schedule: (V, M) per period, an extra start (e.g. another format's optimum).
    Returns the result dict that is written to optimal_<name>.json in the user cache
    directory (``agents.cache``).
    """
    t_all = time.perf_counter()
    params = params or CarParams()
    if control_dt is not None:
        spec_overrides["control_dt"] = control_dt
    spec = race_spec(fmt, **spec_overrides)
    run = _Run(spec, params, dict(seg_opts or {}), jit, hessian, preroll, max_iter,
               float(max_wall), rounds, print if verbose else (lambda *a, **k: None))
    n, warm, starts = _horizon(run, n_ctrl, starts)
    V_fv = np.full(n, params.battery.V_batt)
    fv_race = replay(V_fv, np.zeros_like(V_fv), spec, params)
    run.log(f"[{spec.name}] full-voltage reference: {fv_race}")
    best, history = _search(run, n, warm, starts, warm_schedule)
    corr = _correct_margin(run, best)
    r, race = best["r"], best["race"]
    if best["J"] is None:
        raise RuntimeError(f"{spec.name}: no schedule valid in the env; history: {history}")
    run.log(f"[{spec.name}] best: start {best['start']}, J* = {best['J']}, race {race}")

    # checks: integrator (DEFAULT_DT / 2) and control grid (control_dt / 2)
    checks = {}
    race_half = replay(r["V"], r["M"], spec, params, dt=DEFAULT_DT / 2)
    checks["integrator_dt_half"] = {"objective": race_half["objective"],
                                    "rel_change": _rel(race_half["objective"], best["J"])}
    if grid_check:
        checks["control_grid_half"] = _grid_check(spec, params, r, best["N"], jit, hessian,
                                                  max_wall, max_iter, best["J"], run.log,
                                                  run.seg_opts)
    result = {
        "format": spec.name, "spec": asdict(spec), "params_hash": params_hash(params),
        "objective": spec.objective, "J_star": best["J"],
        "nlp_objective": _nlp_objective(spec, best["nlp"], r),
        "race": race, "full_voltage": fv_race,
        "improvement_vs_full_voltage": _improvement(spec, best["J"], fv_race),
        "control_dt": spec.control_dt, "dt": DEFAULT_DT, "n_periods": len(r["V"]),
        "last_period_length": r["tau"],
        "V": [float(v) for v in r["V"]], "M_brake": [float(m) for m in r["M"]],
        "solver": {"status": r["status"], "iterations": r["iterations"],
                   "wall_time": round(r["wall_time"], 2), "start": best["start"],
                   "hessian": hessian, "linear_solver": "mumps", "preroll": preroll,
                   "history": history, "margin_corrections": corr,
                   "total_wall_time": round(time.perf_counter() - t_all, 1),
                   "checks": checks},
        "method": "direct multiple shooting, RK4 at DEFAULT_DT inside each control period "
                  "(the env's own map), IPOPT/MUMPS",
        "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
    }
    if save:
        path = save_optimum(result)
        run.log(f"[{spec.name}] wrote {path}")
    best["nlp"].close()
    return result


@dataclass
class _Run:
    """What every stage of one solve shares: the race, the car and the solver settings."""

    spec: RaceSpec
    params: CarParams
    seg_opts: dict
    jit: bool
    hessian: str
    preroll: int
    max_iter: int
    max_wall: float
    rounds: int
    log: object

    def nlp(self, spec, n):
        return ShootingNLP(spec, self.params, n, segs=segments(spec, n, **self.seg_opts),
                           jit=self.jit, hessian=self.hessian, preroll=self.preroll)


def _horizon(run, n_ctrl, starts):
    """(number of periods, warm start or None, starts): for min_time from the full-voltage
    run, decided with the longest-distance problem over one period less."""
    spec, params, c = run.spec, run.params, run.spec.control_dt
    if spec.objective != "min_time":
        return (int(round(spec.time_limit / c)) if n_ctrl is None else int(n_ctrl)), None, starts
    _, _, Yfv = heuristic("full", int(math.ceil(200.0 / c)) + 1, params, c)
    kx = int(np.argmax(Yfv[:, PL.X] >= spec.distance))
    if Yfv[kx, PL.X] < spec.distance:
        raise ValueError(f"{spec.name}: full voltage does not cover {spec.distance} m in 200 s")
    n = kx if n_ctrl is None else int(n_ctrl)   # the line is crossed in period kx - 1
    if n_ctrl is not None or n <= 2:
        return n, None, starts
    # the optimum may cross one period earlier than full voltage: decide with the
    # (well-conditioned) longest-distance problem over n - 1 periods, whose solution
    # then warm-starts the min-time problem
    spec_d = replace(spec, objective="max_distance", distance=None, time_limit=(n - 1) * c)
    nlp_d = run.nlp(spec_d, n - 1)
    Vh, Mh, _ = heuristic("full", n - 1, params, c)
    rd = nlp_d.solve(nlp_d.pack_guess(Vh, Mh), max_iter=run.max_iter,
                     max_wall_time=run.max_wall)
    nlp_d.close()
    x_d = simulate((n - 1) * c, rd["V"], rd["M"], params=params, control_dt=c,
                   record_dt=c).x[-1]
    run.log(f"[{spec.name}] longest distance in {(n - 1) * c:g} s: {x_d:.6f} m "
            f"({rd['status']}, {rd['iterations']} iterations, {rd['wall_time']:.0f} s)")
    if x_d >= spec.distance:
        n -= 1
        warm = (rd["V"], rd["M"])
    else:
        warm = (np.r_[rd["V"], params.battery.V_batt], np.r_[rd["M"], 0.0])
    return n, warm, ("warm",) if starts is None else starts


def _candidates(run, n, best, warm, starts, warm_schedule):
    """Starts for a solve over n periods: [(name, V, M, Y nodes or None)]."""
    params = run.params
    if best is None and warm is not None and "warm" in (starts or ()):
        return [("longest-distance solution", warm[0], warm[1], None)]
    if best is not None:                       # shifted N: start from the best so far
        Vp = np.r_[best["r"]["V"], best["r"]["V"][-1:]][:n]
        Mp = np.r_[best["r"]["M"], best["r"]["M"][-1:]][:n]
        return [(f"previous (N={best['N']})", Vp, Mp, None)]
    cand = start_schedules(run.spec, n, params, run.spec.control_dt)
    if starts is not None:
        cand = [s for s in cand if s[0] in starts]
    if warm_schedule is not None:
        Vw = np.r_[warm_schedule[0], np.full(n, params.battery.V_batt)][:n]
        Mw = np.r_[warm_schedule[1], np.zeros(n)][:n]
        cand = [("warm schedule", Vw, Mw, None)] + cand
    return cand


def _from_start(run, nlp, n, name, V0, M0, best_n, history):
    """One start: the start schedule as is, then IPOPT (and its monotone-barrier fallback);
    returns the better of best_n and what this start gave."""
    spec, params = run.spec, run.params
    w0 = nlp.pack_guess(V0, M0)
    # the start schedule itself is a candidate (IPOPT's iterates are interior points:
    # an unconverged one can be worse than a start on the bounds)
    V0p, M0p = nlp.to_periods(*nlp.to_segments(V0, M0))
    race0 = replay(V0p, M0p, spec, params)
    J0 = _feasible_objective(spec, race0)
    Y0n, _, _, tau0 = nlp.unpack(w0)
    r0 = {"w": w0, "V": V0p, "M": M0p, "Y": Y0n, "tau": tau0, "status": "start",
          "iterations": 0, "wall_time": 0.0}
    if _better(spec, J0, best_n["J"] if best_n else None):
        best_n = {"J": J0, "r": r0, "race": race0, "start": name + " (as is)", "nlp": nlp,
                  "N": n}
    history.append({"start": name + " (as is)", "N": n, "replayed": J0})
    tries = [dict(max_iter=run.max_iter, max_wall_time=run.max_wall),
             dict(max_iter=run.max_iter, max_wall_time=run.max_wall, mu_strategy="monotone",
                  mu_init=1e-3)]
    for k, opt in enumerate(tries):          # fallback: monotone barrier update
        r = _snap(nlp.solve(w0, **opt), nlp, spec, params)
        for _ in range(run.rounds - 1):      # out of time: continue from the iterate
            if r["status"] != "Maximum_WallTime_Exceeded":
                break
            it = r["iterations"]
            r = _snap(nlp.solve(r["w"], **opt), nlp, spec, params)
            r["iterations"] += it
        race = replay(r["V"], r["M"], spec, params)
        J = _feasible_objective(spec, race)
        rec = {"start": name, "N": n, "fallback": k, "status": r["status"],
               "iterations": r["iterations"], "wall_time": round(r["wall_time"], 2),
               "nlp_objective": _nlp_objective(spec, nlp, r), "replayed": J}
        history.append(rec)
        run.log(f"[{spec.name}] {rec}")
        if r["status"] in _OK or r["status"] == "Maximum_WallTime_Exceeded":
            break                            # (the last iterate is kept if valid)
    usable = r["status"] in _OK or r["status"] == "Maximum_WallTime_Exceeded"
    if usable and best_n is None and J is None:     # margin correction may fix it
        return {"J": None, "r": r, "race": race, "start": name, "nlp": nlp, "N": n}
    if usable and _better(spec, J, best_n["J"] if best_n else None):
        return {"J": J, "r": r, "race": race, "start": name, "nlp": nlp, "N": n}
    return best_n


def _search(run, n, warm, starts, warm_schedule):
    """The best start over n periods; for min_time, n shifted until the last period's length
    tau is interior. Returns (best, history)."""
    spec, c = run.spec, run.spec.control_dt
    best, tried, history = None, [], []
    for _attempt in range(4):
        nlp = run.nlp(spec, n)
        best_n = None
        for name, V0, M0, _Y0 in _candidates(run, n, best, warm, starts, warm_schedule):
            best_n = _from_start(run, nlp, n, name, V0, M0, best_n, history)
        tried.append(n)
        if best_n is not None and _better(spec, best_n["J"], best["J"] if best else None):
            if best is not None:
                best["nlp"].close()
            best = best_n
        elif best_n is None or best_n["nlp"] is not (best or {}).get("nlp"):
            nlp.close()
        if spec.objective != "min_time" or best_n is None:
            break
        tau = best_n["r"]["tau"]
        if tau <= 1e-6 * c and n - 1 not in tried:
            n -= 1
        elif tau >= (1 - 1e-6) * c and n + 1 not in tried:
            n += 1
        else:
            break
    if best is None:
        raise RuntimeError(f"{spec.name}: no start converged; history: {history}")
    return best, history


def _correct_margin(run, best):
    """The coarse RK4 after the launch differs from the env's by ~1e-5: where the replay
    misses the constraint (Eco DNF, budget cut), tighten the margin by the miss and solve
    again. Updates best; returns the corrections made."""
    spec, params = run.spec, run.params
    corr = []
    for _ in range(3):
        miss = _constraint_miss(spec, best["r"], params)
        if miss is None:
            break
        nlp = best["nlp"]
        nlp.set_margin(miss)
        r = nlp.solve(best["r"]["w"], max_iter=run.max_iter, max_wall_time=run.max_wall)
        race = replay(r["V"], r["M"], spec, params)
        J = _feasible_objective(spec, race)
        corr.append({"margin": miss, "status": r["status"], "iterations": r["iterations"],
                     "replayed": J})
        run.log(f"[{spec.name}] margin correction: {corr[-1]}")
        if J is not None or best["J"] is None:
            best.update(J=J, r=r, race=race)
    return corr


def _snap(r, nlp, spec, params, tol=1e-3):
    """Controls within tol of a bound moved onto it (IPOPT stops at interior points); kept
    only if the env replay scores better."""
    Vm, Mm = nlp.model.V_max, nlp.model.M_max
    V = np.where(r["V"] > (1 - tol) * Vm, Vm, r["V"])
    M = np.where(r["M"] < tol * Mm, 0.0, r["M"])
    if np.array_equal(V, r["V"]) and np.array_equal(M, r["M"]):
        return r
    J_raw = _feasible_objective(spec, replay(r["V"], r["M"], spec, params))
    J_snap = _feasible_objective(spec, replay(V, M, spec, params))
    if _better(spec, J_snap, J_raw):
        r = dict(r, V=V, M=M, snapped=True)
    return r


def _constraint_miss(spec, r, params):
    """None if the schedule meets its end constraint in the env's own integration with room to
    spare; else the margin (m beyond D, or unused budget fraction) that would fix it."""
    if spec.objective == "max_distance" and spec.energy_budget is None or \
            spec.objective == "min_time":
        return None
    c = spec.control_dt
    tel = simulate(len(r["V"]) * c, r["V"], r["M"], params=params, control_dt=c, record_dt=c)
    if spec.objective == "min_energy":
        x_sim, x_nlp = tel.states[-1, PL.X], r["Y"][-1, 0]
        if x_sim >= spec.distance + 0.2 * DISTANCE_MARGIN:
            return None
        return DISTANCE_MARGIN + max(x_nlp - x_sim, 0.0) * 2.0
    E_sim, E_nlp = tel.states[-1, PL.E_BATT], r["Y"][-1, 5]
    if E_sim <= spec.energy_budget * (1.0 - 0.2 * ENERGY_MARGIN):
        return None
    return ENERGY_MARGIN + max(E_sim - E_nlp, 0.0) / spec.energy_budget * 2.0


def _nlp_objective(spec, nlp, r):
    """The NLP's own prediction of the race objective (physical units)."""
    if spec.objective == "min_time":
        return (nlp.n_periods - 1) * spec.control_dt + r["tau"]
    if spec.objective == "max_distance":
        return float(r["Y"][-1, 0])
    return float(r["Y"][-1, 5])


def _rel(a, b):
    return abs(a - b) / abs(b)


def _improvement(spec, J, ref_race):
    """Relative gain over the full-voltage race (for a budget race: full voltage until the
    supply is cut, then coasting)."""
    if not ref_race.get("finished"):
        return None
    ref = ref_race["objective"]
    return (ref - J) / ref if spec.objective in ("min_time", "min_energy") else (J - ref) / ref


def _grid_check(spec, params, r, N, jit, hessian, max_wall, max_iter, J, log, seg_opts):
    """Solve again on a control grid twice as fine (every segment halved, same RK4 substep),
    warm-started from the solution; the objective should change by < 0.05 %."""
    c2 = spec.control_dt / 2
    spec2 = replace(spec, control_dt=c2)
    nlp = ShootingNLP(spec2, params, 2 * N, segs=segments(spec2, 2 * N, **seg_opts), jit=jit,
                      hessian=hessian)
    V2, M2 = np.repeat(r["V"], 2), np.repeat(r["M"], 2)
    w0 = nlp.pack_guess(V2, M2)
    s = nlp.solve(w0, max_iter=max_iter, max_wall_time=float(max_wall) / 2)
    race2 = replay(s["V"], s["M"], spec2, params)
    J2 = _feasible_objective(spec2, race2)
    nlp.close()
    out = {"control_dt": c2, "status": s["status"], "iterations": s["iterations"],
           "wall_time": round(s["wall_time"], 2), "objective": J2,
           "rel_change": None if J2 is None else _rel(J2, J)}
    log(f"[{spec.name}] control-grid check: {out}")
    return out
