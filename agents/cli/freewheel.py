"""The freewheel car's reference optimum (quasi-steady DP), and its replay."""

from __future__ import annotations

import argparse
import json

from agents.cli import prog, tool
from agents.optimal.freewheel import FORMATS, figure, measure


@tool("freewheel")
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog=prog("freewheel"), description=(
        "Freewheel reference optimum (quasi-steady DP) on the env's circuit formats, the "
        "paper's car for comparison, and the replay through the full model."))
    ap.add_argument("--format", default="SilesiaLap", choices=FORMATS + ("all",))
    ap.add_argument("--dv", type=float, default=0.05, help="DP speed grid [m/s]")
    ap.add_argument("--ds", type=float, default=1.0, help="DP distance step [m]")
    ap.add_argument("--windy", type=int, default=0,
                    help="also replay on this many randomised windy seeds")
    ap.add_argument("--json", help="write the results to this file")
    ap.add_argument("--figure", help="only draw the SilesiaLap figure to this PNG")
    a = ap.parse_args(argv)
    if a.figure:
        print(figure(a.figure, a.dv, a.ds))
        return 0
    fmts = FORMATS if a.format == "all" else (a.format,)
    results = []
    for fmt in fmts:
        r = measure(fmt, a.dv, a.ds, a.windy)
        results.append({k: v for k, v in r.items() if not k.endswith("_res")})
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(results, fh, indent=1, default=float)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
