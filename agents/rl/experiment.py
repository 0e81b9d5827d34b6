"""Stable-Baselines3 training from RL Baselines3 Zoo hyperparameter files, in the Zoo's folders.

    >>> run = train("ppo", "mvm_env/Sprint-v3", out="logs")   # -> logs/ppo/mvm_env-Sprint-v3_1/
    >>> model, vecnorm, cfg = load_run(run)

Hyperparameters: ``agents/hyperparams/<algo>.yml``, the files ``python -m rl_zoo3.train``
takes unmodified, keyed by env id (falling back to ``default``), read as the Zoo reads them:
``n_envs``, ``n_timesteps``, ``policy``, ``normalize`` (bool, a dict, or a dict as a string),
``policy_kwargs`` (a string evaluated with ``nn``, ``th``, ``np``), ``env_kwargs`` (gym.make's),
``env_wrapper`` and ``callback`` (``module.Class``, ``{module.Class: {kwargs}}`` or a list of
them), ``lin_<x>`` schedules of learning_rate / clip_range / clip_range_vf / delta_std, TD3's
``noise_type`` / ``noise_std``; every other key goes to the algorithm's constructor.

Run folder (the Zoo's layout: ``rl_zoo3.enjoy`` loads a train.py run, ``load_run`` a Zoo run)::

    <out>/<algo>/mvm_env-Sprint-v3_<n>/
        mvm_env-Sprint-v3.zip   final model           best_model.zip   best evaluation
        evaluations.npz         EvalCallback history  rl_model_<k>_steps.zip   checkpoints
        rl_model_vecnormalize_<k>_steps.pkl           <i>.monitor.csv  episodes per env
        train.lock              the writer's pid, held (flock) while it trains
        tb/                     TensorBoard           train_time.txt   steps, wall s per run
        mvm_env-Sprint-v3/      config.yml (the hyperparameters trained with), args.yml (algo,
                                env, seed, eval settings), vecnormalize.pkl (final),
                                vecnormalize_best.pkl (at the best model), command.txt
"""

from __future__ import annotations

import ast
import difflib
import importlib
import os
import pickle
import re
import shlex
import sys
import time
import zipfile
from pathlib import Path

import numpy as np

from agents.rl.residual import ResidualWrapper, residual_spec, scale_vector
from mvm_env import ENV_IDS
from mvm_env.tasks import N_OBS, N_OBS_CIRCUIT, get_format

HYPERPARAMS_DIR = Path(__file__).resolve().parents[1] / "hyperparams"   # agents/hyperparams
ALGOS = ("ppo", "sac", "td3", "tqc", "ars")
#: keys the Zoo (and so train.py) takes itself; the rest go to the algorithm
ZOO_KEYS = ("n_envs", "n_timesteps", "normalize", "env_kwargs", "env_wrapper", "callback",
            "noise_type", "noise_std", "policy", "monitor_kwargs")
UNSUPPORTED = ("frame_stack", "vec_env_wrapper")
SCHEDULES = ("learning_rate", "clip_range", "clip_range_vf", "delta_std")
RESIDUAL = "agents.rl.residual.ResidualWrapper"
#: without SB3's progress bar (it draws on a terminal only) a progress line on stdout every
#: this share of the run's steps, or sooner once this many seconds passed since the last
PROGRESS_SHARE = 0.1
PROGRESS_SECONDS = 60.0


class RunError(ValueError):
    """A run folder or model file is missing, corrupt, locked or incompatible (named)."""


#: what train.py / evaluate.py report as a one-line error (exit 2) rather than a traceback
CLI_ERRORS = (RunError, FileNotFoundError, ValueError, KeyError, ImportError)


# --- env ids ---------------------------------------------------------------------------------
def env_ids():
    return list(ENV_IDS)


