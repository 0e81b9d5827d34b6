"""Learned circuit strategies in one command: train on random conditions, judge on held-out ones.

    python -m mvm_lab.circuit_rl --format SilesiaLap                 # ARS, seeds 0 1 2
    python -m mvm_lab.circuit_rl --format SilesiaStop --car car.toml --seeds 0 1 2 3
    python -m mvm_lab.circuit_rl --format SilesiaLap --eval-only     # judge the runs there

Each training seed is one ``train.py`` run (``mvm_lab.sb3_factory.train``, the algorithm's
hyperparameter file: for ARS a residual on the plan tracker trained on random conditions,
``mvm_lab/hyperparams/ars.yml``); a seed whose finished run is already in --out is reused,
a half-trained one resumed. Then every run is evaluated on the held-out condition seeds
(``mvm_lab.circuit_eval``: G_c, NS_c, finish rate against the per-episode optimum) with the
rivals, and the runs' episodes are pooled into one row per algorithm (IQM and 95 % bootstrap
CI over seeds x episodes), which is what the targets of docs/circuit_metrics.md are judged on.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from .circuit_eval import DEFAULT_RIVALS, evaluate, gap_c, ns_c, summarize, write_result
from .optimal.episode import HELD_OUT_START, parse_seeds


def finished_runs(out, algo, env_id) -> dict:
    """{training seed: run folder} of the runs under out with a final model."""
    from .sb3_factory import env_folder_name, read_config

    runs = {}
    root = Path(out) / algo
    for run in sorted(root.glob(f"{env_folder_name(env_id)}_*")):
        if (run / f"{env_folder_name(env_id)}.zip").exists():
            runs.setdefault(read_config(run)["seed"], run)
    return runs


def with_base(algo, env_id, base) -> dict:
    """Hyperparameter overrides that put the residual on ``base`` (a baseline name)."""
    from .sb3_factory import RESIDUAL, entries, load_hyperparams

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
    from .sb3_factory import resolve_env_id, train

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
                    command=f"python -m mvm_lab.circuit_rl --format {fmt} --seeds {s}")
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


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m mvm_lab.circuit_rl",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--format", default="SilesiaLap")
    ap.add_argument("--algo", default="ars")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="training seeds")
    ap.add_argument("--car", help="car TOML (e.g. the freewheel car); default: the default car")
    ap.add_argument("--timesteps", type=int, help="per run (default: the hyperparameter file)")
    ap.add_argument("--base", help="the residual's base driver instead of the file's "
                                   "(plan_tracker); e.g. pulse_glide for the freewheel car")
    ap.add_argument("--eval-seeds", help=f"held-out seeds, e.g. {HELD_OUT_START}-"
                                         f"{HELD_OUT_START + 19} (default: 20 from there)")
    ap.add_argument("--out", default="runs/circuit_rl")
    ap.add_argument("--eval-only", action="store_true", help="no training: judge the runs")
    ap.add_argument("--solve-missing", action="store_true",
                    help="solve per-episode optima missing from the cache")
    ap.add_argument("--reference", default="steady",
                    help="judged against: steady, gusts or both (as mvm_lab.circuit_eval)")
    a = ap.parse_args(argv)
    from .sb3_factory import resolve_env_id

    from mvm_env.params import load_car

    params = load_car(a.car) if a.car else None
    env_id = resolve_env_id(a.format)
    if a.eval_only:
        runs = {s: r for s, r in finished_runs(a.out, a.algo, env_id).items() if s in a.seeds}
    else:
        runs = train_seeds(a.format, a.seeds, algo=a.algo, out=a.out, car=a.car,
                           timesteps=a.timesteps, base=a.base)
    if not runs:
        raise SystemExit(f"no finished {a.algo} runs for {env_id} under {a.out}")
    seeds = (parse_seeds(a.eval_seeds) if a.eval_seeds else
             list(range(HELD_OUT_START, HELD_OUT_START + 20)))
    res = evaluate(a.format, seeds, [str(r) for r in runs.values()], rivals=DEFAULT_RIVALS,
                   params=params, solve_missing=a.solve_missing,
                   reference=tuple(r for r in a.reference.split(",") if r))
    names = [Path(r).name for r in runs.values()]
    for ref, judged in res["judged"].items():
        judged["rows"].insert(0, pooled_row(res, names, f"{a.algo.upper()} ({len(runs)} seeds)",
                                            ref))
    write_result(res, Path(a.out) / "eval" / a.format)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
