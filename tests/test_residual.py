"""Residual RL (agents.rl.residual): a zero correction drives the base exactly; run folders
rebuild base + agent from config.yml alone."""

import gymnasium as gym
import numpy as np
import pytest
import yaml

pytest.importorskip("stable_baselines3")   # the [train] extra; CI installs it

from agents.rl import experiment as F   # noqa: E402
from agents.baselines import get_baseline   # noqa: E402
from agents.drivers.rollout import rollout   # noqa: E402
from agents.drivers.policy import FunctionPolicy   # noqa: E402
from agents.registry import load_sb3_policy   # noqa: E402
from agents.rl.residual import (ResidualPolicy, ResidualWrapper, base_policy,  # noqa: E402
                              residual_spec)

RESIDUAL = "agents.rl.residual.ResidualWrapper"
SHORT = {"distance": 20.0, "time_limit": 6.0}


def _residual(base="full", scale=0.2, start=None):
    """Overrides for a residual run (a 'full' base: nothing to tune for a short race)."""
    hp = {"env_wrapper": [{RESIDUAL: {"base": base, "scale": scale}}], "callback": None}
    if start is not None:
        hp["callback"] = [{"agents.rl.zoo_callbacks.InitialAction": {"action": start,
                                                                     "exact": True}}]
    return hp


@pytest.fixture(autouse=True)
def _baseline_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("MVM_BASELINE_CACHE", str(tmp_path / "baseline_cache"))


def _episode_return(env, action):
    obs, _ = env.reset(seed=0)
    total = 0.0
    for _ in range(1000):
        obs, r, term, trunc, info = env.step(action)
        total += float(r)
        if term or trunc:
            return total, info
    raise AssertionError("episode did not end")


def test_zero_correction_drives_the_base_exactly():
    base = get_baseline("traction", "Sprint", tune_missing=False)   # shipped tuning
    want = rollout(base, {"format": "Sprint"}, seeds=[0])
    env = ResidualWrapper(gym.make("mvm_env/Sprint-v3"), base="traction", scale=0.2)
    got, info = _episode_return(env, np.zeros(2, np.float32))
    assert got == pytest.approx(float(want["return"][0]), abs=1e-5)
    assert info["race"]["finished"]
    assert env.residual_kwargs["base"] == "traction" and env.residual_kwargs["params"]
    # a non-zero correction changes the race: the wrapper really applies it
    slower, _ = _episode_return(env, np.array([-1.0, 0.0], np.float32))
    assert slower < got - 1e-3


def test_wrapper_and_policy_give_the_same_actions():
    """Training (ResidualWrapper) and evaluation (ResidualPolicy) drive the same car."""
    seen = []

    class Spy(gym.Wrapper):
        def step(self, action):
            seen.append(np.array(action))
            return self.env.step(action)

    env = ResidualWrapper(Spy(gym.make("mvm_env/Sprint-v3")), base="strong", scale=[0.2, 0.4])
    kw = env.residual_kwargs
    pol = ResidualPolicy(base_policy(kw, "Sprint"),
                         FunctionPolicy(lambda o: np.tile([0.7, 0.3], (len(o), 1))), kw["scale"])
    obs, _ = env.reset(seed=0)
    for _ in range(5):
        want = pol(obs)
        obs, *_ = env.step(np.array([0.7, 0.3], np.float32))
        np.testing.assert_array_equal(seen[-1], want)
    # pinned parameters rebuild the same base without the cache
    again = ResidualWrapper(gym.make("mvm_env/Sprint-v3"), **kw)
    o = np.random.default_rng(0).uniform(0, 1, (3, 13))
    np.testing.assert_array_equal(again.base(o), env.base(o))


def test_residual_policy_adds_the_scaled_correction_and_clips():
    base = FunctionPolicy(lambda o: np.tile([0.9, -1.0], (len(o), 1)), name="b")
    agent = FunctionPolicy(lambda o: np.tile([1.0, -0.5], (len(o), 1)), name="a")
    pol = ResidualPolicy(base, agent, [0.2, 0.4])
    np.testing.assert_allclose(pol(np.zeros((3, 13))), np.tile([1.0, -1.0], (3, 1)))
    pol = ResidualPolicy(base, FunctionPolicy(lambda o: np.tile([-0.5, 1.0], (len(o), 1))),
                         [0.2, 0.4])
    np.testing.assert_allclose(pol(np.zeros(13)), [0.8, -0.6], atol=1e-6)


