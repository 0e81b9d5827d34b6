"""SB3 factory, train.py and evaluate.py on run folders (smoke-sized: a 20 m sprint)."""

import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("stable_baselines3")   # the [train] extra; CI installs it

from agents import sb3_factory as F   # noqa: E402
from agents.policy import SB3Policy, load_sb3_policy   # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def _baseline_cache(tmp_path, monkeypatch):
    """New tunings go to a temporary folder, never into the shipped agents/cache."""
    monkeypatch.setenv("MVM_BASELINE_CACHE", str(tmp_path / "baseline_cache"))
SHORT = {"distance": 20.0, "time_limit": 6.0}   # episodes of <= 60 steps
# plain RL here (the YAML default is residual on the strong baseline: tests/test_residual.py)
TINY = {"ppo": {"n_steps": 32, "batch_size": 32, "n_epochs": 1, "residual": None},
        "sac": {"learning_starts": 32, "batch_size": 32, "buffer_size": 1000, "residual": None},
        "td3": {"learning_starts": 32, "batch_size": 32, "buffer_size": 1000}}


def _train(tmp_path, algo, steps=128, **kw):
    hp = dict(TINY[algo], eval_freq=64, checkpoint_freq=64, n_envs=2)
    return F.train(algo, "Sprint", out=tmp_path, timesteps=steps, overrides=hp, config=SHORT,
                   **kw)


@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory):
    return _train(tmp_path_factory.mktemp("runs"), "ppo")


def test_ppo_run_folder_has_the_zoo_layout(ppo_run):
    for f in ("Sprint-v2.zip", "best_model.zip", "vecnormalize.pkl", "vecnormalize_best.pkl",
              "config.yml", "command.txt", "evaluations.npz"):
        assert (ppo_run / f).stat().st_size > 0, f
    assert list((ppo_run / "checkpoints").glob("rl_model_*_steps.zip"))
    assert list((ppo_run / "tb").iterdir())
    cfg = yaml.safe_load((ppo_run / "config.yml").read_text())
    assert cfg["env_id"] == "mvm_env/Sprint-v2" and cfg["hyperparams"]["n_steps"] == 32
    ev = np.load(ppo_run / "evaluations.npz")
    assert len(ev["timesteps"]) >= 1


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_off_policy_smoke_training(tmp_path, algo):
    run = _train(tmp_path, algo, steps=96)
    model, vecnorm, cfg = F.load_run(run, which="final")
    assert model.num_timesteps >= 96 and cfg["algo"] == algo and vecnorm is not None


def test_tqc_is_optional():
    try:
        import sb3_contrib  # noqa: F401
    except ImportError:
        with pytest.raises(ImportError, match="sb3-contrib"):
            F._algo_class("tqc")
    else:
        assert F._algo_class("tqc").__name__ == "TQC"


def test_save_load_round_trip_gives_the_same_actions(ppo_run):
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    venv = F.make_envs("Sprint", 1, SHORT)
    vn = VecNormalize.load(str(ppo_run / "vecnormalize.pkl"), venv)
    model = PPO.load(ppo_run / "Sprint-v2.zip", device="cpu")
    obs = np.random.default_rng(0).uniform(0, 1, (6, 13)).astype(np.float32)
    want, _ = model.predict(vn.normalize_obs(obs), deterministic=True)
    pol = load_sb3_policy(ppo_run, which="final")
    assert isinstance(pol, SB3Policy)
    np.testing.assert_allclose(pol(obs), np.clip(want, -1, 1), atol=1e-6)
    np.testing.assert_allclose(pol(obs[0]), pol(obs)[0], atol=1e-6)


def test_resume_continues_the_step_count(tmp_path):
    run = _train(tmp_path, "ppo", steps=128)
    m0, vn0, _ = F.load_run(run, which="checkpoint")
    run2 = _train(tmp_path, "ppo", steps=256, resume=True)
    assert run2 == run                                   # same folder, continued
    m1, vn1, _ = F.load_run(run, which="final")
    assert m1.num_timesteps >= 256 > m0.num_timesteps
    assert vn1.obs_rms.count > vn0.obs_rms.count         # the statistics continued too
    ck = sorted(int(p.stem.split("_")[2])
                for p in (run / "checkpoints").glob("rl_model_*_steps.zip"))
    assert ck[-1] >= 192


