"""Evaluate policies on a race format: a table, plots, CSV, a JSON summary.

    python evaluate.py logs/ppo/mvm_env-Sprint-v3_1              # a run folder (best model)
    python evaluate.py traction --format Sprint                  # a baseline by name
    python evaluate.py optimal --format Eco                      # the reference optimum
    python evaluate.py --compare full strong optimal 'logs/ppo/mvm_env-Sprint-v3_*' --format Sprint
    python evaluate.py strong --format Eco --randomize --episodes 20
    python evaluate.py --gear-sweep --format Sprint              # best i12 (agents.design.gear)

python evaluate.py and python -m agents evaluate are the same command. Policies: optimal,
idle, full, constant, traction, pulse_glide, strong, or a run folder (of train.py or of
python -m rl_zoo3.train: the same layout); a quoted glob of run folders (several seeds) is
one row with IQM and bootstrap CI over them. A run too short to have evaluated has no best
model: its final model is used (with a note).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from agents.cli import error_text, prog, tool
from agents.design.gear import gear_sweep, parse_ratios
from agents.evaluation.scores import format_table
from agents.experiments.evaluate import evaluate_policies
from agents.rl.experiment import CLI_ERRORS, format_of
from mvm_env.params import load_car


def build_parser():
    ap = argparse.ArgumentParser(prog=prog("evaluate"), description=__doc__.split("\n\n")[0],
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


@tool("evaluate")
def main(argv=None) -> int:
    ap = build_parser()
    a = ap.parse_args(argv)
    try:
        params = load_car(a.car) if a.car else None
        specs = list(a.compare or []) + ([a.policy] if a.policy else [])
        if a.gear_sweep:
            fmt = format_of(a.format) if a.format else "Sprint"
            out = Path(a.out or f"eval/gear_{fmt}")
            res = gear_sweep(fmt, params, parse_ratios(a.ratios), out_dir=out,
                             with_optimum=a.with_optimum, plot=not a.no_plot)
            print(res["table"])
            print(f"\nbest i12 = {res['best_i12']:g}; files in {out}")
            return 0
        if not specs:
            ap.error("give a policy (run folder, baseline name or 'optimal') or --compare ...")
        res, files = evaluate_policies(specs, a.format, episodes=a.episodes, seed=a.seed,
                                       randomize=a.randomize, params=params, which=a.which,
                                       plot=not a.no_plot, out=a.out)
        print(format_table(res))
        print("\nfiles: " + ", ".join(str(p) for p in files.values()))
        return 0
    except CLI_ERRORS as e:
        print(f"{prog('evaluate')}: error: {error_text(e)}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
