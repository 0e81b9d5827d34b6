"""Held-out circuit evaluation: G_c, NS_c, finish rate vs the per-episode optimum."""

from __future__ import annotations

import argparse

from agents.cli import prog, tool
from agents.evaluation.heldout import DEFAULT_RIVALS, evaluate, write_result
from agents.optimal.episode import HELD_OUT_START, parse_seeds


@tool("heldout")
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog=prog("heldout"), description=(
        "Held-out circuit evaluation: G_c, NS_c and finish rate against the per-episode "
        "optimum, with the nominal-tuned heuristics and the open-loop nominal optimum."))
    ap.add_argument("--format", default="SilesiaLap")
    ap.add_argument("--seeds", help=f"e.g. {HELD_OUT_START}-{HELD_OUT_START + 19}")
    ap.add_argument("--n", type=int, default=20, help=f"seeds {HELD_OUT_START}.. (no --seeds)")
    ap.add_argument("--policy", action="append", default=[],
                    help="a baseline name, open_loop, an SB3 .zip or a run folder (repeat)")
    ap.add_argument("--rivals", default=",".join(DEFAULT_RIVALS),
                    help="comma-separated rivals ('' for none; adaptive_cruise always runs)")
    ap.add_argument("--freewheel", action="store_true")
    ap.add_argument("--solve-missing", action="store_true",
                    help="solve per-episode optima not in the cache (else an error)")
    ap.add_argument("--tune-missing", action="store_true",
                    help="tune baselines not in the cache (nominal car)")
    ap.add_argument("--no-replay", action="store_true",
                    help="use the per-episode optima cached without their replay "
                         "(episode-optimum --no-replay: the 11-lap replay takes minutes a seed)")
    ap.add_argument("--reference", default="steady",
                    help="the per-episode optimum judged against, or several (comma-"
                         "separated, the first in eval.json's rows): 'steady' knows the steady "
                         "wind (the J*_c of docs/circuit_metrics.md), 'gusts' the gusts too; "
                         "with '-replayed' (steady-replayed, gusts-replayed): the lower of J* "
                         "and its schedule's energy in the full car (docs/circuit_metrics.md "
                         "section 2)")
    ap.add_argument("--out", default="runs/circuit_eval", help="folder for eval.json, table.md")
    a = ap.parse_args(argv)
    seeds = parse_seeds(a.seeds) if a.seeds else list(range(HELD_OUT_START,
                                                            HELD_OUT_START + a.n))
    rivals = tuple(r for r in a.rivals.split(",") if r)
    res = evaluate(a.format, seeds, a.policy, rivals=rivals, freewheel=a.freewheel,
                   solve_missing=a.solve_missing, tune_missing=a.tune_missing,
                   optimum_kw={"replay": False} if a.no_replay else None,
                   reference=tuple(r for r in a.reference.split(",") if r))
    write_result(res, a.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