def test_hyperparams_yaml_and_overrides():
    for algo in ("ppo", "sac", "td3"):
        hp = F.load_hyperparams(algo, "mvm_env/Sprint-v2")
        assert {"n_envs", "n_timesteps", "policy", "normalize"} <= set(hp)
        zoo, kw = F.split_hyperparams(algo, hp)
        assert isinstance(kw["policy_kwargs"], dict)
    assert F.parse_overrides(["learning_rate=1e-4", "policy=MlpPolicy", "n_steps=64"]) == {
        "learning_rate": 1e-4, "policy": "MlpPolicy", "n_steps": 64}
    with pytest.raises(ValueError, match="key=value"):
        F.parse_overrides(["learning_rate"])
    assert F._schedule("lin_1e-3")(0.5) == pytest.approx(5e-4)


class _Result:
    def __init__(self, returncode, stdout, stderr):
        self.returncode, self.stdout, self.stderr = returncode, stdout, stderr


def _cli(script, *argv):
    """Run train.py / evaluate.py's main() in this process (torch and SB3 are imported once)."""
    import contextlib
    import importlib
    import io

    sys.path.insert(0, str(ROOT))
    try:
        mod = importlib.import_module(script.removesuffix(".py"))
    finally:
        sys.path.remove(str(ROOT))
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = mod.main(list(argv))
        except SystemExit as e:          # argparse errors
            code = e.code
    return _Result(code, out.getvalue(), err.getvalue())


def test_train_cli_unknown_env_suggests_the_closest():
    p = _cli("train.py", "--env", "Sprnt", "--no-eval")
    assert p.returncode == 2 and "did you mean 'Sprint'" in p.stderr
    p = _cli("train.py", "--algo", "ppp", "--no-eval")
    assert p.returncode == 2 and "did you mean 'ppo'" in p.stderr


def test_train_cli_resume_without_a_run_is_clear(tmp_path):
    p = _cli("train.py", "--resume", "--out", str(tmp_path), "--no-eval")
    assert p.returncode == 2 and "no checkpoint" in p.stderr


def test_evaluate_a_run_folder_and_its_bad_inputs(ppo_run, tmp_path):
    p = _cli("evaluate.py", str(ppo_run), "--out", str(tmp_path / "ev"), "--no-plot")
    assert p.returncode == 0, p.stderr
    assert ppo_run.name in p.stdout and (tmp_path / "ev" / "summary.json").exists()
    p = _cli("evaluate.py", str(ppo_run), "--format", "TimeTrial", "--no-plot")
    assert p.returncode == 2 and "incompatible run folder" in p.stderr
    # corrupt VecNormalize statistics: the error names the file
    import shutil
    bad = tmp_path / "bad"
    shutil.copytree(ppo_run, bad)
    (bad / "vecnormalize_best.pkl").write_bytes(b"\x80\x04not a pickle")
    p = _cli("evaluate.py", str(bad), "--no-plot")
    assert p.returncode == 2 and "vecnormalize_best.pkl: corrupt VecNormalize" in p.stderr
    (bad / "vecnormalize_best.pkl").unlink()
    (bad / "vecnormalize.pkl").unlink()
    p = _cli("evaluate.py", str(bad), "--no-plot")
    assert p.returncode == 2 and "vecnormalize.pkl: VecNormalize statistics file not found" \
        in p.stderr


@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_initial_action_sets_the_starting_policy(algo):
    venv = F.make_envs("Sprint", 1, SHORT)
    model = F._algo_class(algo)("MlpPolicy", venv, seed=0, device="cpu",
                                **({"learning_starts": 0} if algo != "ppo" else {}))
    F.set_initial_action(model, [0.8, -1.0])
    obs = np.random.default_rng(1).uniform(0, 1, (4, 13)).astype(np.float32)
    a, _ = model.predict(obs, deterministic=True)
    tol = 0.02 if algo == "ppo" else 0.15      # off-policy: tanh(0.95-clipped) plus 0.1 x weights
    np.testing.assert_allclose(a, np.tile([0.8, -1.0], (4, 1)), atol=tol)
    F.set_initial_action(model, [0.0, 0.0], exact=True)   # residual runs: exactly no correction
    a, _ = model.predict(obs, deterministic=True)
    np.testing.assert_array_equal(a, np.zeros((4, 2), np.float32))
