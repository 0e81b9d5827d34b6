"""Reference optimum of each race format: the best piecewise-constant control schedule.

Method (issue 4)
----------------
Direct multiple shooting on the CasADi transcription of the physics (agents.casadi_model),
controls (V, M_brake) piecewise constant per control period (env default 0.1 s). Shooting
segments (``segments``): every period during the launch (t < 2 s), blocks of 0.5 s (Sprint)
or 1 s later (still env schedules: the value is repeated per period). Inside a segment the
integrator is RK4 with the env's own substep ``DEFAULT_DT`` and the kernel's projection for
t < 1 s (the stiff launch: the slip floor at low speed), then RK4 at 5e-4 s (Sprint,
TimeTrial) or 1e-3 s (EnergyBudget, Eco), which changes the predicted score by 1e-13 at full
voltage and ~1e-5 on partial throttle. So the NLP is (nearly) the env's discrete-time map, not
a different discretisation of the ODE: no re-validation of a collocation solution is needed,
and the stiff modes (lambda ~ 2e3-5e3 1/s) are inside RK4's stability region at these steps.

NLP: scaled states (x/D, v/20, omega/80, I/500, E/1e5) and controls (V/V_batt, M/M_max),
IPOPT (CasADi's bundled build, MUMPS), limited-memory Hessian, NLP functions JIT-compiled with
the system C compiler when one is available. Starts: full voltage, a traction-control ramp, a
cruise controller, or a given schedule; each start schedule is itself a candidate and controls
within 1e-3 of a bound are snapped onto it when that scores better. Every candidate is
replayed through ``mvm_env.env.MVMRaceEnv``: J* is the env's own race result.

Objectives (the race formats of mvm_env.tasks):
- min_time     (Sprint): the env's finishing time, (N - 1) dt + dt (D - x_(N-1)) / (x_N -
                x_(N-1)) (linear interpolation inside the period that crosses the line),
                subject to x_(N-1) <= D <= x_N; N is shifted if a bound is active.
- max_distance (TimeTrial; EnergyBudget with E_batt(T) <= budget*(1 - 1e-5)).
- min_energy   (Eco): minimise E_batt(T) subject to x(T) >= D + 0.01 m, T = D / v_avg_min.

Checks: (1) the integrator: the schedule replayed in the env with physics_dt = DEFAULT_DT/2
(the env's own discretisation error); (2) the control grid: the problem re-solved with
control period control_dt/2 (segments halved, same RK4 substeps) -- what the 0.1 s hold costs.
Eco / budget: if the replay misses the end constraint, the margin is widened and re-solved.

    python -m agents.optimal --format Sprint       # or TimeTrial, EnergyBudget, Eco, all
    >>> from agents.optimal import load_optimum
    >>> opt = load_optimum("Sprint"); opt["race"]["time"], opt["V"][:3]
"""

from __future__ import annotations

import argparse
import atexit
import datetime
import json
import math
import os
import shutil
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from mvm_env import CarParams, simulate
from mvm_env.physics import DEFAULT_DT, N_STATE, pack, rk4_advance
from mvm_env.physics import layout as PL

from .casadi_model import LAYOUT_INDEX, N_Y, CasadiModel, params_hash

CACHE_DIR = Path(__file__).resolve().parent / "cache"
FORMATS = ("Sprint", "TimeTrial", "EnergyBudget", "Eco")
OBJECTIVES = ("min_time", "max_distance", "min_energy")
ENERGY_MARGIN = 1e-5     # fraction of the budget kept unused (the battery cuts out when spent)
DISTANCE_MARGIN = 0.01   # [m] beyond the Eco distance, so rounding cannot miss the deadline


# --- race formats -----------------------------------------------------------------------------
@dataclass(frozen=True)
class RaceSpec:
    """What the optimiser needs of a race format (SI units)."""

    name: str
    objective: str                  # min_time | max_distance | min_energy
    distance: float | None = None   # [m] goal (min_time, min_energy)
    time_limit: float | None = None  # [s] horizon (max_distance, min_energy)
    energy_budget: float | None = None  # [J] (max_distance under a budget)
    control_dt: float = 0.1         # [s] control period

    def __post_init__(self):
        if self.objective not in OBJECTIVES:
            raise ValueError(f"objective = {self.objective!r}: must be one of {OBJECTIVES}")
        need = {"min_time": ("distance",), "max_distance": ("time_limit",),
                "min_energy": ("distance", "time_limit")}[self.objective]
        for f in need + (("energy_budget",) if self.energy_budget is not None else ()):
            v = getattr(self, f)
            if v is None or not (math.isfinite(v) and v > 0):
                raise ValueError(f"{self.name}.{f} = {v}: must be a positive number for "
                                 f"objective {self.objective}")
        if not (self.control_dt > 0 and math.isfinite(self.control_dt)):
            raise ValueError(f"control_dt = {self.control_dt} s: must be > 0")


