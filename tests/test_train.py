"""SB3 factory, train.py and evaluate.py on run folders (smoke-sized: a 20 m sprint)."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("stable_baselines3")   # the [train] extra; CI installs it

from agents.rl import experiment as F   # noqa: E402
from agents.drivers.policy import SB3Policy   # noqa: E402
from agents.registry import load_sb3_policy   # noqa: E402
from agents.rl.zoo_callbacks import InitialAction, set_initial_action   # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def _baseline_cache(tmp_path, monkeypatch):
    """New tunings go to a temporary folder, never into the shipped agents/data."""
    monkeypatch.setenv("MVM_BASELINE_CACHE", str(tmp_path / "baseline_cache"))
SHORT = {"distance": 20.0, "time_limit": 6.0}   # episodes of <= 60 steps
# plain RL here (the YAML default is residual on the strong baseline: tests/test_residual.py)
PLAIN = {"env_wrapper": None, "callback": None}
TINY = {"ppo": {"n_steps": 32, "batch_size": 32, "n_epochs": 1, **PLAIN},
        "sac": {"learning_starts": 32, "batch_size": 32, "buffer_size": 1000, **PLAIN},
        "td3": {"learning_starts": 32, "batch_size": 32, "buffer_size": 1000}}
RUN = "mvm_env-Sprint-v3"


def _train(tmp_path, algo, steps=128, **kw):
    if kw.get("resume"):
        return F.train(algo, "Sprint", out=tmp_path, timesteps=steps, **kw)
    return F.train(algo, "Sprint", out=tmp_path, timesteps=steps, config=SHORT, eval_freq=64,
                   save_freq=64, overrides=dict(TINY[algo], n_envs=2), **kw)


@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory):
    return _train(tmp_path_factory.mktemp("runs"), "ppo")


def test_ppo_run_folder_has_the_zoo_layout(ppo_run):
    assert ppo_run.name == f"{RUN}_1"
    for f in (f"{RUN}.zip", "best_model.zip", "evaluations.npz", "rl_model_64_steps.zip",
              "rl_model_vecnormalize_64_steps.pkl", "0.monitor.csv", f"{RUN}/vecnormalize.pkl",
              f"{RUN}/vecnormalize_best.pkl", f"{RUN}/config.yml", f"{RUN}/args.yml",
              f"{RUN}/command.txt"):
        assert (ppo_run / f).stat().st_size > 0, f
    assert list((ppo_run / "tb").iterdir())
    hp = yaml.safe_load((ppo_run / RUN / "config.yml").read_text())   # the Zoo's config.yml
    assert hp["n_steps"] == 32 and hp["env_kwargs"] == {"config": SHORT}
    args = yaml.safe_load((ppo_run / RUN / "args.yml").read_text())
    assert args["algo"] == "ppo" and args["env"] == "mvm_env/Sprint-v3" and "env_kwargs" in args
    cfg = F.read_config(ppo_run)
    assert cfg["env_id"] == "mvm_env/Sprint-v3" and cfg["env_config"] == SHORT
    ev = np.load(ppo_run / "evaluations.npz")
    assert len(ev["timesteps"]) >= 1


def test_training_without_a_terminal_prints_progress_lines(tmp_path, capsys):
    """SB3's progress bar draws on a terminal only: piped or under nohup, lines instead."""
    _train(tmp_path, "ppo")                  # pytest's stdout is not a terminal
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("train: ")]
    assert 5 <= len(lines) <= 15, lines
    assert lines[0].startswith("train: ") and "no evaluation yet" in lines[0]
    assert lines[-1].startswith("train: 128/128 steps (100 %)") and "last eval return" in lines[-1]


def test_a_short_run_starts_learning_sooner():
    """learning_starts scales with a --timesteps below the file's budget (a 5000-step SAC try
    would otherwise take no gradient step); the full budget and a set value are kept."""
    hp = F.load_hyperparams("sac", "mvm_env/Sprint-v3")
    assert hp["learning_starts"] == 5000 and float(hp["n_timesteps"]) == 6e4
    assert F.shorter_learning_start(hp, 5000)["learning_starts"] == 416
    assert F.shorter_learning_start(hp, 60_000) is hp
    assert F.shorter_learning_start(hp, 600_000) is hp
    assert F.shorter_learning_start(hp, 5000, {"learning_starts": 4000}) is hp
    ppo = F.load_hyperparams("ppo", "mvm_env/Sprint-v3")
    assert F.shorter_learning_start(ppo, 5000) is ppo


