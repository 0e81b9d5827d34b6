"""The team's race plan: lap plans, driver's tables, energy, gears, sensitivity.

    python -m agents race-plan                   # everything, into out/race_plan/
    python -m agents race-plan --quick           # coarse grids, a few points: out/race_plan_quick/
    python -m agents race-plan --stages plans,energy           # some stages (summary.json merged)
    python -m agents race-plan --out docs/race_plan --figures docs/figures   # the shipped pages

Writes the driver's tables, the per-lap energies, the gear sweep and the sensitivity as
markdown (+ CSV for the driver) into --out and the figures into --figures (default: --out).
Prints each stage's wall time. One core: the BLAS / OpenMP / numba thread pools are pinned
to one thread before numpy loads (unless the environment sets them).
"""

from __future__ import annotations

import argparse
import functools
import os
import sys

from agents.cli import need, prog, tool

THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")


def pin_threads() -> bool:
    """One thread per BLAS / OpenMP / numba pool, where the environment does not say. Only in
    a process that has not loaded numpy yet: later the pools are sized already, and numba
    refuses a changed NUMBA_NUM_THREADS once its threads run. True if it could pin them."""
    if "numpy" in sys.modules:
        return False
    for var in THREAD_VARS:
        os.environ.setdefault(var, "1")
    return True


@tool("race-plan")
def main(argv=None) -> int:
    pin_threads()
    from agents.design.race_plan import stages   # numpy loads here: after the thread settings

    ap = argparse.ArgumentParser(prog=prog("race-plan"), description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("--quick", action="store_true", help="coarse grids, few points (smoke)")
    ap.add_argument("--stages", default=",".join(stages.STAGES),
                    help="comma list of " + ", ".join(stages.STAGES))
    ap.add_argument("--out", help="tables folder (default out/race_plan; --quick: "
                    "out/race_plan_quick)")
    ap.add_argument("--figures", help="figures folder (default: the tables folder)")
    a = ap.parse_args(argv)
    chosen = [s.strip() for s in a.stages.split(",") if s.strip()]
    bad = [s for s in chosen if s not in stages.STAGES]
    if bad:
        ap.error(f"--stages: unknown {bad}; valid: {', '.join(stages.STAGES)}")
    need("casadi", "matplotlib")          # the lap NLPs, the figures: before the DPs
    out = a.out or ("out/race_plan_quick" if a.quick else "out/race_plan")
    fig_dir = a.figures or out
    summary = stages.run(chosen, a.quick, out, fig_dir, log=functools.partial(print, flush=True))
    print(f"== total {summary['wall_seconds']['total']:.0f} s wall; tables in {out}, "
          f"figures in {fig_dir}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
