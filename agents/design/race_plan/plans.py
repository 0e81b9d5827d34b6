"""The lap optima the race plan follows, as one shape (LapPlan) for both cars.

The paper's car (coupled drive, no freewheel): the NLP of ``agents.optimal.circuit``. The
freewheel car: the DP of ``agents.optimal.dp`` (its re-couplings pay the rotor's spin-up;
the NLP's --freewheel does not, docs/circuits.md section 6).

The 11-lap race is planned lap by lap with equal lap times T/11 (a schedule a driver can
check): laps 2-10 are the flying (periodic) lap, v(0) = v(L) = v0; lap 1 starts at rest and
ends at the flying lap's v0 (and, freewheel, its coupling), so the laps join; lap 11 starts at
v0 and its end is free (the car may coast over the line: its kinetic energy is not needed).
The cost of the equal split against the 11-lap optimum is measured in ``energy``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from agents.optimal.circuit import CircuitNLP
from agents.optimal.circuit_spec import SPEC_TABLE_CASES, CircuitRace
from agents.optimal.course import course
from agents.optimal.dp import DP
from agents.optimal.quasi_steady import QSCar, coast_accel
from mvm_env.tasks import WH

DRIVE, COAST, GLIDE, BRAKE = "drive", "coast", "glide", "brake"
I_ON = 1.0      # [A] above this the NLP's step drives (its smoothing leaves ~1e-3 A on coasts)
FB_ON = 1.0     # [N] brake force that counts as braking
A_TOL = 0.02    # [m/s^2] a DP step decelerating more than the coast by this brakes


@dataclass
class LapPlan:
    """One lap of the plan: nodes x, v, t (N + 1); per step I, V, brake force, energy, action."""

    car: str                 # "paper" | "freewheel"
    lap: str                 # "lap 1" | "laps 2-11"
    solver: str
    spec: CircuitRace
    x: np.ndarray
    v: np.ndarray
    t: np.ndarray
    I: np.ndarray
    V: np.ndarray
    Fb: np.ndarray
    E: np.ndarray            # [J] per step (freewheel: the spin-up in the re-coupling step)
    action: np.ndarray       # per step: DRIVE | COAST | GLIDE | BRAKE
    info: dict = field(default_factory=dict)

    @property
    def J(self) -> float:
        return float(self.E.sum())

    @property
    def Wh(self) -> float:
        return self.J / WH

    @property
    def T(self) -> float:
        return float(self.t[-1])


def flying_spec(laps=1) -> CircuitRace:
    return SPEC_TABLE_CASES["flying"] if laps == 1 else SPEC_TABLE_CASES["race"]


def dp_warm(spec, car, grid, v_end=None, mode_end=None, v0=None, mode0=None):
    """(DP, feasible run dict, J at the limit) of a standing lap ending at v_end (or starting
    at v0 with the coupling mode0, end free), or the spec's own rule (flying: the periodic
    optimum) when neither is given."""
    dp = DP(spec, car, dv=grid[0], ds=grid[1])
    if v0 is not None:
        E, run, _, _ = dp.solve_fixed(v0=v0, mode0=mode0)
        run["mode0"] = 1 if mode0 is None else mode0
        return dp, run, E
    if spec.start == "flying":
        res = dp.solve()
        run = dict(v=res.v, t=res.t, mode=res.mode, P=res.P, I=res.I, V=res.V, a=res.a,
                   E=res.E_feasible, T=res.T, spin_ups=res.spin_ups)
        return dp, run, res.E
    E, run, _, _ = dp.solve_fixed(v_end=v_end, end_mode=mode_end)
    return dp, run, E


def plan_from_dp(dp: DP, run: dict, car_kind: str, lap: str, J_hull: float) -> LapPlan:
    """A LapPlan of a DP run: actions from the mode, the power and the coast's deceleration."""
    cr, car = dp.course, dp.car
    v, mode, P, a = run["v"], run["mode"], run["P"], run["a"]
    dt = np.diff(run["t"])
    N = len(P)
    act = np.empty(N, dtype=object)
    E = P * dt
    for k in range(N):
        r = cr.road_id[k]
        coupled = mode[k] == 0
        if P[k] > 0:
            act[k] = DRIVE
            continue
        vm = 0.5 * (v[k] + v[k + 1])
        a_c = coast_accel(vm, cr.grade[r], cr.kappa[r], cr.w_head[r], bool(coupled), car.c,
                          *car.M_res, *car.mu_roll)
        if a[k] < a_c - A_TOL:
            act[k] = BRAKE
        else:
            act[k] = COAST if coupled else GLIDE
    if dp.nm == 2:                       # the spin-up, charged where the car re-couples
        prev = np.concatenate([[run.get("mode0", 1)], mode[:-1]])
        spin = (mode == 0) & (prev == 1) & (v[:-1] > 0)
        E = E + np.where(spin, np.interp(v[:-1], dp.vg, dp.spin), 0.0)
    return LapPlan(car_kind, lap, f"DP (dv {dp.dv} m/s, ds {dp.ds} m)", dp.spec, cr.x, v,
                   run["t"], run["I"], run["V"], np.zeros(N), E, act,
                   dict(J_hull=J_hull, J_run=float(E.sum()), spin_ups=int(run.get(
                       "spin_ups", 0))))


