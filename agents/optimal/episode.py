"""The per-episode optimum of a circuit format: what the best driver who knows the episode's
car and steady wind in advance would spend (docs/circuit_metrics.md).

Given (env id / format / config, seed): reset the env with that seed, read what the optimum
may know in advance, build the env's race (``circuit_spec.race_from_env``) and solve it.

What the optimum knows (``KNOWN``): the car, including its randomised values (driver mass
m_driver, tyre peak friction c1, rolling resistance scale roll_scale, battery EMF V_batt),
and the episode's mean wind (speed, direction). What it does not know: the gusts (their
intensity, length scale and seed; the env draws them per control step), so its J* is that of
the steady wind. Gusts add drag on average (c_air E[(v + w + g)^2] > c_air (v + w)^2), so a
policy in the gusty episode cannot quite reach J*: ``replay`` reports that cost separately.
With ``gusts=True`` (``--gusts``) it also knows the gusts (``gust_optimum``: the race solved in
the head wind the gusts give along its own clock, a fixed point), the yardstick with the day's
luck taken out; its replay drives in those gusts.

The reference (``reference_optimum``, the one function to swap for a better freewheel
reference later):

* the paper's car: the distance-domain NLP (``circuit.solve_circuit``) on ds from
  ``SETTINGS`` (grid refinement < 0.05 %, docs/circuit_metrics.md), warm-started from the DP;
* a freewheel car (``powertrain.freewheel = True``): the DP of ``dp`` (it charges the rotor's
  spin-up at every re-coupling; the smooth NLP cannot).

Replay (paper's car only; ``circuit.replay`` has no freewheel driver): its speed-tracking
driver on the episode's car and steady head wind at the env's control step, then that V /
brake schedule run open loop in the env (1) with the steady wind only (the model gap of the
reduced model: J_replay vs J*) and (2) in the episode itself, gusts included.

Cache: one JSON per episode in episodes/<format>/ of ``agents.cache`` (new entries in
``cache_dir()``: $MVM_EPISODE_CACHE, else the user cache directory; reads there, then in the
shipped agents/data), named by a key over the format's task (track by content,
laps, stop zone, control step, time limit), the car's parameter hash, the known conditions,
the solver settings and ``CODE_VERSION``; the held-out evaluation reads it, never re-solves.

    python -m agents episode-optimum --format SilesiaLap --seeds 1000000-1000019
    python -m agents episode-optimum --format SilesiaStop --seeds nominal --no-replay
    python -m agents episode-optimum --format SilesiaLap --seeds 1000000-1000004 --freewheel
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from pathlib import Path

import numpy as np

from agents.cache import (EPISODE_ENV, find, json_default, params_hash, task_key, write_dir,
                          write_json)
from agents.drivers.policy import ObsDecoder, SchedulePolicy
from agents.drivers.rollout import rollout
from agents.optimal.circuit import replay, solve_circuit
from agents.optimal.circuit_spec import STOP_MARGIN, STOP_POINT, env_setup, race_from_env
from agents.optimal.dp import DP
from agents.optimal.quasi_steady import QSCar
from mvm_env import CarParams
from mvm_env.conditions import Wind, gust_series, wind_components
from mvm_env.env import MVMRaceEnv
from mvm_env.tasks import WH
from mvm_env.track import get_track

#: bump when the model or the transcription changes what a cached result means
CODE_VERSION = "episode-1"
#: bump when the replay driver changes (only entries with a replay carry it); replay-2: the
#: stop brake to the point and the relaunch at the optimum's first step (was +1.6 % a stop);
#: replay-3: the schedule's volts in the episode as a fraction of the episode's battery EMF
#: (was the nominal's: 1-2 % too much or too little voltage on a drawn V_batt)
REPLAY_VERSION = "replay-3"
#: the reference that knows the gusts (``gust_optimum``): version, fixed-point iterations and
#: tolerance on J*, and the spacing [m] of its gust profile (a control step is ~0.8 m)
GUST_VERSION = "gusts-1"
GUST_ITERS = 4
GUST_TOL = 1e-4
GUST_STEP = 0.25
#: the held-out condition seeds (docs/circuit_metrics.md): training resets use seeds
#: seed .. seed + n_envs - 1 and its eval env seed + 10_000 (agents.rl.experiment), so the
#: held-out range starts far above both
HELD_OUT_START = 1_000_000
#: the car's values the env randomises and the optimum reads from info["conditions"]
CAR_KNOWN = ("m_driver", "c1", "roll_scale", "V_batt")
#: everything the optimum knows in advance (the gusts' intensity, length and seed: not)
KNOWN = CAR_KNOWN + ("wind_speed", "wind_from_deg")
#: the gusts as info["conditions"] gives them (the reference with gusts knows these too)
GUST_KEYS = ("wind_intensity", "wind_length_m", "gust_seed")
#: solver settings per format: NLP step ds [m] and the DP warm start's (dv, ds); freewheel:
#: the DP's (dv, ds)
SETTINGS = {
    "SilesiaLap": {"ds": 2.0, "dp_grid": (0.05, 2.0), "tol": 1e-8, "fw_grid": (0.05, 1.0)},
    "SilesiaStop": {"ds": 2.0, "dp_grid": (0.05, 2.0), "tol": 1e-8, "fw_grid": (0.05, 1.0)},
    "SilesiaRace": {"ds": 4.0, "dp_grid": (0.05, 4.0), "tol": 1e-8, "fw_grid": (0.05, 2.0)},
}
_DEFAULT_SETTINGS = SETTINGS["SilesiaLap"]


def cache_dir(fmt=None) -> Path:
    """Where new per-episode optima go: $MVM_EPISODE_CACHE, else the user cache's episodes/."""
    base = write_dir("episodes", EPISODE_ENV)
    return base / fmt if fmt else base


