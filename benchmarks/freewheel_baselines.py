"""The circuit baselines tuned for the freewheel car: nominal and on randomised windy seeds.

    python -m agents baselines --format circuits --car freewheel     # tune (cached)
    python benchmarks/freewheel_baselines.py [--seeds 10] [--formats SilesiaLap,SilesiaStop]

Per format and tuned family (from the cache, never tuned here): the nominal race (the cache
entry's own rollout, seed 0, calm, the nominal car) and the finish rate, mean energy and
mean time of the finishers on ``--seeds`` episodes with ``randomize: True`` (a drawn car and
a drawn wind, the env's ranges); the paper car's nominal numbers beside it. The "strong"
column is what ``get_baseline("strong", ...)`` (and the residual RL's ``base: strong``) picks.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

# the toolkit agents/ is not installed: import it from this checkout
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def main(argv=None):
    from mvm_env import CarParams
    from mvm_env.params import load_car
    from agents.baselines import get_baseline
    from agents.drivers.tuned import CIRCUIT_FORMATS, TUNED, tuned_entry
    from agents.drivers.rollout import rollout

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--formats", default=",".join(CIRCUIT_FORMATS))
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    fw = load_car("freewheel")
    rows = []
    print("| format | baseline | paper car: E [Wh] | freewheel: E [Wh], T [s], finish | "
          f"windy x{a.seeds}: finish rate, mean E [Wh] |")
    print("|---|---|---|---|---|")
    for fmt in a.formats.split(","):
        strong = get_baseline("strong", fmt, params=fw, tune_missing=False).name
        for fam in TUNED[fmt]:
            e = tuned_entry(fam, fmt, fw, tune_missing=False)
            try:
                e0 = tuned_entry(fam, fmt, CarParams(), tune_missing=False)["race"]["energy_Wh"]
            except KeyError:
                e0 = float("nan")
            r = e["race"]
            pol = get_baseline(fam, fmt, params=fw, tune_missing=False)
            t0 = time.perf_counter()
            w = rollout(pol, {"format": fmt, "car": fw, "randomize": True},
                        seeds=list(range(a.seeds)))
            fin = np.asarray(w["race"]["finished"], bool)
            E = np.asarray(w["race"]["energy_Wh"], float)
            row = dict(format=fmt, baseline=fam, strong=fam == strong, paper_Wh=e0,
                       Wh=r["energy_Wh"], T=r["time"], finished=r["finished"],
                       windy_finish_rate=float(fin.mean()),
                       windy_mean_Wh=float(E[fin].mean()) if fin.any() else float("nan"),
                       windy_dnf=[str(x) for x in np.asarray(w["race"]["dnf_reason"])[~fin]],
                       budget=e.get("budget"), seconds=time.perf_counter() - t0)
            rows.append(row)
            print(f"| {fmt} | {fam}{' (strong)' if row['strong'] else ''} | {e0:.2f} | "
                  f"{row['Wh']:.2f}, {row['T']:.1f}, {'yes' if row['finished'] else 'DNF'} | "
                  f"{100 * row['windy_finish_rate']:.0f} %, {row['windy_mean_Wh']:.2f} |",
                  flush=True)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(rows, fh, indent=1, default=str)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