#: used when mvm_env.tasks is absent or lacks a number (documented in notes/optimal.md)
DEFAULT_SPECS = {
    "Sprint": RaceSpec("Sprint", "min_time", distance=200.0),
    "TimeTrial": RaceSpec("TimeTrial", "max_distance", time_limit=60.0),
    "EnergyBudget": RaceSpec("EnergyBudget", "max_distance", time_limit=120.0,
                             energy_budget=30.0 * 3600.0),
    "Eco": RaceSpec("Eco", "min_energy", distance=1000.0, time_limit=1000.0 / (25.0 / 3.6)),
}


def _tasks_spec(name):
    """RaceSpec from mvm_env.tasks if that module exists and knows the format, else None."""
    try:
        from mvm_env import tasks
    except ImportError:
        return None
    fmt = None
    for getter in ("get_format", "get", "race_format", "make"):
        if hasattr(tasks, getter):
            try:
                fmt = getattr(tasks, getter)(name)
                break
            except Exception:               # noqa: BLE001 - try the next way of asking
                pass
    if fmt is None:
        for table in ("FORMATS", "RACE_FORMATS", "TASKS"):
            if isinstance(getattr(tasks, table, None), dict) and name in getattr(tasks, table):
                fmt = getattr(tasks, table)[name]
                break
    if fmt is None:
        return None

    def get(*keys):
        for k in keys:
            v = fmt.get(k) if isinstance(fmt, dict) else getattr(fmt, k, None)
            if v is not None:
                return float(v)
        return None

    D = get("distance", "distance_goal", "goal_distance")
    T = get("time_limit", "max_time", "duration")
    E = get("energy_budget", "energy_budget_J", "E_budget")
    E_wh = get("energy_budget_Wh", "energy_budget_wh")
    if E is None and E_wh is not None:
        E = E_wh * 3600.0
    v_min = get("min_avg_speed", "min_average_speed", "v_min_avg")
    v_kmh = get("min_avg_speed_kmh", "min_average_speed_kmh")
    if v_min is None and v_kmh is not None:
        v_min = v_kmh / 3.6
    dt_c = get("control_dt") or 0.1
    base = DEFAULT_SPECS[name]
    if base.objective == "min_energy" and T is None and D and v_min:
        T = D / v_min
    return replace(base, distance=D if D is not None else base.distance,
                   time_limit=T if T is not None else base.time_limit,
                   energy_budget=E if E is not None else base.energy_budget, control_dt=dt_c)


def race_spec(fmt, **overrides) -> RaceSpec:
    """The RaceSpec of a format name (from mvm_env.tasks when available), with overrides."""
    if isinstance(fmt, RaceSpec):
        return replace(fmt, **overrides) if overrides else fmt
    if fmt not in FORMATS:
        raise ValueError(f"format = {fmt!r}: must be one of {FORMATS}")
    spec = _tasks_spec(fmt) or DEFAULT_SPECS[fmt]
    return replace(spec, **overrides) if overrides else spec


# --- replay through the env ------------------------------------------------------------------
def env_config(spec: RaceSpec, params: CarParams | None = None, physics_dt=None) -> dict:
    """The MVMRaceEnv config that runs this race (format numbers passed explicitly)."""
    cfg = {"format": spec.name, "control_dt": spec.control_dt, "car": params or CarParams(),
           "physics_dt": physics_dt}
    if spec.distance is not None:
        cfg["distance"] = spec.distance
    if spec.time_limit is not None:
        cfg["time_limit"] = spec.time_limit
    if spec.energy_budget is not None:
        cfg["energy_budget_Wh"] = spec.energy_budget / 3600.0
    return cfg


def replay(V, M_brake, spec: RaceSpec, params: CarParams | None = None, dt=None) -> dict:
    """Drive the schedule through ``mvm_env.env.MVMRaceEnv`` and return its info["race"].

    Actions are float64 a = 2 V / V_batt - 1 (the env keeps float64 actions, so V and M_brake
    arrive to rounding); after the schedule the car coasts (a = -1, -1) until the race ends.
    Adds "objective": time [s] (min_time), distance [m] (max_distance) or energy [J]
    (min_energy) of the env's result, and "steps".
    """
    from mvm_env.env import MVMRaceEnv
    params = params or CarParams()
    env = MVMRaceEnv(config=env_config(spec, params, physics_dt=dt))
    env.reset(seed=0)
    Vm, Mm = params.battery.V_batt, params.brakes.M_brake_max
    A = np.c_[2.0 * np.asarray(V, float) / Vm - 1.0, 2.0 * np.asarray(M_brake, float) / Mm - 1.0]
    coast = np.array([-1.0, -1.0])
    k, info = 0, {}
    while True:
        a = A[k] if k < len(A) else coast
        _, _, term, trunc, info = env.step(np.array(a, dtype=np.float64))
        k += 1
        if term or trunc or k > 10 * len(A) + 100000:
            break
    env.close()
    race = dict(info.get("race", {}))
    race["steps"] = k
    race["battery_cut"] = bool(info.get("battery_cut", False))
    race["objective"] = {"min_time": race.get("time"), "max_distance": race.get("distance"),
                         "min_energy": race.get("energy_Wh", math.nan) * 3600.0}[spec.objective]
    return race


