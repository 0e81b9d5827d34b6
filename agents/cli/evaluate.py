"""Evaluate policies on a race format: a table, plots, CSV, a JSON summary.

    python evaluate.py logs/ppo/mvm_env-Sprint-v3_1              # a run folder (best model)
    python evaluate.py traction --format Sprint                  # a baseline by name
    python evaluate.py optimal --format Eco                      # the reference optimum
    python evaluate.py --compare full strong optimal 'logs/ppo/mvm_env-Sprint-v3_*' --format Sprint
    python evaluate.py strong --format Eco --randomize --episodes 20
    python evaluate.py --gear-sweep --format Sprint              # best i12 (agents.design.gear)
    python evaluate.py --format SilesiaLap --car freewheel --policy replan \
        --seeds 7000001-7000008 --json out.json                  # each day against its optimum

python evaluate.py and python -m agents evaluate are the same command. Policies: optimal,
idle, full, constant, traction, pulse_glide, strong, or a run folder (of train.py or of
python -m rl_zoo3.train: the same layout); a quoted glob of run folders (several seeds) is
one row with IQM and bootstrap CI over them. A run too short to have evaluated has no best
model: its final model is used (with a note).

On a circuit format, --seeds judges each policy on those randomised days against each day's
own optimum J*_c (docs/circuit_metrics.md): --json gets one row per episode (seed, finished,
J, J*_c, the signed overspend, G_c, NS_c) and per policy the finish rate, the mean overspend,
G_c and NS_c with IQM and 95 % CI. Optima not yet cached are solved (minutes a seed) and
cached; any seed range works.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from agents.cli import error_text, prog, tool
from agents.design.gear import gear_sweep, parse_ratios
from agents.drivers.tuned import CIRCUIT_FORMATS
from agents.evaluation.scores import format_table
from agents.experiments.evaluate import evaluate_policies, judge_on_circuit
from agents.optimal.episode import parse_seeds
from agents.rl.experiment import CLI_ERRORS, format_of
from mvm_env.params import load_car


def build_parser():
    ap = argparse.ArgumentParser(prog=prog("evaluate"), description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("policy", nargs="?", help="run folder, baseline name or 'optimal'")
    ap.add_argument("--policy", dest="policies", action="append", default=[], metavar="POLICY",
                    help="a policy (repeat for several); the same as the positional one")
    ap.add_argument("--seeds", help="circuit formats: condition seeds, e.g. 7000001-7000008 or "
                         "5,7,9, each judged against its own optimum")
    ap.add_argument("--json", help="with --seeds: the per-episode rows and summaries, as JSON")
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
        specs = list(a.compare or []) + ([a.policy] if a.policy else []) + a.policies
        if a.seeds or a.json:
            return _judge(ap, a, specs, params)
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


def _judge(ap, a, specs, params) -> int:
    if not a.seeds:
        ap.error("--json goes with --seeds (the circuit days to judge)")
    fmt = format_of(a.format or "SilesiaLap")
    if fmt not in CIRCUIT_FORMATS:
        ap.error(f"--seeds: judging against each day's optimum is for the circuit formats "
                 f"({', '.join(CIRCUIT_FORMATS)}), not {fmt}; use --episodes and --seed")
    seeds = parse_seeds(a.seeds)
    if not specs or not seeds or None in seeds:
        ap.error("--seeds needs a policy and a list of integer seeds, e.g. 7000001-7000008")
    judge_on_circuit(specs, fmt, seeds, params=params, json_path=a.json, out=a.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
