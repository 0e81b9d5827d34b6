"""Quasi-steady DP optimum of the circuit table's races vs the best constant-speed cruise.

The table of docs/circuits.md (``agents.optimal.dp``, ``agents.optimal.cruise``):

    python -m agents quasi-steady                  # the table on the default grid
    python -m agents quasi-steady --refine         # and the grid refinement of every row
"""

from __future__ import annotations

import argparse

from agents.cli import prog, tool
from agents.optimal.circuit_spec import SPEC_TABLE_CASES
from agents.optimal.cruise import GRID, SPEC_TABLE_ROWS, row
from agents.optimal.dp import DP, describe
from agents.optimal.quasi_steady import QSCar
from mvm_env import CarParams
from mvm_env.tasks import WH


@tool("quasi-steady")
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog=prog("quasi-steady"), description=(
        "The circuit table: quasi-steady DP optimum vs the best constant-speed cruise."))
    ap.add_argument("--dv", type=float, default=GRID["dv"], help="speed grid [m/s]")
    ap.add_argument("--ds", type=float, default=GRID["ds"], help="distance step [m]")
    ap.add_argument("--refine", action="store_true",
                    help="also solve every row on dv/2 and on ds/2 and print the change")
    ap.add_argument("--rows", default="all",
                    help="comma-separated row numbers (1-10) of the table, default all")
    ap.add_argument("--params", help="car parameter TOML (default: the default car)")
    a = ap.parse_args(argv)
    params = CarParams.from_toml(a.params) if a.params else None
    rows = list(range(len(SPEC_TABLE_ROWS))) if a.rows == "all" else \
        [int(r) - 1 for r in a.rows.split(",")]
    print(f"quasi-steady DP, dv = {a.dv} m/s, ds = {a.ds} m\n")
    print("| case | cruise | optimum | headroom | spec: cruise, optimum, headroom | DP s |")
    print("|---|---|---|---|---|---|")
    ref = []
    for n in rows:
        key, fw, ic, io = SPEC_TABLE_ROWS[n]
        E_c, text, res = row(key, fw, a.dv, a.ds, params=params)
        name = SPEC_TABLE_CASES[key].name + (", freewheel" if fw else "")
        h = (E_c - res.E) / E_c
        print(f"| {name} | {E_c / WH:.2f} Wh ({text}) | {res.Wh:.2f} Wh ({describe(res)}) | "
              f"{100 * h:.2f} % | {ic} / {io} Wh, {100 * (ic - io) / ic:.2f} % | "
              f"{res.seconds:.0f} |", flush=True)
        ref.append((n, name, res))
    if a.refine:
        print("\n| case | J (dv, ds) | J (dv/2, ds) | J (dv, ds/2) | largest change |")
        print("|---|---|---|---|---|")
        for n, name, res in ref:
            key, fw = SPEC_TABLE_ROWS[n][:2]
            car = QSCar.from_params(params, freewheel=fw)
            r1 = DP(SPEC_TABLE_CASES[key], car, dv=a.dv / 2, ds=a.ds).solve()
            r2 = DP(SPEC_TABLE_CASES[key], car, dv=a.dv, ds=a.ds / 2).solve()
            ch = max(abs(r1.E - res.E), abs(r2.E - res.E)) / res.E
            print(f"| {name} | {res.Wh:.3f} | {r1.Wh:.3f} | {r2.Wh:.3f} | {100 * ch:.3f} % |",
                  flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