def solve_nlp(spec, car, ds, warm, v_end=None, log=print, v0=None):
    """The NLP of ``agents.optimal.circuit`` (CircuitNLP), warm-started from ``warm`` (dict x,
    v, I per step), optionally with the end speed fixed to v_end [m/s] or (a standing spec)
    the start speed to v0 [m/s] (the last lap: it starts flying, its end is free)."""
    nlp = CircuitNLP(spec, car, ds)
    if v_end is not None:
        nlp.lbx[nlp.N] = nlp.ubx[nlp.N] = v_end / nlp.V_SCALE
    if v0 is not None:
        nlp.lbx[0] = nlp.ubx[0] = v0 / nlp.V_SCALE
    x = np.asarray(warm["x"])
    w0 = nlp.warm_from(x, warm["v"], 0.5 * (x[1:] + x[:-1]), warm["I"])
    if v0 is not None:
        w0[0] = v0 / nlp.V_SCALE                 # warm_from put the standing start's 0 there
    out = nlp.solve(w0)
    log(f"[{spec.name}] NLP ds = {ds} m (N = {nlp.N}): {out['status']}, {out['iterations']} "
        f"iterations; J* = {out['Wh']:.4f} Wh, T = {out['T']:.3f} s")
    if not out["success"]:
        raise RuntimeError(f"{spec.name}: IPOPT {out['status']}")
    return out


def plan_from_nlp(out: dict, spec, lap: str) -> LapPlan:
    act = np.where(out["Fb"] > FB_ON, BRAKE, np.where(out["I"] > I_ON, DRIVE, COAST))
    E = np.where(out["I"] > I_ON, out["E"], 0.0)   # the smoothing's ~1e-3 A on a coast: 0
    return LapPlan("paper", lap, f"NLP (ds {out['ds']} m)", spec, out["x"], out["v"], out["t"],
                   out["I"], np.where(act == DRIVE, out["V"], 0.0), out["Fb"], E,
                   act.astype(object), dict(J_nlp=out["J"], status=out["status"],
                                            iterations=out["iterations"]))


def DP_x(spec, grid):
    """The DP's nodes of a spec on grid (dv, ds)."""
    return course(spec, grid[1]).x


def paper_plans(ds=1.0, dp_grid=(0.1, 2.0), params=None, log=print) -> dict:
    """The paper's car: flying lap and lap 1 (rest to the flying lap's v0), NLP on ds (a
    first solve on 2 ds warm-starts it and gives the refinement)."""
    car = QSCar.from_params(params)
    fly_spec, lap_spec = SPEC_TABLE_CASES["flying"], SPEC_TABLE_CASES["lap"]
    out = {}
    _, run, _ = dp_warm(fly_spec, car, dp_grid)
    warm = dict(x=DP_x(fly_spec, dp_grid), v=run["v"], I=run["I"])
    coarse = solve_nlp(fly_spec, car, 2 * ds, warm, log=log)
    fly = solve_nlp(fly_spec, car, ds, coarse, log=log)
    v0 = float(fly["v"][0])
    _, run1, _ = dp_warm(lap_spec, car, dp_grid, v_end=v0)
    warm1 = dict(x=DP_x(lap_spec, dp_grid), v=run1["v"], I=run1["I"])
    coarse1 = solve_nlp(lap_spec, car, 2 * ds, warm1, v_end=v0, log=log)
    lap1 = solve_nlp(lap_spec, car, ds, coarse1, v_end=v0, log=log)
    _, run11, _ = dp_warm(lap_spec, car, dp_grid, v0=v0)
    warm11 = dict(x=DP_x(lap_spec, dp_grid), v=run11["v"], I=run11["I"])
    coarse11 = solve_nlp(lap_spec, car, 2 * ds, warm11, v0=v0, log=log)
    lap11 = solve_nlp(lap_spec, car, ds, coarse11, v0=v0, log=log)
    out["flying"] = plan_from_nlp(fly, fly_spec, "laps 2-10")
    out["lap1"] = plan_from_nlp(lap1, lap_spec, "lap 1")
    out["lap11"] = plan_from_nlp(lap11, lap_spec, "lap 11")
    out["refine"] = dict(ds=ds, flying=(coarse["J"], fly["J"]), lap1=(coarse1["J"], lap1["J"]),
                         lap11=(coarse11["J"], lap11["J"]))
    return out


def freewheel_plans(dp_grid=(0.05, 1.0), params=None, log=print) -> dict:
    """The freewheel car (DP): flying lap and lap 1 ending at its v0 and coupling."""
    car = QSCar.from_params(params, freewheel=True)
    fly_spec, lap_spec = SPEC_TABLE_CASES["flying"], SPEC_TABLE_CASES["lap"]
    dp, run, J = dp_warm(fly_spec, car, dp_grid)
    m_end = int(run["mode"][-1])
    run["mode0"] = m_end                      # periodic: the step before the lap is the last
    fly = plan_from_dp(dp, run, "freewheel", "laps 2-10", J)
    dp1, run1, J1 = dp_warm(lap_spec, car, dp_grid, v_end=float(run["v"][0]), mode_end=m_end)
    lap1 = plan_from_dp(dp1, run1, "freewheel", "lap 1", J1)
    dp11, run11, J11 = dp_warm(lap_spec, car, dp_grid, v0=float(run["v"][0]), mode0=m_end)
    lap11 = plan_from_dp(dp11, run11, "freewheel", "lap 11", J11)
    for p in (fly, lap1, lap11):
        log(f"[{p.spec.name}, freewheel] {p.solver}: J = {p.Wh:.4f} Wh (hull "
            f"{p.info['J_hull'] / WH:.4f}), T = {p.T:.2f} s, {p.info['spin_ups']} pulses")
    return dict(flying=fly, lap1=lap1, lap11=lap11)


def lap_energy_check(plan: LapPlan) -> float:
    """Relative gap between the plan's summed step energies and the solver's own J."""
    ref = plan.info.get("J_nlp", plan.info.get("J_run", math.nan))
    return abs(plan.J - ref) / ref
