"""Solve and cache the nominal plan of a circuit format (the plan tracker's)."""

from __future__ import annotations

import argparse

from agents.cli import prog, tool
from agents.plan_drivers.plan_tracker import plan_for


@tool("plan-tracker")
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog=prog("plan-tracker"),
                                 description="Solve and cache the nominal plan of a circuit "
                                             "format (the plan_tracker's reference).")
    ap.add_argument("--format", nargs="+", default=["SilesiaLap", "SilesiaStop"])
    a = ap.parse_args(argv)
    for fmt in a.format:
        p = plan_for({"format": fmt})
        print(f"{fmt}: plan J* = {p['J_star_Wh']:.3f} Wh, T = {p['T']:.2f} s, "
              f"{len(p['x'])} nodes ({p['method']})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
