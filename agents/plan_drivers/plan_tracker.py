"""The race plan followed closed loop: a driver that tracks the nominal optimum's speed profile.

A team computes the optimum for the nominal car before the race (``agents.optimal``) and the
driver follows its speed over the lap (docs/race_plan.md). On the day the car, the wind and the
gusts differ, so the driver closes the loop (``PlanTracker``):

* reference: v_ref = v*(x + v dt / 2) (1 + k_t lag), where lag = t - t*(x) T_plan / T* [s] is
  how far the car is behind the plan's clock (the plan stretched to finish ``margin`` s
  before the limit: T_plan = T_limit - margin), so a head wind that costs time raises the
  reference until the car is back on schedule (the tracking law of
  ``agents.drivers.tracking``, lag within [-5, LAG_MAX] s);
* voltage: the plan's own voltage V*(x) where it drives (feed-forward, 0 where it coasts or
  brakes), plus a PI on v_ref - v (kp [V s/m], ki [V/m]): the integral learns the day's
  offset (more drag, a heavier driver, a weaker battery);
* the pace floor, over the last ``floor_frac`` of the race: v_ref >= f_floor x distance
  left / time left (less the stop's reserve t_res while a stop is due, and the margin). It
  binds only once the car has fallen behind what it needs to finish (the plan's own speed
  stays above 0.9 of its mean pace), so a late gust cannot make the car miss the limit;
  earlier the schedule term alone keeps time (a floor from the start would force the launch);
* corners: the grip-limited corner speed of ``agents.drivers.circuit_baselines.CircuitPolicy``, so a
  plan made for a grippy day does not take a wet corner at its speed;
* stops: the plan's own speed into the stop (it coasts where the optimum coasts), a creep
  over its last metres, and a stop brake sized to stop at the plan's stop point: m a R /
  M_brake_max with a = v^2 / (2 d), once a >= ``tracking.A_STOP`` (the optimum's own hard
  stop: it carries its speed and brakes over the last 2 m; ``tracking.stop_brake``); a
  final brake to rest inside the zone, so a stop is always made. It brakes only where the
  plan does not drive: at the launch the speed profile v*(x) ~ sqrt(x) is steep, and a
  speed error there must not pull the brake against the motor;
* the relaunch: the car rarely comes to rest exactly at the plan's stop point, so for the next
  ``BLEND_M`` metres it reads the plan at x + o (1 - (x - x_rest) / BLEND_M), o = the plan's
  stop point - x_rest: it launches with the plan's launch voltage (not the voltage the plan
  has at the car's x, already 3 m/s into its launch: that doubled the copper loss of the
  relaunch) and blends back onto the plan's clock;
* the finish guard (``end_guard`` g [s], off by default): a plan that ends in a long coast
  to the line keeps its time only if the car coasts as the plan's car does, and a lighter
  driver slows sooner. Over the last ``END_M`` metres the car predicts its lag at the line,
  lag + max(v*(x) / v - 1, 0) (time the plan has left), and where that exceeds margin - g
  it holds its speed: v_ref >= v, with the voltage that holds v on this grade (the series
  motor's torque goes as V^2, so a PI alone near 0 V does nothing) and the PI integral on;
* feed-forward: V* per NLP step (piecewise constant, as the NLP has it), so the drive of the
  first step after a stop is not smeared into the coast before it.

The plan (x, v*, t*, V*) is the nominal optimum of the race the env poses
(``agents.optimal.circuit_spec.race_from_env``), solved once per format, track and car and
cached in plans/ of ``agents.cache`` (``plan_for``: the user cache directory, then the shipped
agents/data). A freewheel car follows its own plan, the DP's pulses and glides, with
``agents.optimal.freewheel.ScheduleDriver`` (``freewheel_tracker``).
"""

from __future__ import annotations

import hashlib
import json

import numpy as np

from agents.cache import find, params_hash, task_key, write_dir, write_json
from agents.drivers.circuit_baselines import BRAKE_FINAL, K_TRACTION, V_FINAL, CircuitPolicy, col
from agents.drivers.tracking import CREEP_NEAR_M, creep, plan_clock, speed_reference, stop_brake
from agents.optimal.circuit_spec import env_setup, race_from_env, stop_point
from agents.optimal.episode import reference_optimum, settings_for
from agents.optimal.freewheel import WINDY_DRIVER, ScheduleDriver, reference
from agents.optimal.quasi_steady import QSCar, drive
from mvm_env import CarParams

PLAN_VERSION = "plan-1"
PLAN_DS = 2.0            # [m] NLP step of the plan (refinement 2 -> 1 m: < 0.01 %)
BLEND_M = 30.0           # [m] after a stop, the plan offset fades out over this distance
END_M = 150.0            # [m] the finish guard's stretch before the line
#: [s] the schedule term's cap: further behind, the reference stays at (1 + k_t LAG_MAX) times
#: the plan's speed (twice it at k_t = 0.05); the pace floor brings a car that late home
LAG_MAX = 20.0


