"""Stable-Baselines3 training in RL Baselines3 Zoo's layout: YAML hyperparameters, run folders.

    >>> run = train("ppo", "mvm_env/Sprint-v2", out="logs")      # -> logs/ppo/Sprint-v2_1/
    >>> model, vecnorm, cfg = load_run(run)

Hyperparameters: ``agents/hyperparams/<algo>.yml``, keyed by env id (``mvm_env/Sprint-v2``,
falling back to ``default``), in the Zoo's format: ``n_envs``, ``n_timesteps``, ``policy``,
``normalize`` (bool or a dict as a string), ``policy_kwargs`` (a string evaluated with ``dict``
and ``nn`` = torch.nn), ``lin_<x>`` linear schedules, TD3's ``noise_type`` / ``noise_std``;
every other key goes to the algorithm's constructor.

Run folder ``<out>/<algo>/<Format>-v1_<n>/``::

    <Format>-v2.zip        final model            best_model.zip       best by EvalCallback
    vecnormalize.pkl       final VecNormalize     vecnormalize_best.pkl   at the best model
    config.yml             everything to rebuild  command.txt          the command line
    evaluations.npz        EvalCallback history   checkpoints/         rl_model_<k>_steps.zip
    tb/                    TensorBoard logs       (+ rl_model_vecnormalize_<k>_steps.pkl)

Training envs are ``agents.sb3_vec_env`` adapters over the batch kernel (all n_envs cars in
one numba call per step), wrapped in VecMonitor and VecNormalize.
"""

from __future__ import annotations

import ast
import difflib
import os
import pickle
import re
import shlex
import sys
import time
import zipfile
from pathlib import Path

import numpy as np

HYPERPARAMS_DIR = Path(__file__).resolve().parent / "hyperparams"
ALGOS = ("ppo", "sac", "td3", "tqc", "ars")
ZOO_KEYS = ("n_envs", "n_timesteps", "policy", "normalize", "noise_type", "noise_std",
            "eval_freq", "checkpoint_freq", "n_eval_episodes", "initial_action", "residual",
            "residual_scale", "initial_log_std")


class RunError(ValueError):
    """A run folder or model file is missing, corrupt or incompatible (the message names it)."""


#: what train.py / evaluate.py report as a one-line error (exit 2) rather than a traceback
CLI_ERRORS = (RunError, FileNotFoundError, ValueError, KeyError, ImportError)


# --- env ids ---------------------------------------------------------------------------------
def env_ids():
    from mvm_env import ENV_IDS

    return list(ENV_IDS)


def resolve_env_id(name: str) -> str:
    """'Sprint', 'Sprint-v2', 'mvm_env/Sprint-v2' or 'mvm_env:mvm_env/Sprint-v2' -> the id."""
    ids = env_ids()
    s = str(name).split(":", 1)[-1]
    if s in ids:
        return s
    for i in ids:
        fmt = i.split("/", 1)[1]
        if s in (fmt, fmt.rsplit("-", 1)[0]):
            return i
    short = [i.split("/", 1)[1].rsplit("-", 1)[0] for i in ids]
    close = difflib.get_close_matches(s, ids + short, n=1, cutoff=0.4)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    raise ValueError(f"env = {name!r}: unknown env id or format{hint} (valid: "
                     f"{', '.join(ids)} or {', '.join(short)})")


def format_of(env_id: str) -> str:
    from mvm_env import ENV_IDS

    return ENV_IDS[resolve_env_id(env_id)]


