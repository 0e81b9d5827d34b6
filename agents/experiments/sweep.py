"""Sweeps on Ray Tune: seeds x formats x algorithms x gear ratios x hyperparameters, one command.

    python -m agents sweep --seeds 0 1 2 --formats Sprint Eco --algos ppo ars --gears 5 8
    python -m agents sweep --algos ppo --hp n_steps=64,128 \
        --search learning_rate=loguniform:1e-5:1e-3 --samples 8   # Optuna per grid cell
    python -m agents sweep --matrix      # the results matrix (agents.experiments.results_matrix)
    python -m agents sweep --gear-sweep --formats Sprint --gears 3 4 5 6 7 8   # agents.design.gear
    python -m agents sweep ... --address auto    # on a running cluster (ray start)
    python -m agents sweep ... --serial          # the same trials without Ray
    python -m agents sweep ... --resume          # continue a killed sweep

The grid (every combination of --formats, --algos, --seeds, --gears and the --hp lists) is a
``tune.grid_search`` over its cells. With --search, Optuna (TPE, seeded with the cell's seed)
proposes --samples values of the searched keys per grid cell: one Tuner per cell, since Tune
mixes no grid_search into a searcher's space. Each trial is one process
(``python -m agents sweep-trial``, agents.experiments.sweep_trial) and writes train.py's run
folder; its score is the best model's return (a gear-sweep trial: the tuned strong
baseline's). Ray runs locally with --workers CPUs (all by default), or on the cluster at
--address; one CPU per trial. A trial killed mid-way is
retried (twice) and continues from its run's last checkpoint; --resume restores the Tuner of
a killed driver (finished trials are not run again, nor are they without --resume: a trial
whose folder has a result.json is only read back). The summary is printed and written to
``<out>/sweep.csv`` and ``<out>/sweep.json``.
"""

from __future__ import annotations

import csv
import itertools
import json
import logging
import math
import os
import sys
import tempfile
from pathlib import Path

from agents.design.gear import SWEEP_BUDGET
from agents.drivers.tuned import CIRCUIT_FORMATS, STRAIGHT_FORMATS
from agents.experiments.sweep_trial import (
    PROJECT_ROOT,
    SINGLE_THREAD_ENV,
    TrialError,
    load_result,
    run_trial,
    trial_key,
)
from agents.rl.experiment import parse_value
from mvm_env import CarParams

FORMATS = STRAIGHT_FORMATS
#: every format --formats accepts: the straight ones (the default) and the circuits
ALL_FORMATS = FORMATS + CIRCUIT_FORMATS
DISTRIBUTIONS = ("loguniform", "uniform", "int", "choice")
#: retries of a trial whose worker died (each continues from the run's last checkpoint)
MAX_FAILURES = 2


# --- the command line's grid and search space ------------------------------------------------
def _split(item: str, flag: str) -> tuple[str, str]:
    if "=" not in item:
        raise ValueError(f"{flag} {item!r}: must be key=value")
    k, v = item.split("=", 1)
    return k.strip(), v.strip()


def parse_hp_grid(items) -> dict:
    """['learning_rate=1e-4,3e-4', 'n_steps=64'] -> {key: [values]} (each a grid axis)."""
    out = {}
    for item in items or []:
        k, v = _split(item, "--hp")
        out[k] = [parse_value(x) for x in v.split(",") if x.strip()]
    return out


def parse_search(items) -> dict:
    """['learning_rate=loguniform:1e-5:1e-2', 'n_epochs=int:3:20', 'gamma=choice:0.99,0.999']
    -> {key: (distribution, args)}."""
    out = {}
    for item in items or []:
        k, v = _split(item, "--search")
        kind, _, rest = v.partition(":")
        if kind not in DISTRIBUTIONS:
            raise ValueError(f"--search {item!r}: distribution must be one of "
                             f"{', '.join(DISTRIBUTIONS)} (e.g. loguniform:1e-5:1e-2)")
        if kind == "choice":
            args = [parse_value(x) for x in rest.split(",") if x.strip()]
        else:
            args = [float(x) for x in rest.split(":")]
            if len(args) != 2 or not args[0] < args[1]:
                raise ValueError(f"--search {item!r}: needs lo:hi with lo < hi")
        out[k] = (kind, args)
    return out


