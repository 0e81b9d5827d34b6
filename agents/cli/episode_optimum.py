"""Per-episode circuit optimum (the episode's car and steady wind), cached."""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

from agents.cache import json_default
from agents.cli import prog, tool
from agents.optimal.episode import HELD_OUT_START, episode_optimum, parse_seeds
from mvm_env import CarParams


@tool("episode-optimum")
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog=prog("episode-optimum"), description=(
        "Per-episode circuit optimum (car and steady wind of the seed's episode), cached."))
    ap.add_argument("--format", default="SilesiaLap", help="a circuit format or env id")
    ap.add_argument("--seeds", default="nominal",
                    help=f"e.g. {HELD_OUT_START}-{HELD_OUT_START + 19}, or nominal")
    ap.add_argument("--freewheel", action="store_true", help="the car with a freewheel (DP)")
    ap.add_argument("--car", help="nominal car TOML (default: the default car)")
    ap.add_argument("--ds", type=float, help="NLP step [m] (default: per format)")
    ap.add_argument("--gusts", action="store_true",
                    help="the reference that also knows the episode's gusts")
    ap.add_argument("--no-replay", action="store_true")
    ap.add_argument("--no-cache", action="store_true", help="solve again, do not write")
    ap.add_argument("--json", help="write the list of results (without schedules) here")
    a = ap.parse_args(argv)
    params = CarParams.from_toml(a.car) if a.car else None
    rows = []
    for seed in parse_seeds(a.seeds):
        t0 = time.perf_counter()
        r = episode_optimum(a.format, seed, params=params, freewheel=a.freewheel or None,
                            settings={"ds": a.ds}, replay=not a.no_replay,
                            cache=not a.no_cache, gusts=a.gusts)
        rp = r.get("replay") or {}
        k = r["known"]
        print(f"{r['format']} seed {seed}: J* = {r['J_star_Wh']:.4f} Wh ({r['status']}, "
              f"{r['seconds']:.1f} s solve) m_driver {k['m_driver']:.1f} c1 {k['c1']:.3f} "
              f"roll {k['roll_scale']:.3f} V_batt {k['V_batt']:.2f} wind {k['wind_speed']:.2f} "
              f"m/s from {k['wind_from_deg']:.0f} deg; replay gap "
              f"{100 * rp.get('gap', math.nan):+.2f} %"
              + (f"; with gusts from {r['gust_iterations_Wh'][0]:.4f} Wh in "
                 f"{len(r['gust_iterations_Wh']) - 1} solves" if r.get("gusts") else "")
              + f" [{time.perf_counter() - t0:.0f} s]",
              flush=True)
        rows.append({kk: vv for kk, vv in r.items() if kk != "profile"} |
                    {"replay": {kk: vv for kk, vv in rp.items() if kk not in ("V", "M")}})
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1, default=json_default))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
