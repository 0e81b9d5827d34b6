"""Train an SB3 agent on a race format, then evaluate it against the baselines and the optimum.

    python train.py                                   # ARS on Sprint, default car (a few min)
    python train.py --algo ppo                        # PPO (or sac, td3, tqc)
    python train.py --format Eco --algo sac --seed 1 --timesteps 300000
    python train.py --hyperparams learning_rate=1e-4 n_steps=512 --n-envs 16
    python train.py --car mycar.toml --out logs
    python train.py --resume                          # continue the latest run's checkpoint

Run folders: <out>/<algo>/<Format>-v1_<n>/ (RL Baselines3 Zoo layout, see agents.sb3_factory).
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
    ap.add_argument("--env", "--format", dest="env", default="mvm_env/Sprint-v2",
                    help="env id or format: Sprint, TimeTrial, EnergyBudget, Eco")
    ap.add_argument("--algo", default="ars",
                    help="ars (default), ppo, sac, td3 or tqc (ars, tqc: sb3-contrib)")
    ap.add_argument("--timesteps", type=int, default=None, help="total env steps (YAML default)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--n-envs", type=int, default=None, help="parallel cars (YAML default)")
    ap.add_argument("--hyperparams", nargs="+", default=[], metavar="KEY=VALUE",
                    help="overrides of agents/hyperparams/<algo>.yml")
    ap.add_argument("--car", default=None, help="car parameter TOML (default: the default car)")
    ap.add_argument("--out", default="logs", help="root of the run folders")
    ap.add_argument("--resume", action="store_true",
                    help="continue the latest run of this algo/env from its last checkpoint")
    ap.add_argument("--no-eval", action="store_true", help="skip the comparison table")
    ap.add_argument("--progress-bar", action="store_true", help="SB3's progress bar")
    ap.add_argument("--verbose", type=int, default=0)
    return ap


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    from agents.sb3_factory import (CLI_ERRORS, format_of, parse_overrides, resolve_env_id,
                                    train)

    try:
        env_id = resolve_env_id(a.env)
        overrides = parse_overrides(a.hyperparams)
        params = None
        if a.car:
            from mvm_env import CarParams

            params = CarParams.from_toml(a.car)   # validates the file now, not mid-training
        cmd = "python train.py " + " ".join(shlex.quote(x) for x in (argv or sys.argv[1:]))
        t0 = time.perf_counter()
        run = train(a.algo, env_id, out=a.out, timesteps=a.timesteps, seed=a.seed,
                    n_envs=a.n_envs, overrides=overrides, car_path=a.car, resume=a.resume,
                    progress_bar=a.progress_bar or None, verbose=a.verbose, command=cmd)
        wall = time.perf_counter() - t0
        print(f"trained {a.algo.upper()} on {env_id} in {wall:.0f} s -> {run}", flush=True)
        if a.no_eval:
            return 0
        from agents.evaluation import (evaluate_specs, format_table, optimum_available,
                                       run_env_config, save_results)

        fmt = format_of(env_id)
        specs = ["idle"] + (["full", "strong"] if fmt == "Sprint" else ["constant", "strong"])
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