# --- heuristic schedules (warm starts) --------------------------------------------------------
def _closed_loop(policy, n, params, control_dt, dt=DEFAULT_DT):
    """Simulate a state-feedback policy(t, y) -> (V, M) per control period; (V, M, Y nodes)."""
    p, tab = pack(params)
    n_sub = int(round(control_dt / dt))
    y = np.zeros(N_STATE)
    V, M, Y = np.zeros(n), np.zeros(n), np.zeros((n + 1, N_STATE))
    for k in range(n):
        V[k], M[k] = policy(k * control_dt, y)
        rk4_advance(y, V[k], M[k], p, tab, dt, n_sub)
        Y[k + 1] = y
    return V, M, Y


def heuristic(kind, n, params, control_dt, v_target=None, E_budget=None):
    """Warm-start schedules: 'full', 'traction' (voltage ramp over the launch), 'glide'
    (pulse-and-glide around v_target), 'cruise' (P controller at v_target), 'budget' (full
    voltage until E_budget is spent)."""
    Vm = params.battery.V_batt
    if kind == "full":
        pol = lambda t, y: (Vm, 0.0)                                          # noqa: E731
    elif kind == "traction":
        pol = lambda t, y: (Vm * min(1.0, 0.45 + 0.55 * t / 0.6), 0.0)        # noqa: E731
    elif kind == "glide":
        state = {"on": True}

        def pol(t, y):
            v = y[PL.V_S]
            if v > 1.06 * v_target:
                state["on"] = False
            elif v < 0.94 * v_target:
                state["on"] = True
            return (Vm if state["on"] else 0.0), 0.0
    elif kind == "cruise":
        def pol(t, y):
            v = y[PL.V_S]
            return float(np.clip(Vm * (0.5 + 2.0 * (v_target - v) / v_target), 0.0, Vm)), 0.0
    elif kind == "budget":
        pol = lambda t, y: ((Vm if y[PL.E_BATT] < E_budget else 0.0), 0.0)   # noqa: E731
    else:
        raise ValueError(f"heuristic kind = {kind!r}: must be full, traction, glide, cruise "
                         "or budget")
    return _closed_loop(pol, n, params, control_dt)


# --- the NLP ----------------------------------------------------------------------------------
def _jit_opts(jit):
    if not jit or shutil.which("gcc") is None and shutil.which("cc") is None:
        return {}, None
    d = tempfile.mkdtemp(prefix="mvm_opt_jit_")
    atexit.register(shutil.rmtree, d, True)
    cc = "gcc" if shutil.which("gcc") else "cc"
    return {"jit": True, "compiler": "shell", "jit_temp_suffix": True,
            "jit_options": {"compiler": cc, "flags": ["-O2"], "directory": d + os.sep,
                            "verbose": False}}, d


def segments(spec, n_periods, *, fine_control=2.0, fine_integrator=1.0, block=None,
             dt_coarse=None):
    """Control segments [(periods, n_sub per period, dt)] covering n_periods control periods.

    Launch window (t < fine_control): one segment per control period, so traction control has
    the env's full resolution. Later: blocks of ``block`` periods (a schedule that holds V over
    several periods is still an env schedule). RK4 substeps: DEFAULT_DT for t < fine_integrator
    (the stiff launch: slip denominators at low speed), dt_coarse later (the replay at DEFAULT_DT
    measures the difference; ~1e-6 relative on pulse-and-glide, ~1e-13 at full voltage).
    """
    c = spec.control_dt
    if block is None:
        block = {"min_time": 5, "max_distance": 10, "min_energy": 10}[spec.objective]
    if dt_coarse is None:   # the long energy races: 1e-3 s (RK4 h*lambda <= ~2 after launch)
        long = spec.objective == "min_energy" or spec.energy_budget is not None
        dt_coarse = 1e-3 if long else 5e-4
    n_fine = int(round(c / DEFAULT_DT))
    n_coarse = max(1, int(round(c / dt_coarse)))
    last_single = spec.objective == "min_time"
    n_main = n_periods - 1 if last_single else n_periods
    segs, k = [], 0
    while k < n_periods:
        if k >= n_main:
            segs.append((1, n_fine if k * c < fine_integrator - 1e-9 else n_coarse,
                         c / (n_fine if k * c < fine_integrator - 1e-9 else n_coarse)))
            k += 1
            continue
        t = k * c
        p = 1 if t < fine_control - 1e-9 else min(block, n_main - k)
        if t < fine_integrator - 1e-9:
            segs.append((p, n_fine, c / n_fine))
        else:
            segs.append((p, n_coarse, c / n_coarse))
        k += p
    return segs


