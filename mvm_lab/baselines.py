"""Baseline drivers: idle, full voltage, best constant voltage, traction-control launch,
pulse-and-glide; tuned on the simulator and cached per format and car.

    >>> pol = get_baseline("traction", "Sprint")          # tuned (cache or tune now)
    >>> pol = get_baseline("strong", "Eco")               # the best tuned one of the format
    >>> a = pol(obs)                                      # Policy interface (mvm_lab.policy)

Controllers (physical quantities decoded from the observation with the env's scales):

* ``idle``: no voltage, no brake.           * ``full``: V = V_max throughout.
* ``constant``: V = (u + 1)/2 V_max, u tuned (grid, then a finer grid).
* ``traction``: launch traction control. Full voltage at i12 = 8 spins the rear wheels
  (slip ~0.9, mu 0.74 instead of the Pacejka peak 0.9 at slip ~0.1, paper Figure 17). The
  voltage a series motor needs to deliver the grip-limited current I* at motor speed omega
  is V = I* R_total + L_sr(I*) I* omega, linear in the speed: so V = V0 + k v (feed-forward,
  tuned V0 [V], k [V s/m]) minus a slip feedback g V_max (slip_b - 0.1)+ holds the slip near
  the peak; then full voltage, or a cruise speed v_cruise [m/s] (P control), and a final
  coast over the last d_coast [m] (goal formats) or t_coast [s] (timed formats).
* ``pulse_glide``: V = u_on-level (with the traction ramp) until v_high, coast until v_low
  (hysteresis read from the observed last action, so the policy is stateless and batches),
  final coast as above.

Circuit formats (SilesiaLap, SilesiaStop, SilesiaRace, or any track / lap count / stop zone
through the config; ``mvm_lab.circuit_baselines``): ``constant`` (constant voltage, plus the
stop manoeuvre where a stop is due), ``adaptive_cruise`` (set speed = f x distance left / time
left, corner and stop limits, PI on the voltage), ``launch_cruise`` (launch, cruise, roll-down
to the line and into the stop zone) and ``pulse_glide`` (the hill- and corner-aware one).
Their cache key adds the track (by content), laps, stop zone and a fixed wind; the 11-lap race
is tuned with a small budget from the one-lap tuning of the same car (warm start).

Tuning maximises the env return (the race ranking) with ``mvm_lab.tuning`` (batched DE), cached
in ``mvm_lab/cache/baselines_<Format>.json`` under the car's parameter hash and the config.
"""

from __future__ import annotations

import datetime
import hashlib
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from .keys import track_key
from .policy import BasePolicy, ConstantPolicy, ObsDecoder

CACHE_DIR = Path(__file__).resolve().parent / "cache"
STRAIGHT_FORMATS = ("Sprint", "TimeTrial", "EnergyBudget", "Eco")
CIRCUIT_FORMATS = ("SilesiaLap", "SilesiaStop", "SilesiaRace")
FORMATS = STRAIGHT_FORMATS + CIRCUIT_FORMATS
S_PEAK = 0.10   # [-] Pacejka peak slip of the default tyre (c3 = 7.936, c4 = -10)
#: names get_baseline accepts; "strong" = the best tuned controller of the format
BASELINES = ("idle", "full", "constant", "traction", "pulse_glide", "adaptive_cruise",
             "launch_cruise", "plan_tracker", "replan", "strong")
#: circuit drivers that are not tuned: their parameters are the defaults of their class
UNTUNED = ("plan_tracker", "replan")
#: tuned controllers per format (the strong baseline is the best of these)
TUNED = {"Sprint": ("constant", "traction"), "TimeTrial": ("constant", "traction"),
         "EnergyBudget": ("constant", "traction", "pulse_glide"),
         "Eco": ("constant", "traction", "pulse_glide"),
         # circuits (mvm_lab.circuit_baselines): constant = constant voltage (+ the stop
         # manoeuvre where a stop is due), pulse_glide = the hill- and corner-aware one
         **{f: ("constant", "adaptive_cruise", "launch_cruise", "pulse_glide")
            for f in CIRCUIT_FORMATS}}
#: config keys that change what a tuned controller should be (besides the car)
_TASK_KEYS = ("format", "control_dt", "physics_dt", "distance", "time_limit",
              "energy_budget_Wh", "reward_weights", "track", "laps", "stop_zone", "wind")


def is_circuit(fmt) -> bool:
    from mvm_env.tasks import get_format

    return get_format(fmt).circuit is not None


def params_hash(params=None) -> str:
    """sha256 of the car's parameter dict (JSON, sorted keys) -- as mvm_lab.optimal's."""
    from mvm_env import CarParams

    params = params or CarParams()
    blob = json.dumps(params.to_dict(), sort_keys=True, default=float).encode()
    return hashlib.sha256(blob).hexdigest()


