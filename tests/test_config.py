"""The env config (mvm_env.config.EnvConfig): one definition per key, validated, frozen."""

import dataclasses
import inspect

import gymnasium as gym
import numpy as np
import pytest

import mvm_env  # noqa: F401  (registers the ids)
from mvm_env.conditions import WIND_RANGES
from mvm_env.config import (CONTROL_DT_MIN, RANDOMIZE_RANGES, EnvConfig, config_table,
                            default_config)
from mvm_env.env import MVMRaceEnv
from mvm_env.fleet import resolve_config
from mvm_env.params import Range


def test_every_key_has_a_unit_a_rule_and_a_doc():
    for f in dataclasses.fields(EnvConfig):
        meta = f.metadata
        assert meta["unit"] and meta["doc"], f.name
        assert isinstance(meta["rule"], (Range, tuple, str)), f.name
    rule = dataclasses.fields(EnvConfig)[1].metadata["rule"]          # control_dt
    assert (rule.lo, rule.hi, rule.lo_open) == (CONTROL_DT_MIN, 10.0, False)


def test_defaults_are_the_old_default_config():
    assert default_config() == {
        "format": "Sprint", "control_dt": 0.1, "physics_dt": None, "car": None,
        "randomize": False, "randomize_ranges": dict(RANDOMIZE_RANGES), "reward_weights": {},
        "distance": None, "time_limit": None, "energy_budget_Wh": None,
        "track": None, "laps": None, "stop_zone": None, "wind": None,
        "wind_ranges": dict(WIND_RANGES)}
    d = default_config()
    d["randomize_ranges"]["c1"] = (0.0, 0.1)
    assert default_config()["randomize_ranges"]["c1"] == (0.75, 1.0)   # fresh every call


def test_frozen_and_replace_validates():
    cfg = EnvConfig.from_dict({"format": "Eco", "randomize_ranges": {"c1": (0.8, 0.9)}})
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.control_dt = 0.2
    assert dict(cfg.randomize_ranges)["c1"] == (0.8, 0.9)
    assert dict(cfg.randomize_ranges)["m_driver"] == (60.0, 90.0)      # merged over defaults
    assert cfg.replace(control_dt=0.05).control_dt == 0.05 and cfg.control_dt == 0.1
    with pytest.raises(ValueError, match=r"config\['control_dt'\] = 20.0 s: must be <= 10; "
                                         r"allowed range \[0.0001, 10\] s"):
        cfg.replace(control_dt=20)


@pytest.mark.parametrize("config, message", [
    ({"contol_dt": 0.05}, r"config: unknown key 'contol_dt'; did you mean 'control_dt'\? "
                          r"\(valid: format, control_dt"),
    ({"format": "Sprnt"}, r"config\['format'\] = 'Sprnt': unknown race format; did you mean "
                          r"'Sprint'\?"),
    ({"control_dt": "fast"}, r"config\['control_dt'\] = 'fast': must be a number in s"),
    ({"physics_dt": 0.0}, r"config\['physics_dt'\] = 0.0 s: must be > 0; allowed range "
                          r"\[1e-06, 10\] s; or None \(chosen per step\)"),
    ({"physics_dt": 0.5}, r"config\['physics_dt'\] = 0.5 s: must be None .* control_dt = 0.1"),
    ({"distance": -5}, r"config\['distance'\] = -5.0 m: must be > 0"),
    ({"energy_budget_Wh": np.inf}, r"config\['energy_budget_Wh'\] = inf Wh: must be finite"),
    ({"randomize": "yes"}, r"config\['randomize'\] = 'yes': must be True or False"),
    ({"randomize_ranges": [1, 2]}, r"config\['randomize_ranges'\] = \[1, 2\]: must be a dict"),
    ({"randomize_ranges": {"c1": "wet"}}, r"\['c1'\] = 'wet': must be \(low, high\) or None"),
    ({"reward_weights": {"enrgy": 1.0}}, r"reward_weights: unknown key 'enrgy'"),
    ({"car": 3.5}, r"config\['car'\] = 3.5: must be a CarParams, a path"),
])
def test_errors_name_the_key_the_value_and_what_is_allowed(config, message):
    with pytest.raises(ValueError, match=message):
        EnvConfig.from_dict(config)
    with pytest.raises(ValueError, match=message):
        gym.make("mvm_env/Sprint-v3", config=config)


def test_rules_that_need_the_car_or_the_task_are_checked_at_resolve():
    with pytest.raises(ValueError, match=r"randomize_ranges'\]\['m_driver'\].*extreme 500"):
        resolve_config({"randomize": True, "randomize_ranges": {"m_driver": (60.0, 500.0)}})
    with pytest.raises(ValueError, match="whole number"):
        resolve_config({"time_limit": 10.05})


def test_dicts_and_env_configs_work_everywhere():
    cfg = EnvConfig(format="Eco", control_dt=0.05)
    env = gym.make("mvm_env/Eco-v3", config={"control_dt": 0.05})
    assert env.unwrapped.env_config == cfg
    assert env.unwrapped.config == cfg.to_dict()            # env.config stays a dict
    assert MVMRaceEnv(cfg).env_config is cfg
    vec = gym.make_vec("mvm_env/Eco-v3", num_envs=2, config={"control_dt": 0.05})
    assert vec.unwrapped.env_config == cfg and vec.unwrapped.max_episode_steps == 2890
    assert resolve_config(None, "TimeTrial").config.format == "TimeTrial"
    assert resolve_config({"format": "Eco"}, "TimeTrial").config.format == "Eco"


def test_docstring_table_is_the_dataclass():
    doc = inspect.cleandoc(MVMRaceEnv.__doc__)
    assert config_table() in doc
    for f in dataclasses.fields(EnvConfig):
        assert f"| {f.name} |" in config_table()
