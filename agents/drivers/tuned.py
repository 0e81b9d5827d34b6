"""Tuned baselines: tuning a family on the simulator, and the cache of its tuned parameters.

Tuning maximises the env return (the race ranking) with ``agents.drivers.tuning`` (batched DE),
cached in ``baselines_<Format>.json`` (``agents.cache``: new tunings in the user cache
directory, reads there and then in the shipped agents/data) under the car's parameter hash and
the config.
The circuit families' cache key adds the track (by content), laps, stop zone and a fixed wind;
the 11-lap race is tuned with a small budget from the one-lap tuning of the same car (warm
start).
"""

from __future__ import annotations

import datetime
import difflib
import hashlib
import json
import time
from pathlib import Path

from agents.cache import BASELINE_ENV, params_hash, read_dirs, track_key, write_dir, write_json
from agents.drivers import circuit_baselines, straight_baselines
from agents.drivers.policy import ObsDecoder
from agents.drivers.rollout import rollout
from agents.drivers.tuning import de_tune, grid_refine
from mvm_env.env import default_config
from mvm_env.tasks import FORMATS as TASK_FORMATS
from mvm_env.tasks import get_format

STRAIGHT_FORMATS = ("Sprint", "TimeTrial", "EnergyBudget", "Eco")
CIRCUIT_FORMATS = ("SilesiaLap", "SilesiaStop", "SilesiaRace")
FORMATS = STRAIGHT_FORMATS + CIRCUIT_FORMATS
#: tuned controllers per format (the strong baseline is the best of these)
TUNED = {"Sprint": ("constant", "traction"), "TimeTrial": ("constant", "traction"),
         "EnergyBudget": ("constant", "traction", "pulse_glide"),
         "Eco": ("constant", "traction", "pulse_glide"),
         # circuits (agents.drivers.circuit_baselines): constant = constant voltage (+ the stop
         # manoeuvre where a stop is due), pulse_glide = the hill- and corner-aware one
         **{f: ("constant", "adaptive_cruise", "launch_cruise", "pulse_glide")
            for f in CIRCUIT_FORMATS}}
#: config keys that change what a tuned controller should be (besides the car)
_TASK_KEYS = ("format", "control_dt", "physics_dt", "distance", "time_limit",
              "energy_budget_Wh", "reward_weights", "track", "laps", "stop_zone", "wind")


def is_circuit(fmt) -> bool:
    return get_format(fmt).circuit is not None



def family(name, fmt, decoder):
    """(make_policy(X), bounds, x0, names) of a tuned family for a format."""
    if decoder.course is not None:
        return circuit_baselines.family(name, decoder)
    return straight_baselines.family(name, fmt, decoder)


def build(name, params_dict, decoder):
    """A Policy from a tuned family's parameter dict."""
    if decoder.course is not None:
        return circuit_baselines.build(name, params_dict, decoder)
    return straight_baselines.build(name, params_dict, decoder)


BUDGETS = {   # (popsize, maxiter) of the DE; small: the cache holds the result
    "default": {"popsize": 8, "maxiter": 8, "grid": (33, 17)},   # Sprint (short episodes)
    "long": {"popsize": 5, "maxiter": 5, "grid": (33, 17)},      # 60-144 s episodes
    "quick": {"popsize": 3, "maxiter": 3, "grid": (17, 9), "refine": False},
    "smoke": {"popsize": 2, "maxiter": 1, "grid": (5, 3), "refine": False},
    # circuits: a lap is ~1.2 s of CPU per car (a 2100 s race ~13 s), so small budgets; the
    # many-lap race starts from the one-lap tuning of the same car and track (warm start)
    "circuit": {"popsize": 3, "maxiter": 3, "grid": (17, 9), "refine": False},
    "race": {"popsize": 1, "maxiter": 1, "grid": (7, 3), "refine": False},
}


def tune(name, fmt, params=None, config=None, budget="default", seed=0) -> dict:
    """Tune one family for a format and car; returns the cache entry dict."""
    cfg = task_config(fmt, config)
    if params is not None:
        cfg["car"] = params
    dec = ObsDecoder(cfg)
    make, bounds, x0, names = family(name, fmt, dec)
    if dec.course is not None and dec.course.laps > 3 and len(bounds) > 1:
        x0 = _lap_warm_start(name, params, cfg, names) or x0
    if x0 is not None:      # the start inside the car's own bounds (a smaller battery's V_batt)
        x0 = [min(max(float(x), lo), hi) for x, (lo, hi) in zip(x0, bounds)]
    if budget == "default" and fmt != "Sprint":
        budget = "long"
        if is_circuit(fmt):
            laps = cfg.get("laps") or get_format(fmt).circuit.laps
            budget = "race" if laps > 3 else "circuit"
    b = BUDGETS[budget] if isinstance(budget, str) else budget
    t0 = time.perf_counter()
    if len(bounds) == 1:
        r = grid_refine_call(make, bounds, cfg, b["grid"])
    else:
        r = de_tune(make, bounds, cfg, x0=x0, popsize=b["popsize"], maxiter=b["maxiter"],
                    seed=seed, refine=b.get("refine", True))
    pars = dict(zip(names, r["x"]))
    pol = build(name, pars, dec)
    res = rollout(pol, cfg, seeds=[0])
    race = {k: (v[0].item() if hasattr(v[0], "item") else v[0]) for k, v in res["race"].items()}
    return {"params": pars, "return": float(res["return"][0]), "race": race,
            "evaluations": r["evaluations"], "wall_time": round(time.perf_counter() - t0, 1),
            "budget": budget if isinstance(budget, str) else dict(budget)}