def cached_path(fmt, key) -> Path:
    """An episode's cache entry: the write folder's, else the shipped one; where a new one goes
    if there is neither."""
    name = f"{fmt}/{key}.json"
    return find(name, "episodes", EPISODE_ENV) or cache_dir(fmt) / f"{key}.json"


# --- the episode --------------------------------------------------------------------------------
def read_episode(env="SilesiaLap", seed=None, config=None, params: CarParams | None = None,
                 randomize=True) -> dict:
    """The episode of a seed: {format, seed, config, params, conditions, known, setup}.

    env: an env id, a format name or a config dict; params: the nominal car (default: the
    config's, or the default car); randomize: draw the car and the wind (the held-out
    evaluation's setting). seed None: the nominal episode (nominal car, calm, no gusts).
    """
    cfg = dict(env) if isinstance(env, dict) else {}
    setup, fmt = env_setup(env, config)
    cfg = {**cfg, **(config or {}), "format": fmt}
    if params is not None:
        cfg["car"] = params
    if seed is None:
        cfg["randomize"] = False
        cfg.pop("wind", None)
    else:
        cfg.setdefault("randomize", randomize)

    e = MVMRaceEnv(config=cfg)
    _, info = e.reset(seed=None if seed is None else int(seed))
    cond = dict(info["conditions"])
    nominal = e._setup.params
    car = nominal.replace(**{k: float(cond[k]) for k in CAR_KNOWN})
    # the car is the env's own draw (a config that randomises more would break this)
    env_car = e._cars.cars[0]
    if params_hash(car) != params_hash(env_car):
        raise ValueError(f"seed {seed}: the env's car differs from the nominal car with "
                         f"{', '.join(CAR_KNOWN)} replaced; the optimum would not know it")
    e.close()
    known = {k: float(cond[k]) for k in KNOWN}
    return {"format": fmt, "seed": seed, "config": cfg, "params": car, "nominal": nominal,
            "conditions": cond, "known": known, "setup": e._setup}


