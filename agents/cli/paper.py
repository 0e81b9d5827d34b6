"""Reproduce the paper's Figures 17-21 with the default car (PNG, CSV, a summary)."""

from __future__ import annotations

import argparse

from agents.cli import prog, tool
from agents.design.paper_figures import M_BRAKE, make_figures, summary
from mvm_env.params import CarParams


@tool("paper")
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog=prog("paper"),
                                 description="Reproduce the paper's Figures 17-21 (PNG + CSV).")
    ap.add_argument("--out", required=True, help="output directory (created if missing)")
    ap.add_argument("--dpi", type=int, default=100, help="PNG resolution (default 100)")
    ap.add_argument("--brake", type=float, default=None,
                    help=f"braking torque of Fig 20/21 [N*m] (default {M_BRAKE:g}, at most "
                         "the car's M_brake_max)")
    ap.add_argument("--params", default=None, help="car parameter TOML (default: default car)")
    ap.add_argument("--model", choices=("paper", "v2"), default="paper",
                    help="paper: the paper's IX and R_batt on the full current (its figures); "
                         "v2: the car's own model forms (default whole-car balance, buck chopper)")
    args = ap.parse_args(argv)
    if args.dpi < 20 or args.dpi > 600:
        ap.error(f"--dpi = {args.dpi}: must be in [20, 600]")
    params = CarParams.from_toml(args.params) if args.params else None
    data = make_figures(args.out, dpi=args.dpi, brake=args.brake, params=params,
                        model=args.model)
    print(summary(data))
    print("wrote " + ", ".join(str(p) for p in data["files"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
