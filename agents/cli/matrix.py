"""The RL results matrix: train every (algorithm, format, seed); a table per format."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from agents.cli import prog, tool
from agents.experiments.results_matrix import ALL_FORMATS, FORMATS, tables, train_all


@tool("matrix")
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog=prog("matrix"), description=(
        "The RL results of docs/experiments/straight_formats.md: train every (algorithm, "
        "format, seed) with a pool of --jobs trainings on the local machine (on Ray: python -m "
        "agents sweep --matrix), then "
        "a table per format. Run it again after an interruption: finished runs are kept, "
        "unfinished ones continue from their last checkpoint."))
    ap.add_argument("--algos", nargs="+", default=["ppo", "sac", "ars"])
    ap.add_argument("--formats", nargs="+", default=list(FORMATS), choices=ALL_FORMATS)
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    ap.add_argument("--jobs", type=int, default=2, help="trainings at once (2 cores: 2)")
    ap.add_argument("--out", default="logs/matrix")
    ap.add_argument("--table-only", action="store_true", help="evaluate existing runs only")
    a = ap.parse_args(argv)
    if not a.table_only:
        codes = train_all(a.out, a.algos, a.formats, a.seeds, a.jobs)
        bad = {k: c for k, c in codes.items() if c != 0}
        if bad:
            print(f"failed trainings (see their logs in {a.out}): {bad}", file=sys.stderr)
    text = tables(a.out, a.algos, a.formats, a.seeds)
    (Path(a.out) / "results.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