def test_a_run_without_a_best_model_loads_its_final_one_with_a_note(ppo_run, tmp_path, capsys):
    import shutil

    run = tmp_path / ppo_run.name
    shutil.copytree(ppo_run, run)
    (run / "best_model.zip").unlink()
    model, _, _ = F.load_run(run, which="best")
    assert model.num_timesteps == 128
    assert "no best_model.zip" in capsys.readouterr().err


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
    vn = VecNormalize.load(str(ppo_run / RUN / "vecnormalize.pkl"), venv)
    model = PPO.load(ppo_run / f"{RUN}.zip", device="cpu")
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
    assert F.latest_checkpoint(run)[2] >= 192


def test_resume_keeps_the_best_model_and_the_evaluation_history(tmp_path):
    run = _train(tmp_path, "ppo", steps=128)
    ev = dict(np.load(run / "evaluations.npz"))
    assert list(ev["timesteps"]) == [64, 128]
    ev["results"] = ev["results"].copy()
    ev["results"][0] = 1e9            # a best score no later evaluation can beat
    np.savez(run / "evaluations.npz", **ev)
    best = (run / "best_model.zip").read_bytes()
    _train(tmp_path, "ppo", steps=256, resume=True)
    ev2 = np.load(run / "evaluations.npz")
    assert list(ev2["timesteps"]) == [64, 128, 192, 256]      # history kept, then continued
    assert ev2["results"][0][0] == 1e9
    assert (run / "best_model.zip").read_bytes() == best       # not overwritten by a worse one


@pytest.mark.parametrize("broken", ["rl_model_128_steps.zip",
                                    "rl_model_vecnormalize_128_steps.pkl"])
def test_resume_falls_back_from_a_corrupt_newest_checkpoint(tmp_path, capsys, broken):
    run = _train(tmp_path, "ppo", steps=128)
    path = run / broken
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])   # torn by a crash
    _train(tmp_path, "ppo", steps=192, resume=True)
    err = capsys.readouterr().err
    assert broken in err and "trying the checkpoint before it" in err
    assert F.load_run(run, which="final")[0].num_timesteps >= 192


def test_resume_without_a_loadable_checkpoint_is_clear(tmp_path):
    run = _train(tmp_path, "ppo", steps=64)
    (run / "rl_model_64_steps.zip").write_bytes(b"not a zip")
    with pytest.raises(F.RunError, match="no loadable checkpoint.*rl_model_64_steps.zip"):
        _train(tmp_path, "ppo", steps=128, resume=True)


HOLD = """
import sys, time
from agents.rl.experiment import lock_run
lock = lock_run(sys.argv[1])
print("locked", flush=True)
time.sleep(120)
"""


def test_a_run_folder_has_one_writer(tmp_path):
    run = _train(tmp_path, "ppo", steps=64)
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(run)], cwd=ROOT,
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(F.RunError) as e:
            _train(tmp_path, "ppo", steps=128, resume=True)
        assert str(run) in str(e.value) and f"pid {holder.pid}" in str(e.value)
    finally:
        holder.kill()
        holder.wait()
    # the holder is dead: its pid is still in the file, its flock went with it
    assert (run / "train.lock").read_text().strip() == str(holder.pid)
    _train(tmp_path, "ppo", steps=128, resume=True)
    assert F.load_run(run, which="final")[0].num_timesteps >= 128


def test_a_stale_lock_of_a_dead_pid_is_taken_over(tmp_path):
    run = _train(tmp_path, "ppo", steps=64)
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True).stdout.strip()
    (run / "train.lock").write_text(dead + "\n")
    fh = F.lock_run(run)
    try:
        import os

        assert (run / "train.lock").read_text().strip() == str(os.getpid())
    finally:
        fh.close()