def optuna_space(search: dict) -> dict:
    """Optuna distributions, named as OptunaSearch flattens the trial config ("hp/<key>")."""
    from optuna.distributions import CategoricalDistribution, FloatDistribution, IntDistribution

    space = {}
    for k, (kind, args) in search.items():
        if kind == "choice":
            space[f"hp/{k}"] = CategoricalDistribution(args)
        elif kind == "int":
            space[f"hp/{k}"] = IntDistribution(int(args[0]), int(args[1]))
        else:
            space[f"hp/{k}"] = FloatDistribution(args[0], args[1], log=kind == "loguniform")
    return space


def _unflatten(params: dict) -> dict:
    return {"hp": {k.split("/", 1)[1]: v for k, v in params.items()}}


def grid_specs(base: dict, formats, algos=(None,), seeds=(None,), gears=(None,),
               hp_grid=None) -> list[dict]:
    """Every cell of the grid as a trial spec, in a fixed order (format, algo, seed, gear, hp)."""
    hp_grid = hp_grid or {}
    keys = sorted(hp_grid)
    specs = []
    for fmt, algo, seed, gear, *vals in itertools.product(
            formats, algos, seeds, gears, *(hp_grid[k] for k in keys)):
        hp = {**(base.get("hp") or {}), **dict(zip(keys, vals))}
        spec = {**base, "format": fmt, "algo": algo, "seed": seed, "hp": hp,
                "gear": None if gear is None else float(gear)}
        specs.append(spec)
    return specs


def _with_hp(spec: dict, config: dict) -> dict:
    """A cell's spec with the searched values of a trial config merged into its hp."""
    return {**spec, "hp": {**spec["hp"], **(config.get("hp") or {})}}


def _error_row(spec: dict, message: str) -> dict:
    return {"key": trial_key(spec), "kind": spec["kind"], "format": spec["format"],
            "algo": spec.get("algo"), "seed": spec.get("seed"), "gear": spec.get("gear"),
            "hp": spec.get("hp") or {}, "score": math.nan, "status": f"error: {message}"}


# --- the serial path (the reference) -----------------------------------------------------------
def _serial_trial(spec: dict) -> dict:
    try:
        return run_trial(spec)
    except TrialError as e:
        print(e, file=sys.stderr)
        return _error_row(spec, str(e).splitlines()[0])


def run_serial(specs, search=None, samples=0) -> list[dict]:
    """The trials one after another in this process's children, no Ray.

    With a search, Optuna's ask/tell with the same sampler and space as OptunaSearch: with
    one trial at a time (Ray at --workers 1) both propose the same values.
    """
    if not search:
        return [_serial_trial(s) for s in specs]
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    space, rows = optuna_space(search), []
    for cell in specs:
        study = optuna.create_study(direction="maximize",
                                    sampler=optuna.samplers.TPESampler(seed=cell["seed"]))
        found = []
        for _ in range(samples):
            t = study.ask(fixed_distributions=space)
            row = _serial_trial(_with_hp(cell, _unflatten(t.params)))
            ok = math.isfinite(row["score"])
            study.tell(t, row["score"] if ok else None,
                       state=None if ok else optuna.trial.TrialState.FAIL)
            found.append(row)
        rows += best_first(found)
    return rows


# --- Ray ---------------------------------------------------------------------------------------
def init_ray(address=None, workers=None):
    """Local Ray with ``workers`` CPUs (a fresh private instance, never a stale one), or the
    cluster at ``address`` ("auto", "host:6379" or "ray://host:10001"). A Ray this process
    already runs is kept as it is (ray.shutdown() first for another size)."""
    os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")   # the old, quiet reporter: before tune
    import ray

    if ray.is_initialized():
        return ray
    env = dict(SINGLE_THREAD_ENV, RAY_CHDIR_TO_TRIAL_DIR="0")
    common = {"log_to_driver": False, "logging_level": logging.ERROR}
    if address:     # every node: mvm_env installed, the checkout on PYTHONPATH (docs/agents.md)
        ray.init(address=address, runtime_env={"env_vars": env}, **common)
    else:           # this checkout, on the workers' PYTHONPATH
        env["PYTHONPATH"] = os.pathsep.join(
            p for p in (str(PROJECT_ROOT), os.environ.get("PYTHONPATH")) if p)
        ray.init(address="local", num_cpus=int(workers or os.cpu_count() or 1),
                 include_dashboard=False, runtime_env={"env_vars": env}, **common)
    return ray


