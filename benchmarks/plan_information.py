"""What the plan tracker's gap to J*_c is made of: the plan it follows, or the gusts.

    python benchmarks/plan_information.py --format SilesiaLap [--seeds 1000000-1000019]
    python benchmarks/plan_information.py --format SilesiaLap --freewheel

Per held-out seed, the plan tracker (``agents.plan_drivers.plan_tracker``; a freewheel car's: the
DP's schedule by ``ScheduleDriver`` with ``WINDY_DRIVER``) is run four ways:
on the nominal plan (what it races with) and on the episode's own plan (the per-episode
optimum, solved here: it knows the day's car and steady wind), each in the episode's steady
wind (no gusts) and in the episode itself (gusts). Against that episode's J*_c:

* own plan, steady: the tracker's own loss (the replay of a plan in its own conditions);
* nominal plan, steady - own plan, steady: the value of knowing the day's car and wind;
* gusts - steady (either plan): what the gusts cost a closed-loop driver, which J*_c (calm
  but for the steady wind) does not charge.

Writes a JSON of the rows and prints a markdown table (means over the seeds).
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


def own_plan(ep, log=lambda *a: None):
    """The per-episode optimum as a plan: {x, v, t, V} (as ``plan_tracker.plan_for`` makes) for
    the paper's car, the DPResult for a freewheel car (as ``freewheel_tracker`` takes)."""
    from agents.optimal.episode import episode_race, reference_optimum, settings_for
    from agents.plan_drivers.plan_tracker import PLAN_DS, plan_of

    if ep["params"].powertrain.freewheel:
        from agents.optimal.freewheel import qs_car
        from agents.optimal.dp import DP

        return DP(episode_race(ep), qs_car(ep["params"]), dv=0.05, ds=1.0).solve()
    return plan_of(reference_optimum(episode_race(ep), ep["params"],
                                     settings_for(ep["format"], ds=PLAN_DS), log=log))


def tracker(fmt, params, plan):
    """The plan tracker of the nominal car on a plan (None: the nominal one)."""
    from agents.optimal.freewheel import WINDY_DRIVER, ScheduleDriver, reference
    from agents.plan_drivers.plan_tracker import PlanTracker
    from agents.drivers.policy import ObsDecoder

    dec = ObsDecoder({"format": fmt, "car": params})
    if params.powertrain.freewheel:
        res = plan if plan is not None else reference(fmt, params)
        return ScheduleDriver(res, dec, **WINDY_DRIVER)
    return PlanTracker(dec, plan=plan)


def run(fmt, seeds, params=None, log=print) -> list:
    from mvm_env import CarParams
    from agents.optimal.episode import episode_optimum, read_episode
    from agents.drivers.rollout import rollout

    params = params or CarParams()
    rows = []
    for s in seeds:
        t0 = time.perf_counter()
        J = episode_optimum(fmt, s, params=params, solve=False)["J_star_Wh"]
        ep = read_episode(fmt, s, params=params)
        k = ep["known"]
        base = {kk: vv for kk, vv in ep["config"].items() if kk not in ("randomize", "wind")}
        steady = dict(base, car=ep["params"], randomize=False,
                      wind={"speed": k["wind_speed"], "from_deg": k["wind_from_deg"],
                            "intensity": 0.0})
        plans = {"nominal": None, "own": own_plan(ep)}
        row = {"seed": s, "J_star_Wh": J}
        for pname, plan in plans.items():
            for cname, cfg, seed in (("steady", steady, 0), ("gusts", ep["config"], s)):
                pol = tracker(fmt, params, plan)
                r = rollout(pol, cfg, seeds=[seed])["race"]
                fin = bool(r["finished"][0])
                row[f"{pname}_{cname}"] = (float(r["energy_Wh"][0]) / J - 1.0) if fin else None
        row["seconds"] = time.perf_counter() - t0
        rows.append(row)
        log(json.dumps({kk: (round(v, 5) if isinstance(v, float) else v)
                        for kk, v in row.items()}))
    return rows


def table(rows) -> str:
    cols = ("own_steady", "nominal_steady", "own_gusts", "nominal_gusts")
    out = ["| plan, conditions | finished | mean (J - J*_c) / J*_c % | mean G_c % | min % "
           "| max % |", "|---|---|---|---|---|---|"]
    for c in cols:
        v = np.array([r[c] for r in rows if r[c] is not None], float)
        label = c.replace("_", ", ")
        out.append(f"| {label} | {len(v)}/{len(rows)} | {100 * v.mean():+.3f} | "
                   f"{100 * np.abs(v).mean():.3f} | {100 * v.min():+.3f} | {100 * v.max():+.3f} |")
    return "\n".join(out)


def main(argv=None):
    from agents.optimal.episode import parse_seeds

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--format", default="SilesiaLap")
    ap.add_argument("--seeds", default="1000000-1000019")
    ap.add_argument("--freewheel", action="store_true", help="the freewheel car")
    ap.add_argument("--json", help="write the rows here")
    a = ap.parse_args(argv)
    params = None
    if a.freewheel:
        from mvm_env.params import load_car

        params = load_car("freewheel")
    rows = run(a.format, parse_seeds(a.seeds), params)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    print(table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
