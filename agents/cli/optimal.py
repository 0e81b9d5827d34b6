"""Solve and cache the reference optimum of each straight format (CasADi)."""

from __future__ import annotations

import argparse
import json

from agents.cli import prog, tool
from agents.optimal.solve import solve
from agents.optimal.spec import FORMATS
from agents.optimal.straight_cache import baseline_schedule, cache_table
from mvm_env import CarParams


@tool("optimal")
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog=prog("optimal"),
        description="Solve and cache the reference optimum of each race format (docs/agents.md).")
    ap.add_argument("--format", default="all", choices=FORMATS + ("all",))
    ap.add_argument("--params", help="car parameter TOML (default: the default car)")
    ap.add_argument("--control-dt", type=float, default=None, help="control period [s]")
    ap.add_argument("--no-grid-check", action="store_true", help="skip the control_dt/2 solve")
    ap.add_argument("--max-wall", type=float, default=600.0, help="IPOPT wall-time limit [s]")
    ap.add_argument("--rounds", type=int, default=1,
                    help="IPOPT runs of --max-wall each, continuing from the last iterate")
    ap.add_argument("--exact-hessian", action="store_true", help="exact instead of L-BFGS")
    ap.add_argument("--no-jit", action="store_true", help="CasADi VM instead of compiled C")
    ap.add_argument("--warm-baseline", action="store_true",
                    help="also start from the strong tuned baseline's schedule")
    ap.add_argument("--table", action="store_true",
                    help="print the table of the cached optima (docs/agents.md) and exit")
    a = ap.parse_args(argv)
    if a.table:
        print(cache_table())
        return 0
    params = CarParams.from_toml(a.params) if a.params else None
    for fmt in FORMATS if a.format == "all" else (a.format,):
        warm = baseline_schedule(fmt, params) if a.warm_baseline else None
        res = solve(fmt, params, control_dt=a.control_dt, grid_check=not a.no_grid_check,
                    max_wall=a.max_wall, jit=not a.no_jit, rounds=a.rounds, warm_schedule=warm,
                    hessian="exact" if a.exact_hessian else "limited-memory")
        print(json.dumps({k: res[k] for k in ("format", "J_star", "race",
                                                 "improvement_vs_full_voltage")}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