def _as_col(x, n):
    return np.broadcast_to(np.asarray(x, dtype=np.float64), (n,))


class TractionPolicy(BasePolicy):
    """Traction-control launch, then full voltage / cruise, then coast (module docstring).

    Parameters may be scalars or arrays (n,) (one candidate per batch row).
    """

    def __init__(self, decoder: ObsDecoder, V0=26.0, k=8.0, g=0.0, v_cruise=np.inf,
                 d_coast=0.0, t_coast=0.0, name="traction"):
        self.dec = decoder
        self.V_max = decoder.params.battery.V_batt
        self.V0, self.k, self.g = V0, k, g
        self.v_cruise, self.d_coast, self.t_coast = v_cruise, d_coast, t_coast
        self.has_goal = decoder.task.distance is not None
        self.name = name

    def voltage(self, d, n):
        v = d["v"]
        V = _as_col(self.V0, n) + _as_col(self.k, n) * v
        V = V - _as_col(self.g, n) * self.V_max * np.maximum(d["slip_b"] - S_PEAK, 0.0)
        vc = _as_col(self.v_cruise, n)
        cruise = np.isfinite(vc)
        if cruise.any():   # P control with a 0.5 m/s band below the set speed
            Vc = self.V_max * np.clip((vc - v) / 0.5, 0.0, 1.0)
            V = np.where(cruise, np.minimum(V, Vc), V)
        return V

    def act(self, obs):
        n = len(obs)
        d = self.dec(obs)
        V = np.clip(self.voltage(d, n), 0.0, self.V_max)
        coast = d["t_remaining"] < _as_col(self.t_coast, n)
        if self.has_goal:
            coast |= d["x_remaining"] < _as_col(self.d_coast, n)
        V = np.where(coast, 0.0, V)
        a = np.full((n, 2), -1.0, dtype=np.float32)
        a[:, 0] = 2.0 * V / self.V_max - 1.0
        return a


class PulseGlidePolicy(TractionPolicy):
    """Pulse (u_on level, traction ramp) up to v_high, glide (V = 0) down to v_low, coast."""

    def __init__(self, decoder: ObsDecoder, u_on=0.0, v_low=6.0, v_high=8.0, d_coast=0.0,
                 t_coast=0.0, V0=26.0, k=8.0, name="pulse_glide"):
        super().__init__(decoder, V0=V0, k=k, d_coast=d_coast, t_coast=t_coast, name=name)
        self.u_on, self.v_low, self.v_high = u_on, v_low, v_high

    def voltage(self, d, n):
        v = d["v"]
        was_on = d["a_voltage"] > -1.0 + 1e-6      # the last action, as observed
        on = (v < _as_col(self.v_low, n)) | (was_on & (v < _as_col(self.v_high, n)))
        V_on = np.minimum(0.5 * (_as_col(self.u_on, n) + 1.0) * self.V_max,
                          _as_col(self.V0, n) + _as_col(self.k, n) * v)
        return np.where(on, V_on, 0.0)


# --- parametrised families for tuning ---------------------------------------------------------
def _family(name, fmt, decoder):
    """(make_policy(X), bounds, x0, names) of a tuned family for a format."""
    if decoder.course is not None:
        from .circuit_baselines import family

        return family(name, decoder)
    has_goal = decoder.task.distance is not None
    coast_key = "d_coast" if has_goal else "t_coast"
    coast_hi = 0.4 * (decoder.task.distance or 0.0) if has_goal else 0.4 * decoder.task.time_limit
    if name == "constant":
        return (lambda X: ConstantPolicy(X[:, 0], -1.0, name="constant"),
                [(-1.0, 1.0)], None, ["u"])
    if name == "traction":
        if fmt in ("Sprint", "TimeTrial"):
            names = ["V0", "k", "g"]
            bounds = [(5.0, 50.9), (0.0, 30.0), (0.0, 3.0)]
            x0 = [26.0, 8.0, 0.0]

            def make(X):
                return TractionPolicy(decoder, V0=X[:, 0], k=X[:, 1], g=X[:, 2])
        else:                       # launch, cruise at v_cruise, coast to the end
            names = ["V0", "k", "v_cruise", coast_key]
            bounds = [(5.0, 50.9), (0.0, 30.0), (3.0, 15.0), (0.0, coast_hi)]
            x0 = [26.0, 8.0, 8.0, 0.1 * coast_hi]

            def make(X):
                return TractionPolicy(decoder, V0=X[:, 0], k=X[:, 1], v_cruise=X[:, 2],
                                      **{coast_key: X[:, 3]})
        return make, bounds, x0, names
    if name == "pulse_glide":
        names = ["u_on", "v_low", "dv", coast_key]
        bounds = [(-0.8, 1.0), (2.0, 12.0), (0.2, 8.0), (0.0, coast_hi)]
        x0 = [-0.2, 6.0, 3.0, 0.1 * coast_hi]

        def make(X):
            return PulseGlidePolicy(decoder, u_on=X[:, 0], v_low=X[:, 1],
                                    v_high=X[:, 1] + X[:, 2], **{coast_key: X[:, 3]})
        return make, bounds, x0, names
    raise ValueError(f"baseline = {name!r}: no tuned family (tuned: constant, traction, "
                     "pulse_glide)")