@pytest.mark.parametrize("algo", F.ALGOS)
def test_every_hyperparameter_file_builds(algo):
    """Each entry of every file: Zoo keys only, wrappers and callbacks importable."""
    if algo in ("tqc", "ars"):
        pytest.importorskip("sb3_contrib")
    data = yaml.safe_load((F.HYPERPARAMS_DIR / f"{algo}.yml").read_text())
    for env_id in data:
        hp = F.load_hyperparams(algo, env_id if env_id != "default" else "Sprint")
        assert {"n_envs", "n_timesteps", "policy", "normalize"} <= set(hp)
        zoo, kw = F.split_hyperparams(algo, hp)
        assert isinstance(kw.get("policy_kwargs", {}), dict)
        assert not {"residual", "residual_scale", "initial_action"} & set(hp)
        F.make_wrapper(zoo.get("env_wrapper"))
        for cb in F.make_callbacks(zoo.get("callback")):
            assert isinstance(cb, InitialAction)
        assert F.normalize_kwargs(zoo["normalize"], 0.99)["gamma"] == 0.99


def test_hyperparams_overrides_and_schedules():
    assert F.parse_overrides(["learning_rate=1e-4", "policy=MlpPolicy", "n_steps=64"]) == {
        "learning_rate": 1e-4, "policy": "MlpPolicy", "n_steps": 64}
    with pytest.raises(ValueError, match="key=value"):
        F.parse_overrides(["learning_rate"])
    assert F._schedule("learning_rate", "lin_1e-3")(0.5) == pytest.approx(5e-4)
    assert F.normalize_kwargs(True) == {} and F.normalize_kwargs(False) is None
    assert F.normalize_kwargs("dict(norm_obs=True, norm_reward=False)") == {
        "norm_obs": True, "norm_reward": False}
    with pytest.raises(ValueError, match="frame_stack"):
        F.split_hyperparams("ppo", {"frame_stack": 4})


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
    (bad / RUN / "vecnormalize_best.pkl").write_bytes(b"\x80\x04not a pickle")
    p = _cli("evaluate.py", str(bad), "--no-plot")
    assert p.returncode == 2 and "vecnormalize_best.pkl: corrupt VecNormalize" in p.stderr
    (bad / RUN / "vecnormalize_best.pkl").unlink()
    (bad / RUN / "vecnormalize.pkl").unlink()
    p = _cli("evaluate.py", str(bad), "--no-plot")
    assert p.returncode == 2 and "vecnormalize.pkl: VecNormalize statistics file not found" \
        in p.stderr


@pytest.mark.parametrize("algo", ["ppo", "sac", "td3", "ars"])
def test_initial_action_sets_the_starting_policy(algo):
    if algo == "ars":
        pytest.importorskip("sb3_contrib")
    venv = F.make_envs("Sprint", 1, SHORT)
    policy = "LinearPolicy" if algo == "ars" else "MlpPolicy"
    kw = {"policy_kwargs": {"with_bias": True}} if algo == "ars" else {}
    if algo in ("sac", "td3"):
        kw["learning_starts"] = 0
    model = F._algo_class(algo)(policy, venv, seed=0, device="cpu", **kw)
    set_initial_action(model, [0.8, -1.0])
    obs = np.random.default_rng(1).uniform(0, 1, (4, 13)).astype(np.float32)
    a, _ = model.predict(obs, deterministic=True)
    # off-policy: tanh of the 0.95-clipped target plus 0.1 x the weights; ARS starts at zero
    tol = {"ppo": 0.02, "sac": 0.15, "td3": 0.15, "ars": 1e-6}[algo]
    np.testing.assert_allclose(a, np.tile([0.8, -1.0], (4, 1)), atol=tol)
    set_initial_action(model, [0.0, 0.0], exact=True)   # residual runs: exactly no correction
    a, _ = model.predict(obs, deterministic=True)
    np.testing.assert_array_equal(a, np.zeros((4, 2), np.float32))
    if algo == "ars":       # ARS perturbs its own copy of the parameters: it must follow
        assert not model.weights.any()


def test_initial_action_callback_leaves_a_resumed_model_alone():
    from stable_baselines3 import PPO

    model = PPO("MlpPolicy", F.make_envs("Sprint", 1, SHORT), n_steps=32, batch_size=32,
                n_epochs=1, seed=0, device="cpu")
    cb = InitialAction([0.5, -1.0], exact=True)
    cb.init_callback(model)
    cb.on_training_start({}, {})
    obs = np.zeros((1, 13), np.float32)
    np.testing.assert_allclose(model.predict(obs, deterministic=True)[0], [[0.5, -1.0]])
    model.num_timesteps = 64
    set_initial_action(model, [0.1, 0.1], exact=True)
    cb.on_training_start({}, {})            # from step 64: keeps what it has learned
    np.testing.assert_allclose(model.predict(obs, deterministic=True)[0], [[0.1, 0.1]])
