"""The identify-and-re-plan driver (``agents.plan_drivers.replan``) against the plan tracker on
held-out seeds, for the freewheel car (default) or the paper's car (``--paper``).

    python benchmarks/replan_day.py [--format SilesiaLap] [--seeds 1000000-1000019] [--paper]
        [--mass | --no-mass] [--replan-at 150,250,400,600,800,1000] [--oracle] [--no-tracker]
        [--gusts] [--replayed] [--grid 0.025,4] [--margin 0.3] [--end-guard 0.1 | --no-end-guard]
        [--no-nlp]
    python benchmarks/replan_day.py --paper --track lusail_international --seeds 1000000-1000003

--oracle: re-plan at the same points on the episode's true car and steady wind instead of the
fitted ones (what the identification could at best give). --gusts: judge against the
per-episode optimum that also knows the gusts (docs/circuit_metrics.md section 2); --replayed:
against the lower of J* and the energy its schedule spends in the full car. --margin,
--end-guard, --no-nlp: the paper car's time in hand, its finish guard, and following the DP's
rest unpolished (docs/circuit_metrics.md section 6). Per seed:
the last fitted day (driver mass, rolling scale, wind) beside the episode's true one, and each
driver's (J - J*_c) / J*_c; the means over the finishers. --track (a builtin name or a track
file; --stop-zone a,b for SilesiaStop there): another circuit, which has no cached per-episode
optima, so each driver's energy is given against the plan tracker's on the same seed.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

# the toolkit agents/ is not installed: import it from this checkout
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

DAY = ("m_driver", "roll_scale", "wind_speed", "wind_from_deg")


def cached_optimum(fmt, seed, car, gusts, replayed=False):
    """The cached per-episode optimum, solved with its replay or (unless replayed) without."""
    from agents.optimal.episode import episode_optimum

    try:
        return episode_optimum(fmt, seed, params=car, solve=False, gusts=gusts)
    except FileNotFoundError:
        if replayed:
            raise
        return episode_optimum(fmt, seed, params=car, solve=False, gusts=gusts, replay=False)


def main(argv=None):
    from mvm_env.params import load_car
    from agents.evaluation.circuit_metrics import summarize
    from agents.optimal.episode import parse_seeds, read_episode, reference_Wh
    from agents.plan_drivers.plan_tracker import PlanTracker, freewheel_tracker
    from agents.drivers.policy import ObsDecoder
    from agents.plan_drivers.replan import ReplanDriver
    from agents.drivers.rollout import rollout

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--format", default="SilesiaLap")
    ap.add_argument("--seeds", default="1000000-1000019")
    ap.add_argument("--paper", action="store_true", help="the paper's car (no freewheel)")
    ap.add_argument("--mass", action=argparse.BooleanOptionalAction, default=True,
                    help="fit the driver's mass (default), or keep the nominal (--no-mass)")
    ap.add_argument("--grid", help="the re-plan's DP grid dv,ds [m/s, m] (default: the "
                                   "driver's, per car)")
    ap.add_argument("--gusts", action="store_true",
                    help="judge against the optimum that also knows the gusts")
    ap.add_argument("--replayed", action="store_true",
                    help="judge against the lower of J* and its schedule's energy in the full "
                         "car (circuit_eval's steady-replayed / gusts-replayed)")
    ap.add_argument("--replan-at", help="comma-separated distances [m] (default: the driver's)")
    ap.add_argument("--margin", type=float, help="the paper car's time in hand [s] (default: "
                                                  "the driver's)")
    ap.add_argument("--end-guard", type=float,
                    help="the paper car's finish guard [s] (default: the driver's)")
    ap.add_argument("--no-end-guard", action="store_true", help="the paper car: no guard")
    ap.add_argument("--no-nlp", action="store_true",
                    help="the paper car: follow the DP's rest, not polished by the NLP")
    ap.add_argument("--oracle", action="store_true", help="re-plan on the true day")
    ap.add_argument("--no-tracker", action="store_true", help="leave out the plan tracker")
    ap.add_argument("--track", help="another circuit: judged against the plan tracker")
    ap.add_argument("--stop-zone", help="start,end [m into the lap] with --track")
    ap.add_argument("--json", help="write the rows here")
    a = ap.parse_args(argv)
    seeds = parse_seeds(a.seeds)
    car = load_car("default" if a.paper else "freewheel")
    race = {}
    if a.track:
        race["track"] = a.track
        if a.stop_zone:
            race["stop_zone"] = tuple(float(q) for q in a.stop_zone.split(","))
    elif a.stop_zone:
        raise SystemExit("--stop-zone: only with --track")
    if a.track and (a.oracle or a.gusts or a.replayed or a.no_tracker):
        raise SystemExit("--track: no per-episode optima there, so no --oracle, --gusts, "
                         "--replayed or --no-tracker")
    cfg = {"format": a.format, "car": car, "randomize": True, **race}
    if a.track:
        J, known = None, [read_episode(cfg, s, params=car)["known"] for s in seeds]
    else:
        opts = [cached_optimum(a.format, s, car, a.gusts, a.replayed) for s in seeds]
        J = np.array([reference_Wh(o, a.replayed) for o in opts])
        known = [o["known"] for o in opts]          # the episode's true car and steady wind
    at = tuple(float(x) for x in a.replan_at.split(",")) if a.replan_at else None

    class Oracle(ReplanDriver):
        def day(self, row, j):
            return {q: known[j][q] for q in DAY}

    dec = ObsDecoder({"format": a.format, "car": car, **race})
    grid = tuple(float(q) for q in a.grid.split(",")) if a.grid else None
    kw = {k: q for k, q in (("margin", a.margin), ("end_guard", a.end_guard)) if q is not None}
    if a.no_end_guard:
        kw["end_guard"] = None
    rp = (Oracle if a.oracle else ReplanDriver)(dec, replan_at=at, fit_mass=a.mass,
                                                dp_grid=grid, nlp=not a.no_nlp, **kw)
    out = {}
    tracker = PlanTracker(dec) if a.paper else freewheel_tracker(dec)
    drivers = [("replan", rp)] + ([] if a.no_tracker else [("plan_tracker", tracker)])
    races = {name: rollout(pol, cfg, seeds=seeds)["race"] for name, pol in drivers}
    if a.track:      # the reference: the plan tracker where it finished
        r = races["plan_tracker"]
        J = np.where(np.asarray(r["finished"], bool), np.asarray(r["energy_Wh"], float), np.nan)
    ref = "J_plan_tracker" if a.track else "J*_c"
    for name, r in races.items():
        fin = np.asarray(r["finished"], bool)
        over = np.where(fin, np.asarray(r["energy_Wh"], float) / J - 1.0, np.nan)
        out[name] = over
        g = summarize(np.abs(over))
        print(f"{name}: finished {fin.sum()}/{len(seeds)}, mean (J - {ref}) / {ref} of the "
              f"finishers {100 * np.nanmean(over):+.2f} %, mean |.| {100 * g['mean']:.3f} % "
              f"[{100 * g['mean_ci'][0]:.3f}, {100 * g['mean_ci'][1]:.3f}]")
    rows = []
    for j, s in enumerate(seeds):
        rows.append({"seed": s, "true": {q: known[j][q] for q in DAY},
                     "fit": (rp.fits.get(j) or [{}])[-1],
                     **{name: float(out[name][j]) for name in out},
                     "J_ref_Wh": float(J[j]) if J is not None else None,
                     "energy_Wh": {name: float(r["energy_Wh"][j]) for name, r in races.items()},
                     "finished": {name: bool(r["finished"][j]) for name, r in races.items()}})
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
