"""Tune and cache the baseline drivers of a format."""

from __future__ import annotations

import argparse

from agents.cli import prog, tool
from agents.drivers.tuned import BUDGETS, CIRCUIT_FORMATS, FORMATS, TUNED, tuned_entry
from mvm_env.params import load_car


@tool("baselines")
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog=prog("baselines"),
                                 description="Tune and cache the baselines of a format.")
    ap.add_argument("--format", default="all", choices=FORMATS + ("all", "circuits"),
                    help="a format; all: every format; circuits: the three circuit formats")
    ap.add_argument("--car", help="car parameter TOML or a shipped car: default, freewheel "
                         "(mvm_env/data/cars; default: the default car)")
    ap.add_argument("--budget", default="default", choices=list(BUDGETS))
    ap.add_argument("--retune", action="store_true",
                    help="tune again; keep the better of the cached and the new tuning")
    a = ap.parse_args(argv)
    params = load_car(a.car) if a.car else None
    fmts = {"all": FORMATS, "circuits": CIRCUIT_FORMATS}.get(a.format, (a.format,))
    for fmt in fmts:
        for fam in TUNED[fmt]:
            e = tuned_entry(fam, fmt, params, budget=a.budget, retune=a.retune)
            r = e["race"]
            print(f"{fmt:12s} {fam:16s} return {e['return']:.6f}  "
                  f"{'finished' if r['finished'] else 'DNF'}  time {r['time']:.3f} s  "
                  f"distance {r['distance']:.2f} m  energy {r['energy_Wh']:.3f} Wh  params "
                  f"{ {k: round(v, 4) for k, v in e['params'].items()} }", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
