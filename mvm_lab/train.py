"""Train an SB3 agent on a race format, then evaluate it against the baselines and the optimum.

    python train.py                                   # ARS on Sprint, default car (a few min)
    python train.py --algo ppo                        # PPO (or sac, td3, tqc)
    python train.py --format Eco --algo sac --seed 1 --timesteps 300000
    python train.py --format SilesiaLap               # ARS, residual on the strong circuit base
    python train.py --hyperparams learning_rate=1e-4 n_steps=512 --n-envs 16
    python train.py --car mycar.toml --out logs
    python train.py --resume                          # continue the latest run's checkpoint

Hyperparameters: mvm_lab/hyperparams/<algo>.yml, RL Baselines3 Zoo files (python -m
rl_zoo3.train takes them unmodified). Run folders: <out>/<algo>/mvm_env-<Format>-v3_<n>/, the
Zoo's layout (rl_zoo3.enjoy loads them; see mvm_lab.sb3_factory). --resume keeps the best
model and the evaluation history, falls back from a corrupt newest checkpoint, and refuses a
folder that another training is writing (train.lock).
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time


def build_parser():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("--env", "--format", dest="env", default="mvm_env/Sprint-v3",
                    help="env id or format: Sprint, TimeTrial, EnergyBudget, Eco, SilesiaLap, "
                         "SilesiaStop, SilesiaRace")
    ap.add_argument("--algo", default="ars",
                    help="ars (default), ppo, sac, td3 or tqc (ars, tqc: sb3-contrib)")
    ap.add_argument("--timesteps", type=int, default=None, help="total env steps (YAML default)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--n-envs", type=int, default=None, help="parallel cars (YAML default)")
    ap.add_argument("--hyperparams", nargs="+", default=[], metavar="KEY=VALUE",
                    help="overrides of mvm_lab/hyperparams/<algo>.yml")
    ap.add_argument("--car", default=None,
                    help="car parameter TOML or a shipped car: default, freewheel "
                         "(mvm_env/data/cars; default: the default car)")
    ap.add_argument("--out", default="logs", help="root of the run folders")
    ap.add_argument("--resume", action="store_true",
                    help="continue the latest run of this algo/env from its last checkpoint")
    ap.add_argument("--eval-freq", type=int, default=None,
                    help="env steps between evaluations (default n_timesteps / 20)")
    ap.add_argument("--eval-episodes", type=int, default=1,
                    help="deterministic races per evaluation (default 1)")
    ap.add_argument("--save-freq", type=int, default=None,
                    help="env steps between checkpoints (default n_timesteps / 10)")
    ap.add_argument("--no-eval", action="store_true", help="skip the comparison table")
    ap.add_argument("--progress-bar", action="store_true", help="SB3's progress bar")
    ap.add_argument("--verbose", type=int, default=0)
    return ap


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    from mvm_lab.sb3_factory import (CLI_ERRORS, format_of, parse_overrides, resolve_env_id,
                                    train)

    try:
        env_id = resolve_env_id(a.env)
        overrides = parse_overrides(a.hyperparams)
        params = None
        if a.car:
            from mvm_env.params import load_car

            params = load_car(a.car)   # validates the file (or name) now, not mid-training
        cmd = "python train.py " + " ".join(shlex.quote(x) for x in (argv or sys.argv[1:]))
        t0 = time.perf_counter()
        run = train(a.algo, env_id, out=a.out, timesteps=a.timesteps, seed=a.seed,
                    n_envs=a.n_envs, overrides=overrides, car_path=a.car, resume=a.resume,
                    eval_freq=a.eval_freq, eval_episodes=a.eval_episodes,
                    save_freq=a.save_freq, progress_bar=a.progress_bar or None,
                    verbose=a.verbose, command=cmd)
        wall = time.perf_counter() - t0
        print(f"trained {a.algo.upper()} on {env_id} in {wall:.0f} s -> {run}", flush=True)
        if a.no_eval:
            return 0
        from mvm_lab.evaluation import evaluate_specs, format_table, save_results
        from mvm_lab.registry import optimum_available, run_env_config

        fmt = format_of(env_id)
        from mvm_lab.baselines import is_circuit

        if is_circuit(fmt):    # the constant voltage, the adaptive cruise (NS_c's 0), the best
            specs = ["constant", "adaptive_cruise", "strong"]
        else:
            specs = ["idle"] + (["full", "strong"] if fmt == "Sprint" else
                                ["constant", "strong"])
        if optimum_available(fmt, params):
            specs.append("optimal")
        cfg = {k: v for k, v in run_env_config(run).items() if k != "car"}
        res = evaluate_specs(specs + [str(run)], fmt, cfg, params=params)
        save_results(res, run / "eval")
        print(format_table(res))
        print(f"\ntraining wall time {wall:.0f} s; files in {run / 'eval'}")
        return 0
    except CLI_ERRORS as e:
        print(f"train.py: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
