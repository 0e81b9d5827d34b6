"""Residual RL (agents.residual): a zero correction drives the base exactly; run folders
rebuild base + agent from config.yml alone."""

import numpy as np
import pytest
import yaml

pytest.importorskip("stable_baselines3")   # the [train] extra; CI installs it

from agents import sb3_factory as F   # noqa: E402
from agents.baselines import get_baseline   # noqa: E402
from agents.evaluation import rollout   # noqa: E402
from agents.policy import FunctionPolicy, load_sb3_policy   # noqa: E402
from agents.residual import ResidualPolicy, ResidualVecEnv, base_policy, residual_spec  # noqa: E402
from agents.sb3_vec_env import make_sb3_vec_env   # noqa: E402


@pytest.fixture(autouse=True)
def _baseline_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("MVM_BASELINE_CACHE", str(tmp_path / "baseline_cache"))


def _episode_return(venv, actions_fn):
    obs = venv.reset()
    total = 0.0
    for _ in range(1000):
        obs, r, done, info = venv.step(actions_fn(obs))
        total += float(r[0])
        if done[0]:
            return total, info[0]
    raise AssertionError("episode did not end")


def test_zero_correction_drives_the_base_exactly():
    base = get_baseline("traction", "Sprint", tune_missing=False)   # shipped tuning
    want = rollout(base, {"format": "Sprint"}, seeds=[0])
    venv = ResidualVecEnv(make_sb3_vec_env("mvm_env/Sprint-v2", n_envs=1, seed=0), base, 0.2)
    got, info = _episode_return(venv, lambda obs: np.zeros((1, 2), np.float32))
    assert got == pytest.approx(float(want["return"][0]), abs=1e-5)
    assert info["race"]["finished"]
    # a non-zero correction changes the race: the wrapper really applies it
    slower, _ = _episode_return(venv, lambda obs: np.array([[-1.0, 0.0]], np.float32))
    assert slower < got - 1e-3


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
    short = {"distance": 20.0, "time_limit": 6.0}
    run = F.train("ppo", "Sprint", out=tmp_path, timesteps=64, config=short,
                  overrides={"n_steps": 32, "batch_size": 32, "n_epochs": 1, "n_envs": 2,
                             "eval_freq": 64, "checkpoint_freq": 64, "residual": "full",
                             "residual_scale": 0.3, "initial_action": [0.0, 0.0]})
    cfg = yaml.safe_load((run / "config.yml").read_text())
    assert cfg["residual"] == {"base": "full", "params": {}, "scale": [0.3, 0.3]}
    pol = load_sb3_policy(run, which="final")
    assert isinstance(pol, ResidualPolicy) and pol.base.name == "full"
    obs = np.random.default_rng(0).uniform(0, 1, (4, 13)).astype(np.float32)
    want = np.clip(np.array([1.0, -1.0]) + 0.3 * pol.agent(obs), -1, 1)
    np.testing.assert_allclose(pol(obs), want, atol=1e-6)
    # resume continues with the stored residual spec
    run2 = F.train("ppo", "Sprint", out=tmp_path, timesteps=128, resume=True)
    assert run2 == run
    assert yaml.safe_load((run / "config.yml").read_text())["residual"] == cfg["residual"]


def test_off_policy_evaluations_start_after_learning(tmp_path):
    """Before learning_starts a residual SAC drives the base itself: never its best model."""
    short = {"distance": 20.0, "time_limit": 6.0}
    run = F.train("sac", "Sprint", out=tmp_path, timesteps=160, config=short,
                  overrides={"learning_starts": 96, "batch_size": 32, "buffer_size": 1000,
                             "n_envs": 2, "eval_freq": 32, "checkpoint_freq": 64,
                             "residual": "full"})
    ev = np.load(run / "evaluations.npz")
    assert len(ev["timesteps"]) >= 1 and ev["timesteps"].min() > 96


def test_baseline_schedule_replays_to_the_baseline():
    from agents.optimal import baseline_schedule
    from agents.policy import ObsDecoder, SchedulePolicy

    V, M = baseline_schedule("Sprint")
    dec = ObsDecoder({"format": "Sprint"})
    want = rollout(get_baseline("strong", "Sprint", tune_missing=False), {"format": "Sprint"})
    got = rollout(SchedulePolicy(V, M, 0.1, dec), {"format": "Sprint"})
    assert got["return"][0] == pytest.approx(want["return"][0], abs=1e-6)


def test_ars_smoke_training_starts_at_the_base(tmp_path):
    """ARS (sb3-contrib): a residual run on the voltage only; zero policy = the base."""
    short = {"distance": 20.0, "time_limit": 6.0}
    run = F.train("ars", "Sprint", out=tmp_path, timesteps=300, config=short,
                  overrides={"n_delta": 2, "n_top": 2, "eval_freq": 100,
                             "checkpoint_freq": 100, "residual": "full"})
    cfg = yaml.safe_load((run / "config.yml").read_text())
    assert cfg["algo"] == "ars" and cfg["residual"]["scale"] == [0.2, 0.0]
    model, _, _ = F.load_run(run, which="final")
    assert model.num_timesteps >= 300
    pol = load_sb3_policy(run, which="final")
    obs = np.random.default_rng(0).uniform(0, 1, (3, 13)).astype(np.float32)
    np.testing.assert_array_equal(pol(obs)[:, 1], -1.0)   # no brake correction at all
    run2 = F.train("ars", "Sprint", out=tmp_path, timesteps=600, resume=True)
    assert run2 == run and F.load_run(run, which="final")[0].num_timesteps >= 600
