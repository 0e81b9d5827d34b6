"""Best achievable score of a straight format vs the gear ratio i12."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from agents.cli import need, prog, tool
from agents.design.gear import gear_sweep, parse_ratios


@tool("gear")
def main(argv=None) -> int:
    """The sweep of one format in this process (each ratio a trial on Ray:
    ``python -m agents sweep --gear-sweep``)."""
    ap = argparse.ArgumentParser(prog=prog("gear"), description=(
        "Gear-ratio design: the best achievable score of a race format vs the chain ratio i12 "
        "(the tuned strong baseline per ratio). On Ray, each ratio a trial: python -m agents "
        "sweep --gear-sweep."))
    ap.add_argument("--format", default="Sprint",
                    choices=("Sprint", "TimeTrial", "EnergyBudget", "Eco"))
    ap.add_argument("--ratios", default="3:10:0.5", help="lo:hi:step or a comma list")
    ap.add_argument("--out", default=None, help="default logs/gear/<Format>")
    ap.add_argument("--with-optimum", action="store_true", help="also solve the optimum (slow)")
    a = ap.parse_args(argv)
    try:
        ratios = parse_ratios(a.ratios)
    except ValueError as e:
        print(f"{prog('gear')}: error: {e}", file=sys.stderr)
        return 2
    need("matplotlib", *(("casadi",) if a.with_optimum else ()))   # the plot comes last
    out = Path(a.out or f"logs/gear/{a.format}")
    res = gear_sweep(a.format, ratios=ratios, out_dir=out, with_optimum=a.with_optimum)
    print(res["table"], f"\nbest i12 = {res['best_i12']:g}; files in {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
