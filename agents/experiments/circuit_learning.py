"""Learned circuit strategies in one command: train on random conditions, judge on held-out ones.

    python -m agents circuit-learning --format SilesiaLap                 # ARS, seeds 0 1 2
    python -m agents circuit-learning --format SilesiaStop --car car.toml --seeds 0 1 2 3
    python -m agents circuit-learning --format SilesiaLap --eval-only     # judge the runs there

Each training seed is one ``train.py`` run (``agents.rl.experiment.train``, the algorithm's
hyperparameter file: for ARS a residual on the plan tracker trained on random conditions,
``agents/hyperparams/ars.yml``); a seed whose finished run is already in --out is reused,
a half-trained one resumed. Then every run is evaluated on the held-out condition seeds
(``agents.evaluation.heldout``: G_c, NS_c, finish rate against the per-episode optimum) with the
rivals, and the runs' episodes are pooled into one row per algorithm (IQM and 95 % bootstrap
CI over seeds x episodes), which is what the targets of docs/circuit_metrics.md are judged on.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from agents.evaluation.heldout import (
    DEFAULT_RIVALS,
    evaluate,
    gap_c,
    ns_c,
    summarize,
    write_result,
)
from agents.optimal.episode import HELD_OUT_START
from agents.rl.experiment import (
    RESIDUAL,
    entries,
    env_folder_name,
    load_hyperparams,
    read_config,
    resolve_env_id,
    train,
)


def finished_runs(out, algo, env_id) -> dict:
    """{training seed: run folder} of the runs under out with a final model."""
    runs = {}
    root = Path(out) / algo
    for run in sorted(root.glob(f"{env_folder_name(env_id)}_*")):
        if (run / f"{env_folder_name(env_id)}.zip").exists():
            runs.setdefault(read_config(run)["seed"], run)
    return runs


def with_base(algo, env_id, base) -> dict:
    """Hyperparameter overrides that put the residual on ``base`` (a baseline name)."""
    hp = load_hyperparams(algo, env_id)
    wrappers = [{n: (dict(kw, base=base) if n == RESIDUAL else kw)}
                for n, kw in entries(hp.get("env_wrapper"))]
    if not any(RESIDUAL in w for w in wrappers):
        raise ValueError(f"--base {base}: the {algo} entry of {env_id} has no residual wrapper")
    return {"env_wrapper": wrappers}


def train_seeds(fmt, seeds, *, algo="ars", out="runs/circuit_rl", car=None, timesteps=None,
                base=None, log=print) -> dict:
    """Train (or reuse) one run per seed; {seed: run folder}. base: the residual's base
    instead of the hyperparameter file's (e.g. pulse_glide for the freewheel car)."""
    env_id = resolve_env_id(fmt)
    overrides = with_base(algo, env_id, base) if base else None
    done = finished_runs(out, algo, env_id)
    for s in seeds:
        if s in done:
            log(f"[{fmt}] seed {s}: reusing {done[s]}")
            continue
        t0 = time.perf_counter()
        run = train(algo, env_id, out=out, seed=s, car_path=car, timesteps=timesteps,
                    overrides=overrides,
                    command=f"python -m agents circuit-learning --format {fmt} --seeds {s}")
        log(f"[{fmt}] seed {s}: trained in {time.perf_counter() - t0:.0f} s -> {run}")
        done[s] = run
    return {s: done[s] for s in seeds}


def pooled_row(result: dict, names, label, reference=None) -> dict:
    """One row over several runs' episodes (seeds x held-out episodes), judged against the
    result's primary reference or ``reference`` (one of those it was judged against)."""
    ref = reference or result.get("reference", "steady")
    eps = result["episodes"]
    Js = np.array([e.get("J_star_Wh_by_reference", {}).get(ref, e["J_star_Wh"]) for e in eps])
    J_ac = np.array([e["adaptive_cruise"]["J_Wh"] for e in eps])
    J = np.concatenate([[e[name]["J_Wh"] for e in eps] for name in names])
    Js_all, Jac_all = np.tile(Js, len(names)), np.tile(J_ac, len(names))
    over = (J - Js_all) / Js_all
    fin = [e[name]["finished"] for name in names for e in eps]
    return {"policy": label, "episodes": len(fin), "finish_rate": float(np.mean(fin)),
            "G_c": summarize(gap_c(J, Js_all)),
            "NS_c": summarize(ns_c(J, Jac_all, Js_all, result["min_headroom"])),
            "overspend": summarize(over), "signed_gap_mean": float(np.nanmean(over)),
            "energy_Wh_mean": float("nan"), "runs": [str(n) for n in names]}


def judge(fmt, runs: dict, *, algo="ars", seeds=None, params=None, solve_missing=False,
          reference=("steady",), out="runs/circuit_rl") -> dict:
    """Every run ({seed: run folder}) on the held-out seeds (default: 20 from
    ``HELD_OUT_START``) with the rivals, the runs' episodes pooled into one row per algorithm
    at the top of each judged table; eval.json and table.md into <out>/eval/<fmt>."""
    seeds = list(seeds) if seeds else list(range(HELD_OUT_START, HELD_OUT_START + 20))
    res = evaluate(fmt, seeds, [str(r) for r in runs.values()], rivals=DEFAULT_RIVALS,
                   params=params, solve_missing=solve_missing, reference=tuple(reference))
    names = [Path(r).name for r in runs.values()]
    for ref, judged in res["judged"].items():
        judged["rows"].insert(0, pooled_row(res, names, f"{algo.upper()} ({len(runs)} seeds)",
                                            ref))
    write_result(res, Path(out) / "eval" / fmt)
    return res