def _lap_warm_start(name, params, cfg, names):
    """x0 for a many-lap circuit race: the cached one-lap tuning of the same car, track and
    stop zone (SilesiaLap, or SilesiaStop with a stop zone), if there is one."""
    cfg1 = {k: v for k, v in cfg.items() if k not in ("laps", "time_limit", "car")}
    stop = cfg.get("stop_zone") or get_format(cfg["format"]).circuit.stop_zone
    cfg1["format"] = "SilesiaStop" if stop else "SilesiaLap"
    try:
        e = tuned_entry(name, cfg1["format"], params, cfg1, tune_missing=False)
    except KeyError:
        return None
    p = e["params"]
    if not all(k in p for k in names):
        return None
    return [float(p[k]) for k in names]             # tune() puts it inside the bounds


def grid_refine_call(make, bounds, cfg, grid):
    (lo, hi), = bounds
    return grid_refine(make, lo, hi, cfg, n1=grid[0], n2=grid[1])


# --- cache -----------------------------------------------------------------------------------
def task_config(fmt, config):
    """The config keys of ``config`` that change a tuning, with the format checked."""
    if fmt not in TASK_FORMATS:
        close = difflib.get_close_matches(str(fmt), list(TASK_FORMATS), n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ValueError(f"format = {fmt!r}: unknown race format{hint} (valid: "
                         f"{', '.join(TASK_FORMATS)})")
    cfg = {k: v for k, v in dict(config or {}).items() if k in _TASK_KEYS}
    cfg["format"] = fmt
    return cfg



def config_key(cfg) -> str:
    full = default_config()
    full.update({k: v for k, v in cfg.items() if k != "car"})
    sub = {k: full[k] for k in _TASK_KEYS}
    if not is_circuit(full["format"]):       # straight formats: the keys they always had
        for k in ("track", "laps", "stop_zone", "wind"):
            sub.pop(k)
    else:
        sub["track"] = track_key(sub["track"])
    return hashlib.sha256(json.dumps(sub, sort_keys=True, default=str).encode()).hexdigest()[:16]


def cache_path(fmt, cache_dir=None) -> Path:
    """The file new tunings of a format go to: in cache_dir, else $MVM_BASELINE_CACHE, else
    the user cache directory (``agents.cache.write_dir``); never the shipped one."""
    return write_dir(env=BASELINE_ENV, cache_dir=cache_dir) / f"baselines_{fmt}.json"


def _load_cache(path: Path) -> dict:
    if not path.exists():
        return {"entries": {}}
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: corrupt baseline cache ({e}); delete it to re-tune") from None
    if not isinstance(data, dict) or not isinstance(data.get("entries"), dict):
        raise ValueError(f"{path}: not a baseline cache (needs an 'entries' table); delete it "
                         "to re-tune")
    return data


def tuned_entry(name, fmt, params=None, config=None, *, cache_dir=None, tune_missing=True,
                save=True, budget="default", retune=False) -> dict:
    """The cached tuning of family ``name`` (tuning and caching it when missing).

    Looks in the write folder (``cache_path``: cache_dir, $MVM_BASELINE_CACHE or the user
    cache directory) and then in the shipped agents/data; new tunings are merged into the
    write folder's file only (the shipped file is never written). retune: tune again and keep
    whichever of the cached and the new tuning scores higher.
    """
    cfg = task_config(fmt, config)
    key = f"{params_hash(params)[:16]}-{config_key(cfg)}"
    path = cache_path(fmt, cache_dir)
    cached = None
    for d in read_dirs(env=BASELINE_ENV, cache_dir=cache_dir):
        entry = _load_cache(d / path.name)["entries"].get(key, {})
        if name in entry:
            cached = entry[name]
            break
    if cached is not None and not retune:
        return cached
    if cached is None and not tune_missing:
        raise KeyError(f"{path}: no tuned {name!r} for this car/config (key {key}); "
                       "run `python -m agents baselines --format " + fmt + "`")
    res = tune(name, fmt, params, cfg, budget=budget)
    if cached is not None and cached["return"] >= res["return"]:
        return cached
    if save:
        data = _load_cache(path)          # re-read: another process may have added entries
        ent = data["entries"].setdefault(key, {})
        ent[name] = res
        ent["_meta"] = {"params_hash": params_hash(params), "config": {
            k: (track_key(v) if k == "track" else v) for k, v in cfg.items() if k != "car"},
            "updated": datetime.datetime.now(datetime.timezone.utc).isoformat(
                timespec="seconds")}
        write_json(path, data, indent=1, default=float)
    return res


def tuned_policy(name, fmt, params=None, config=None, **kw):
    """The tuned Policy of family ``name`` ("strong": the best tuned family of the format)."""
    cfg = task_config(fmt, config)
    if name == "strong":
        best, best_name = None, None
        for fam in TUNED[fmt]:
            e = tuned_entry(fam, fmt, params, cfg, **kw)
            if best is None or e["return"] > best["return"]:
                best, best_name = e, fam
        name, entry = best_name, best
    else:
        if name not in TUNED[fmt]:
            raise ValueError(f"baseline = {name!r} is not tuned for {fmt} (tuned there: "
                             f"{', '.join(TUNED[fmt])})")
        entry = tuned_entry(name, fmt, params, cfg, **kw)
    pol = build(name, entry["params"], decoder_for(cfg, params))
    pol.tuned = entry
    return pol


def decoder_for(cfg, params=None):
    """The ObsDecoder of a task config and car."""
    dcfg = dict(cfg)
    if params is not None:
        dcfg["car"] = params
    return ObsDecoder(dcfg)
