"""The paper's model forms against physics v2: the before/after table."""

from __future__ import annotations

import argparse

from agents.cli import prog, tool
from agents.design.paper_vs_v2 import table
from mvm_env.params import CarParams


@tool("paper-vs-v2")
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog=prog("paper-vs-v2"), description=(
        "The paper's model forms (IX, R_batt on the full current) against physics v2 (the "
        "whole car's moment balance, the averaged buck chopper): spin-onset ratio, t(100 m), "
        "braking, the Eco energy; the Markdown table of docs/physics.md."))
    ap.add_argument("--params", default=None, help="car parameter TOML (default: default car)")
    a = ap.parse_args(argv)
    print(table(CarParams.from_toml(a.params) if a.params else None))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