def resolve_env_id(name: str) -> str:
    """'Sprint', 'Sprint-v3', 'mvm_env/Sprint-v3' or 'mvm_env:mvm_env/Sprint-v3' -> the id."""
    ids = env_ids()
    s = str(name).split(":", 1)[-1]
    if s in ids:
        return s
    for i in ids:
        fmt = i.split("/", 1)[1]
        if s in (fmt, fmt.rsplit("-", 1)[0], i.replace("/", "-")):
            return i
    short = [i.split("/", 1)[1].rsplit("-", 1)[0] for i in ids]
    close = difflib.get_close_matches(s, ids + short, n=1, cutoff=0.4)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    raise ValueError(f"env = {name!r}: unknown env id or format{hint} (valid: "
                     f"{', '.join(ids)} or {', '.join(short)})")


def format_of(env_id: str) -> str:
    return ENV_IDS[resolve_env_id(env_id)]


def env_folder_name(env_id) -> str:
    """The Zoo's name of an id in folder and file names: mvm_env/Sprint-v3 -> mvm_env-Sprint-v3."""
    return resolve_env_id(env_id).replace("/", "-")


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
    """A command-line value (--hyperparams, a sweep's grid): a Python literal if it parses
    (1e-4, 64, None, True), else the string itself; surrounding blanks dropped."""
    try:
        return ast.literal_eval(text.strip())
    except (ValueError, SyntaxError):
        return text.strip()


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


def shorter_learning_start(hp: dict, timesteps: int, overrides: dict | None = None) -> dict:
    """hp for a run of ``timesteps`` steps: a run shorter than its file's budget
    (n_timesteps) starts learning proportionally sooner. Before learning_starts an off-policy
    algorithm takes random actions and no gradient step (and the run has no evaluation), so
    the file's 5000 of 60000 steps would leave a 5000-step try untrained. The file's value is
    kept for its full budget or longer, and wherever the run sets learning_starts itself."""
    if "learning_starts" not in hp or "learning_starts" in (overrides or {}):
        return hp
    budget = int(float(hp.get("n_timesteps", timesteps)))
    start = int(hp["learning_starts"])
    if timesteps >= budget or start <= 0:
        return hp
    new = int(start * timesteps / budget)
    print(f"learning_starts {start} -> {new}: the file's share of its {budget}-step budget, "
          f"for this {timesteps}-step run", flush=True)
    return {**hp, "learning_starts": new}


def _schedule(key, value):
    if key in SCHEDULES and isinstance(value, str):
        v0 = float(value.split("_", 1)[1])    # the Zoo's "lin_<x>"
        return lambda progress: progress * v0   # progress_remaining: 1 -> 0
    return value


def _eval_expr(value):
    """The Zoo's convention: a Python expression as a string (trusted: our own files / CLI)."""
    if not isinstance(value, str):
        return value
    import torch
    from torch import nn

    return eval(value, {"__builtins__": {}}, {"dict": dict, "list": list, "nn": nn,  # noqa: S307
                                              "th": torch, "np": np, "True": True,
                                              "False": False, "None": None})


def normalize_kwargs(value, gamma=None):
    """VecNormalize kwargs of a ``normalize`` value as the Zoo reads it, or None (off)."""
    if value in (None, False, "False", "false"):
        return None
    kw = {} if value is True else dict(_eval_expr(value))
    if gamma is not None:
        kw["gamma"] = gamma      # the Zoo discounts returns with the algorithm's gamma
    return kw


def import_object(name: str):
    """'module.Class' -> the class."""
    module, _, attr = str(name).rpartition(".")
    if not module:
        raise ValueError(f"{name!r}: must be module.Class")
    try:
        return getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as e:
        raise ImportError(f"{name}: cannot import ({e})") from None


def entries(value) -> list[tuple[str, dict]]:
    """An env_wrapper / callback value -> [(name, kwargs)] (str, {name: kwargs} or a list)."""
    if value is None:
        return []
    out = []
    for item in value if isinstance(value, list) else [value]:
        if isinstance(item, dict):
            if len(item) != 1:
                raise ValueError(f"{item!r}: one 'module.Class: {{kwargs}}' per list item")
            (name, kw), = item.items()
            out.append((name, dict(kw or {})))
        else:
            out.append((item, {}))
    return out


def make_wrapper(value):
    """The Zoo's env_wrapper: a function wrapping one env in each class in turn, or None."""
    found = [(import_object(n), kw) for n, kw in entries(value)]
    if not found:
        return None

    def wrap(env):
        for cls, kw in found:
            env = cls(env, **kw)
        return env

    return wrap


