"""Evaluate policies on a race format: one table, plots, CSV and a JSON summary.

    python evaluate.py logs/ppo/mvm_env-Sprint-v3_1              # a run folder (best model)
    python evaluate.py traction --format Sprint                  # a baseline by name
    python evaluate.py optimal --format Eco                      # the reference optimum
    python evaluate.py --compare full strong optimal 'logs/ppo/mvm_env-Sprint-v3_*' --format Sprint
    python evaluate.py strong --format Eco --randomize --episodes 20
    python evaluate.py --gear-sweep --format Sprint              # best i12 (mvm_lab.gear)

Policies: optimal, idle, full, constant, traction, pulse_glide, strong, or a run folder (of
train.py or of python -m rl_zoo3.train: the same layout); a quoted glob of run folders
(several seeds) is one row with IQM and bootstrap CI over them.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def build_parser():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("policy", nargs="?", help="run folder, baseline name or 'optimal'")
    ap.add_argument("--compare", nargs="+", metavar="POLICY", help="several policies, one table")
    ap.add_argument("--format", "--env", dest="format", default=None,
                    help="race format or env id (default: the run's, else Sprint)")
    ap.add_argument("--episodes", type=int, default=None,
                    help="episodes per policy (default 1, or 20 with --randomize)")
    ap.add_argument("--seed", type=int, default=0, help="first episode seed")
    ap.add_argument("--randomize", action="store_true", help="randomised cars (domain rand.)")
    ap.add_argument("--car", help="car parameter TOML or a shipped car: default, freewheel "
                         "(mvm_env/data/cars; default: the default car)")
    ap.add_argument("--which", default="best", help="model of a run: best, final, checkpoint")
    ap.add_argument("--out", default=None, help="output folder (default eval/<format>)")
    ap.add_argument("--no-plot", action="store_true", help="skip the matplotlib plots")
    ap.add_argument("--gear-sweep", action="store_true",
                    help="best score vs gear ratio i12 with the tuned strong baseline")
    ap.add_argument("--ratios", default="3:10:0.5", help="gear sweep lo:hi:step (default 3:10:0.5)")
    ap.add_argument("--with-optimum", action="store_true",
                    help="gear sweep: also solve the reference optimum per ratio (slow)")
    return ap


def main(argv=None) -> int:
    ap = build_parser()
    a = ap.parse_args(argv)
    from mvm_lab.evaluation import evaluate_specs, format_table, save_results
    from mvm_lab.registry import expand_spec, is_run_spec, run_env_config, run_format
    from mvm_lab.sb3_factory import CLI_ERRORS, format_of

    try:
        params = None
        if a.car:
            from mvm_env.params import load_car

            params = load_car(a.car)
        specs = list(a.compare or []) + ([a.policy] if a.policy else [])
        fmt = format_of(a.format) if a.format else None
        if a.gear_sweep:
            from mvm_lab.gear import gear_sweep, parse_ratios

            fmt = fmt or "Sprint"
            out = Path(a.out or f"eval/gear_{fmt}")
            res = gear_sweep(fmt, params, parse_ratios(a.ratios), out_dir=out,
                             with_optimum=a.with_optimum, plot=not a.no_plot)
            print(res["table"])
            print(f"\nbest i12 = {res['best_i12']:g}; files in {out}")
            return 0
        if not specs:
            ap.error("give a policy (run folder, baseline name or 'optimal') or --compare ...")
        runs = [m for s in specs if is_run_spec(s) for m in expand_spec(s)]
        config = {}
        if runs and Path(runs[0]).is_dir():
            # evaluate on what the (first) run was trained on, unless told otherwise
            config = {k: v for k, v in run_env_config(runs[0]).items()
                      if k not in ("randomize", "randomize_ranges")}
            if params is not None:
                config.pop("car", None)
        if fmt is None:
            fmt = run_format(runs[0]) if runs and Path(runs[0]).is_dir() else "Sprint"
        n = a.episodes or (20 if a.randomize else 1)
        if a.randomize:
            config["randomize"] = True
        res = evaluate_specs(specs, fmt, config, n_episodes=n, seed=a.seed, params=params,
                             which=a.which, record=not a.no_plot)
        out = Path(a.out or f"eval/{fmt}")
        files = save_results(res, out, plot=not a.no_plot)
        print(format_table(res))
        print("\nfiles: " + ", ".join(str(p) for p in files.values()))
        return 0
    except CLI_ERRORS as e:
        print(f"evaluate.py: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
