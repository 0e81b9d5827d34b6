"""One trial of a sweep (agents.experiments.sweep): a spec dict in, a run folder and result.json
out.

A trial runs in its own Python process, ``python -m agents sweep-trial <trial>/spec.json``
(``run_spec_file``), both on Ray and on the serial path: the same command with the same
environment (one thread per BLAS / OpenMP / numba pool, torch's set by train()), so a trial's
result depends on its spec only, not on the executor or on what ran before it in the same
worker. The parent (``run_trial``) watches the run folder for SB3 checkpoints and reports
them; the child dies with it (Linux: PR_SET_PDEATHSIG), so a killed Ray worker leaves no
training behind that would hold the run's lock.

Kinds (spec["kind"]):

* ``rl``: agents.rl.experiment.train() of (algo, format, seed) with hp overrides, on the
  default car or the car with gear ratio spec["gear"]; then the best model drives
  spec["eval_episodes"] races (seeds 0, 1, ...) and its mean return is the score. The run
  folder is train.py's: ``<root>/<algo>/mvm_env-<Format>-v3_<n>/``. A finished run is only
  evaluated, one with a checkpoint continues from it (train(resume=True)), one that died
  before its first checkpoint starts again: the run folder, not Ray, holds the progress.
* ``gear``: agents.design.gear.gear_row: the tuned strong baseline (and optionally the optimum) for
  the car with i12 = spec["gear"]; the score is its return.

Files: ``<out>/trials/<key>/`` holds spec.json, result.json, trial.log (the child's output)
and cache/ (baseline tunings of this trial's car: trials never write a shared cache file).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from agents.cache import write_json
from agents.design.gear import SWEEP_BUDGET, gear_row
from agents.drivers.rollout import rollout
from agents.registry import load_sb3_policy, run_env_config
from agents.rl.experiment import (
    checkpoints,
    env_folder_name,
    latest_checkpoint,
    latest_run_dir,
    read_config,
    resolve_env_id,
    train,
)
from mvm_env import CarParams

#: one thread per pool in every trial process: trials share the CPUs with each other, and
#: thread counts would otherwise make bits differ between executors
SINGLE_THREAD_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
                     "OPENBLAS_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}
#: the checkout: the trial's process imports agents from it (agents is not installed)
PROJECT_ROOT = Path(__file__).resolve().parents[2]
#: spec keys that do not change what a trial computes (not compared on reuse)
NOT_IDENTITY = ("crash_once",)


class TrialError(RuntimeError):
    """A trial's process failed; the message names its log."""


# --- names and folders -----------------------------------------------------------------------
def _short(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return "".join(c if c.isalnum() or c in ".-" else "-" for c in str(v))[:24]


def trial_key(spec: dict) -> str:
    """A readable, unique folder name: format, algo, seed, gear, hp (+ a hash of the hp)."""
    parts = [spec["format"]]
    if spec["kind"] == "rl":
        parts += [spec["algo"], f"seed{spec['seed']}"]
    if spec.get("gear") is not None:
        parts.append(f"i12={float(spec['gear']):g}")
    hp = spec.get("hp") or {}
    if hp:
        parts += [f"{k}={_short(v)}" for k, v in sorted(hp.items())]
        # the readable part rounds floats: the hash keeps searched values apart
        blob = json.dumps(hp, sort_keys=True, default=str).encode()
        parts.append(hashlib.sha1(blob).hexdigest()[:8])
    return "_".join(parts)


def trial_dir(spec: dict) -> Path:
    return Path(spec["out"]) / "trials" / trial_key(spec)


def run_root(spec: dict) -> Path:
    """train()'s out: the trial folder, or <out>/seed<k> in agents.experiments.results_matrix's
    layout."""
    if spec.get("layout") == "matrix":
        return Path(spec["out"]) / f"seed{spec['seed']}"
    return trial_dir(spec)


def identity(spec: dict) -> dict:
    return {k: v for k, v in spec.items() if k not in NOT_IDENTITY}


def load_result(spec: dict) -> dict | None:
    p = trial_dir(spec) / "result.json"
    return json.loads(p.read_text()) if p.exists() else None


def _write_json(path: Path, data) -> None:
    write_json(path, data, indent=1, sort_keys=True, default=float)   # atomic: never torn


def _prepare(spec: dict) -> Path:
    """The trial folder with spec.json; a folder made for another spec is an error."""
    tdir = trial_dir(spec)
    tdir.mkdir(parents=True, exist_ok=True)
    path = tdir / "spec.json"
    if path.exists():
        old = identity(json.loads(path.read_text()))
        new = json.loads(json.dumps(identity(spec), default=float))
        if old != new:
            diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
            raise TrialError(f"{tdir}: made by a sweep with other settings ({', '.join(diff)}"
                             "); use another --out or delete the folder")
    else:
        _write_json(path, spec)
    return tdir


# --- the parent side ---------------------------------------------------------------------------
def child_env(spec: dict) -> dict:
    env = dict(os.environ, **SINGLE_THREAD_ENV)
    # the package of this process, also where it is not installed (a checkout)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(PROJECT_ROOT),
                                                    os.environ.get("PYTHONPATH")) if p)
    env["MVM_BASELINE_CACHE"] = str(trial_dir(spec) / "cache")
    env["MVM_SWEEP_PARENT"] = str(os.getpid())
    return env