def make_callbacks(value) -> list:
    return [import_object(n)(**kw) for n, kw in entries(value)]


def split_hyperparams(algo, hp: dict, n_actions: int = 2):
    """(zoo settings, algorithm kwargs): schedules, policy_kwargs and noise built."""
    hp = dict(hp)
    bad = [k for k in UNSUPPORTED if k in hp]
    if bad:
        raise ValueError(f"{', '.join(bad)}: not supported by train.py (use rl_zoo3.train)")
    zoo = {k: hp.pop(k) for k in ZOO_KEYS if k in hp}
    kwargs = {k: _schedule(k, v) for k, v in hp.items()}
    for key in ("policy_kwargs", "replay_buffer_kwargs"):
        if key in kwargs:
            kwargs[key] = _eval_expr(kwargs[key])
    if isinstance(kwargs.get("train_freq"), list):
        kwargs["train_freq"] = tuple(kwargs["train_freq"])
    if isinstance(zoo.get("policy"), str) and "." in zoo["policy"]:
        zoo["policy"] = import_object(zoo["policy"])
    noise_type = zoo.get("noise_type")
    if noise_type is not None:
        from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise

        std = float(zoo.get("noise_std", 0.1))
        cls = {"normal": NormalActionNoise, "ornstein-uhlenbeck": OrnsteinUhlenbeckActionNoise}
        if noise_type not in cls:
            raise ValueError(f"noise_type = {noise_type!r}: must be one of {list(cls)}")
        kwargs["action_noise"] = cls[noise_type](np.zeros(n_actions), std * np.ones(n_actions))
    return zoo, kwargs


def pin_residual(env_id, hp: dict) -> dict:
    """hp with each ResidualWrapper's base resolved to its family and tuned parameters.

    Built on the env itself, so the pinned base is the one the wrapper would have looked up.
    """
    import gymnasium as gym

    out = []
    for name, kw in entries(hp.get("env_wrapper")):
        if name == RESIDUAL and "params" not in kw:
            env = gym.make(resolve_env_id(env_id), **dict(hp.get("env_kwargs") or {}))
            kw = dict(ResidualWrapper(env, **kw).residual_kwargs)
            env.close()
        out.append({name: kw})
    return dict(hp, env_wrapper=out) if out else hp


# --- envs ------------------------------------------------------------------------------------
def make_envs(env_id, n_envs, config=None, seed=0, normalize=None, training=True,
              wrapper=None, env_kwargs=None, monitor_dir=None, resume=False):
    """As the Zoo builds them: DummyVecEnv of gym.make(id, **env_kwargs), each env in Monitor
    then ``wrapper``; then VecNormalize if normalize is a kwargs dict. config: shorthand for
    env_kwargs={"config": config}. resume: append to the monitor files."""
    import gymnasium as gym
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    spec = gym.spec(resolve_env_id(env_id))
    kw = dict(env_kwargs or {})
    if config is not None:
        kw["config"] = {k: v for k, v in dict(config).items() if k != "format"}
    venv = make_vec_env(lambda **k: spec.make(**k), n_envs=n_envs, seed=seed, env_kwargs=kw,
                        monitor_dir=None if monitor_dir is None else str(monitor_dir),
                        wrapper_class=wrapper,
                        monitor_kwargs={"override_existing": False} if resume else None)
    if normalize is not None:
        kw = dict(normalize)
        if not training:
            kw["norm_reward"] = False
        venv = VecNormalize(venv, training=training, **kw)
    return venv


# --- run folders -----------------------------------------------------------------------------
def _runs(base: Path, name: str) -> list[tuple[int, Path]]:
    if not base.exists():
        return []
    return [(int(m.group(1)), p) for p in base.iterdir()
            if (m := re.fullmatch(re.escape(name) + r"_(\d+)", p.name))]


def new_run_dir(out, algo, env_id) -> Path:
    base = Path(out) / algo
    name = env_folder_name(env_id)
    base.mkdir(parents=True, exist_ok=True)
    while True:   # two trainings started at once must not share a folder
        run = base / f"{name}_{max((n for n, _ in _runs(base, name)), default=0) + 1}"
        try:
            run.mkdir()
            return run
        except FileExistsError:
            continue


