"""RL Baselines3 Zoo runs every file of agents/hyperparams unmodified (train, enjoy, -optimize),
and its run folders and train.py's load in both directions."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("rl_zoo3")   # the [zoo] extra (in [dev]: CI installs it)
pytest.importorskip("optuna")

from agents.rl import experiment as F   # noqa: E402
from agents.registry import load_sb3_policy   # noqa: E402
from agents.rl.residual import ResidualPolicy   # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
HP = ROOT / "agents" / "hyperparams"
ENV = "mvm_env/Sprint-v3"
FILES = sorted(p.stem for p in HP.glob("*.yml"))
# off-policy files learn from step 5000 / 2000 on: start earlier so a smoke run updates too
EXTRA = {"sac": ["-params", "learning_starts:500"], "td3": ["-params", "learning_starts:500"],
         "tqc": ["-params", "learning_starts:500"], "ppo": ["--eval-freq", "1024"]}


@pytest.fixture(autouse=True, scope="module")
def _baseline_cache(tmp_path_factory):
    """New tunings (none expected: the default config is in the shipped cache) go to a
    temporary folder, here and in the Zoo's processes."""
    old = os.environ.get("MVM_BASELINE_CACHE")
    os.environ["MVM_BASELINE_CACHE"] = str(tmp_path_factory.mktemp("baseline_cache"))
    yield
    if old is None:
        del os.environ["MVM_BASELINE_CACHE"]
    else:
        os.environ["MVM_BASELINE_CACHE"] = old


def _env():
    path = os.pathsep.join([str(ROOT), str(ROOT / "zoo")])   # zoo/: the custom_envs module
    return dict(os.environ, PYTHONPATH=path, OMP_NUM_THREADS="1")