def episode_race(ep: dict, stop_at=STOP_POINT):
    k = ep["known"]
    return race_from_env(ep["setup"].config, wind_speed=k["wind_speed"],
                         wind_from_deg=k["wind_from_deg"], stop_at=stop_at,
                         name=f"{ep['format']} seed {ep['seed']}")


def settings_for(fmt, **overrides) -> dict:
    s = dict(SETTINGS.get(fmt, _DEFAULT_SETTINGS))
    s.update({k: v for k, v in overrides.items() if v is not None})
    return s




def cache_key(ep: dict, settings: dict, stop_at=STOP_POINT, replay=True, gusts=False) -> str:
    """The entry's name: format's task, car hash, known conditions, solver settings, the stop
    point rule (formats with a stop zone), REPLAY_VERSION (or no replay) and CODE_VERSION; with
    gusts, also the gusts (intensity, length, seed) and GUST_VERSION."""
    has_stop = ep["setup"].task.course.stop_zone is not None
    if not has_stop:
        stop_at = None
    blob = {"task": task_key(ep["setup"]), "params": params_hash(ep["params"]),
            "known": {k: repr(float(v)) for k, v in ep["known"].items()},
            "settings": {k: list(v) if isinstance(v, tuple) else v for k, v in
                         sorted(settings.items())},
            "stop_at": stop_at, "stop_margin": STOP_MARGIN if has_stop else None,
            "replay": REPLAY_VERSION if replay else False,
            "code": CODE_VERSION}
    if gusts:                          # absent otherwise: the steady entries keep their names
        blob["gusts"] = {"version": GUST_VERSION, "iters": GUST_ITERS, "tol": GUST_TOL,
                         "step": GUST_STEP,
                         **{k: repr(ep["conditions"][k]) for k in GUST_KEYS}}
    return hashlib.sha256(json.dumps(blob, sort_keys=True, default=str).encode()).hexdigest()[:20]


# --- the reference ------------------------------------------------------------------------------
def reference_optimum(race, params: CarParams, settings: dict, log=print, warm=None) -> dict:
    """J* of a race for a car: the NLP (paper's car) or the DP (freewheel car); see the module
    docstring. Returns {method, J [J], Wh, T, status, seconds, x, v, t, ...} (arrays: numpy).
    warm: a previous NLP result to start from instead of the DP (paper's car)."""
    t0 = time.perf_counter()
    if params.powertrain.freewheel:
        dv, ds = settings["fw_grid"]
        car = QSCar.from_params(params, freewheel=True)
        r = DP(race, car, dv=dv, ds=ds).solve()
        return {"method": f"qs.DP(dv={dv}, ds={ds}), freewheel", "J": float(r.E), "Wh": r.Wh,
                "T": float(r.T), "status": "DP", "success": True, "spin_ups": int(r.spin_ups),
                "seconds": time.perf_counter() - t0, "x": r.x, "v": r.v, "t": r.t}

    car = QSCar.from_params(params)
    r = solve_circuit(race, car, settings["ds"], dp_grid=tuple(settings["dp_grid"]),
                      tol=settings["tol"], log=log, warm=warm)
    r["seconds_ipopt"] = r["seconds"]
    r["method"] = f"circuit NLP (ds={settings['ds']}, DP warm start {tuple(settings['dp_grid'])})"
    r["seconds"] = time.perf_counter() - t0           # everything: DP, build, IPOPT
    return r


def head_wind_fn(track, speed, from_deg, gusts=None):
    """(x [m], t [s]) -> the head wind [m/s] exactly as ``mvm_env.tasks.apply_wind`` (the
    track's heading interpolated linearly on its grid, head = -w.d): the steady wind, plus with
    gusts = (Wind, (n, 2) gust series, control dt) the gust of the control step at t."""
    w = Wind(speed=speed, from_deg=from_deg) if gusts is None else gusts[0]
    s_grid = np.arange(track.n) * track.ds
    hd = np.asarray(track.heading, float)
    L = track.length

    def f(x, t=0.0):
        s = x % L if track.closed else min(max(x, 0.0), L)
        h = float(np.interp(s, s_grid, hd))
        if gusts is None:
            return float(wind_components(w, h)[0])
        g, dt = gusts[1], gusts[2]
        k = min(max(int(t / dt + 1e-9), 0), len(g) - 1)
        return float(wind_components(w, h, g[k, 0], g[k, 1])[0])
    return f