def _env_id(fmt: str) -> str:
    return resolve_env_id(fmt)


def _complete_checkpoint(spec: dict, seen: dict):
    """(steps, run folder) of the newest checkpoint that is fully written, or None.

    The newest is taken as complete once its size held for one poll and, for a normalised
    run, its VecNormalize statistics (written after the model) exist. Any older one is
    complete: the callback writes a checkpoint whole before it starts the next. (Waiting for
    the newest alone never reported anything while checkpoints came as fast as the polls.)
    """
    if spec["kind"] != "rl":
        return None

    run = latest_run_dir(run_root(spec), spec["algo"], _env_id(spec["format"]))
    if run is None:
        return None
    found = checkpoints(run)
    if not found:
        return None
    model, vecnorm, steps = found[0]
    try:
        sizes = (model.stat().st_size, vecnorm.stat().st_size if vecnorm else None)
    except FileNotFoundError:
        sizes = None
    stable = sizes is not None and seen.get(model) == sizes
    seen[model] = sizes
    if stable and not (vecnorm is None and _normalized(run)):
        return steps, run
    return (found[1][2], run) if len(found) > 1 else None


def _normalized(run: Path) -> bool:
    try:
        return bool(read_config(run).get("normalize"))
    except Exception:   # noqa: BLE001 - config not written yet: wait for the next poll
        return True


def run_trial(spec: dict, on_progress=None, poll: float = 0.5) -> dict:
    """Run one trial (or take its result.json); on_progress(steps, run_dir) per checkpoint."""
    tdir = _prepare(spec)
    done = load_result(spec)
    if done is not None:
        return done
    cmd = [sys.executable, "-m", "agents", "sweep-trial", str(tdir / "spec.json")]
    seen, last = {}, -1
    with open(tdir / "trial.log", "a") as log:
        log.write(f"--- {time.strftime('%Y-%m-%d %H:%M:%S')} start (pid {os.getpid()})\n")
        log.flush()
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=tdir,
                                env=child_env(spec))
        try:
            while proc.poll() is None:
                time.sleep(poll)
                ck = _complete_checkpoint(spec, seen) if on_progress else None
                if ck is not None and ck[0] > last:
                    last = ck[0]
                    on_progress(*ck)
        finally:
            if proc.poll() is None:       # interrupted: do not leave the training behind
                proc.kill()
                proc.wait()
    result = load_result(spec)
    if proc.returncode != 0 or result is None:
        tail = (tdir / "trial.log").read_text().strip().splitlines()[-5:]
        raise TrialError(f"trial {tdir.name}: exit {proc.returncode} (log {tdir / 'trial.log'}"
                         "):\n  " + "\n  ".join(tail))
    return result


# --- the child side ----------------------------------------------------------------------------
def die_with_parent() -> None:
    """SIGKILL this process when its parent dies (Linux), so no orphan keeps training."""
    parent = int(os.environ.get("MVM_SWEEP_PARENT", "0") or 0)
    if sys.platform.startswith("linux"):
        import ctypes
        import signal

        ctypes.CDLL(None).prctl(1, int(signal.SIGKILL))   # 1 = PR_SET_PDEATHSIG
    if parent and os.getppid() != parent:                 # the parent died before prctl
        os._exit(1)