def _crash_once(spec: dict) -> None:
    """Tests: kill this worker once (marker file), as a node failure would."""
    marker = spec.get("crash_once")
    if marker and not os.path.exists(marker):
        Path(marker).write_text(str(os.getpid()))
        os._exit(1)


def ray_trainable(config: dict) -> None:
    """The Tune trainable: one trial; every complete SB3 checkpoint is reported as a Tune
    checkpoint (the run folder's step count: the run folder itself holds the state)."""
    from ray import tune

    spec = _with_hp(config["spec"], config)

    def progress(steps, run):
        with tempfile.TemporaryDirectory() as d:
            Path(d, "progress.json").write_text(json.dumps({"steps": steps, "run": str(run)}))
            tune.report({"score": math.nan, "steps": steps},
                        checkpoint=tune.Checkpoint.from_directory(d))
        _crash_once(spec)

    res = run_trial(spec, on_progress=progress)
    tune.report({k: v for k, v in res.items() if isinstance(v, (int, float, str, bool))})


def _trial_dirname(trial) -> str:
    """Tune's folder of a trial: its id and the trial folder's name (not the whole spec)."""
    return f"{trial.trial_id}_{trial_key(_with_hp(trial.config['spec'], trial.config))}"[:120]


def _fit(name, space, tune_config, storage, resume):
    from ray import tune

    trainable = tune.with_resources(ray_trainable, {"cpu": 1})
    path = os.path.join(storage, name)
    if resume and tune.Tuner.can_restore(path):
        tuner = tune.Tuner.restore(path, trainable=trainable, resume_errored=True)
    else:
        run_config = tune.RunConfig(
            name=name, storage_path=storage, verbose=0,
            failure_config=tune.FailureConfig(max_failures=MAX_FAILURES))
        tuner = tune.Tuner(trainable, param_space=space, tune_config=tune_config,
                           run_config=run_config)
    return tuner.fit()


def best_first(rows) -> list[dict]:
    """A search cell's rows by score, best first (failed ones last)."""
    return sorted(rows, key=lambda r: -r["score"] if math.isfinite(r["score"]) else math.inf)


def _rows_of(grid, specs_by_config) -> list[dict]:
    """The results read back from the trial folders (the truth, also after a restore)."""
    rows = []
    for r in grid:
        spec = specs_by_config(r.config)
        res = load_result(spec)
        rows.append(res if res is not None else _error_row(spec, str(r.error)[:200]))
    return rows


def run_ray(specs, search=None, samples=0, *, out, workers=None, address=None,
            resume=False) -> list[dict]:
    """The trials on Ray; the grid in one Tuner, or one Optuna Tuner per cell."""
    init_ray(address, workers)
    from ray import tune

    storage = str(Path(out) / "ray")
    limit = None if address else int(workers or os.cpu_count() or 1)
    if not search:
        cfg = tune.TuneConfig(max_concurrent_trials=limit, reuse_actors=True,
                              trial_dirname_creator=_trial_dirname)
        grid = _fit("grid", {"spec": tune.grid_search(list(specs))}, cfg, storage, resume)
        rows = {r["key"]: r for r in _rows_of(grid, lambda c: c["spec"])}
        return [rows.get(trial_key(s)) or _error_row(s, "no result") for s in specs]
    import optuna
    from ray.tune.search.optuna import OptunaSearch

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    rows = []
    for cell in specs:
        alg = OptunaSearch(space=optuna_space(search), metric="score", mode="max",
                           seed=cell["seed"])
        cfg = tune.TuneConfig(search_alg=alg, num_samples=samples, max_concurrent_trials=limit,
                              reuse_actors=True, trial_dirname_creator=_trial_dirname)
        grid = _fit(f"search_{trial_key(cell)}", {"spec": cell}, cfg, storage, resume)
        rows += best_first(_rows_of(grid, lambda c, cell=cell: _with_hp(cell, c)))
    return rows