def episode_wind(ep: dict):
    """The episode's whole wind (mean and gust parameters) as ``mvm_env.conditions.Wind``."""
    c, k = ep["conditions"], ep["known"]
    return Wind(speed=k["wind_speed"], from_deg=k["wind_from_deg"],
                intensity=float(c["wind_intensity"]), length_m=float(c["wind_length_m"]))


def episode_gusts(ep: dict, race) -> tuple:
    """(Wind, (n, 2) gusts along / across the mean wind per control step, control dt) over the
    race's time limit, as the env draws them (``mvm_env.conditions.gust_series``)."""
    wind = episode_wind(ep)
    dt = float(ep["setup"].control_dt)
    n = int(math.ceil(race.time_limit / dt)) + 2
    return wind, gust_series(wind, int(ep["conditions"]["gust_seed"]), n, dt), dt


def gust_head_profile(ep: dict, race, x, t, step=GUST_STEP) -> tuple:
    """((x...), (w...)): the gusts' head wind [m/s] (beyond the steady one) that a car at time
    t(x) meets along the driven distance x, exactly as the env draws and applies them (the gust
    of control step k held over it, head = -w.d at the car's heading)."""
    wind, g, dt = episode_gusts(ep, race)
    n = len(g)
    track = get_track(race.track)
    xs = np.append(np.arange(0.0, race.distance, step), race.distance)
    k = np.clip(np.floor(np.interp(xs, x, t) / dt + 1e-9).astype(np.int64), 0, n - 1)
    h = np.interp(np.mod(race.start_at + xs, track.length), track.s, np.unwrap(track.heading))
    w = wind_components(wind, h, g[k, 0], g[k, 1])[0] - wind_components(wind, h)[0]
    return tuple(xs.tolist()), tuple(np.round(w, 9).tolist())


def gust_optimum(ep: dict, race, settings: dict, first: dict, log=print) -> tuple:
    """The optimum that also knows the episode's gusts: the race solved with the head wind the
    gusts give along the previous solution's clock, until J* moves by < GUST_TOL (a fixed point
    of x -> t(x) -> gusts(x)). first: the steady-wind optimum. Returns (result, race, J per
    iteration)."""
    opt, Js = first, [float(first["J"])]
    for _ in range(GUST_ITERS):
        race_g = race.with_(gust_head=gust_head_profile(ep, race, opt["x"], opt["t"]))
        opt = reference_optimum(race_g, ep["params"], settings, log=log,
                                warm=None if ep["params"].powertrain.freewheel else opt)
        Js.append(float(opt["J"]))
        if abs(Js[-1] - Js[-2]) <= GUST_TOL * abs(Js[-2]):
            break
    return opt, race_g, Js


def run_schedule(V, M, config: dict, seeds, params=None) -> dict:
    """An open-loop V / brake schedule (one value per control step) in the env: race results
    per seed (``agents.drivers.rollout``). params: the car the schedule's volts are meant for (the
    action is a fraction of the battery EMF: the episode's car, not the config's nominal)."""
    dec = ObsDecoder(config, params)
    pol = SchedulePolicy(V, M, dec.control_dt, dec, name="schedule")
    return rollout(pol, config, seeds=list(seeds))["race"]


def _race_row(race, j=0) -> dict:
    out = {}
    for k, v in race.items():
        x = v[j]
        out[k] = x.item() if hasattr(x, "item") else x
    return out


