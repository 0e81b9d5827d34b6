"""Circuit reference optimum of a table race: DP warm start, NLP, replay."""

from __future__ import annotations

import argparse
import json

from agents.cli import need, prog, tool
from agents.optimal.circuit import refine, replay, solve_circuit
from agents.optimal.circuit_spec import SPEC_TABLE_CASES
from agents.optimal.quasi_steady import QSCar


@tool("circuit-optimum")
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog=prog("circuit-optimum"), description=(
        "Circuit reference optimum: DP warm start, distance-domain NLP, refinement, replay."))
    ap.add_argument("--race", default="lap", choices=sorted(SPEC_TABLE_CASES),
                    help="a race of the reference table (agents.optimal.circuit_spec; not the "
                    "env's races: those are python -m agents episode-optimum)")
    ap.add_argument("--ds", type=float, default=1.0, help="NLP step [m]")
    ap.add_argument("--refine", action="store_true", help="also solve on ds/2 (and 2 ds)")
    ap.add_argument("--freewheel", action="store_true",
                    help="the reduced model's freewheel car WITHOUT the rotor's spin-up cost: "
                         "a lower bound, not a reference (that is python -m agents "
                         "freewheel, the DP with the spin-up)")
    ap.add_argument("--no-replay", action="store_true")
    ap.add_argument("--json", help="write the summary to this file")
    a = ap.parse_args(argv)
    need("casadi")                        # the NLP, after the DP warm start
    spec = SPEC_TABLE_CASES[a.race]
    car = QSCar.from_params(freewheel=a.freewheel)
    summary = {"race": spec.name, "freewheel": a.freewheel}
    if a.freewheel:     # no spin-up cost in this NLP: below what the full model pays
        summary["reference"] = False
        print("note: --freewheel has no spin-up cost (not a reference); the freewheel "
              "reference is python -m agents freewheel", flush=True)
    if a.refine:
        rs = refine(spec, car, (2 * a.ds, a.ds, a.ds / 2))
        summary["refine"] = [dict(ds=r["ds"], Wh=r["Wh"], status=r["status"],
                                  iterations=r["iterations"], seconds=r["seconds"])
                             for r in rs]
        ch = abs(rs[-1]["J"] - rs[-2]["J"]) / rs[-1]["J"]
        summary["refine_change"] = ch
        print(f"[{spec.name}] J*(ds/2) vs J*(ds): {100 * ch:.4f} %")
        opt = rs[-1]
    else:
        opt = solve_circuit(spec, car, a.ds)
    summary.update(J_Wh=opt["Wh"], T=opt["T"], status=opt["status"], seconds=opt["seconds"],
                   total_seconds=opt["total_seconds"], inf_pr=opt["inf_pr"], inf_du=opt["inf_du"])
    if not a.no_replay and not a.freewheel and spec.start == "standing" and spec.start_at == 0:
        rp = replay(opt, spec)
        summary["replay"] = {k: v for k, v in rp.items() if k not in ("V", "M")}
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(summary, fh, indent=1, default=float)
    print(json.dumps(summary, indent=1, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