@pytest.mark.parametrize("scale", [0.0, [0.0, 0.0], -0.1, 3.0, float("nan"), [0.1, 0.2, 0.3]])
def test_bad_residual_scale_names_the_value(scale):
    with pytest.raises(ValueError, match="residual_scale"):
        residual_spec("full", scale, "Sprint")


def test_unknown_residual_base_is_named():
    with pytest.raises(ValueError, match="residual: baseline = 'tracton'.*did you mean"):
        residual_spec("tracton", 0.2, "Sprint")


def test_residual_spec_keeps_the_tuned_parameters():
    spec = residual_spec("strong", 0.1, "Sprint")
    assert spec["base"] == "traction" and set(spec["params"]) == {"V0", "k", "g"}
    assert spec["scale"] == [0.1, 0.1]
    pol = base_policy(spec, "Sprint")
    obs = np.random.default_rng(1).uniform(0, 1, (5, 13))
    np.testing.assert_array_equal(pol(obs), get_baseline("traction", "Sprint")(obs))


def test_residual_run_round_trip(tmp_path):
    run = F.train("ppo", "Sprint", out=tmp_path, timesteps=64, config=SHORT, eval_freq=64,
                  save_freq=64, overrides={"n_steps": 32, "batch_size": 32, "n_epochs": 1,
                                           "n_envs": 2, **_residual("full", 0.3, [0.0, 0.0])})
    hp = yaml.safe_load((run / "mvm_env-Sprint-v3" / "config.yml").read_text())
    assert hp["env_wrapper"] == [{RESIDUAL: {"base": "full", "params": {},
                                             "scale": [0.3, 0.3]}}]
    assert F.read_config(run)["residual"] == {"base": "full", "params": {}, "scale": [0.3, 0.3]}
    pol = load_sb3_policy(run, which="final")
    assert isinstance(pol, ResidualPolicy) and pol.base.name == "full"
    obs = np.random.default_rng(0).uniform(0, 1, (4, 13)).astype(np.float32)
    want = np.clip(np.array([1.0, -1.0]) + 0.3 * pol.agent(obs), -1, 1)
    np.testing.assert_allclose(pol(obs), want, atol=1e-6)
    # resume continues with the stored wrapper
    run2 = F.train("ppo", "Sprint", out=tmp_path, timesteps=128, resume=True)
    assert run2 == run
    assert yaml.safe_load((run / "mvm_env-Sprint-v3" / "config.yml").read_text()) == hp


def test_off_policy_evaluations_start_after_learning(tmp_path):
    """Before learning_starts a residual SAC drives the base itself: never its best model."""
    run = F.train("sac", "Sprint", out=tmp_path, timesteps=160, config=SHORT, eval_freq=32,
                  save_freq=64, overrides={"learning_starts": 96, "batch_size": 32,
                                           "buffer_size": 1000, "n_envs": 2,
                                           **_residual("full")})
    ev = np.load(run / "evaluations.npz")
    assert len(ev["timesteps"]) >= 1 and ev["timesteps"].min() > 96


def test_baseline_schedule_replays_to_the_baseline():
    from agents.optimal import baseline_schedule
    from agents.drivers.policy import ObsDecoder, SchedulePolicy

    V, M = baseline_schedule("Sprint")
    dec = ObsDecoder({"format": "Sprint"})
    want = rollout(get_baseline("strong", "Sprint", tune_missing=False), {"format": "Sprint"})
    got = rollout(SchedulePolicy(V, M, 0.1, dec), {"format": "Sprint"})
    assert got["return"][0] == pytest.approx(want["return"][0], abs=1e-6)


def test_ars_smoke_training_starts_at_the_base(tmp_path):
    """ARS (sb3-contrib): a residual run on the voltage only; zero policy = the base."""
    pytest.importorskip("sb3_contrib")
    run = F.train("ars", "Sprint", out=tmp_path, timesteps=300, config=SHORT, eval_freq=100,
                  save_freq=100, overrides={"n_delta": 2, "n_top": 2,
                                            **_residual("full", [0.2, 0.0])})
    cfg = F.read_config(run)
    assert cfg["algo"] == "ars" and cfg["residual"]["scale"] == [0.2, 0.0]
    model, _, _ = F.load_run(run, which="final")
    assert model.num_timesteps >= 300
    pol = load_sb3_policy(run, which="final")
    obs = np.random.default_rng(0).uniform(0, 1, (3, 13)).astype(np.float32)
    np.testing.assert_array_equal(pol(obs)[:, 1], -1.0)   # no brake correction at all
    run2 = F.train("ars", "Sprint", out=tmp_path, timesteps=600, resume=True)
    assert run2 == run and F.load_run(run, which="final")[0].num_timesteps >= 600