def replay_episode(opt: dict, race, ep: dict, log=print) -> dict:
    """The optimum through the full physics (paper's car): the replay driver in the steady
    wind, then its schedule in the env (steady wind only; and the episode itself, gusts)."""
    setup = ep["setup"]
    k = ep["known"]
    track = get_track(race.track)
    # the reference that knows the gusts drives in them (by the clock, as the env has them)
    hw = head_wind_fn(track, k["wind_speed"], k["wind_from_deg"],
                      episode_gusts(ep, race) if race.gust_head else None)
    rp = replay(opt, race, ep["params"], control_dt=setup.control_dt, head_wind=hw, log=log)
    V, M = rp["V"], rp["M"]
    base = {kk: vv for kk, vv in ep["config"].items() if kk not in ("randomize", "wind")}
    steady = dict(base, car=ep["params"], randomize=False,
                  wind={"speed": k["wind_speed"], "from_deg": k["wind_from_deg"],
                        "intensity": 0.0})
    r1 = _race_row(run_schedule(V, M, steady, [0]))
    out = {"periods": int(rp["periods"]), "steady": r1,
           "gap": (r1["energy_Wh"] * WH - opt["J"]) / opt["J"] if r1["finished"] else math.nan,
           "V": np.round(V, 5).tolist(), "M": np.round(M, 4).tolist()}
    if ep["seed"] is not None:
        r2 = _race_row(run_schedule(V, M, ep["config"], [ep["seed"]], ep["params"]))
        out["episode"] = r2
        out["gust_cost"] = ((r2["energy_Wh"] - r1["energy_Wh"]) / r1["energy_Wh"]
                            if r1["finished"] and r2["finished"] else math.nan)
        if race.gust_head:             # its gap is in the conditions it solved for
            out["gap"] = ((r2["energy_Wh"] * WH - opt["J"]) / opt["J"] if r2["finished"]
                          else math.nan)
    log(f"[{race.name}] replay in the env, steady wind: {'finished' if r1['finished'] else 'DNF'}"
        f" {r1['time']:.2f} s, {r1['energy_Wh']:.3f} Wh (gap {100 * out['gap']:+.2f} %"
        f"{' in the episode' if race.gust_head else ''})"
        + (f"; in the episode (gusts): {out['episode']['energy_Wh']:.3f} Wh, "
           f"{'finished' if out['episode']['finished'] else out['episode'].get('dnf_reason')}"
           if "episode" in out else ""))
    return out