def _build(name, params_dict, decoder):
    """A Policy from a tuned family's parameter dict."""
    if name == "plan_tracker":
        from .plan_tracker import PlanTracker, freewheel_tracker

        if decoder.params.powertrain.freewheel:
            return freewheel_tracker(decoder, **params_dict)
        return PlanTracker(decoder, **params_dict)
    if name == "replan":
        from .replan import ReplanDriver

        return ReplanDriver(decoder, **params_dict)
    if decoder.course is not None:
        from .circuit_baselines import build

        return build(name, params_dict, decoder)
    if name == "constant":
        return ConstantPolicy(params_dict["u"], -1.0, name="constant")
    kw = dict(params_dict)
    if name == "traction":
        return TractionPolicy(decoder, **kw)
    if name == "pulse_glide":
        kw["v_high"] = kw["v_low"] + kw.pop("dv")
        return PulseGlidePolicy(decoder, **kw)
    raise ValueError(name)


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
    cfg = _task_config(fmt, config)
    if params is not None:
        cfg["car"] = params
    dec = ObsDecoder(cfg)
    make, bounds, x0, names = _family(name, fmt, dec)
    if dec.course is not None and dec.course.laps > 3 and len(bounds) > 1:
        x0 = _lap_warm_start(name, params, cfg, names, bounds) or x0
    if budget == "default" and fmt != "Sprint":
        budget = "long"
        if is_circuit(fmt):
            laps = cfg.get("laps") or _task_format(fmt).circuit.laps
            budget = "race" if laps > 3 else "circuit"
    b = BUDGETS[budget] if isinstance(budget, str) else budget
    t0 = time.perf_counter()
    if len(bounds) == 1:
        r = grid_refine_call(make, bounds, cfg, b["grid"])
    else:
        from .tuning import de_tune

        r = de_tune(make, bounds, cfg, x0=x0, popsize=b["popsize"], maxiter=b["maxiter"],
                    seed=seed, refine=b.get("refine", True))
    pars = dict(zip(names, r["x"]))
    pol = _build(name, pars, dec)
    from .rollout import rollout

    res = rollout(pol, cfg, seeds=[0])
    race = {k: (v[0].item() if hasattr(v[0], "item") else v[0]) for k, v in res["race"].items()}
    return {"params": pars, "return": float(res["return"][0]), "race": race,
            "evaluations": r["evaluations"], "wall_time": round(time.perf_counter() - t0, 1),
            "budget": budget if isinstance(budget, str) else dict(budget)}


def _lap_warm_start(name, params, cfg, names, bounds):
    """x0 for a many-lap circuit race: the cached one-lap tuning of the same car, track and
    stop zone (SilesiaLap, or SilesiaStop with a stop zone), if there is one."""
    cfg1 = {k: v for k, v in cfg.items() if k not in ("laps", "time_limit", "car")}
    stop = cfg.get("stop_zone") or _task_format(cfg["format"]).circuit.stop_zone
    cfg1["format"] = "SilesiaStop" if stop else "SilesiaLap"
    try:
        e = tuned_entry(name, cfg1["format"], params, cfg1, tune_missing=False)
    except KeyError:
        return None
    p = e["params"]
    if not all(k in p for k in names):
        return None
    return [min(max(float(p[k]), lo), hi) for k, (lo, hi) in zip(names, bounds)]


def grid_refine_call(make, bounds, cfg, grid):
    from .tuning import grid_refine

    (lo, hi), = bounds
    return grid_refine(make, lo, hi, cfg, n1=grid[0], n2=grid[1])


