"""Train an SB3 agent on a race format, then compare it with the baselines.

    python train.py                                   # ARS on Sprint, default car (a few min)
    python train.py --algo ppo                        # PPO (or sac, td3, tqc)
    python train.py --format Eco --algo sac --seed 1 --timesteps 300000
    python train.py --format SilesiaLap               # ARS, residual on the strong circuit base
    python train.py --hyperparams learning_rate=1e-4 n_steps=512 --n-envs 16
    python train.py --car mycar.toml --out logs
    python train.py --resume                          # continue the latest run's checkpoint

python train.py and python -m agents train are the same command. Hyperparameters:
agents/hyperparams/<algo>.yml, RL Baselines3 Zoo files (python -m rl_zoo3.train takes them
unmodified); a --timesteps below the file's budget scales an off-policy file's
learning_starts with it. Run folders: <out>/<algo>/mvm_env-<Format>-v3_<n>/, the Zoo's layout
(rl_zoo3.enjoy loads them; see agents.rl.experiment). --resume keeps the best model and the
evaluation history, falls back from a corrupt newest checkpoint, and refuses a folder that
another training is writing (train.lock). Without a terminal (piped, nohup) progress is a
line every tenth of the run or minute instead of the progress bar.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time

from agents.cli import error_text, prog, tool
from agents.evaluation.scores import format_table
from agents.experiments.train import compare
from agents.rl.experiment import CLI_ERRORS, format_of, parse_overrides, resolve_env_id, train
from mvm_env.params import load_car


def build_parser():
    ap = argparse.ArgumentParser(prog=prog("train"), description=__doc__.split("\n\n")[0],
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
                    help="overrides of agents/hyperparams/<algo>.yml")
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
    ap.add_argument("--progress-bar", action="store_true",
                    help="SB3's progress bar (default: on a terminal; else progress lines)")
    ap.add_argument("--verbose", type=int, default=0)
    return ap


@tool("train")
def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    a = build_parser().parse_args(argv)
    try:
        env_id = resolve_env_id(a.env)
        overrides = parse_overrides(a.hyperparams)
        params = None
        if a.car:
            params = load_car(a.car)   # validates the file (or name) now, not mid-training
        cmd = "python train.py " + " ".join(shlex.quote(x) for x in argv)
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
        res = compare(run, format_of(env_id), params)
        print(format_table(res))
        print(f"\ntraining wall time {wall:.0f} s; files in {run / 'eval'}")
        return 0
    except CLI_ERRORS as e:
        print(f"{prog('train')}: error: {error_text(e)}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