def run(specs, search=None, samples=0, *, out, serial=False, workers=None, address=None,
        resume=False) -> list[dict]:
    if serial:
        return run_serial(specs, search, samples)
    return run_ray(specs, search, samples, out=out, workers=workers, address=address,
                   resume=resume)


# --- the summary -------------------------------------------------------------------------------
COLUMNS = ("format", "algo", "seed", "gear", "hp", "score", "time", "distance", "energy_Wh",
           "steps", "wall_s", "status")


def _cell(row, col) -> str:
    v = row.get(col)
    if col == "hp":
        return " ".join(f"{k}={v}" for k, v in sorted((v or {}).items()))
    if isinstance(v, float):
        return f"{v:.1f}" if col == "wall_s" else f"{v:.6g}" if col != "score" else f"{v:.6f}"
    return "" if v is None else str(v)


def summary_table(rows) -> str:
    cols = [c for c in COLUMNS if any(r.get(c) not in (None, {}, "") for r in rows)]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(_cell(r, c) for c in cols) + " |" for r in rows]
    return "\n".join(lines)


def write_summary(rows, out) -> dict:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"csv": out / "sweep.csv", "json": out / "sweep.json"}
    paths["json"].write_text(json.dumps(rows, indent=1, default=float))
    with open(paths["csv"], "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(COLUMNS + ("run_dir", "key"))
        for r in rows:
            w.writerow([_cell(r, c) if c == "hp" else r.get(c, "") for c in COLUMNS]
                       + [r.get("run_dir", ""), r.get("key", "")])
    return paths


# --- what agents.experiments.results_matrix and agents.design.gear run through ----------------
def rl_base(out, *, layout="sweep", timesteps=None, n_envs=None, save_freq=None,
            eval_episodes=1, hp=None, config=None) -> dict:
    return {"kind": "rl", "out": str(Path(out).resolve()), "layout": layout,
            "timesteps": timesteps, "n_envs": n_envs, "save_freq": save_freq,
            "eval_freq": None, "eval_episodes": eval_episodes, "hp": dict(hp or {}),
            "config": config, "car": None}


def matrix_trials(out, algos, formats, seeds, *, serial=False, workers=None, address=None,
                  resume=False, timesteps=None, n_envs=None) -> list[dict]:
    """The results matrix's trainings (agents.experiments.results_matrix's folders:
    <out>/seed<k>/<algo>/...)."""
    base = rl_base(out, layout="matrix", timesteps=timesteps, n_envs=n_envs)
    specs = grid_specs(base, formats, algos, seeds)
    return run(specs, out=out, serial=serial, workers=workers, address=address, resume=resume)


def gear_trials(fmt, ratios, out, *, params=None, budget=None, config=None,
                with_optimum=False, serial=False, workers=None, address=None,
                resume=False) -> list[dict]:
    """agents.design.gear's rows, each ratio a trial; a failed ratio is a row with a nan return."""
    out = Path(out).resolve()
    car = None
    if params is not None:
        if params != CarParams():
            out.mkdir(parents=True, exist_ok=True)
            params.to_toml(out / "base_car.toml")
            car = str(out / "base_car.toml")
    base = {"kind": "gear", "out": str(out), "layout": "sweep", "car": car,
            "budget": dict(budget or SWEEP_BUDGET), "config": config,
            "with_optimum": bool(with_optimum), "hp": {}}
    specs = grid_specs(base, [fmt], gears=list(ratios))
    rows = run(specs, out=out, serial=serial, workers=workers, address=address, resume=resume)
    return [r["row"] if "row" in r else
            {"i12": float(s["gear"]), "controller": r["status"], "return": math.nan,
             "time": math.nan, "distance": math.nan, "energy_Wh": math.nan, "finished": False,
             "params": {}} for s, r in zip(specs, rows)]