class ShootingNLP:
    """Multiple-shooting NLP of one race format: one node per control segment."""

    def __init__(self, spec: RaceSpec, params: CarParams, n_ctrl: int, *, segs=None,
                 jit=True, hessian="limited-memory", preroll=0):
        import casadi as ca
        self.ca = ca
        self.spec, self.params = spec, params
        self.model = m = CasadiModel(params)
        c = spec.control_dt
        self.segs = segs if segs is not None else segments(spec, int(n_ctrl))
        self.periods = np.array([s[0] for s in self.segs])
        self.n_periods = int(self.periods.sum())
        S = self.N = len(self.segs)
        self.preroll = int(preroll)
        D = spec.distance or 1000.0
        self.sy = sy = np.array([max(D, 100.0), 20.0, 80.0, 80.0, 500.0, 1e5])
        self.su = su = np.array([m.V_max, m.M_max])
        Zy = ca.MX.sym("Zy", N_Y, S)            # scaled states at the ends of the segments
        Zu = ca.MX.sym("Zu", 2, S)              # scaled controls of the segments
        y0 = ca.MX.sym("y0", N_Y)               # start state (parameter)
        SY = ca.repmat(ca.DM(sy), 1, S)
        Yn = Zy * SY
        Yprev = ca.horzcat(y0, Yn[:, : S - 1])
        Uphys = Zu * ca.repmat(ca.DM(su), 1, S)
        # consecutive identical segments share one mapped integrator
        outs, j = [], 0
        while j < S:
            k = j
            while k + 1 < S and self.segs[k + 1] == self.segs[j]:
                k += 1
            p, n_sub, dt = self.segs[j]
            F = m.interval(p * n_sub, dt).map(k - j + 1)
            outs.append(F(Yprev[:, j: k + 1], Uphys[:, j: k + 1]))
            j = k + 1
        Ynext = ca.horzcat(*outs)
        g = [ca.vec((Ynext - Yn) / SY)]
        lbg, ubg = [np.zeros(N_Y * S)], [np.zeros(N_Y * S)]
        w = [ca.vec(Zy), ca.vec(Zu)]
        yN = Yn[:, S - 1]
        T_ref = spec.time_limit or 20.0
        if spec.objective == "min_time":
            # the env's rule: the finishing time is interpolated linearly inside the control
            # period in which the line is crossed -- here the last one (nodes N-1 -> N)
            if self.segs[-1][0] != 1:
                raise ValueError("min_time needs a last segment of one control period")
            x_a = Yn[0, S - 2] if S > 1 else y0[0]
            x_b = yN[0]
            f = ((self.n_periods - 1) * c + c * (spec.distance - x_a) / (x_b - x_a)) / T_ref
            g.append(ca.vertcat(x_a - spec.distance, x_b - spec.distance) / sy[0])
            lbg.append([-np.inf, 0.0]), ubg.append([0.0, np.inf])
        elif spec.objective == "max_distance":
            f = -yN[0] / sy[0]
            if spec.energy_budget is not None:
                g.append(yN[5] / spec.energy_budget)
                lbg.append([-np.inf]), ubg.append([1.0 - ENERGY_MARGIN])
        else:
            f = yN[5] / sy[5]
            g.append((yN[0] - spec.distance) / sy[0])
            lbg.append([DISTANCE_MARGIN / sy[0]]), ubg.append([np.inf])
        self.w = ca.vertcat(*w)
        self.g = ca.vertcat(*g)
        self.lbg, self.ubg = np.concatenate(lbg), np.concatenate(ubg)
        # bounds: v, omega, I >= 0 (the kernel projects onto these); controls in their boxes
        lby = np.array([-np.inf, 0.0, 0.0, 0.0, 0.0, -np.inf])
        lbw = [np.tile(lby, S), np.zeros(2 * S)]
        ubw = [np.full(N_Y * S, np.inf), np.ones(2 * S)]
        if self.preroll:                        # first periods fixed at full voltage, no brake
            k = 2 * self.preroll
            lbw[1][:k:2] = 1.0
            ubw[1][1:k:2] = 0.0
        self.lbw, self.ubw = np.concatenate(lbw), np.concatenate(ubw)
        self.f = f
        opts = {"ipopt.linear_solver": "mumps", "ipopt.print_level": 0, "print_time": False,
                "ipopt.sb": "yes", "ipopt.tol": 1e-8, "ipopt.acceptable_tol": 1e-5,
                "ipopt.acceptable_iter": 5, "ipopt.acceptable_obj_change_tol": 1e-10,
                "ipopt.max_iter": 1000,
                "ipopt.mu_strategy": "adaptive", "ipopt.nlp_scaling_method": "gradient-based"}
        if hessian == "limited-memory":
            opts["ipopt.hessian_approximation"] = "limited-memory"
            opts["ipopt.limited_memory_max_history"] = 20
        jo, self._jit_dir = _jit_opts(jit)
        opts.update(jo)
        self.base_opts = opts
        self.nlp = {"x": self.w, "p": y0, "f": f, "g": self.g}
        self._solvers = {}

    def set_margin(self, margin):
        """Margin of the last constraint: [m] beyond the distance (min_energy) or fraction of
        the budget left unused (energy budget); bounds only, no rebuild."""
        if self.spec.objective == "min_energy":
            self.lbg[-1] = margin / self.sy[0]
        elif self.spec.energy_budget is not None:
            self.ubg[-1] = 1.0 - margin

    def solver(self, **ipopt):
        key = tuple(sorted(ipopt.items()))
        if key not in self._solvers:
            opts = dict(self.base_opts)
            opts.update({f"ipopt.{k}": v for k, v in ipopt.items()})
            self._solvers[key] = self.ca.nlpsol("opt", "ipopt", self.nlp, opts)
        return self._solvers[key]

    # per-period schedules <-> segments
    def to_segments(self, V, M):
        """Mean of per-period values over each segment (and the partial period for min_time)."""
        V, M = np.asarray(V, float), np.asarray(M, float)
        idx = np.r_[0, np.cumsum(self.periods)]
        Vs = np.array([V[a:b].mean() for a, b in zip(idx[:-1], idx[1:])])
        Ms = np.array([M[a:b].mean() for a, b in zip(idx[:-1], idx[1:])])
        return Vs, Ms

    def to_periods(self, Vs, Ms):
        V = np.repeat(Vs[: self.N], self.periods)
        M = np.repeat(Ms[: self.N], self.periods)
        return V, M

    def pack_guess(self, V, M):
        """w0 from a per-period schedule: averaged onto the segments, states by simulation."""
        Vs, Ms = self.to_segments(V, M)
        Vp, Mp = self.to_periods(Vs, Ms)
        c = self.spec.control_dt
        Y = simulate(len(Vp) * c, Vp, Mp, params=self.params, control_dt=c,
                     record_dt=c).states[:, list(LAYOUT_INDEX)]
        nodes = np.cumsum(self.periods)
        zy = (Y[nodes] / self.sy).ravel()
        zu = np.clip(np.c_[Vs[: self.N], Ms[: self.N]] / self.su, 0, 1).ravel()
        return np.concatenate([zy, zu])

    def unpack(self, w):
        """(node states (S, 6), per-period V, per-period M, tau)."""
        w = np.asarray(w).ravel()
        S = self.N
        Y = w[: N_Y * S].reshape(S, N_Y) * self.sy
        U = w[N_Y * S: N_Y * S + 2 * S].reshape(S, 2) * self.su
        Vs, Ms = U[:, 0], U[:, 1]
        tau = None
        if self.spec.objective == "min_time":     # where in the last period the line is
            x_a = Y[-2, 0] if S > 1 else 0.0
            tau = float((self.spec.distance - x_a) / (Y[-1, 0] - x_a) * self.spec.control_dt)
        V, M = self.to_periods(Vs, Ms)
        # the box is exact; clip rounding of IPOPT's interior iterates
        return Y, np.clip(V, 0, self.model.V_max), np.clip(M, 0, self.model.M_max), tau

    def solve(self, w0, y0=None, **ipopt):
        y0 = np.zeros(N_Y) if y0 is None else np.asarray(y0, float)
        S = self.solver(**ipopt)
        t0 = time.perf_counter()
        r = S(x0=w0, p=y0, lbx=self.lbw, ubx=self.ubw, lbg=self.lbg, ubg=self.ubg)
        wall = time.perf_counter() - t0
        st = S.stats()
        Y, V, M, tau = self.unpack(r["x"])
        return {"w": np.asarray(r["x"]).ravel(), "f": float(r["f"]), "V": V, "M": M, "tau": tau,
                "Y": Y, "status": st.get("return_status"), "success": bool(st.get("success")),
                "iterations": int(st.get("iter_count", -1)), "wall_time": wall}

    def close(self):
        """Drop the solvers; CasADi deletes its JIT files, the folder goes at exit."""
        self._solvers.clear()


