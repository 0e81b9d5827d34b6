"""The plan tracker: the nominal optimum's speed profile followed closed loop."""

import pytest

from mvm_env.env import MVMRaceEnv
from mvm_lab.baselines import get_baseline
from mvm_lab.plan_tracker import PlanTracker, plan_for
from mvm_lab.policy import ObsDecoder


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


def test_it_follows_the_plan_into_the_stop():
    plan = plan_for({"format": "SilesiaStop"}, solve=False)
    r = _race(PlanTracker(ObsDecoder({"format": "SilesiaStop"})), {"format": "SilesiaStop"})
    assert r["finished"] and r["time"] <= 190.9
    # the stop and the relaunch cost what the optimum's replay costs (+1.5 %), not the
    # 4 % of a generic stop profile
    assert plan["J_star_Wh"] < r["energy_Wh"] < 1.02 * plan["J_star_Wh"]
