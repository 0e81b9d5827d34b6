"""The freewheel car: its shipped car file, its reference optimum (the DP with the
spin-up cost), the replay of that optimum in the full model, and its tuned baselines.

Smoke size: the DP on a coarse grid (dv 0.2 m/s, ds 4 m, seconds); the replays are one lap.
"""

import math

import gymnasium as gym
import pytest

import mvm_env  # noqa: F401  (registers the ids)
from mvm_env import CarParams
from mvm_env.config import car_params
from mvm_env.params import BUILTIN_CARS, ParameterError, builtin_car_path, load_car
from agents.optimal.freewheel import (WINDY_DRIVER, env_spec, qs_car, reference, replay,
                                       strategy)
from agents.optimal.quasi_steady import C_I12, C_R, spin_down_time

GRID = dict(dv=0.2, ds=4.0)


def test_shipped_freewheel_car():
    fw = load_car("freewheel")
    assert fw.powertrain.freewheel
    # only the flag differs from the default car (the file keeps every other default)
    assert fw == CarParams().replace(freewheel=True)
    assert CarParams.from_toml(builtin_car_path("freewheel")) == fw
    assert "freewheel" in BUILTIN_CARS and load_car("default") == CarParams()
    assert car_params("freewheel") == fw and load_car(None) == CarParams()
    from agents.cache import params_hash
    assert params_hash(fw) != params_hash(CarParams())   # its own cache entries


def test_freewheel_car_in_the_env():
    env = gym.make("mvm_env/SilesiaLap-v3", config={"car": "freewheel"})
    env.reset(seed=0)
    assert env.unwrapped.car.powertrain.freewheel
    env.close()


def test_unknown_car_name():
    with pytest.raises(ParameterError, match="did you mean 'freewheel'"):
        load_car("frewheel")
    with pytest.raises(ParameterError, match="not found"):
        load_car("no/such/car.toml")
    with pytest.raises(ValueError, match="must be a CarParams"):
        car_params(3)


def test_env_spec_matches_the_env_formats():
    lap, stop, race = (env_spec(f) for f in ("SilesiaLap", "SilesiaStop", "SilesiaRace"))
    assert lap.laps == 1 and math.isclose(lap.time_limit, 190.9)
    assert math.isclose(lap.lap_length, 1319.695, abs_tol=1e-3) and lap.stops == ()
    assert 320.0 < stop.stops[0] < 370.0                  # the env's stop zone
    assert race.laps == 11 and race.time_limit == 2100.0


@pytest.fixture(scope="module")
def lap_refs():
    return (reference("SilesiaLap", CarParams(), **GRID),
            reference("SilesiaLap", load_car("freewheel"), **GRID))


def test_freewheel_reference_below_paper_car(lap_refs):
    paper, fw = lap_refs
    assert fw.T <= 190.9 + 1e-9 and paper.T <= 190.9 + 1e-9
    assert fw.E < 0.9 * paper.E                 # the freewheel saves > 10 % (14-19 % measured)
    s = strategy(fw)
    assert s["pulses"] >= 3 and s["spin_ups"] >= 2 and s["coast_distance_frac"] > 0.5
    assert strategy(paper)["spin_ups"] == 0


def test_glides_outlast_the_spin_down(lap_refs):
    """The DP charges each spin-up from rest: valid only if every glide a pulse ends is longer
    than the free rotor's spin-down from the glide's start speed."""
    fw = lap_refs[1]
    car = qs_car(load_car("freewheel"))
    assert strategy(fw, car)["glide_over_spin_down_s"] > 0.0
    # and the spin-down itself: from 25 km/h about 9 s (docs/physics.md section 20)
    assert 6.0 < spin_down_time(car, car.c[C_I12] * (25 / 3.6) / car.c[C_R]) < 12.0


def test_replay_finishes_close_to_the_reference(lap_refs):
    fw = lap_refs[1]
    r = replay(fw, "SilesiaLap", load_car("freewheel"))
    race = r["race"]
    assert race["finished"][0] and race["time"][0] <= 190.9
    assert abs(r["gap"][0]) < 0.03, r["gap"]


def test_stop_replay_makes_the_stop():
    fw = load_car("freewheel")
    res = reference("SilesiaStop", fw, **GRID)
    r = replay(res, "SilesiaStop", fw)
    assert r["race"]["finished"][0] and r["race"]["stops"][0] == 1, r["race"]
    # the stop brake to the DP's point and its relaunch: +0.25 % at the fine grid (a fixed
    # 0.15 brake from 2 m before the point stopped 2 s late: +1.3 %)
    assert abs(r["gap"][0]) < 0.01, r["gap"]


def test_the_pace_floor_saves_a_late_lap(lap_refs):
    # seed 1000003: a drawn car and wind that put the schedule 0.4 s behind at the line
    fw = lap_refs[1]
    kw = dict(config={"randomize": True}, seeds=[1000003], **WINDY_DRIVER)
    late = replay(fw, "SilesiaLap", load_car("freewheel"), f_floor=0.0, **kw)["race"]
    assert not late["finished"][0] and late["dnf_reason"][0] == "time limit"
    saved = replay(fw, "SilesiaLap", load_car("freewheel"), **kw)["race"]
    assert saved["finished"][0] and saved["time"][0] <= 190.9


def _cached(fmt, params):
    from agents.drivers.tuned import TUNED, tuned_entry
    try:
        return {f: tuned_entry(f, fmt, params, tune_missing=False) for f in TUNED[fmt]}
    except KeyError:
        pytest.skip(f"no tuned baselines of this car for {fmt} in the cache")


def test_reference_below_the_best_tuned_baseline(lap_refs):
    fw = lap_refs[1]
    entries = _cached("SilesiaLap", load_car("freewheel"))
    best = min(e["race"]["energy_Wh"] for e in entries.values() if e["race"]["finished"])
    assert fw.Wh < best                      # the coarse DP is an upper bound of its J*


def test_strong_base_follows_the_car():
    from agents.rl.residual import residual_spec
    fw = load_car("freewheel")
    entries = _cached("SilesiaLap", fw)
    best = max(entries, key=lambda f: entries[f]["return"])
    spec = residual_spec("strong", 0.3, "SilesiaLap", config={"car": "freewheel"})
    assert spec["base"] == best and spec["params"] == entries[best]["params"]


def test_open_loop_rival_of_the_freewheel_car():
    """The nominal optimum replayed open loop (the held-out evaluation's rival b) exists for the
    freewheel car too: the DP's schedule recorded on the nominal episode, then applied by the
    clock."""
    from agents.evaluation.heldout import open_loop_policy
    from agents.drivers.rollout import rollout

    fw = load_car("freewheel")
    pol = open_loop_policy("SilesiaLap", fw)
    r = rollout(pol, {"format": "SilesiaLap", "car": fw}, seeds=[0])["race"]
    J = reference("SilesiaLap", fw).Wh
    assert r["finished"][0] and r["time"][0] <= 190.9
    assert J < r["energy_Wh"][0] < 1.01 * J          # the replay's +0.3 %, by the clock