# --- solve one format -------------------------------------------------------------------------
_OK = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


def _starts(spec, n, params, c):
    """Heuristic warm starts for a format: list of (name, V, M, Y nodes) of n (+1) periods."""
    kinds = ["full", "traction"]   # the energy races: one start each (cost), see notes
    v_t = None
    if spec.objective == "min_energy":
        v_t = 1.04 * spec.distance / spec.time_limit   # room for the launch
        kinds = ["cruise"]
    elif spec.energy_budget is not None:
        kinds = ["cruise"]
        # cruise speed that spends the budget by the end: a few closed-loop bisection steps
        lo, hi = 2.0, 20.0
        for _ in range(12):
            v_t = 0.5 * (lo + hi)
            _, _, Y = heuristic("cruise", n, params, c, v_target=v_t)
            lo, hi = (v_t, hi) if Y[-1, PL.E_BATT] < spec.energy_budget else (lo, v_t)
        v_t = lo
    out = []
    for kind in kinds:
        V, M, Y = heuristic(kind, n, params, c, v_target=v_t, E_budget=spec.energy_budget)
        out.append((kind, V, M, Y))
    return out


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
    Returns the result dict that is written to agents/cache/optimal_<name>.json.
    """
    t_all = time.perf_counter()
    params = params or CarParams()
    seg_opts = dict(seg_opts or {})
    if control_dt is not None:
        spec_overrides["control_dt"] = control_dt
    spec = race_spec(fmt, **spec_overrides)
    c = spec.control_dt
    log = print if verbose else (lambda *a, **k: None)

    # full-voltage reference and the horizon
    warm = None
    if spec.objective == "min_time":
        _, _, Yfv = heuristic("full", int(math.ceil(200.0 / c)) + 1, params, c)
        kx = int(np.argmax(Yfv[:, PL.X] >= spec.distance))
        if Yfv[kx, PL.X] < spec.distance:
            raise ValueError(f"{spec.name}: full voltage does not cover {spec.distance} m in 200 s")
        n = kx if n_ctrl is None else int(n_ctrl)   # the line is crossed in period kx - 1
        if n_ctrl is None and n > 2:
            # the optimum may cross one period earlier than full voltage: decide with the
            # (well-conditioned) longest-distance problem over n - 1 periods, whose solution
            # then warm-starts the min-time problem
            spec_d = replace(spec, objective="max_distance", distance=None,
                             time_limit=(n - 1) * c)
            nlp_d = ShootingNLP(spec_d, params, n - 1, segs=segments(spec_d, n - 1, **seg_opts),
                                jit=jit, hessian=hessian, preroll=preroll)
            Vh, Mh, _ = heuristic("full", n - 1, params, c)
            rd = nlp_d.solve(nlp_d.pack_guess(Vh, Mh), max_iter=max_iter,
                             max_wall_time=float(max_wall))
            nlp_d.close()
            x_d = simulate((n - 1) * c, rd["V"], rd["M"], params=params, control_dt=c,
                           record_dt=c).x[-1]
            log(f"[{spec.name}] longest distance in {(n - 1) * c:g} s: {x_d:.6f} m "
                f"({rd['status']}, {rd['iterations']} iterations, {rd['wall_time']:.0f} s)")
            if x_d >= spec.distance:
                n -= 1
                warm = (rd["V"], rd["M"])
            else:
                warm = (np.r_[rd["V"], params.battery.V_batt], np.r_[rd["M"], 0.0])
            if starts is None:
                starts = ("warm",)
    else:
        n = int(round(spec.time_limit / c)) if n_ctrl is None else int(n_ctrl)
    V_fv = np.full(n, params.battery.V_batt)
    fv_race = replay(V_fv, np.zeros_like(V_fv), spec, params)
    log(f"[{spec.name}] full-voltage reference: {fv_race}")

    best, tried, history = None, [], []
    for _attempt in range(4):                   # min_time: shift N until tau is interior
        nlp = ShootingNLP(spec, params, n, segs=segments(spec, n, **seg_opts), jit=jit,
                          hessian=hessian, preroll=preroll)
        if best is None and warm is not None and "warm" in (starts or ()):
            cand = [("longest-distance solution", warm[0], warm[1], None)]
        elif best is None:
            cand = _starts(spec, n, params, c)
            if starts is not None:
                cand = [s for s in cand if s[0] in starts]
            if warm_schedule is not None:
                Vw = np.r_[warm_schedule[0], np.full(n, params.battery.V_batt)][:n]
                Mw = np.r_[warm_schedule[1], np.zeros(n)][:n]
                cand = [("warm schedule", Vw, Mw, None)] + cand
        else:                                  # shifted N: start from the best so far
            Vp = np.r_[best["r"]["V"], best["r"]["V"][-1:]][:n]
            Mp = np.r_[best["r"]["M"], best["r"]["M"][-1:]][:n]
            cand = [(f"previous (N={best['N']})", Vp, Mp, None)]
        best_n = None
        for name, V0, M0, _Y0 in cand:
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
                best_n = {"J": J0, "r": r0, "race": race0, "start": name + " (as is)",
                          "nlp": nlp, "N": n}
            history.append({"start": name + " (as is)", "N": n, "replayed": J0})
            tries = [dict(max_iter=max_iter, max_wall_time=float(max_wall)),
                     dict(max_iter=max_iter, max_wall_time=float(max_wall),
                          mu_strategy="monotone", mu_init=1e-3)]
            for k, opt in enumerate(tries):          # fallback: monotone barrier update
                r = _snap(nlp.solve(w0, **opt), nlp, spec, params)
                for _ in range(rounds - 1):          # out of time: continue from the iterate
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
                log(f"[{spec.name}] {rec}")
                if r["status"] in _OK or r["status"] == "Maximum_WallTime_Exceeded":
                    break                            # (the last iterate is kept if valid)
            usable = r["status"] in _OK or r["status"] == "Maximum_WallTime_Exceeded"
            if usable and best_n is None and J is None:     # margin correction may fix it
                best_n = {"J": None, "r": r, "race": race, "start": name, "nlp": nlp, "N": n}
            elif usable and _better(spec, J, best_n["J"] if best_n else None):
                best_n = {"J": J, "r": r, "race": race, "start": name, "nlp": nlp, "N": n}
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
    # the coarse RK4 after the launch differs from the env's by ~1e-5: where the replay misses
    # the constraint (Eco DNF, budget cut), tighten the margin by the miss and solve again
    corr = []
    for _ in range(3):
        miss = _constraint_miss(spec, best["r"], params)
        if miss is None:
            break
        nlp = best["nlp"]
        margin = miss
        nlp.set_margin(margin)
        w0 = best["r"]["w"]
        r = nlp.solve(w0, max_iter=max_iter, max_wall_time=float(max_wall))
        race = replay(r["V"], r["M"], spec, params)
        J = _feasible_objective(spec, race)
        corr.append({"margin": margin, "status": r["status"], "iterations": r["iterations"],
                     "replayed": J})
        log(f"[{spec.name}] margin correction: {corr[-1]}")
        if J is not None or best["J"] is None:
            best.update(J=J, r=r, race=race)
    r, race = best["r"], best["race"]
    if best["J"] is None:
        raise RuntimeError(f"{spec.name}: no schedule valid in the env; history: {history}")
    log(f"[{spec.name}] best: start {best['start']}, J* = {best['J']}, race {race}")

    # checks: integrator (DEFAULT_DT / 2) and control grid (control_dt / 2)
    checks = {}
    race_half = replay(r["V"], r["M"], spec, params, dt=DEFAULT_DT / 2)
    checks["integrator_dt_half"] = {"objective": race_half["objective"],
                                    "rel_change": _rel(race_half["objective"], best["J"])}
    if grid_check:
        checks["control_grid_half"] = _grid_check(spec, params, r, best["N"], jit, hessian,
                                                  max_wall, max_iter, best["J"], log, seg_opts)
    result = {
        "format": spec.name, "spec": asdict(spec), "params_hash": params_hash(params),
        "objective": spec.objective, "J_star": best["J"],
        "nlp_objective": _nlp_objective(spec, best["nlp"], r),
        "race": race, "full_voltage": fv_race,
        "improvement_vs_full_voltage": _improvement(spec, best["J"], fv_race),
        "control_dt": c, "dt": DEFAULT_DT, "n_periods": len(r["V"]),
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
        CACHE_DIR.mkdir(parents=True, exist_ok=True)
        path = cache_path(spec.name)
        path.write_text(json.dumps(result, indent=1))
        log(f"[{spec.name}] wrote {path}")
    best["nlp"].close()
    return result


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


# --- cache ------------------------------------------------------------------------------------
def cache_path(fmt) -> Path:
    return CACHE_DIR / f"optimal_{fmt}.json"


def load_optimum(fmt, params: CarParams | None = None) -> dict:
    """The cached optimum of a format for this car; raises if missing or for another car."""
    name = fmt.name if isinstance(fmt, RaceSpec) else fmt
    if name not in FORMATS and not isinstance(fmt, RaceSpec):
        raise ValueError(f"format = {fmt!r}: must be one of {FORMATS}")
    path = cache_path(name)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no cached optimum for format {name!r}; run "
                                f"`python -m agents.optimal --format {name}`")
    res = json.loads(path.read_text())
    h = params_hash(params)
    if res.get("params_hash") != h:
        raise ValueError(f"{path}: cached for car parameters {res.get('params_hash')[:12]}, "
                         f"asked for {h[:12]}; call agents.optimal.solve({name!r}, params)")
    return res


def baseline_schedule(fmt, params: CarParams | None = None):
    """(V, M_brake) per control period of the format's strong tuned baseline (a warm start)."""
    from .baselines import get_baseline
    from .evaluation import rollout

    cfg = {"format": fmt} if params is None else {"format": fmt, "car": params}
    pol = get_baseline("strong", fmt, params, tune_missing=False)
    tr = rollout(pol, cfg, seeds=[0], record=True)["trace"][0]
    return np.asarray(tr["V"][1:]), np.asarray(tr["M_brake"][1:])