def latest_run_dir(out, algo, env_id) -> Path | None:
    runs = _runs(Path(out) / algo, env_folder_name(env_id))
    return max(runs)[1] if runs else None


def lock_run(run_dir):
    """Hold ``<run>/train.lock`` while training: a second writer gets a RunError naming the
    folder and the holder's pid. An flock dies with its process, so the lock of a dead pid
    is simply taken over. Returns the open file (close it to release), or None without flock.
    """
    try:
        import fcntl
    except ImportError:        # no flock (Windows): runs are not locked
        return None
    path = Path(run_dir) / "train.lock"
    fh = open(path, "a+")
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        fh.seek(0)
        holder = fh.read().strip() or "unknown"
        fh.close()
        raise RunError(f"{run_dir}: locked by another training (pid {holder}, {path}); wait "
                       "for it to end or stop it") from None
    fh.seek(0)
    fh.truncate()
    fh.write(f"{os.getpid()}\n")
    fh.flush()
    return fh


def checkpoints(run_dir) -> list[tuple[Path, Path | None, int]]:
    """[(model zip, vecnormalize pkl or None, steps)] of a run's checkpoints, newest first."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        return []
    found = [(int(m.group(1)), p) for p in run_dir.glob("rl_model_*_steps.zip")
             if (m := re.fullmatch(r"rl_model_(\d+)_steps\.zip", p.name))]
    out = []
    for steps, path in sorted(found, reverse=True):
        vn = run_dir / f"rl_model_vecnormalize_{steps}_steps.pkl"
        out.append((path, vn if vn.exists() else None, steps))
    return out


def latest_checkpoint(run_dir) -> tuple[Path, Path | None, int] | None:
    """(model zip, vecnormalize pkl or None, steps) of the newest checkpoint, or None."""
    found = checkpoints(run_dir)
    return found[0] if found else None


class _Loader:
    """yaml.SafeLoader that also reads the Zoo's ``!!python/object/apply:collections.OrderedDict``
    (its config.yml and args.yml), and nothing else of python's tags."""

    _cls = None

    @classmethod
    def get(cls):
        if cls._cls is None:
            import yaml

            class Loader(yaml.SafeLoader):
                pass

            def ordered(loader, node):
                args = loader.construct_sequence(node, deep=True)
                return dict(args[0]) if args else {}

            Loader.add_constructor(
                "tag:yaml.org,2002:python/object/apply:collections.OrderedDict", ordered)
            cls._cls = Loader
        return cls._cls


