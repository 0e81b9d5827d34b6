"""The plan tracker: the nominal optimum's speed profile followed closed loop."""

import numpy as np
import pytest

from mvm_env.env import MVMRaceEnv
from agents.baselines import get_baseline
from agents.plan_drivers.plan_tracker import PlanTracker, plan_for
from agents.drivers.policy import ObsDecoder


def _race(policy, config, seed=None):
    env = MVMRaceEnv(config)
    obs, _ = env.reset(seed=seed)
    policy.reset()
    done = False
    while not done:
        obs, _, term, trunc, info = env.step(policy(obs))
        done = term or trunc
    return info["race"]


def test_on_the_nominal_car_it_drives_the_plan():
    plan = plan_for({"format": "SilesiaLap"}, solve=False)      # the shipped plan
    r = _race(PlanTracker(ObsDecoder({"format": "SilesiaLap"})), {"format": "SilesiaLap"})
    assert r["finished"]
    assert 190.0 < r["time"] <= 190.9                          # the plan's 0.5 s margin
    assert r["energy_Wh"] == pytest.approx(plan["J_star_Wh"], rel=2e-3)


def test_the_pace_floor_saves_a_late_lap():
    # seed 1000006: a 3.4 m/s wind and heavy rolling; without the floor the car is 0.1 s late
    cfg = {"format": "SilesiaLap", "randomize": True}
    dec = ObsDecoder({"format": "SilesiaLap"})
    late = _race(PlanTracker(dec, floor_frac=0.0), cfg, seed=1000006)
    assert not late["finished"] and late["dnf_reason"] == "time limit"
    saved = _race(PlanTracker(dec), cfg, seed=1000006)
    assert saved["finished"]


def test_it_is_a_named_baseline_and_only_on_circuits():
    pol = get_baseline("plan_tracker", "SilesiaStop")
    assert isinstance(pol, PlanTracker) and pol.tuned == {"params": {}}
    with pytest.raises(ValueError, match="circuit driver"):
        get_baseline("plan_tracker", "Sprint")


def _trace(policy, config):
    env = MVMRaceEnv(config)
    obs, _ = env.reset()
    policy.reset()
    rows, done = [], False
    while not done:
        obs, _, term, trunc, info = env.step(policy(obs))
        d = policy.dec(obs[None])
        rows.append((d["x"][0], d["v"][0], d["stop_due"][0], info["V"], info["M_brake"]))
        done = term or trunc
    return np.array(rows), info["race"]


def test_it_follows_the_plan_into_the_stop_and_out_of_it():
    cfg = {"format": "SilesiaStop"}
    plan = plan_for(cfg, solve=False)
    pol = PlanTracker(ObsDecoder(cfg))
    tr, r = _trace(pol, cfg)
    assert r["finished"] and r["time"] <= 190.9 and r["stops"] == 1
    # the stop and the relaunch cost what the optimum's own do: within 0.3 % of J* (before
    # the relaunch read the plan where the car stood, 3 m/s into its launch: +1.6 %)
    assert plan["J_star_Wh"] < r["energy_Wh"] < 1.003 * plan["J_star_Wh"]
    x, v, due, V, M = tr.T
    rest = int(np.flatnonzero(due > 0.5)[-1]) + 1            # the period the stop is made
    assert v[rest] == 0.0
    assert abs(x[rest] - pol.x_stops[0]) < 1.0               # at rest at the plan's stop point
    # the relaunch: about the voltage of the plan's first step after its stop (the PI's
    # integral adds the day's offset), not the 24 V of the plan 3 m further on
    k = int(np.searchsorted(pol.x, pol.x_stops[0]))
    assert 0.8 * pol.V_plan[k] < V[rest + 1] < 1.05 * pol.V_plan[k]
    assert V[rest + 1] < 20.0 < max(V[rest + 1:rest + 40])
    # no brake against the motor where the plan drives: none over the first 50 m
    assert not np.any(M[x < 50.0] > 0.0)


def test_the_finish_guard_saves_a_light_driver_s_coast_to_the_line():
    """The nominal plan ends in a coast to the line; a 55 kg driver slows sooner than the
    plan's 75 kg one. With 0.1 s in hand (and no pace floor) that lap is late; the guard
    holds the speed that still makes the line. On the nominal car it never acts."""
    from mvm_env.params import load_car

    base = {"format": "SilesiaLap"}
    dec, plan = ObsDecoder(base), plan_for(base, solve=False)
    light = {"format": "SilesiaLap", "car": load_car("default").replace(m_driver=55.0)}
    kw = dict(plan=plan, margin=0.1, floor_frac=0.0)
    late = _race(PlanTracker(dec, **kw), light)
    assert not late["finished"] and late["dnf_reason"] == "time limit"
    saved = _race(PlanTracker(dec, end_guard=0.05, **kw), light)
    assert saved["finished"] and saved["time"] <= 190.9
    assert saved["energy_Wh"] < 1.002 * late["energy_Wh"]       # a small price
    nominal = [_race(PlanTracker(dec, plan=plan, end_guard=g), base) for g in (None, 0.1)]
    assert (nominal[0]["energy_Wh"], nominal[0]["time"]) == (nominal[1]["energy_Wh"],
                                                              nominal[1]["time"])