# --- CLI --------------------------------------------------------------------------------------
def cache_table(formats=FORMATS) -> str:
    """Markdown table of the cached optima (J*, full voltage, solver, checks)."""
    unit = {"Sprint": ("s", 1.0), "TimeTrial": ("m", 1.0), "EnergyBudget": ("m", 1.0),
            "Eco": ("Wh", 1 / 3600.0)}
    rows = ["| format | J* (env replay) | full voltage | gain | NLP status, iterations, wall "
            "(total) | start | integrator dt/2 | control grid 0.05 s |",
            "|---|---|---|---|---|---|---|---|"]
    for fmt in formats:
        path = cache_path(fmt)
        if not path.exists():
            rows.append(f"| {fmt} | (no cache: python -m agents.optimal --format {fmt}) |"
                        + " |" * 6)
            continue
        d = json.loads(path.read_text())
        u, k = unit[fmt]
        s = d["solver"]
        fv = d["full_voltage"]
        fv_J = fv["energy_Wh"] * 3600.0 if fmt == "Eco" else fv["objective"]
        ck = s.get("checks", {})
        dt_half = ck.get("integrator_dt_half", {}).get("rel_change")
        grid = ck.get("control_grid_half", {}).get("rel_change")
        gain = d.get("improvement_vs_full_voltage")
        rows.append(
            f"| {fmt} | {d['J_star'] * k:.6f} {u} | {fv_J * k:.6f} {u} | "
            f"{'—' if gain is None else f'{100 * gain:.3f} %'} | {s['status']}, "
            f"{s['iterations']}, {s['wall_time']:.0f} s ({s.get('total_wall_time', 0):.0f} s) | "
            f"{s.get('start', '')} | {'—' if dt_half is None else f'{dt_half:.1e}'} | "
            f"{'not run' if grid is None else f'{grid:.2e}'} |")
    return "\n".join(rows)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m agents.optimal", description=__doc__.split(
        "\n\n")[0])
    ap.add_argument("--format", default="all", choices=FORMATS + ("all",))
    ap.add_argument("--params", help="car parameter TOML (default: the default car)")
    ap.add_argument("--control-dt", type=float, default=None, help="control period [s]")
    ap.add_argument("--no-grid-check", action="store_true", help="skip the control_dt/2 solve")
    ap.add_argument("--max-wall", type=float, default=600.0, help="IPOPT wall-time limit [s]")
    ap.add_argument("--rounds", type=int, default=1,
                    help="IPOPT runs of --max-wall each, continuing from the last iterate")
    ap.add_argument("--exact-hessian", action="store_true", help="exact instead of L-BFGS")
    ap.add_argument("--no-jit", action="store_true", help="CasADi VM instead of compiled C")
    ap.add_argument("--warm-baseline", action="store_true",
                    help="also start from the strong tuned baseline's schedule")
    ap.add_argument("--table", action="store_true",
                    help="print the README's table of the cached optima and exit")
    a = ap.parse_args(argv)
    if a.table:
        print(cache_table())
        return 0
    params = CarParams.from_toml(a.params) if a.params else None
    for fmt in FORMATS if a.format == "all" else (a.format,):
        warm = baseline_schedule(fmt, params) if a.warm_baseline else None
        res = solve(fmt, params, control_dt=a.control_dt, grid_check=not a.no_grid_check,
                    max_wall=a.max_wall, jit=not a.no_jit, rounds=a.rounds, warm_schedule=warm,
                    hessian="exact" if a.exact_hessian else "limited-memory")
        print(json.dumps({k: res[k] for k in ("format", "J_star", "race",
                                                 "improvement_vs_full_voltage")}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
