"""Every number the shipped caches give, recomputed through the toolkit, as one JSON file.

    .venv/bin/python benchmarks/cache_numbers.py out.json                 # ~6 min on 2 cores
    .venv/bin/python benchmarks/cache_numbers.py out.json --compare before.json

What it recomputes from ``agents/data`` (the default car and the freewheel car):

* every tuned baseline entry: its policy rolled out (seed 0): return and energy, beside the
  return the entry records;
* every straight-format optimum: its schedule replayed in the env (the objective, beside J*),
  and the table of the cached optima;
* the plan tracker on SilesiaLap, SilesiaStop and SilesiaRace, both cars (nominal; on the lap
  formats also two random-condition seeds);
* every per-episode optimum: found again under the key the code computes now, and its
  yardsticks (J*, and replayed where it has a replay).

A refactor that must not change behaviour gives the same file before and after (``--compare``
lists every number that moved). When the physics changes, the recorded returns beside the
recomputed ones show which caches to regenerate.
"""

import argparse
import glob
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mvm_env import CarParams  # noqa: E402
from mvm_env.params import load_car  # noqa: E402

from agents.baselines import build, get_baseline  # noqa: E402
from agents.cache import SHIPPED, params_hash  # noqa: E402
from agents.drivers.policy import ObsDecoder  # noqa: E402
from agents.drivers.rollout import rollout  # noqa: E402
from agents.drivers.tuned import task_config  # noqa: E402
from agents.optimal import episode as E  # noqa: E402
from agents.optimal.spec import race_spec, replay  # noqa: E402
from agents.optimal.straight_cache import cache_table, load_optimum  # noqa: E402

STRAIGHT = ("Sprint", "TimeTrial", "EnergyBudget", "Eco")


def baselines(cars, out):
    for f in sorted(SHIPPED.glob("baselines_*.json")):
        fmt = f.stem.split("_", 1)[1]
        for key, ent in sorted(json.loads(f.read_text())["entries"].items()):
            meta = ent.get("_meta", {})
            car = cars.get(meta.get("params_hash"))
            cfg = dict(meta.get("config", {}))
            if car is None or str(cfg.get("track") or "").startswith(("track:", "file:")):
                continue                        # another car, or a track known by content
            for fam, e in sorted(ent.items()):
                if fam == "_meta":
                    continue
                dc = dict(task_config(fmt, cfg), car=car)
                r = rollout(build(fam, e["params"], ObsDecoder(dc)), dc, seeds=[0])
                out[f"baseline/{fmt}/{key}/{fam}"] = [float(r["return"][0]),
                                                      float(r["race"]["energy_Wh"][0]),
                                                      e["return"]]


def optima(out):
    for fmt in STRAIGHT:
        o = load_optimum(fmt)
        r = replay(o["V"], o["M_brake"], race_spec(fmt))
        out[f"optimum/{fmt}"] = [float(r["objective"]), o["J_star"]]
    out["cache_table"] = cache_table()


def plans(out):
    for fmt in ("SilesiaLap", "SilesiaStop", "SilesiaRace"):
        for name, car in (("paper", None), ("freewheel", load_car("freewheel"))):
            pol = get_baseline("plan_tracker", fmt, car, tune_missing=False)
            cfg = {"format": fmt} if car is None else {"format": fmt, "car": car}
            r = rollout(pol, cfg, seeds=[0])
            out[f"plan_tracker/{fmt}/{name}/nominal"] = [float(r["return"][0]),
                                                         float(r["race"]["energy_Wh"][0])]
            if fmt != "SilesiaRace":
                r = rollout(pol, dict(cfg, randomize=True), seeds=[1000000, 1000001])
                out[f"plan_tracker/{fmt}/{name}/random"] = [float(x)
                                                            for x in r["race"]["energy_Wh"]]


def episodes(out):
    found, missing = 0, []
    for f in sorted(glob.glob(str(SHIPPED / "episodes" / "*" / "*.json"))):
        e = json.loads(Path(f).read_text())
        kw = dict(solve=False, freewheel=e["freewheel"], gusts=e.get("gusts") is not None,
                  log=lambda *a, **k: None)
        if "replay" not in e and not e["freewheel"]:
            kw["replay"] = False
        try:
            g = E.episode_optimum(e["format"], e["seed"], **kw)
        except Exception as ex:  # noqa: BLE001 - an entry the code no longer finds is a result
            missing.append(f"{Path(f).name}: {type(ex).__name__}: {ex}"[:200])
            continue
        found += g["key"] == e["key"]
        replayed = bool(g.get("replay")) and "error" not in g["replay"]
        out[f"episode/{e['format']}/{e['seed']}/{e['freewheel']}/{e.get('gusts') is not None}"] \
            = [E.reference_Wh(g), E.reference_Wh(g, replayed=replayed)]
    out["episode_found"], out["episode_missing"] = found, missing


def compare(a, b):
    keys = sorted(set(a) | set(b))
    return [f"{k}: {a.get(k)!r} -> {b.get(k)!r}"[:300] for k in keys if a.get(k) != b.get(k)]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", help="the JSON file to write")
    ap.add_argument("--compare", help="a file of an earlier run: list what moved")
    a = ap.parse_args()
    os.environ.setdefault("MVM_CACHE_DIR", str(Path(a.out).resolve().parent / "cache_numbers"))
    cars = {params_hash(c): c for c in (CarParams(), load_car("freewheel"))}
    out, t0 = {}, time.perf_counter()
    for part in (lambda o: baselines(cars, o), optima, plans, episodes):
        part(out)
    Path(a.out).write_text(json.dumps(out, indent=1, sort_keys=True))
    print(f"{len(out)} numbers in {time.perf_counter() - t0:.0f} s: {a.out}")
    if a.compare:
        moved = compare(json.loads(Path(a.compare).read_text()), out)
        print("\n".join(moved) if moved else f"the same as {a.compare}")
        return 1 if moved else 0
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