def _algo_class(algo: str):
    algo = algo.lower()
    if algo not in ALGOS:
        close = difflib.get_close_matches(algo, ALGOS, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ValueError(f"algo = {algo!r}: unknown{hint} (valid: {', '.join(ALGOS)})")
    if algo in ("tqc", "ars"):
        try:
            import sb3_contrib
        except ImportError:
            raise ImportError(f"algo {algo!r} needs sb3-contrib: pip install sb3-contrib") \
                from None
        return getattr(sb3_contrib, algo.upper())
    import stable_baselines3 as sb3

    return {"ppo": sb3.PPO, "sac": sb3.SAC, "td3": sb3.TD3}[algo]


# --- hyperparameters -------------------------------------------------------------------------
def parse_value(text: str):
    """A --hyperparams value: a Python literal if it parses, else the string itself."""
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


def parse_overrides(items) -> dict:
    out = {}
    for item in items or []:
        if "=" not in item:
            raise ValueError(f"--hyperparams {item!r}: must be key=value (e.g. "
                             "learning_rate=1e-4 n_steps=512)")
        k, v = item.split("=", 1)
        out[k.strip()] = parse_value(v.strip())
    return out


def load_hyperparams(algo: str, env_id: str, overrides: dict | None = None,
                     hyperparams_dir=None) -> dict:
    """The YAML entry for env_id (or 'default') of agents/hyperparams/<algo>.yml, overridden."""
    path = Path(hyperparams_dir or HYPERPARAMS_DIR) / f"{algo}.yml"
    if not path.exists():
        raise FileNotFoundError(f"{path}: no hyperparameter file for algo {algo!r}")
    import yaml

    with open(path) as fh:
        data = yaml.safe_load(fh) or {}
    env_id = resolve_env_id(env_id)
    if env_id in data:
        hp = dict(data[env_id])
    elif "default" in data:
        hp = dict(data["default"])
    else:
        raise KeyError(f"{path}: no entry for {env_id!r} and no 'default' entry")
    hp.update(overrides or {})
    return hp


def _schedule(value):
    if isinstance(value, str) and value.startswith("lin_"):
        v0 = float(value[4:])
        return lambda progress: progress * v0   # progress_remaining: 1 -> 0
    return value


def _policy_kwargs(value):
    if value is None or isinstance(value, dict):
        return value or {}
    import torch
    from torch import nn

    # the Zoo's convention: a Python expression as a string (trusted: our own YAML / CLI)
    return eval(value, {"__builtins__": {}}, {"dict": dict, "nn": nn, "th": torch,  # noqa: S307
                                              "list": list})


def _normalize_kwargs(value, gamma):
    if value in (None, False, "False", "false"):
        return None
    kw = {"norm_obs": True, "norm_reward": True}
    if isinstance(value, str) and value not in ("True", "true"):
        kw.update(ast.literal_eval(value))
    elif isinstance(value, dict):
        kw.update(value)
    kw.setdefault("gamma", gamma)
    return kw


def split_hyperparams(algo, hp: dict, n_actions: int = 2):
    """(zoo settings, algorithm kwargs) with schedules, policy_kwargs and noise built."""
    hp = dict(hp)
    zoo = {k: hp.pop(k) for k in ZOO_KEYS if k in hp}
    kwargs = {k: _schedule(v) for k, v in hp.items()}
    if "policy_kwargs" in kwargs:
        kwargs["policy_kwargs"] = _policy_kwargs(kwargs["policy_kwargs"])
    noise_type = zoo.get("noise_type")
    if noise_type is not None:
        from stable_baselines3.common.noise import (NormalActionNoise,
                                                    OrnsteinUhlenbeckActionNoise)

        std = float(zoo.get("noise_std", 0.1))
        cls = {"normal": NormalActionNoise, "ornstein-uhlenbeck": OrnsteinUhlenbeckActionNoise}
        if noise_type not in cls:
            raise ValueError(f"noise_type = {noise_type!r}: must be one of {list(cls)}")
        kwargs["action_noise"] = cls[noise_type](np.zeros(n_actions), std * np.ones(n_actions))
    return zoo, kwargs


# --- envs ------------------------------------------------------------------------------------
def make_envs(env_id, n_envs, config=None, seed=0, normalize=None, training=True,
              residual=None):
    """VecMonitor(MVMRaceSB3VecEnv), in a ResidualVecEnv if residual is a spec
    (agents.residual), then in VecNormalize if normalize is a kwargs dict."""
    from stable_baselines3.common.vec_env import VecNormalize

    from .sb3_vec_env import make_sb3_vec_env

    cfg = {k: v for k, v in dict(config or {}).items() if k != "format"}
    venv = make_sb3_vec_env(resolve_env_id(env_id), n_envs=n_envs, config=cfg, seed=seed)
    if residual is not None:
        from .residual import ResidualVecEnv, base_policy

        venv = ResidualVecEnv(venv, base_policy(residual, format_of(env_id), cfg),
                              residual["scale"])
    if normalize is not None:
        kw = dict(normalize)
        if not training:
            kw["norm_reward"] = False
        venv = VecNormalize(venv, training=training, **kw)
    return venv


# --- run folders -----------------------------------------------------------------------------
def env_folder_name(env_id) -> str:
    return resolve_env_id(env_id).split("/", 1)[1]


def new_run_dir(out, algo, env_id) -> Path:
    base = Path(out) / algo
    name = env_folder_name(env_id)
    base.mkdir(parents=True, exist_ok=True)
    while True:   # two trainings started at once must not share a folder
        nums = [int(m.group(1)) for p in base.iterdir()
                if (m := re.fullmatch(re.escape(name) + r"_(\d+)", p.name))]
        run = base / f"{name}_{max(nums, default=0) + 1}"
        try:
            run.mkdir()
            return run
        except FileExistsError:
            continue


def latest_run_dir(out, algo, env_id) -> Path | None:
    base = Path(out) / algo
    name = env_folder_name(env_id)
    if not base.exists():
        return None
    runs = [(int(m.group(1)), p) for p in base.iterdir()
            if (m := re.fullmatch(re.escape(name) + r"_(\d+)", p.name))]
    return max(runs)[1] if runs else None


def latest_checkpoint(run_dir) -> tuple[Path, Path | None, int] | None:
    """(model zip, vecnormalize pkl or None, steps) of the newest checkpoint, or None."""
    ck = Path(run_dir) / "checkpoints"
    if not ck.exists():
        return None
    found = [(int(m.group(1)), p) for p in ck.glob("rl_model_*_steps.zip")
             if (m := re.fullmatch(r"rl_model_(\d+)_steps\.zip", p.name))]
    if not found:
        return None
    steps, path = max(found)
    vn = ck / f"rl_model_vecnormalize_{steps}_steps.pkl"
    return path, (vn if vn.exists() else None), steps


def read_config(run_dir) -> dict:
    path = Path(run_dir) / "config.yml"
    if not Path(run_dir).is_dir():
        raise RunError(f"{run_dir}: run folder not found")
    if not path.exists():
        raise RunError(f"{path}: missing; {run_dir} is not a run folder of agents.sb3_factory")
    import yaml

    try:
        cfg = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise RunError(f"{path}: corrupt config ({e})") from None
    if not isinstance(cfg, dict) or "algo" not in cfg or "env_id" not in cfg:
        raise RunError(f"{path}: not a run config (needs 'algo' and 'env_id')")
    return cfg


def load_vecnormalize(path):
    """The VecNormalize object saved at path (without a venv; its statistics are what counts)."""
    path = Path(path)
    if not path.exists():
        raise RunError(f"{path}: VecNormalize statistics file not found")
    try:
        with open(path, "rb") as fh:
            vn = pickle.load(fh)
    except Exception as e:   # noqa: BLE001 - unpickling fails in many ways; name the file
        raise RunError(f"{path}: corrupt VecNormalize file ({type(e).__name__}: {e})") from None
    if not hasattr(vn, "obs_rms"):
        raise RunError(f"{path}: not a VecNormalize file (no obs_rms)")
    return vn


def load_model(algo, path, device="cpu", env=None):
    path = Path(path)
    if not path.exists():
        raise RunError(f"{path}: model file not found")
    if not zipfile.is_zipfile(path):
        raise RunError(f"{path}: corrupt model file (not a zip archive saved by SB3)")
    try:
        return _algo_class(algo).load(path, device=device, env=env)
    except Exception as e:   # noqa: BLE001
        raise RunError(f"{path}: cannot load the {algo.upper()} model ({type(e).__name__}: "
                       f"{e})") from None


def load_run(run_dir, which="best", device="cpu", env_id=None):
    """(model, VecNormalize or None, config) of a run; which: best, final or last checkpoint.

    env_id: if given, the run must be for that env (same id and observation space).
    """
    run_dir = Path(run_dir)
    cfg = read_config(run_dir)
    if env_id is not None and resolve_env_id(env_id) != cfg["env_id"]:
        raise RunError(f"{run_dir}: trained on {cfg['env_id']}, asked for "
                       f"{resolve_env_id(env_id)}: incompatible run folder")
    name = env_folder_name(cfg["env_id"])
    final, best = run_dir / f"{name}.zip", run_dir / "best_model.zip"
    vn_final, vn_best = run_dir / "vecnormalize.pkl", run_dir / "vecnormalize_best.pkl"
    if which == "best" and not best.exists():
        which = "final"
    if which == "final" and not final.exists():
        ck = latest_checkpoint(run_dir)
        if ck is None:
            raise RunError(f"{final}: model file not found (and no best model or checkpoint)")
        which = "checkpoint"
    if which == "best":
        mpath, vpath = best, vn_best if vn_best.exists() else vn_final
    elif which == "final":
        mpath, vpath = final, vn_final
    elif which == "checkpoint":
        ck = latest_checkpoint(run_dir)
        if ck is None:
            raise RunError(f"{run_dir / 'checkpoints'}: no checkpoint")
        mpath, vpath = ck[0], ck[1]
    else:
        mpath, vpath = Path(which), vn_final
    model = load_model(cfg["algo"], mpath, device=device)
    _check_spaces(model, mpath)
    vecnorm = None
    if cfg.get("normalize"):
        if vpath is None:
            raise RunError(f"{run_dir}: the run normalised observations but has no "
                           "VecNormalize file for its model")
        vecnorm = load_vecnormalize(vpath)
    return model, vecnorm, cfg


def _check_spaces(model, path):
    from mvm_env.tasks import OBS_HIGH

    shape = getattr(model.observation_space, "shape", None)
    if shape != OBS_HIGH.shape:
        raise RunError(f"{path}: model observation space has shape {shape}, this env's is "
                       f"{OBS_HIGH.shape}: incompatible run folder")
    if getattr(model.action_space, "shape", None) != (2,):
        raise RunError(f"{path}: model action space has shape {model.action_space.shape}, "
                       "this env's is (2,): incompatible run folder")


# --- training --------------------------------------------------------------------------------
def _callbacks(run_dir, eval_env, venv, zoo, n_envs, n_timesteps, verbose):
    from stable_baselines3.common.callbacks import (BaseCallback, CheckpointCallback,
                                                    EvalCallback)

    class SaveVecNormalizeOnBest(BaseCallback):
        def _on_step(self):
            if hasattr(venv, "obs_rms"):
                venv.save(str(run_dir / "vecnormalize_best.pkl"))
            return True

    class LearnedEvalCallback(EvalCallback):
        """EvalCallback that starts once learning has: before an off-policy algorithm's
        learning_starts the policy is its initial one (in a residual run: the base driver
        itself), which must not become the run's "best model"."""

        def _on_step(self):
            if self.model.num_timesteps <= getattr(self.model, "learning_starts", 0):
                return True
            return super()._on_step()

    eval_freq = int(zoo.get("eval_freq", max(n_timesteps // 20, 2000)))
    ck_freq = int(zoo.get("checkpoint_freq", max(n_timesteps // 10, 5000)))
    ev = LearnedEvalCallback(eval_env, n_eval_episodes=int(zoo.get("n_eval_episodes", 1)),
                             eval_freq=max(eval_freq // n_envs, 1), log_path=str(run_dir),
                             best_model_save_path=str(run_dir), deterministic=True,
                             verbose=verbose, callback_on_new_best=SaveVecNormalizeOnBest())
    ck = CheckpointCallback(save_freq=max(ck_freq // n_envs, 1),
                            save_path=str(run_dir / "checkpoints"), name_prefix="rl_model",
                            save_vecnormalize=True, verbose=verbose)
    return [ev, ck]


def train(algo="ppo", env_id="mvm_env/Sprint-v2", *, out="logs", timesteps=None, seed=0,
          n_envs=None, overrides=None, config=None, car_path=None, resume=False,
          progress_bar=None, verbose=0, device="cpu", command=None, hyperparams_dir=None,
          torch_threads=1) -> Path:
    """Train one model; returns the run folder. resume: continue the latest run's checkpoint."""
    import torch

    algo = algo.lower()
    cls = _algo_class(algo)
    env_id = resolve_env_id(env_id)
    torch.set_num_threads(max(1, int(torch_threads)))
    config = dict(config or {})
    if car_path is not None:
        config["car"] = str(car_path)

    if resume:
        run_dir = latest_run_dir(out, algo, env_id)
        ck = latest_checkpoint(run_dir) if run_dir is not None else None
        if ck is None:
            raise RunError(f"--resume: no checkpoint under {Path(out) / algo} for {env_id} "
                           "(train without --resume first)")
        saved = read_config(run_dir)
        hp, seed, config = saved["hyperparams"], saved["seed"], saved.get("env_config") or {}
        residual = saved.get("residual")
        if timesteps is not None:
            hp["n_timesteps"] = int(timesteps)
    else:
        hp = load_hyperparams(algo, env_id, overrides, hyperparams_dir)
        if timesteps is not None:
            hp["n_timesteps"] = int(timesteps)
        if n_envs is not None:
            hp["n_envs"] = int(n_envs)
        run_dir = new_run_dir(out, algo, env_id)
    zoo, kwargs = split_hyperparams(algo, hp)
    n_timesteps = int(float(zoo.get("n_timesteps", 100_000)))
    n = int(zoo.get("n_envs", 1))
    gamma = kwargs.get("gamma", 0.99)
    norm = _normalize_kwargs(zoo.get("normalize"), gamma)
    policy = zoo.get("policy", "MlpPolicy")

    import yaml

    if not resume:
        from .residual import residual_spec

        residual = residual_spec(zoo.get("residual"), zoo.get("residual_scale", 0.2),
                                 format_of(env_id), config)
        cfg = {"algo": algo, "env_id": env_id, "format": format_of(env_id), "seed": int(seed),
               "hyperparams": hp, "normalize": norm is not None, "residual": residual,
               "env_config": {k: (str(v) if k == "car" else v) for k, v in config.items()},
               "n_timesteps": n_timesteps, "created": time.strftime("%Y-%m-%dT%H:%M:%S")}
        (run_dir / "config.yml").write_text(yaml.safe_dump(_plain(cfg), sort_keys=False))
    (run_dir / "command.txt").open("a").write(
        (command or " ".join(shlex.quote(a) for a in sys.argv)) + "\n")

    venv = make_envs(env_id, n, config, seed=seed, normalize=norm, training=True,
                     residual=residual)
    eval_env = make_envs(env_id, 1, config, seed=seed + 10_000, normalize=norm, training=False,
                         residual=residual)
    if resume:
        mpath, vpath, steps = ck
        if norm is not None:
            if vpath is None:
                raise RunError(f"{mpath}: no VecNormalize checkpoint beside it")
            from stable_baselines3.common.vec_env import VecNormalize

            venv = VecNormalize.load(str(vpath), venv.venv)
            venv.training = True
        model = load_model(algo, mpath, device=device, env=venv)
        buf = mpath.parent / f"rl_model_replay_buffer_{steps}_steps.pkl"
        if hasattr(model, "load_replay_buffer") and buf.exists():
            model.load_replay_buffer(str(buf))
        remaining = max(n_timesteps - model.num_timesteps, 0)
    else:
        model = cls(policy, venv, seed=seed, device=device, verbose=verbose,
                    tensorboard_log=str(run_dir / "tb"), **kwargs)
        if zoo.get("initial_action") is not None:
            set_initial_action(model, zoo["initial_action"], exact=residual is not None,
                               log_std=zoo.get("initial_log_std"))
        remaining = n_timesteps
    cbs = _callbacks(run_dir, eval_env, venv, zoo, n, n_timesteps, verbose)
    if progress_bar is None:
        progress_bar = sys.stdout.isatty()
    t0 = time.perf_counter()
    if remaining > 0:
        model.learn(total_timesteps=remaining, callback=cbs, progress_bar=progress_bar,
                    reset_num_timesteps=not resume, tb_log_name=algo.upper())
    wall = time.perf_counter() - t0
    model.save(str(run_dir / f"{env_folder_name(env_id)}.zip"))
    if norm is not None:
        venv.save(str(run_dir / "vecnormalize.pkl"))
    with open(run_dir / "train_time.txt", "a") as fh:
        fh.write(f"{model.num_timesteps} {wall:.1f}\n")
    venv.close()
    eval_env.close()
    return run_dir


def set_initial_action(model, action, exact: bool = False, log_std=None) -> None:
    """Start the deterministic policy at ``action`` (in [-1, 1]^2) by the output layer's bias.

    A fresh network outputs ~0 for every observation: half voltage and *half braking torque*
    (275 N m), a car that barely moves, so the first tens of thousands of steps only learn to
    release the brake. Starting at e.g. (0.8, -1) -- brisk, brake off -- is a prior, not a
    solution: the weights are untouched and the policy still learns everything else.
    exact: also zero the output layer's weights, so the policy starts at ``action`` for every
    observation (residual runs: the car then drives exactly the base driver). log_std: SAC /
    TQC only, the starting log standard deviation of the (pre-tanh) exploration noise for
    every observation (SB3 starts at ~0, i.e. std 1; PPO has log_std_init instead).
    """
    import torch

    a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    pol = model.policy
    with torch.no_grad():
        if hasattr(pol, "action_net"):                    # PPO / A2C: Gaussian mean, clipped
            pol.action_net.bias.copy_(torch.as_tensor(a, dtype=torch.float32))
            if exact:
                pol.action_net.weight.zero_()
        elif hasattr(pol, "actor") and hasattr(pol.actor, "mu"):   # SAC / TQC / TD3
            mu = pol.actor.mu
            layer = ([m for m in mu if isinstance(m, torch.nn.Linear)][-1]
                     if isinstance(mu, torch.nn.Sequential) else mu)   # TD3: an MLP + tanh
            squashed = np.arctanh(np.clip(a, -0.95, 0.95))   # the output is tanh(mu)
            layer.weight.mul_(0.0 if exact else 0.1)   # PyTorch's default init is not small
            layer.bias.copy_(torch.as_tensor(squashed, dtype=torch.float32))
            if log_std is not None and hasattr(pol.actor, "log_std"):
                pol.actor.log_std.weight.zero_()
                pol.actor.log_std.bias.fill_(float(log_std))
            if hasattr(pol, "actor_target"):
                pol.actor_target.load_state_dict(pol.actor.state_dict())
        else:
            raise ValueError(f"initial_action: unsupported policy {type(pol).__name__}")


def _plain(obj):
    """YAML-safe copy (tuples -> lists, numpy -> python)."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, os.PathLike):
        return str(obj)
    return obj
