"""Learned circuit strategies: train on random conditions, judge on held-out ones."""

from __future__ import annotations

import argparse

from agents.cli import prog, tool
from agents.experiments.circuit_learning import finished_runs, judge, train_seeds
from agents.optimal.episode import HELD_OUT_START, parse_seeds
from agents.rl.experiment import resolve_env_id
from mvm_env.params import load_car


@tool("circuit-learning")
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog=prog("circuit-learning"), description=(
        "Learned circuit strategies in one command: train on random conditions (one run per "
        "seed; finished runs in --out are reused, half-trained ones resumed), then judge every "
        "run on the held-out condition seeds against the per-episode optimum, pooled over "
        "seeds (docs/circuit_metrics.md)."))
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
                    help="judged against: steady, gusts or both (as python -m agents heldout)")
    a = ap.parse_args(argv)

    params = load_car(a.car) if a.car else None
    env_id = resolve_env_id(a.format)
    if a.eval_only:
        runs = {s: r for s, r in finished_runs(a.out, a.algo, env_id).items() if s in a.seeds}
    else:
        runs = train_seeds(a.format, a.seeds, algo=a.algo, out=a.out, car=a.car,
                           timesteps=a.timesteps, base=a.base)
    if not runs:
        raise SystemExit(f"no finished {a.algo} runs for {env_id} under {a.out}")
    judge(a.format, runs, algo=a.algo, seeds=parse_seeds(a.eval_seeds) if a.eval_seeds else None,
          params=params, solve_missing=a.solve_missing,
          reference=[r for r in a.reference.split(",") if r], out=a.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