def _zoo(module, *argv):
    cmd = [sys.executable, "-m", f"rl_zoo3.{module}", "--env", ENV, "--gym-packages",
           "mvm_env", *argv]
    return subprocess.Popen(cmd, cwd=ROOT, env=_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


def _inproc(module, *argv):
    """(output, exit code) of rl_zoo3.<module>'s command line run in this process: no
    import of torch and the Zoo per run (the subprocess runs show --gym-packages suffices)."""
    import contextlib
    import importlib
    import io
    import traceback

    main = getattr(importlib.import_module(f"rl_zoo3.{module}"), module)
    out, old, code = io.StringIO(), sys.argv, 0
    sys.argv = [f"rl_zoo3.{module}", "--env", ENV, "--gym-packages", "mvm_env", *argv]
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
            main()
    except SystemExit as e:
        code = e.code or 0
    except Exception:   # noqa: BLE001 - the test reports it with the Zoo's output
        code = 1
        out.write(traceback.format_exc())
    finally:
        sys.argv = old
    return out.getvalue(), code


def _ok(results, key):
    out, code = results[key]
    assert code == 0, f"{key} failed:\n{out[-4000:]}"
    return out


#: a Zoo-like process that imports only rl_zoo3.import_envs (as record_video does)
CUSTOM_ENVS = f"import rl_zoo3.import_envs, gymnasium as gym; print({ENV!r} in gym.registry)"


def _train_args(algo, logs):
    return ("--algo", algo, "-conf", str(HP / f"{algo}.yml"), "-f", str(logs), "-n", "2000",
            "--eval-freq", "-1", "--seed", "0", "--num-threads", "1", *EXTRA.get(algo, []))


@pytest.fixture(scope="module")
def zoo(tmp_path_factory):
    """Every Zoo run of this module. In fresh processes (beside the rest): rl_zoo3.train on
    ppo.yml and the custom_envs check; in this one: rl_zoo3.train on the other files (2000
    steps each), -optimize, a train.py run, then rl_zoo3.enjoy on a Zoo PPO run, on the
    train.py run and on a Zoo ARS run."""
    import gymnasium as gym

    env = gym.make(ENV)      # compile the kernel here once: the runs load numba's cache
    env.reset(seed=0)
    env.step(env.action_space.sample())
    env.close()
    logs, opt, ours = (tmp_path_factory.mktemp(n) for n in ("zoo", "optimize", "ours"))
    procs = {"ppo": _zoo("train", *_train_args("ppo", logs)),
             "custom_envs": subprocess.Popen(
                 [sys.executable, "-c", CUSTOM_ENVS], cwd=ROOT, env=_env(), text=True,
                 stdout=subprocess.PIPE, stderr=subprocess.STDOUT)}
    results = {algo: _inproc("train", *_train_args(algo, logs)) for algo in FILES
               if algo != "ppo"}
    # -optimize keeps env_wrapper and callback (the residual start) and samples the rest
    results["optimize"] = _inproc(
        "train", "--algo", "ppo", "-conf", str(HP / "ppo.yml"), "-f", str(opt), "-optimize",
        "--n-trials", "2", "-n", "1000", "--n-jobs", "1", "--sampler", "random", "--pruner",
        "none", "--eval-episodes", "1", "--no-optim-plots", "--seed", "0", "--num-threads",
        "1", "-params", "n_envs:1")
    run = F.train("ppo", "Sprint", out=ours, timesteps=64, eval_freq=64, save_freq=64,
                  overrides={"n_steps": 32, "batch_size": 32, "n_epochs": 1, "n_envs": 2})
    results.update({k: (p.communicate(timeout=900)[0], p.returncode) for k, p in procs.items()})
    enjoy = ("--no-render", "-n", "400", "--deterministic", "--num-threads", "1")
    results["enjoy zoo ppo"] = _inproc("enjoy", "--algo", "ppo", "-f", str(logs),
                                       "--load-best", *enjoy)
    results["enjoy train.py ppo"] = _inproc("enjoy", "--algo", "ppo", "-f", str(ours),
                                            "--load-best", *enjoy)
    results["enjoy zoo ars"] = _inproc("enjoy", "--algo", "ars", "-f", str(logs), *enjoy)
    return logs, run, results


@pytest.mark.parametrize("algo", FILES)
def test_the_zoo_trains_every_file_unmodified(zoo, algo):
    logs, _, results = zoo
    out = _ok(results, algo)
    run = logs / algo / "mvm_env-Sprint-v3_1"
    assert (run / "mvm_env-Sprint-v3.zip").stat().st_size > 0, out[-2000:]
    assert (run / "mvm_env-Sprint-v3" / "config.yml").exists()
    # and the project reads the Zoo's run folder: same config, same residual base
    cfg = F.read_config(run)
    assert cfg["algo"] == algo and cfg["env_id"] == ENV and cfg["normalize"]
    assert (cfg["residual"] is not None) == (algo in ("ppo", "sac", "ars"))


def test_evaluate_loads_a_zoo_run(zoo, tmp_path):
    logs, _, results = zoo
    _ok(results, "ppo")
    run = logs / "ppo" / "mvm_env-Sprint-v3_1"
    pol = load_sb3_policy(run)       # best_model.zip: the Zoo evaluated every 1024 steps
    assert isinstance(pol, ResidualPolicy) and pol.base.name == "traction"
    from agents.cli.evaluate import main

    assert main([str(run), "--out", str(tmp_path / "ev"), "--no-plot"]) == 0
    assert (tmp_path / "ev" / "summary.json").exists()


@pytest.mark.parametrize("what", ["enjoy zoo ppo", "enjoy train.py ppo", "enjoy zoo ars"])
def test_enjoy_loads_zoo_and_train_py_runs(zoo, what):
    _, run, results = zoo
    assert run.name == "mvm_env-Sprint-v3_1"
    assert "Episode Reward" in _ok(results, what)


def test_optimize_runs_on_the_project_file(zoo):
    out = _ok(zoo[2], "optimize")
    assert "Number of finished trials:  2" in out, out[-3000:]


def test_custom_envs_module_registers_the_ids(zoo):
    """record_video has no --gym-packages: PYTHONPATH=zoo makes the ids exist anyway."""
    assert _ok(zoo[2], "custom_envs").strip().splitlines()[-1] == "True"