def plan_key(config: dict, params=None) -> str:
    """The plan's name: the env's task (format, track, laps, zone, limit) and the car."""
    setup, _ = env_setup(dict(config))

    blob = {"task": task_key(setup), "params": params_hash(params or CarParams()),
            "ds": PLAN_DS, "code": PLAN_VERSION}
    return hashlib.sha256(json.dumps(blob, sort_keys=True, default=str).encode()).hexdigest()[:16]


def plan_of(opt: dict) -> dict:
    """A plan {x, v, t, V, J_star_Wh, T, method} from an NLP optimum (``reference_optimum``):
    its voltage where it drives (current > 1e-3 A), 0 where it coasts or brakes."""
    drive = np.asarray(opt["I"]) > 1e-3
    return {"x": np.asarray(opt["x"]), "v": np.asarray(opt["v"]), "t": np.asarray(opt["t"]),
            "V": np.where(drive, opt["V"], 0.0), "J_star_Wh": float(opt["Wh"]),
            "T": float(opt["T"]), "method": opt["method"]}


def plan_for(config: dict, params=None, solve=True, log=print) -> dict:
    """The nominal optimum's plan {x, v, t, V} [m, m/s, s, V] of the env's race (cached)."""
    params = params or CarParams()
    fmt = dict(config).get("format", "SilesiaLap")
    name = f"{fmt}_{plan_key(config, params)}.json"
    path = find(name, "plans")
    if path is not None:
        return json.loads(path.read_text())
    path = write_dir("plans") / name
    if not solve:
        raise FileNotFoundError(f"{path}: no cached plan; python -m agents plan-tracker "
                                f"--format {fmt}")

    race = race_from_env(dict(config))
    st = settings_for(fmt, ds=PLAN_DS)
    pl = plan_of(reference_optimum(race, params, st, log=log))
    plan = {"format": fmt, **{k: pl[k] for k in ("J_star_Wh", "T", "method")},
            **{k: np.round(pl[k], dec).tolist() for k, dec in (("x", 4), ("v", 5), ("t", 4),
                                                                ("V", 4))}}
    write_json(path, plan)
    return plan


