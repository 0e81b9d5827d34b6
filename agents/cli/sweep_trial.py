"""One trial of a sweep in its own process (internal: the sweep starts it)."""

from __future__ import annotations

import argparse

from agents.cli import prog, tool
from agents.experiments.sweep_trial import die_with_parent, run_spec_file


@tool("sweep-trial")
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog=prog("sweep-trial"), description=(
        "One trial of a sweep: reads <trial>/spec.json, writes the run folder and "
        "<trial>/result.json. Started by python -m agents sweep (the trial's parent watches "
        "its checkpoints; this process dies with it)."))
    ap.add_argument("spec", help="the trial's spec.json")
    a = ap.parse_args(argv)
    die_with_parent()
    res = run_spec_file(a.spec)
    print(f"score {res['score']!r} in {res['wall_s']:.1f} s", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