# --- cached per-episode optimum -----------------------------------------------------------------
def episode_optimum(env="SilesiaLap", seed=None, config=None, *, params=None, freewheel=None,
                    settings=None, stop_at=STOP_POINT, replay=True, cache=True, solve=True,
                    gusts=False, log=print) -> dict:
    """The cached per-episode optimum (module docstring): a JSON-able dict with J_star [J],
    J_star_Wh, the known conditions, solver status and times, and the replay (paper's car).

    params: the nominal car (default car); freewheel: its powertrain.freewheel (None: as the
    car has it). solve=False: raise FileNotFoundError instead of solving a missing entry.
    gusts: the reference that also knows the episode's gusts (``gust_optimum``, from the
    steady-wind solution); the nominal episode has none, so it is the steady one there.
    """
    if freewheel is not None:
        params = (params or CarParams()).replace(freewheel=bool(freewheel))
    ep = read_episode(env, seed, config, params)
    fmt = ep["format"]
    st = settings_for(fmt, **(settings or {}))
    fw = ep["params"].powertrain.freewheel
    do_replay = replay and not fw
    gusts = bool(gusts) and seed is not None
    key = cache_key(ep, st, stop_at, do_replay, gusts)
    path = cached_path(fmt, key)
    if cache and path.exists():
        return json.loads(path.read_text())
    if not solve:
        raise FileNotFoundError(f"{path}: no cached per-episode optimum for {fmt} seed {seed}"
                                f"{' with gusts' if gusts else ''}; run python -m "
                                f"agents.optimal.episode --format {fmt} --seeds "
                                f"{seed if seed is not None else 'nominal'}"
                                f"{' --freewheel' if fw else ''}{' --gusts' if gusts else ''}")
    race = episode_race(ep, stop_at)
    log(f"[{fmt}] seed {seed}: its per-episode optimum is not cached; solving it"
        f"{' with its gusts' if gusts else ''} (minutes)")
    t0 = time.perf_counter()
    opt = reference_optimum(race, ep["params"], st, log=log)
    Js = None
    if gusts:
        opt, race, Js = gust_optimum(ep, race, st, opt, log=log)
    seconds = time.perf_counter() - t0
    out = {"format": fmt, "seed": seed, "key": key, "code": CODE_VERSION,
           "params_hash": params_hash(ep["params"]), "freewheel": bool(fw),
           "known": ep["known"],
           "unknown": {} if gusts else {k: ep["conditions"][k] for k in GUST_KEYS},
           "gusts": {k: ep["conditions"][k] for k in GUST_KEYS} if gusts else None,
           "gust_iterations_Wh": None if Js is None else [J / WH for J in Js],
           "race": {"lap_length": race.lap_length, "laps": race.laps,
                    "time_limit": race.time_limit, "stops": list(race.stops),
                    "wind_speed": race.wind_speed, "wind_from_deg": race.wind_from_deg},
           "settings": st, "method": opt["method"], "J_star": float(opt["J"]),
           "J_star_Wh": float(opt["J"]) / WH, "T": float(opt["T"]),
           "status": opt.get("status"), "success": bool(opt.get("success", True)),
           "iterations": opt.get("iterations"), "seconds": seconds,
           "ipopt_seconds": opt.get("seconds_ipopt"),
           "dp": opt.get("dp"), "inf_pr": opt.get("inf_pr"), "inf_du": opt.get("inf_du"),
           "profile": {"x": np.round(opt["x"][::5], 3).tolist(),
                       "v": np.round(opt["v"][::5], 4).tolist()}}
    if do_replay:
        try:
            out["replay"] = replay_episode(opt, race, ep, log=log)
        except Exception as e:  # noqa: BLE001 - a failed replay is a result, not a crash
            out["replay"] = {"error": f"{type(e).__name__}: {e}"}
    if cache:
        write_json(cache_dir(fmt) / f"{key}.json", out, default=json_default)
    log(f"[{fmt}] seed {seed}: solved in {seconds:.0f} s, J*_c = {out['J_star_Wh']:.3f} Wh"
        f"{f' (cached in {cache_dir(fmt)})' if cache else ''}")
    return out


def reference_Wh(opt: dict, replayed=False) -> float:
    """The yardstick of one cached optimum [Wh]: its J* (the reduced model's), or replayed, the
    lower of J* and the energy its own schedule spends in the full car, open loop (in the
    steady wind; the optimum that knows the gusts: in its own gusty episode). The replay is an
    energy the car reached, so the full car's optimum is at most that; J* where it is a DNF."""
    J = float(opt["J_star_Wh"])
    if not replayed:
        return J
    rp = opt.get("replay") or {}
    run = rp.get("episode") if opt.get("gusts") else rp.get("steady")
    if run is None:
        why = rp.get("error", "solved with --no-replay, or a freewheel car")
        raise ValueError(f"{opt['format']} seed {opt['seed']}: the cached optimum has no "
                         f"replay ({why}); a replayed reference needs one")
    return min(J, float(run["energy_Wh"])) if run["finished"] else J


def parse_seeds(text: str) -> list:
    """'1000-1019', '5,7,9', 'nominal' (None), or a mix: '1000-1002,nominal'."""
    out = []
    for part in str(text).split(","):
        part = part.strip()
        if part == "nominal":
            out.append(None)
        elif "-" in part:
            a, b = part.split("-")
            out.extend(range(int(a), int(b) + 1))
        elif part:
            out.append(int(part))
    return out
