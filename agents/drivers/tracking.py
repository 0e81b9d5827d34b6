"""The tracking law of the drivers that follow a planned speed profile, and their stop brake.

A plan is a speed profile v*(x) on nodes x_0..x_N [m] with its clock t*(x) [s] (an optimum's,
or the rest of one from t*_0 > 0). Three drivers follow one: the replay of the NLP optimum in
the full model (``agents.optimal.circuit.ReplayDriver``), the plan tracker
(``agents.plan_drivers.plan_tracker.PlanTracker``) and the freewheel car's pulse-and-glide
replay (``agents.optimal.freewheel.ScheduleDriver``). Each takes its speed reference from

    t_p(x) = t*_0 + (t*(x) - t*_0) (T_end - t*_0) / (t*_N - t*_0)       (the plan's clock)
    lag    = t - t_p(x)                                                  [s]
    v_ref  = v*(x + v dt / 2) (1 + k_t clip(lag, lag_min, lag_max))      [m/s]
    v_ref >= v_creep  while a stop is due and d_near <= d < d_far        (the creep)

* the clock is the plan's, stretched to end at T_end (T_limit less the time the driver keeps
  in hand), so a car on the plan finishes that much early;
* v* is read half a control period dt ahead, at the position the car reaches mid-period;
* the schedule term: behind the clock by 1 s raises the reference by k_t [1/s]; ahead of it
  by more than -lag_min = 5 s it is not slowed further; lag_max caps the catch-up;
* the creep: d [m] is the distance to the stop point. The plan's own speed falls to 0 there,
  so over its last d_far = 15 m the reference is held at >= 1 m/s, down to d_near, where the
  stop brake (``stop_brake``) has taken over.

What differs between the drivers is a parameter: k_t, lag_max (the plan tracker's 20 s, none
for the others), d_near (3 m, the freewheel replay's 2 m) and where the creep applies.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

LAG_MIN = -5.0       # [s] a car further ahead of the plan's clock is not slowed further
CREEP_M = 15.0       # [m] the creep starts this far before the stop point
CREEP_NEAR_M = 3.0   # [m] ... and ends this far before it, where the stop brake stops the car
V_CREEP = 1.0        # [m/s] the creep's least reference speed
#: the stop brake: the optimum carries its speed and brakes hard over its last 2 m, so the
#: drivers brake once stopping at the point needs A_STOP [m/s^2], with m a R of the brake, and
#: at BRAKE_STOP of M_brake_max over the last 0.5 m (no wheel lifts even at full brake)
A_STOP = 3.5
BRAKE_STOP = 0.6


class Reference(NamedTuple):
    """The tracking law at the car: v_ref [m/s], lag [s] behind the plan's clock, and the
    plan's clock t_p(x) [s] at the car's position."""

    v_ref: np.ndarray
    lag: np.ndarray
    t_x: np.ndarray


def plan_clock(t, T_end) -> np.ndarray:
    """The plan's clock t*(x) [s] stretched to end at T_end [s] (from its own start t*_0)."""
    t = np.asarray(t, float)
    return t[0] + (t - t[0]) * (T_end - t[0]) / (t[-1] - t[0])


def speed_reference(x, v, t, x_plan, v_plan, t_plan, dt, k_t, lag_min=LAG_MIN,
                    lag_max=np.inf) -> Reference:
    """The speed reference of the law (module docstring) for cars at x [m], speed v [m/s],
    time t [s] (arrays or scalars); t_plan is the stretched clock (``plan_clock``), dt [s]
    the control period, k_t [1/s] the schedule gain."""
    t_x = np.interp(x, x_plan, t_plan)
    lag = t - t_x
    v_ref = np.interp(x + 0.5 * v * dt, x_plan, v_plan) * (
        1.0 + k_t * np.clip(lag, lag_min, lag_max))
    return Reference(v_ref, lag, t_x)


def creep(v_ref, to_stop, due=True, d_near=CREEP_NEAR_M, d_far=CREEP_M, v_creep=V_CREEP):
    """(v_ref, creeping): the reference held at >= v_creep while the stop is due and the stop
    point is d_near <= to_stop < d_far metres ahead."""
    on = due & (to_stop >= d_near) & (to_stop < d_far)
    return np.where(on, np.maximum(v_ref, v_creep), v_ref), on


def stop_brake(v, to_stop, car):
    """(brake now, brake fraction of M_brake_max) of the drivers' stop brake (A_STOP):
    v [m/s], to_stop [m] to the stop point, car the CarParams (m a R of brake torque). Arrays
    or scalars; the caller applies it only while the stop is due."""
    a_req = v * v / (2.0 * np.maximum(to_stop, 0.2))
    now = (v > 0.0) & (to_stop < 20.0) & ((a_req >= A_STOP) | (to_stop < 0.5))
    per_a = car.m_total * car.tyre.R / car.brakes.M_brake_max           # [s^2/m]
    frac = np.where(to_stop < 0.5, BRAKE_STOP, np.minimum(per_a * a_req, BRAKE_STOP))
    return now, frac