class PlanTracker(CircuitPolicy):
    """Track the plan's speed with its feed-forward voltage, a PI and a schedule term."""

    def __init__(self, decoder, plan: dict | None = None, kp=8.0, ki=1.0, k_t=0.05,
                 margin=0.5, k_ff=1.0, f_floor=0.9, floor_frac=0.25, t_res=20.0, c_grip=0.6,
                 a_stop=0.2, s_stop=20.0, end_guard=None, end_m=END_M, name="plan_tracker"):
        super().__init__(decoder, c_grip=c_grip, a_stop=a_stop, s_stop=s_stop)
        plan = plan or plan_for(decoder.config, decoder.params)
        self.x = np.asarray(plan["x"], float)
        self.v_plan = np.asarray(plan["v"], float)
        T_lim = float(decoder.task.time_limit)
        # the plan's clock stretched to finish margin s early (a re-planned rest of the race,
        # from t[0] > 0: only what is left of it)
        self.t_plan = plan_clock(plan["t"], T_lim - margin)
        self.V_plan = np.asarray(plan["V"], float)
        self.kp, self.ki, self.k_t, self.k_ff = kp, ki, k_t, k_ff
        self.margin, self.f_floor, self.t_res = margin, f_floor, t_res
        self.end_guard, self.end_m, self._qs = end_guard, float(end_m), None
        self.x_floor = floor_frac * float(decoder.task.distance)
        zone = decoder.course.stop_zone
        self.s_plan = 0.0
        if zone is not None:
            self.s_plan = stop_point(zone) - float(zone[0])   # the plan's stop, into the zone
        self.x_stops = self.x[1:][self.v_plan[1:] <= 0.0]      # the plan's stop points [m]
        self.name = name

    def plan_x(self, d, st):
        """The car's position on the plan [m]: x, shifted after a stop (module docstring)."""
        x = d["x"]
        made = (st["due"] > 0.5) & (d["stop_due"] <= 0.5)    # a stop made in this period
        st["due"] = d["stop_due"].copy()
        if made.any() and len(self.x_stops):
            near = self.x_stops[np.abs(x[:, None] - self.x_stops[None, :]).argmin(axis=1)]
            off = np.clip(near - x + 1e-3, -0.5 * BLEND_M, 0.5 * BLEND_M)
            st["off"] = np.where(made, off, st["off"])
            st["x_rest"] = np.where(made, x, st["x_rest"])
        return x + st["off"] * np.clip(1.0 - (x - st["x_rest"]) / BLEND_M, 0.0, 1.0)

    def step_of(self, x):
        return np.clip(np.searchsorted(self.x, x, side="right") - 1, 0, len(self.V_plan) - 1)

    def act(self, obs):
        n = len(obs)
        d = self.dec(obs)
        st = self._rows(d, n, i=0.0, off=0.0, x_rest=0.0, due=0.0)
        x, v = self.plan_x(d, st), d["v"]
        v_ref, lag, t_x = speed_reference(x, v, d["t"], self.x, self.v_plan, self.t_plan,
                                          self.dt, col(self.k_t, n), lag_max=LAG_MAX)
        t_left = self.t_left(d, n, self.t_res) - self.margin
        floor = col(self.f_floor, n) * d["x_remaining"] / np.maximum(t_left, 1.0)
        v_ref = np.where(d["x_remaining"] < self.x_floor, np.maximum(v_ref, floor), v_ref)
        V_ff = col(self.k_ff, n) * self.V_plan[self.step_of(x)]
        v_ref, V_ff, guard = self.finish_guard(d, n, x, lag, t_x, v_ref, V_ff)
        v_ref, brake, final = self.stop_and_corners(d, n, v_ref, V_ff > 0.0)
        e = v_ref - v
        # the integral learns the day's offset where the plan drives; frozen where it coasts
        # or brakes (V* = 0), so a long glide into a stop does not wind it down
        learn = (V_ff > 0.0) | guard
        integ = np.where(learn, st["i"] + col(self.ki, n) * e * self.dt, st["i"])
        integ = np.clip(integ, -0.3 * self.V_max, 0.3 * self.V_max)
        V = V_ff + integ + col(self.kp, n) * e
        V_cap = 20.0 + K_TRACTION * v
        st["i"] = integ
        V = np.clip(np.minimum(V, np.maximum(V_cap, V_ff)), 0.0, self.V_max)
        V = np.where((brake > 0.0) | final, 0.0, V)
        return self.action(V, brake)

    def finish_guard(self, d, n, x, lag, t_x, v_ref, V_ff):
        """(v_ref, V_ff, late): over the last ``end_m`` metres, a car that would finish more
        than margin - end_guard behind the plan's clock at its present shortfall holds its
        speed, with the voltage that holds it on this grade (module docstring)."""
        late = np.zeros(n, bool)
        if self.end_guard is None:
            return v_ref, V_ff, late
        v = np.maximum(d["v"], 0.5)
        short = np.maximum(np.interp(x, self.x, self.v_plan) / v - 1.0, 0.0)
        lag_end = lag + short * (self.t_plan[-1] - t_x)
        late = (d["x_remaining"] < self.end_m) & (lag_end > self.margin - self.end_guard) \
            & (d["stop_due"] <= 0.5)
        for j in np.flatnonzero(late):
            V_ff[j] = max(V_ff[j], self.V_hold(d["v"][j], d["grade_0m"][j], d["kappa_0m"][j]))
        return np.where(late, np.maximum(v_ref, d["v"]), v_ref), V_ff, late

    def V_hold(self, v, grade, kappa):
        """The nominal car's quasi-steady voltage [V] to hold speed v here (no wind)."""
        if self._qs is None:
            self._qs = QSCar.from_params(self.dec.params).args()
        _, _, V, st = drive(float(v), 0.0, float(grade), abs(float(kappa)), 0.0, True,
                            *self._qs)
        return V if st == 0 else 0.0

    def stop_and_corners(self, d, n, v_ref, drives):
        """(v_ref, brake fraction, brake-to-stop mask): the plan's own speed into a stop, a
        creep at >= 1 m/s over its last 15 m, a brake when over the reference by 0.3 m/s where
        the plan does not drive, the stop brake to the plan's stop point (module docstring)
        and the final brake once inside the zone below V_FINAL; the grip limit in corners."""
        v = d["v"]
        vc = self.v_corner(d, n)
        due = d["stop_due"] > 0.5
        to_stop = d["d_stop"] + self.s_plan           # to the plan's stop point [m]
        v_ref = np.minimum(creep(v_ref, to_stop, due)[0], vc)
        brake = np.clip(0.05 * (v - vc - 0.5), 0.0, 1.0)
        over = np.clip(0.05 * (v - v_ref - 0.3), 0.0, 1.0)
        brake = np.maximum(brake, np.where(due & ~drives, over, 0.0))
        final = due & (d["d_stop"] <= 0.0) & ((v < V_FINAL) | (to_stop <= CREEP_NEAR_M))
        brake = np.where(final, np.maximum(brake, BRAKE_FINAL), brake)
        hard, f_stop = stop_brake(v, to_stop, self.dec.params)
        hard &= due
        brake = np.where(hard, np.maximum(brake, f_stop), brake)
        return v_ref, brake, final | hard


def freewheel_tracker(decoder, **kw):
    """The freewheel car's plan followed closed loop: its DP optimum (the pulses and glides,
    ``agents.optimal.freewheel``) driven by the pulse-and-glide ``ScheduleDriver`` with the
    windy-day settings (1 s in hand, and the pace floor). Solved when built (~10 s)."""
    res = reference(decoder.format, decoder.params, config=decoder.config)
    return ScheduleDriver(res, decoder, **{**WINDY_DRIVER, **kw, "name": "plan_tracker"})