def _car_toml(spec: dict, tdir: Path):
    """A TOML of the trial's car (the base car with i12 = gear), or the base car's path."""
    if spec.get("gear") is None:
        return spec.get("car")

    base = CarParams.from_toml(spec["car"]) if spec.get("car") else CarParams()
    path = tdir / "car.toml"
    base.replace(i12=float(spec["gear"])).to_toml(path)
    return str(path)


def _train(spec: dict, tdir: Path) -> tuple[Path, int | None]:
    """Train (fresh, resumed or not at all); returns (run folder, steps resumed from: 0 for a
    fresh run, None for a run that had finished before)."""
    env_id = _env_id(spec["format"])
    root, algo = run_root(spec), spec["algo"]
    run = latest_run_dir(root, algo, env_id)
    if run is not None and (run / f"{env_folder_name(env_id)}.zip").exists():
        return run, None                                # finished earlier: evaluate only
    resume = run is not None and latest_checkpoint(run) is not None
    if run is not None and not resume:                  # died before its first checkpoint
        shutil.rmtree(run)
    start = latest_checkpoint(run)[2] if resume else 0
    print(f"train {algo} {env_id} seed {spec['seed']}: "
          + (f"resume from step {start}" if resume else "fresh"), flush=True)
    run = train(algo, env_id, out=str(root), timesteps=spec.get("timesteps"),
                seed=int(spec["seed"]), n_envs=spec.get("n_envs"),
                overrides=dict(spec.get("hp") or {}), config=spec.get("config"),
                car_path=_car_toml(spec, tdir), resume=resume,
                eval_freq=spec.get("eval_freq"), save_freq=spec.get("save_freq"),
                command=f"python -m agents sweep-trial {tdir / 'spec.json'}")
    return Path(run), start


def _score_run(run: Path, fmt: str, episodes: int) -> dict:
    """The best model's mean return over races with seeds 0..episodes-1, and its race."""
    import numpy as np

    pol = load_sb3_policy(run, which="best", fmt=fmt)
    cfg = dict(run_env_config(run), format=fmt)
    r = rollout(pol, cfg, seeds=list(range(episodes)))
    race = {k: float(np.mean(np.asarray(v, dtype=float))) for k, v in r["race"].items()}
    return {"score": float(np.mean(r["return"])), **race}


def _trained_steps(run: Path) -> int:
    p = run / "train_time.txt"
    lines = [ln.split() for ln in p.read_text().splitlines() if ln.strip()] if p.exists() else []
    return int(lines[-1][0]) if lines else 0


def rl_result(spec: dict, tdir: Path) -> dict:
    run, start = _train(spec, tdir)
    res = _score_run(run, spec["format"], int(spec.get("eval_episodes") or 1))
    return {**res, "steps": _trained_steps(run), "resumed_from": start, "run_dir": str(run)}


def gear_result(spec: dict, tdir: Path) -> dict:
    budget = dict(spec.get("budget") or SWEEP_BUDGET)
    if "grid" in budget:
        budget["grid"] = tuple(budget["grid"])          # JSON made it a list
    car = CarParams.from_toml(spec["car"]) if spec.get("car") else CarParams()
    row = gear_row(spec["format"], car, float(spec["gear"]), cache_dir=tdir / "cache",
                   budget=budget, config=spec.get("config"),
                   with_optimum=bool(spec.get("with_optimum")))
    return {"score": float(row["return"]), "row": row}


def run_spec_file(path) -> dict:
    """The child's work: the trial of ``path`` (its spec.json), result.json written beside it
    (atomically); returns the result."""
    path = Path(path)
    spec = json.loads(path.read_text())
    t0, c0 = time.perf_counter(), time.process_time()
    res = (rl_result if spec["kind"] == "rl" else gear_result)(spec, path.parent)
    res.update({"key": trial_key(spec), "kind": spec["kind"], "format": spec["format"],
                "algo": spec.get("algo"), "seed": spec.get("seed"), "gear": spec.get("gear"),
                "hp": spec.get("hp") or {}, "wall_s": time.perf_counter() - t0,
                "cpu_s": time.process_time() - c0, "status": "ok"})
    if not math.isfinite(res["score"]):
        res["status"] = "non-finite score"
    _write_json(path.parent / "result.json", res)
    return res