# --- cache -----------------------------------------------------------------------------------
def _task_config(fmt, config):
    from mvm_env.tasks import FORMATS as TASK_FORMATS

    if fmt not in TASK_FORMATS:
        import difflib

        close = difflib.get_close_matches(str(fmt), list(TASK_FORMATS), n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ValueError(f"format = {fmt!r}: unknown race format{hint} (valid: "
                         f"{', '.join(TASK_FORMATS)})")
    cfg = {k: v for k, v in dict(config or {}).items() if k in _TASK_KEYS}
    cfg["format"] = fmt
    return cfg


def _task_format(fmt):
    from mvm_env.tasks import get_format

    return get_format(fmt)


def _config_key(cfg) -> str:
    from mvm_env.env import default_config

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
    return Path(cache_dir or CACHE_DIR) / f"baselines_{fmt}.json"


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


def _write_dir(cache_dir):
    """Where new tunings go: cache_dir, else $MVM_BASELINE_CACHE, else the shipped cache."""
    return Path(cache_dir or os.environ.get("MVM_BASELINE_CACHE") or CACHE_DIR)


def tuned_entry(name, fmt, params=None, config=None, *, cache_dir=None, tune_missing=True,
                save=True, budget="default", retune=False) -> dict:
    """The cached tuning of family ``name`` (tuning and caching it when missing).

    Looks in the write folder (cache_dir / $MVM_BASELINE_CACHE) and then in the shipped
    mvm_lab/cache; new tunings are written to the write folder only. retune: tune again and
    keep whichever of the cached and the new tuning scores higher.
    """
    cfg = _task_config(fmt, config)
    key = f"{params_hash(params)[:16]}-{_config_key(cfg)}"
    path = cache_path(fmt, _write_dir(cache_dir))
    cached = None
    for p in dict.fromkeys([path, cache_path(fmt, CACHE_DIR)]):
        entry = _load_cache(p)["entries"].get(key, {})
        if name in entry:
            cached = entry[name]
            break
    if cached is not None and not retune:
        return cached
    if cached is None and not tune_missing:
        raise KeyError(f"{path}: no tuned {name!r} for this car/config (key {key}); "
                       "run `python -m mvm_lab.baselines --format " + fmt + "`")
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
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(data, indent=1, default=float))
        tmp.replace(path)
    return res


def get_baseline(name, fmt, params=None, config=None, *, cache_dir=None, tune_missing=True,
                 save=True, budget="default"):
    """A baseline Policy by name for a format and car (tuned ones from the cache or tuned now).

    name: idle, full, constant (best constant voltage), traction, pulse_glide, strong.
    """
    if name not in BASELINES:
        import difflib

        close = difflib.get_close_matches(str(name), BASELINES, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ValueError(f"baseline = {name!r}: unknown{hint} (valid: {', '.join(BASELINES)})")
    cfg = _task_config(fmt, config)
    if name == "idle":
        return ConstantPolicy(-1.0, -1.0, name="idle")
    if name == "full":
        return ConstantPolicy(1.0, -1.0, name="full")
    kw = dict(cache_dir=cache_dir, tune_missing=tune_missing, save=save, budget=budget)
    if name in UNTUNED:
        if not is_circuit(fmt):
            raise ValueError(f"baseline = {name!r}: a circuit driver (formats "
                             f"{', '.join(CIRCUIT_FORMATS)}), not {fmt}")
        entry = {"params": {}}                    # its class's defaults
    elif name == "strong":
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
    dcfg = dict(cfg)
    if params is not None:
        dcfg["car"] = params
    pol = _build(name, entry["params"], ObsDecoder(dcfg))
    pol.tuned = entry
    return pol


def main(argv=None):
    import argparse

    ap = argparse.ArgumentParser(prog="python -m mvm_lab.baselines",
                                 description="tune and cache the baselines of a format")
    ap.add_argument("--format", default="all", choices=FORMATS + ("all", "circuits"),
                    help="a format; all: every format; circuits: the three circuit formats")
    ap.add_argument("--car", help="car parameter TOML or a shipped car: default, freewheel "
                         "(mvm_env/data/cars; default: the default car)")
    ap.add_argument("--budget", default="default", choices=list(BUDGETS))
    ap.add_argument("--retune", action="store_true",
                    help="tune again; keep the better of the cached and the new tuning")
    a = ap.parse_args(argv)
    from mvm_env.params import load_car

    params = load_car(a.car) if a.car else None
    fmts = {"all": FORMATS, "circuits": CIRCUIT_FORMATS}.get(a.format, (a.format,))
    for fmt in fmts:
        for fam in TUNED[fmt]:
            e = tuned_entry(fam, fmt, params, budget=a.budget, retune=a.retune)
            r = e["race"]
            print(f"{fmt:12s} {fam:16s} return {e['return']:.6f}  "
                  f"{'finished' if r['finished'] else 'DNF'}  time {r['time']:.3f} s  "
                  f"distance {r['distance']:.2f} m  energy {r['energy_Wh']:.3f} Wh  params "
                  f"{ {k: round(v, 4) for k, v in e['params'].items()} }", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
