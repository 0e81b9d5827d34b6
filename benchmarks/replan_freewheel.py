"""The identify-and-re-plan driver (``mvm_lab.replan``) against the freewheel car's plan tracker
on held-out seeds.

    python benchmarks/replan_freewheel.py [--format SilesiaLap] [--seeds 1000000-1000019]
        [--no-mass] [--replan-at 150,250,400,600,800,1000] [--oracle] [--no-tracker]

--oracle: re-plan at the same points on the episode's true car and steady wind instead of the
fitted ones (what the identification could at best give). Per seed: the last fitted day
(driver mass, rolling scale, wind) beside the episode's true one, and each driver's
(J - J*_c) / J*_c; the means over the finishers.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

DAY = ("m_driver", "roll_scale", "wind_speed", "wind_from_deg")


def main(argv=None):
    from mvm_env.params import load_car
    from mvm_lab.optimal.episode import episode_optimum, parse_seeds
    from mvm_lab.plan_tracker import freewheel_tracker
    from mvm_lab.policy import ObsDecoder
    from mvm_lab.replan import ReplanDriver
    from mvm_lab.rollout import rollout

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--format", default="SilesiaLap")
    ap.add_argument("--seeds", default="1000000-1000019")
    ap.add_argument("--no-mass", action="store_true", help="keep the nominal driver's mass")
    ap.add_argument("--replan-at", help="comma-separated distances [m] (default: the driver's)")
    ap.add_argument("--oracle", action="store_true", help="re-plan on the true day")
    ap.add_argument("--no-tracker", action="store_true", help="leave out the plan tracker")
    ap.add_argument("--json", help="write the rows here")
    a = ap.parse_args(argv)
    seeds = parse_seeds(a.seeds)
    car = load_car("freewheel")
    cfg = {"format": a.format, "car": car, "randomize": True}
    opts = [episode_optimum(a.format, s, params=car, solve=False) for s in seeds]
    J = np.array([o["J_star_Wh"] for o in opts])
    known = [o["known"] for o in opts]              # the episode's true car and steady wind
    at = tuple(float(x) for x in a.replan_at.split(",")) if a.replan_at else None

    class Oracle(ReplanDriver):
        def day(self, row, j):
            return {q: known[j][q] for q in DAY}

    dec = ObsDecoder({"format": a.format, "car": car})
    rp = (Oracle if a.oracle else ReplanDriver)(dec, replan_at=at, fit_mass=not a.no_mass)
    out = {}
    drivers = [("replan", rp)] + ([] if a.no_tracker else [("plan_tracker",
                                                             freewheel_tracker(dec))])
    for name, pol in drivers:
        r = rollout(pol, cfg, seeds=seeds)["race"]
        fin = np.asarray(r["finished"], bool)
        over = np.where(fin, np.asarray(r["energy_Wh"], float) / J - 1.0, np.nan)
        out[name] = over
        print(f"{name}: finished {fin.sum()}/{len(seeds)}, mean (J - J*_c) / J*_c of the "
              f"finishers {100 * np.nanmean(over):+.2f} %")
    rows = []
    for j, s in enumerate(seeds):
        rows.append({"seed": s, "true": {q: known[j][q] for q in DAY},
                     "fit": (rp.fits.get(j) or [{}])[-1],
                     **{name: float(out[name][j]) for name in out}})
    for r in rows:
        print(r["seed"], "true", {q: round(v, 2) for q, v in r["true"].items()}, "fit",
              {q: round(v, 2) for q, v in r["fit"].items() if q in r["true"]},
              ", ".join(f"{name} {100 * r[name]:+.2f} %" for name in out))
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"rows": rows, "fits": rp.fits}, fh, indent=1, default=float)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
