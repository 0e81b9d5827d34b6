"""PairedConditions: condition seeds from a pool, the base's return subtracted at the end."""

import gymnasium as gym
import numpy as np
import pytest

import mvm_env  # noqa: F401 - registers the ids
from agents.rl.control_variate import PairedConditions
from agents.rl.residual import ResidualWrapper


def _episode(env, seed=None):
    obs, info = env.reset(seed=seed)
    G, done = 0.0, False
    while not done:
        obs, r, term, trunc, info = env.step(np.zeros(2, np.float32))
        G += r
        done = term or trunc
    return G, info, obs


def test_the_base_itself_scores_zero_and_its_return_is_the_same_seeds_race():
    base = gym.make("mvm_env/SilesiaLap-v3", config={"randomize": True})
    env = PairedConditions(ResidualWrapper(base, base="adaptive_cruise", scale=0.2), pool=2,
                           first_seed=7)
    G, info, _ = _episode(env, seed=0)
    p = info["paired"]
    assert p["seed"] in (7, 8)
    assert abs(G) < 1e-9                      # a zero residual drives exactly the base
    assert p["return"] == pytest.approx(p["base_return"], abs=1e-9)
    assert p["return"] > 1.0                  # a finisher's return (w_p + w_f - energy)
    # the same seed on a plain env gives the same conditions, hence the same race
    plain = ResidualWrapper(gym.make("mvm_env/SilesiaLap-v3", config={"randomize": True}),
                            base="adaptive_cruise", scale=0.2)
    G_plain, info_plain, _ = _episode(plain, seed=p["seed"])
    assert G_plain == pytest.approx(p["return"], abs=1e-12)
    # a correction changes the race; the paired return is its difference to the base
    seeds = {info["paired"]["seed"]}
    obs, _ = env.reset()
    G2, done = 0.0, False
    while not done:
        obs, r, term, trunc, info = env.step(np.array([1.0, 0.0], np.float32))  # +0.2 V units
        G2 += r
        done = term or trunc
    p2 = info["paired"]
    seeds.add(p2["seed"])
    assert G2 == pytest.approx(p2["return"] - p2["base_return"], abs=1e-9)
    assert p2["return"] < p2["base_return"]   # more voltage all lap: more energy
    assert len(env._base_return) == len(seeds)  # each seed's base return computed once


def test_bad_settings_are_named():
    env = gym.make("mvm_env/SilesiaLap-v3")
    with pytest.raises(ValueError, match="pool = 0"):
        PairedConditions(env, pool=0)
    with pytest.raises(ValueError, match="first_seed = -1"):
        PairedConditions(env, first_seed=-1)
    with pytest.raises(ValueError, match="ResidualWrapper"):
        PairedConditions(env, pool=1).base_return(0)
