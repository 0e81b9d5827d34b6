"""The identify-and-re-plan driver (``mvm_lab.replan``) against the freewheel car's plan tracker
on held-out seeds.

    python benchmarks/replan_freewheel.py [--format SilesiaLap] [--seeds 1000000-1000019]
        [--fit-mass]

Per seed: the fitted day (driver mass, rolling scale, wind) beside the episode's true one,
and both drivers' (J - J*_c) / J*_c; the means over the finishers.
"""

from __future__ import annotations

import argparse
import json

import numpy as np


def main(argv=None):
    from mvm_env.params import load_car
    from mvm_lab.optimal.episode import episode_optimum, parse_seeds, read_episode
    from mvm_lab.plan_tracker import freewheel_tracker
    from mvm_lab.policy import ObsDecoder
    from mvm_lab.replan import ReplanDriver
    from mvm_lab.rollout import rollout

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--format", default="SilesiaLap")
    ap.add_argument("--seeds", default="1000000-1000019")
    ap.add_argument("--fit-mass", action="store_true", help="fit the driver's mass too")
    ap.add_argument("--json", help="write the rows here")
    a = ap.parse_args(argv)
    seeds = parse_seeds(a.seeds)
    car = load_car("freewheel")
    cfg = {"format": a.format, "car": car, "randomize": True}
    J = np.array([episode_optimum(a.format, s, params=car, solve=False)["J_star_Wh"]
                  for s in seeds])
    rp = ReplanDriver(ObsDecoder({"format": a.format, "car": car}), fit_mass=a.fit_mass)
    out = {}
    for name, pol in (("replan", rp), ("plan_tracker",
                                       freewheel_tracker(ObsDecoder({"format": a.format,
                                                                     "car": car})))):
        r = rollout(pol, cfg, seeds=seeds)["race"]
        fin = np.asarray(r["finished"], bool)
        over = np.where(fin, np.asarray(r["energy_Wh"], float) / J - 1.0, np.nan)
        out[name] = over
        print(f"{name}: finished {fin.sum()}/{len(seeds)}, mean (J - J*_c) / J*_c of the "
              f"finishers {100 * np.nanmean(over):+.2f} %")
    rows = []
    for j, s in enumerate(seeds):
        k = read_episode(a.format, s, params=car)["known"]
        rows.append({"seed": s, "true": {q: k[q] for q in ("m_driver", "roll_scale",
                                                           "wind_speed", "wind_from_deg")},
                     "fit": rp.fits.get(j, {}),
                     "replan": float(out["replan"][j]),
                     "plan_tracker": float(out["plan_tracker"][j])})
    for r in rows:
        print(r["seed"], "true", {q: round(v, 2) for q, v in r["true"].items()}, "fit",
              {q: round(v, 2) for q, v in r["fit"].items() if q in r["true"]},
              f"replan {100 * r['replan']:+.2f} %, plan tracker {100 * r['plan_tracker']:+.2f} %")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"rows": rows, "fits": rp.fits}, fh, indent=1, default=float)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