def _read_yaml(path: Path) -> dict:
    import yaml

    try:
        data = yaml.load(path.read_text(), Loader=_Loader.get())  # noqa: S506 - safe subclass
    except yaml.YAMLError as e:
        raise RunError(f"{path}: corrupt ({str(e).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise RunError(f"{path}: corrupt (not a mapping)")
    return data


def params_dir(run_dir) -> Path:
    """The run's ``<env name>/`` folder (config.yml, args.yml, vecnormalize.pkl)."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise RunError(f"{run_dir}: run folder not found")
    name = run_dir.name.rsplit("_", 1)[0]
    found = [d for d in run_dir.iterdir() if d.is_dir() and (d / "config.yml").exists()]
    found.sort(key=lambda d: d.name != name)
    if not found:
        raise RunError(f"{run_dir}: not a run folder ({name}/config.yml missing; RL Zoo / "
                       "train.py layout)")
    return found[0]


def read_config(run_dir) -> dict:
    """What a run was trained with, from a train.py or an ``rl_zoo3.train`` run folder:
    algo, env_id, format, seed, hyperparams (config.yml), env_config, normalize, residual
    (base, params, scale of its ResidualWrapper, or None), n_timesteps."""
    run_dir = Path(run_dir)
    pdir = params_dir(run_dir)
    hp = _read_yaml(pdir / "config.yml")
    args = _read_yaml(pdir / "args.yml") if (pdir / "args.yml").exists() else {}
    try:
        env_id = resolve_env_id(args.get("env") or pdir.name)
    except ValueError as e:
        raise RunError(f"{pdir}: {e}") from None
    algo = str(args.get("algo") or run_dir.parent.name).lower()
    env_kwargs = args.get("env_kwargs") or hp.get("env_kwargs") or {}
    env_config = dict(env_kwargs.get("config") or {})
    fmt = format_of(env_id)
    residual = None
    for name, kw in entries(hp.get("env_wrapper")):
        if name == RESIDUAL:
            scale = kw.get("scale", 0.2)
            if "params" in kw:
                residual = {"base": kw.get("base", "strong"), "params": dict(kw["params"]),
                            "scale": [float(x) for x in scale_vector(scale)]}
            else:     # a Zoo run: the base as the cache has it now
                cfg = {k: v for k, v in env_config.items()
                       if k not in ("randomize", "randomize_ranges")}
                residual = residual_spec(kw.get("base", "strong"), scale, fmt, cfg)
    return {"algo": algo, "env_id": env_id, "format": fmt, "seed": int(args.get("seed") or 0),
            "hyperparams": hp, "env_config": env_config,
            "normalize": normalize_kwargs(hp.get("normalize")) is not None,
            "residual": residual, "n_timesteps": int(float(hp.get("n_timesteps", 0))),
            "args": args}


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
    """(model, VecNormalize or None, config) of a run; which: best, final, checkpoint (the
    newest), or a model path. A Zoo run has one vecnormalize.pkl (the final statistics).

    env_id: if given, the run must be for that env (same id and observation space).
    """
    run_dir = Path(run_dir)
    cfg = read_config(run_dir)
    if env_id is not None and resolve_env_id(env_id) != cfg["env_id"]:
        raise RunError(f"{run_dir}: trained on {cfg['env_id']}, asked for "
                       f"{resolve_env_id(env_id)}: incompatible run folder")
    pdir = params_dir(run_dir)
    final, best = run_dir / f"{env_folder_name(cfg['env_id'])}.zip", run_dir / "best_model.zip"
    vn_final, vn_best = pdir / "vecnormalize.pkl", pdir / "vecnormalize_best.pkl"
    if which == "best" and not best.exists():
        print(f"note: {run_dir}: no best_model.zip (the run ended before its first evaluation): "
              "using the final model", file=sys.stderr)
        which = "final"
    if which == "final" and not final.exists():
        if latest_checkpoint(run_dir) is None:
            raise RunError(f"{final}: model file not found (and no best model or checkpoint)")
        which = "checkpoint"
    if which == "best":
        mpath, vpath = best, vn_best if vn_best.exists() else vn_final
    elif which == "final":
        mpath, vpath = final, vn_final
    elif which == "checkpoint":
        ck = latest_checkpoint(run_dir)
        if ck is None:
            raise RunError(f"{run_dir}: no checkpoint (rl_model_<k>_steps.zip)")
        mpath, vpath = ck[0], ck[1] or vn_final
    else:
        mpath, vpath = Path(which), vn_final
    model = load_model(cfg["algo"], mpath, device=device)
    _check_spaces(model, mpath, cfg["format"])
    vecnorm = None
    if cfg["normalize"]:
        if vpath is None or not vpath.exists():
            raise RunError(f"{vpath}: VecNormalize statistics file not found (the run "
                           "normalised observations)")
        vecnorm = load_vecnormalize(vpath)
    return model, vecnorm, cfg


def obs_shape(fmt: str) -> tuple:
    """The observation shape of a format: 13 entries on the straight, 32 on a circuit."""
    return (N_OBS_CIRCUIT,) if get_format(fmt).circuit is not None else (N_OBS,)


def _check_spaces(model, path, fmt: str = "Sprint"):
    shape = getattr(model.observation_space, "shape", None)
    want = obs_shape(fmt)
    if shape != want:
        raise RunError(f"{path}: model observation space has shape {shape}, the {fmt} env's is "
                       f"{want}: incompatible run folder")
    if getattr(model.action_space, "shape", None) != (2,):
        raise RunError(f"{path}: model action space has shape {model.action_space.shape}, "
                       "this env's is (2,): incompatible run folder")


# --- training --------------------------------------------------------------------------------
def _eval_callback(run_dir, pdir, eval_env, venv, n_episodes, eval_freq, verbose):
    from stable_baselines3.common.callbacks import BaseCallback, EvalCallback

    class SaveVecNormalizeOnBest(BaseCallback):
        def _on_step(self):
            if hasattr(venv, "obs_rms"):
                venv.save(str(pdir / "vecnormalize_best.pkl"))
                venv.save(str(pdir / "vecnormalize.pkl"))    # as the Zoo does, for enjoy
            return True

    class LearnedEvalCallback(EvalCallback):
        """EvalCallback that starts once learning has: before an off-policy algorithm's
        learning_starts the policy is its initial one (in a residual run: the base driver
        itself), which must not become the run's "best model"."""

        def _on_step(self):
            if self.model.num_timesteps <= getattr(self.model, "learning_starts", 0):
                return True
            return super()._on_step()

    return LearnedEvalCallback(eval_env, n_eval_episodes=n_episodes, eval_freq=eval_freq,
                               log_path=str(run_dir), best_model_save_path=str(run_dir),
                               deterministic=True, verbose=verbose,
                               callback_on_new_best=SaveVecNormalizeOnBest())


def _progress_callback(total, ev, share=PROGRESS_SHARE, seconds=PROGRESS_SECONDS):
    from stable_baselines3.common.callbacks import BaseCallback

    class ProgressLog(BaseCallback):
        """A line on stdout every ``share`` of the run or ``seconds``: steps done / total,
        elapsed wall time, the last evaluation's return (SB3's progress bar needs a
        terminal, so under nohup or a pipe a training would print nothing for minutes)."""

        def _on_training_start(self):
            self.t0 = self.last = time.perf_counter()
            self.every = max(int(total * share), 1)
            self.next = (self.num_timesteps // self.every + 1) * self.every
            self.done = self.num_timesteps

        def _line(self, now):
            n = self.num_timesteps
            r, best = ev.last_mean_reward, ev.best_mean_reward
            evals = (f"last eval return {r:.5g} (best {best:.5g})" if np.isfinite(r) else
                     f"best eval return {best:.5g}" if np.isfinite(best) else "no evaluation yet")
            print(f"train: {n}/{total} steps ({100 * n / max(total, 1):.0f} %), "
                  f"{now - self.t0:.0f} s, {evals}", flush=True)
            self.last, self.done = now, n
            self.next = (n // self.every + 1) * self.every

        def _on_step(self):
            now = time.perf_counter()
            if self.num_timesteps >= self.next or now - self.last >= seconds:
                self._line(now)
            return True

        def _on_training_end(self):
            if self.num_timesteps != self.done:
                self._line(time.perf_counter())

    return ProgressLog()


def _restore_evaluations(ev, run_dir, steps) -> None:
    """A resumed run keeps its evaluation history (up to the checkpoint it continues from)
    and its best model: only a better evaluation replaces best_model.zip."""
    path = Path(run_dir) / "evaluations.npz"
    if not path.exists():
        return
    try:
        d = np.load(path)
        ts, res, lens = d["timesteps"], d["results"], d["ep_lengths"]
    except Exception as e:   # noqa: BLE001 - a torn file: start a new history, say so
        print(f"resume: {path}: unreadable ({e}); the evaluation history starts anew",
              file=sys.stderr)
        return
    if len(ts) == 0:
        return
    # the best model on disk may come from after the checkpoint: its score stays the bar
    ev.best_mean_reward = float(np.max(np.mean(res, axis=1)))
    keep = ts <= steps
    ev.evaluations_timesteps = [int(t) for t in ts[keep]]
    ev.evaluations_results = [list(r) for r in res[keep]]
    ev.evaluations_length = [list(n) for n in lens[keep]]


def _resume_model(algo, run_dir, venv, normalize, device):
    """(model, its VecNormalize venv, steps) from the newest checkpoint that loads; a corrupt
    newest checkpoint (say, torn by a crash while it was written) falls back to the one
    before, with a message naming it."""
    from stable_baselines3.common.vec_env import VecNormalize

    tried = []
    for mpath, vpath, steps in checkpoints(run_dir):
        try:
            env = venv
            if normalize:
                if vpath is None:
                    raise RunError(f"{mpath}: no VecNormalize checkpoint beside it")
                load_vecnormalize(vpath)        # names the file if it is corrupt
                env = VecNormalize.load(str(vpath), venv)
                env.training = True
            with zipfile.ZipFile(mpath) as z:
                if z.testzip() is not None:
                    raise RunError(f"{mpath}: corrupt model file (CRC error)")
            model = load_model(algo, mpath, device=device, env=env)
        except (RunError, zipfile.BadZipFile, OSError) as e:
            print(f"resume: {e}; trying the checkpoint before it", file=sys.stderr)
            tried.append(mpath.name)
            continue
        buf = run_dir / f"rl_model_replay_buffer_{steps}_steps.pkl"
        if hasattr(model, "load_replay_buffer") and buf.exists():
            model.load_replay_buffer(str(buf))
        return model, env, steps
    if tried:
        raise RunError(f"{run_dir}: no loadable checkpoint (corrupt: {', '.join(tried)})")
    raise RunError(f"--resume: no checkpoint in {run_dir} (train without --resume first)")


def _write_run_files(run_dir, pdir, algo, env_id, seed, hp, eval_settings, command):
    import yaml

    pdir.mkdir(exist_ok=True)
    (pdir / "config.yml").write_text(yaml.safe_dump(_plain(hp), sort_keys=True))
    args = {"algo": algo, "env": env_id, "seed": int(seed), "env_kwargs": None,
            "gym_packages": ["mvm_env"], "trained_by": "agents.rl.experiment",
            "created": time.strftime("%Y-%m-%dT%H:%M:%S"), **eval_settings}
    (pdir / "args.yml").write_text(yaml.safe_dump(_plain(args), sort_keys=True))


def train(algo="ppo", env_id="mvm_env/Sprint-v3", *, out="logs", timesteps=None, seed=0,
          n_envs=None, overrides=None, config=None, car_path=None, resume=False,
          eval_freq=None, eval_episodes=1, save_freq=None, progress_bar=None, verbose=0,
          device="cpu", command=None, hyperparams_dir=None, torch_threads=1) -> Path:
    """Train one model; returns the run folder. resume: continue the latest run's newest
    (loadable) checkpoint, with its hyperparameters, seed, eval settings and history.

    config: env config overrides (into env_kwargs.config of the run's config.yml).
    eval_freq / save_freq: env steps between evaluations / checkpoints (default 1/20 and
    1/10 of n_timesteps); eval_episodes: deterministic races per evaluation.
    """
    import torch

    algo = algo.lower()
    cls = _algo_class(algo)
    env_id = resolve_env_id(env_id)
    torch.set_num_threads(max(1, int(torch_threads)))
    lock = None
    if resume:
        run_dir = latest_run_dir(out, algo, env_id)
        if run_dir is None:
            raise RunError(f"--resume: no checkpoint under {Path(out) / algo} for {env_id} "
                           "(train without --resume first)")
        lock = lock_run(run_dir)
    try:
        if resume:
            saved = read_config(run_dir)
            hp, seed, args = dict(saved["hyperparams"]), saved["seed"], saved["args"]
            if timesteps is not None:
                hp["n_timesteps"] = int(timesteps)
            settings = {k: args[k] for k in ("eval_freq", "eval_episodes", "save_freq")
                        if k in args}
        else:
            hp = load_hyperparams(algo, env_id, overrides, hyperparams_dir)
            if timesteps is not None:
                hp = shorter_learning_start(hp, int(timesteps), overrides)
                hp["n_timesteps"] = int(timesteps)
            if n_envs is not None:
                hp["n_envs"] = int(n_envs)
            config = dict(config or {})
            if car_path is not None:
                config["car"] = str(car_path)
            if config:
                kw = dict(hp.get("env_kwargs") or {})
                kw["config"] = {**dict(kw.get("config") or {}), **config}
                hp["env_kwargs"] = kw
            hp = pin_residual(env_id, hp)
            n_t = int(float(hp.get("n_timesteps", 100_000)))
            settings = {"eval_freq": int(eval_freq or max(n_t // 20, 2000)),
                        "eval_episodes": int(eval_episodes),
                        "save_freq": int(save_freq or max(n_t // 10, 5000))}
            run_dir = new_run_dir(out, algo, env_id)
            lock = lock_run(run_dir)
            _write_run_files(run_dir, run_dir / env_folder_name(env_id), algo, env_id, seed,
                             hp, settings, command)
        return _train(cls, algo, env_id, run_dir, hp, seed, settings, resume, command,
                      progress_bar, verbose, device)
    finally:
        if lock is not None:
            lock.close()


def _train(cls, algo, env_id, run_dir, hp, seed, settings, resume, command, progress_bar,
           verbose, device) -> Path:
    pdir = run_dir / env_folder_name(env_id)
    with open(pdir / "command.txt", "a") as fh:
        fh.write((command or " ".join(shlex.quote(a) for a in sys.argv)) + "\n")
    zoo, kwargs = split_hyperparams(algo, hp)
    n_timesteps = int(float(zoo.get("n_timesteps", 100_000)))
    n = int(zoo.get("n_envs", 1))
    if algo == "ars" and n > 1:
        raise ValueError("ars with n_envs > 1 (AsyncEval workers): use python -m "
                         "rl_zoo3.train; train.py runs ARS with n_envs: 1")
    norm = normalize_kwargs(zoo.get("normalize"), kwargs.get("gamma"))
    wrapper = make_wrapper(zoo.get("env_wrapper"))
    env_kwargs = zoo.get("env_kwargs")
    venv = make_envs(env_id, n, seed=seed, normalize=None if resume else norm, training=True,
                     wrapper=wrapper, env_kwargs=env_kwargs, monitor_dir=run_dir,
                     resume=resume)
    eval_env = make_envs(env_id, 1, seed=seed + 10_000, normalize=norm, training=False,
                         wrapper=wrapper, env_kwargs=env_kwargs)
    steps = 0
    if resume:
        model, venv, steps = _resume_model(algo, run_dir, venv, norm is not None, device)
    else:
        model = cls(zoo.get("policy", "MlpPolicy"), venv, seed=seed, device=device,
                    verbose=verbose, tensorboard_log=str(run_dir / "tb"), **kwargs)
    from stable_baselines3.common.callbacks import CheckpointCallback

    ev = _eval_callback(run_dir, pdir, eval_env, venv, int(settings.get("eval_episodes", 1)),
                        max(int(settings.get("eval_freq", 10_000)) // n, 1), verbose)
    if resume:
        _restore_evaluations(ev, run_dir, steps)
    ck = CheckpointCallback(save_freq=max(int(settings.get("save_freq", 10_000)) // n, 1),
                            save_path=str(run_dir), name_prefix="rl_model",
                            save_vecnormalize=True, verbose=verbose)
    cbs = make_callbacks(zoo.get("callback")) + [ev, ck]
    if progress_bar is None:
        progress_bar = sys.stdout.isatty()
    if not progress_bar:               # piped, nohup, a log file: lines instead of the bar
        cbs.append(_progress_callback(n_timesteps, ev))
    remaining = max(n_timesteps - model.num_timesteps, 0) if resume else n_timesteps
    t0 = time.perf_counter()
    if remaining > 0:
        model.learn(total_timesteps=remaining, callback=cbs, progress_bar=progress_bar,
                    reset_num_timesteps=not resume, tb_log_name=algo.upper())
    wall = time.perf_counter() - t0
    model.save(str(run_dir / f"{env_folder_name(env_id)}.zip"))
    if norm is not None:
        venv.save(str(pdir / "vecnormalize.pkl"))
    with open(run_dir / "train_time.txt", "a") as fh:
        fh.write(f"{model.num_timesteps} {wall:.1f}\n")
    if not (run_dir / "best_model.zip").exists():
        print(f"note: {run_dir}: no evaluation ran in {model.num_timesteps} steps (every "
              f"{settings.get('eval_freq')} steps, after learning starts): no best_model.zip; "
              "evaluate.py uses the final model (rl_zoo3.enjoy: without --load-best)",
              flush=True)
    venv.close()
    eval_env.close()
    return run_dir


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
