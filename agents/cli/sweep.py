"""Sweeps on Ray Tune: seeds x formats x algorithms x gears x hyperparameters."""

from __future__ import annotations

import argparse
import functools
import math
import sys
import time
from pathlib import Path

from agents.cli import error_text, prog, tool
from agents.design.gear import gear_sweep
from agents.experiments import results_matrix as matrix
from agents.experiments import sweep
from agents.experiments.sweep import (
    ALL_FORMATS,
    FORMATS,
    gear_trials,
    grid_specs,
    matrix_trials,
    parse_hp_grid,
    parse_search,
    rl_base,
    run,
    summary_table,
    write_summary,
)
from agents.experiments.sweep_trial import TrialError


def build_parser():
    doc = sweep.__doc__
    ap = argparse.ArgumentParser(prog=prog("sweep"), description=doc.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=doc.split("\n\n", 1)[1])
    ap.add_argument("--seeds", nargs="+", type=int, default=None, help="default 0")
    ap.add_argument("--formats", nargs="+", default=None, choices=ALL_FORMATS,
                    help="default Sprint")
    ap.add_argument("--algos", nargs="+", default=None, help="default ars")
    ap.add_argument("--gears", nargs="+", type=float, default=None,
                    help="gear ratios i12 (default: the default car's)")
    ap.add_argument("--hp", nargs="+", default=[], metavar="KEY=V1,V2",
                    help="hyperparameter grid axes (overrides of agents/hyperparams)")
    ap.add_argument("--search", nargs="+", default=[], metavar="KEY=DIST:ARGS",
                    help="searched by Optuna: loguniform:lo:hi, uniform:lo:hi, int:lo:hi, "
                         "choice:a,b,c")
    ap.add_argument("--samples", type=int, default=8, help="Optuna trials per grid cell")
    ap.add_argument("--timesteps", type=int, default=None, help="env steps (YAML default)")
    ap.add_argument("--n-envs", type=int, default=None, help="parallel cars (YAML default)")
    ap.add_argument("--save-freq", type=int, default=None,
                    help="env steps between checkpoints (train's default: 1/10 of the budget)")
    ap.add_argument("--eval-episodes", type=int, default=1, help="races of the score")
    ap.add_argument("--out", default=None,
                    help="output folder (logs/sweep; --matrix logs/matrix; --gear-sweep "
                         "logs/gear); on a cluster a path every node shares")
    ap.add_argument("--address", default=None,
                    help="Ray cluster: auto, <head>:6379 or ray://<head>:10001 (default: local)")
    ap.add_argument("--workers", type=int, default=None, help="local CPUs (default: all)")
    ap.add_argument("--resume", action="store_true", help="restore the Tuner of a killed sweep")
    ap.add_argument("--serial", action="store_true", help="the same trials without Ray")
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--matrix", action="store_true",
                      help="the results matrix (python -m agents matrix's grid and tables)")
    mode.add_argument("--gear-sweep", action="store_true",
                      help="the gear sweep (python -m agents gear): per format, each gear "
                           "ratio a trial")
    ap.add_argument("--with-optimum", action="store_true",
                    help="--gear-sweep: also solve the optimum per ratio (slow)")
    return ap


def executor(a) -> dict:
    return {"serial": a.serial, "workers": a.workers, "address": a.address,
            "resume": a.resume}


def main_matrix(a) -> int:
    out = Path(a.out or "logs/matrix").resolve()
    algos, formats = a.algos or ["ppo", "sac", "ars"], a.formats or list(FORMATS)
    seeds = a.seeds if a.seeds is not None else [0, 1, 2]
    rows = matrix_trials(out, algos, formats, seeds, timesteps=a.timesteps, n_envs=a.n_envs,
                         **executor(a))
    report(rows, out)
    text = matrix.tables(out, algos, formats, seeds)
    (out / "results.md").write_text(text)
    print(text)
    return 0 if all(r["status"] == "ok" for r in rows) else 1


def main_gear(a) -> int:
    out = Path(a.out or "logs/gear").resolve()
    ratios = a.gears or [3, 4, 5, 6, 7, 8, 9, 10]
    ok = True
    for fmt in a.formats or ["Sprint"]:
        res = gear_sweep(fmt, ratios=ratios, out_dir=out / fmt, with_optimum=a.with_optimum,
                         trials=functools.partial(gear_trials, **executor(a)))
        ok &= all(math.isfinite(r["return"]) for r in res["rows"])
        print(res["table"], f"\nbest i12 = {res['best_i12']:g}; files in {out / fmt}\n")
    return 0 if ok else 1


def report(rows, out) -> None:
    paths = write_summary(rows, out)
    print(summary_table(rows))
    bad = [r for r in rows if r.get("status") != "ok"]
    print(f"\n{len(rows)} trials, {len(bad)} failed; {paths['csv']}, {paths['json']}")


@tool("sweep")
def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    try:
        if a.matrix:
            return main_matrix(a)
        if a.gear_sweep:
            return main_gear(a)
        out = Path(a.out or "logs/sweep").resolve()
        base = rl_base(out, timesteps=a.timesteps, n_envs=a.n_envs, save_freq=a.save_freq,
                       eval_episodes=a.eval_episodes)
        search = parse_search(a.search)
        specs = grid_specs(base, a.formats or ["Sprint"], a.algos or ["ars"],
                           a.seeds if a.seeds is not None else [0], a.gears or [None],
                           parse_hp_grid(a.hp))
        t0 = time.perf_counter()
        rows = run(specs, search, a.samples if search else 0, out=out, **executor(a))
        report(rows, out)
        print(f"wall time {time.perf_counter() - t0:.0f} s")
        return 0 if all(r.get("status") == "ok" for r in rows) else 1
    except (ValueError, TrialError, ImportError) as e:
        print(f"{prog('sweep')}: error: {error_text(e)}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
