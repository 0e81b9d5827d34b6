"""Fuzz harness ("never silent"): random cars and configs through simulate() and the env.

    .venv/bin/python benchmarks/fuzz.py --cars 10000 --env-steps 1000000 --workers 2 --seed 0 \
        --out out/fuzz
    .venv/bin/python benchmarks/fuzz.py --seed 0 --replay car-123     # one case, in-process
    .venv/bin/python benchmarks/fuzz.py --seed 0 --show car-123       # its spec and snippet

Two parts, each case run in a worker subprocess (so a segfault or a hang is counted, attributed
to its case, and the run goes on with a fresh worker):

* ``--cars N`` car / config cases (ids ``car-<i>``):
  - ``sim`` (80 %): a fuzzed CarParams (a random subset of the numeric fields, each drawn
    log-uniform over 1e-3x..1e3x its default, sign kept, or 0.1x..10x; for v_wind, default 0,
    +-1e-3..100 m/s; 10 % of cars also get one extreme value: 0, negative, NaN, +-inf, 1e300,
    1e-300, 10**400 or a non-number; 10 % a perturbed table; 25 % the paper's model forms),
    then ``simulate()`` for 2-5 s at control_dt 0.1 with a random launch / cruise / coast /
    brake schedule (one value per control interval), 10 % on the hilly Silesia track;
  - ``sim_cfg`` (8 %): a mildly fuzzed car with fuzzed simulate arguments (dt, control_dt,
    record_dt, duration, schedule values, y0);
  - ``env_cfg`` (12 %): gym.make / gym.make_vec with a fuzzed config (format, control_dt,
    physics_dt from 1e-300 to 1e300 and NaN, randomize, randomize_ranges, distance,
    time_limit, energy_budget_Wh, car) and a short episode of random actions.
* ``--env-steps M`` env steps (ids ``env-<j>``, 2000 car-steps each): gym.make (75 %) or
  gym.make_vec with 4 cars (25 %), randomize=True (70 %) or a fuzzed valid car, random
  actions (uniform, sticky, full throttle, launch-then-brake, out of the Box) with a NaN / inf
  component now and then (it must raise ValueError naming the action).
* ``INPUT_CASES``: fixed inputs, each once accepted or refused without naming what was wrong
  (a huge time_limit, a control_dt below the integrator's floor, actions that are not real
  numbers, numpy scalars in the config, a cut-off car file, a one-knot table, an unreachable
  distance, a track that crosses itself), run in-process first (``run_input``) and listed in
  the summary: each must end in an error naming it, or be accepted as documented.

Classes: ``ok`` (simulate: the energy audit closes, |residual| <= 1e-6 J + 1e-4 scale with
scale = max(|E_batt|, |kinetic|, |potential|, sum |losses|) (``audit_problems``); no loss
below -1e-9 max(1, E_batt) J (aero excepted in a tail wind, which feeds energy in); every
telemetry array finite. env: every obs / reward / info finite, obs in the Box, and the energy
audit of each car's state (``env.unwrapped._cars``) closes at every episode end),
``clear_error`` (ParameterError, ValueError or PhysicsError whose message is non-empty and
names a field, a config key or argument, or the car), ``unclear_error`` (such an error that
names nothing), ``silent_wrong`` (no error, but the audit fails / a loss is negative / an
output is non-finite / a NaN action was accepted), ``other_exception`` (anything else:
OverflowError, numba TypingError, ZeroDivisionError ...), ``segfault`` / ``crash`` (the
worker died; the signal / exit code is kept) and ``timeout`` (no answer within the case's
timeout). Every case that is neither ok nor clear_error is listed with its reproducer (the
field changes, the config, a Python snippet) in ``<out>/summary.json`` and
``<out>/summary.md``; failing cases with more than one change are then re-run one change at
a time (``.../only:<key>`` ids) to name the change that alone reproduces the class.

Deterministic by seed: every case draws from ``default_rng([seed, part, index])``, never from
worker state; ``summary.json`` carries a digest of (id, class, message) over all cases.
"""

from __future__ import annotations

import argparse
import collections
import copy
import hashlib
import json
import math
import multiprocessing as mp
import os
import re
import signal
import sys
import time
import traceback
from multiprocessing.connection import wait as mp_wait
from pathlib import Path

import numpy as np

SIM_SHARE, SIM_CFG_SHARE = 0.80, 0.08          # the rest of the car cases are env_cfg
ENV_CASE_STEPS = 2000                          # car-steps per env case
AUDIT_TOL = 1e-4                               # relative energy audit tolerance: the
# kernels' own (physics/audit.py AUDIT_RTOL, per control period), which an explicit coarse
# physics_dt may use up; the step chosen per period stays near 1e-6 and below (a wheel that
# locks or stops inside a step is a kink: docs/physics.md §12, §13); the spread is reported
AUDIT_ATOL = 1e-6                              # [J] absolute floor
NEG_LOSS_TOL = 1e-9                            # a loss may dip to -1e-9 max(1, E_batt) J
FORMATS = ("Sprint", "TimeTrial", "EnergyBudget", "Eco", "SilesiaLap", "SilesiaStop", "SilesiaRace")


def _registered_ids():
    """Format -> the newest registered env id (mvm_env.ENV_IDS: id -> format or (format, ...))."""
    import mvm_env
    ids = {}
    for k in sorted(mvm_env.ENV_IDS):
        v = mvm_env.ENV_IDS[k]
        ids[v[0] if isinstance(v, tuple) else v] = k
    return ids


ENV_IDS = _registered_ids()
CLASS_ORDER = ("ok", "clear_error", "unclear_error", "silent_wrong", "other_exception",
               "timeout", "crash", "segfault", "harness_error")
FAILURE_CLASSES = CLASS_ORDER[2:]
EXTREMES = ("zero", "negative", "nan", "inf", "-inf", "1e300", "1e-300", "bigint", "string",
            "none", "bool")
#: words an error message may use to name what is wrong (besides the car's field names)
ARG_WORDS = ("duration", "voltage", "brake_torque", "dt", "control_dt", "record_dt", "y0",
             "track", "action", "actions", "config", "physics_dt", "format", "randomize",
             "randomize_ranges", "distance", "time_limit", "energy_budget_Wh", "car",
             "num_envs", "reward_weights")


# ----------------------------------------------------------------------------------------------
# the car's fields (read from mvm_env.params, so the fuzzer follows any new field)
# ----------------------------------------------------------------------------------------------
def _fields():
    from dataclasses import fields

    from mvm_env.params import UNITS

    scalars, tables, choices = [], [], []
    for unit, cls in UNITS.items():
        for f in fields(cls):
            rule = f.metadata.get("rule")
            path = f"{unit}.{f.name}"
            if rule == "table":
                tables.append((path, f.default_factory()))
            elif isinstance(rule, tuple) and all(isinstance(r, (str, bool)) for r in rule):
                choices.append((path, rule))          # model forms, and flags (False, True)
            else:
                scalars.append((path, float(f.default)))
    return scalars, tables, choices


_FIELDS = None


def fields_cached():
    global _FIELDS
    if _FIELDS is None:
        _FIELDS = _fields()
    return _FIELDS


def _extreme(kind, default):
    return {"zero": 0.0, "negative": -abs(default) if default else -1.0, "nan": math.nan,
            "inf": math.inf, "-inf": -math.inf, "1e300": 1e300, "1e-300": 1e-300,
            "bigint": 10 ** 400, "string": str(default), "none": None, "bool": True}[kind]


def draw_scalar(rng, default, wide=True):
    """default x 10^U(-3, 3) (wide) or 10^U(-1, 1), sign kept; default 0: +-10^U(-3, 2)."""
    if default == 0.0:
        return float(rng.choice((-1.0, 1.0)) * 10.0 ** rng.uniform(-3.0, 2.0))
    span = 3.0 if wide else 1.0
    return float(default * 10.0 ** rng.uniform(-span, span))


def draw_table(rng, table):
    """A perturbed Table as {"x": [...], "y": [...]}, or a broken one."""
    x, y = list(table.x), list(table.y)
    kind = rng.choice(("scale_y", "scale_x", "entry", "short", "unsorted", "bad"),
                      p=(0.35, 0.15, 0.2, 0.1, 0.1, 0.1))
    if kind == "scale_y":
        f = 10.0 ** rng.uniform(-3, 3)
        y = [v * f for v in y]
    elif kind == "scale_x":
        f = 10.0 ** rng.uniform(-2, 2)
        x = [v * f for v in x]
    elif kind == "entry":
        j = int(rng.integers(len(y)))
        y[j] = float(rng.choice((0.0, -1e-3, math.nan, math.inf, 1e300, 1e-300)))
    elif kind == "short":
        n = int(rng.integers(1, 3))
        x, y = x[:n], y[:n]
    elif kind == "unsorted":
        j = int(rng.integers(len(x) - 1))
        x[j], x[j + 1] = x[j + 1], x[j]
    else:
        return [{"x": [1.0, 2.0]}, {"x": ["a", "b"], "y": [1, 2]},
                {"x": [[1.0, 2.0]], "y": [[1.0, 2.0]]}, "not a table"][int(rng.integers(4))]
    return {"x": [float(v) for v in x], "y": [float(v) for v in y]}


def draw_car(rng, style="fuzz"):
    """Field changes {"unit.name": value} of one random car and a note of how they were drawn.

    style "fuzz": the wide fuzz (wide draws, extremes, tables, model forms);
    "mild": a few fields 0.5x..2x (mostly valid cars, for the env part and config cases).
    """
    scalars, tables, choices = fields_cached()
    changes, note = {}, []
    if style == "mild":
        k = int(rng.integers(0, 4))
        for j in rng.choice(len(scalars), size=k, replace=False):
            path, d = scalars[j]
            changes[path] = (float(d * 10.0 ** rng.uniform(-0.3, 0.3)) if d
                             else float(rng.uniform(-3.0, 3.0)))
        if rng.random() < 0.25:
            changes.update({"model.body": "paper", "model.battery": "paper"})
        return changes, ["mild"]
    u = rng.random()
    if u < 0.10:
        idx = []
        note.append("default fields")
    elif u < 0.45:
        idx = [int(rng.integers(len(scalars)))]
    elif u < 0.80:
        idx = list(rng.choice(len(scalars), size=int(rng.integers(2, 6)), replace=False))
    else:
        idx = list(range(len(scalars)))
        note.append("all fields")
    wide = rng.random() < 0.5
    note.append("1e-3x..1e3x" if wide else "0.1x..10x")
    for j in idx:
        path, d = scalars[j]
        changes[path] = draw_scalar(rng, d, wide)
    if rng.random() < 0.10:
        path, d = scalars[int(rng.integers(len(scalars)))]
        kind = str(rng.choice(EXTREMES, p=(0.15, 0.15, 0.15, 0.1, 0.1, 0.1, 0.1, 0.05, 0.04,
                                             0.03, 0.03)))
        changes[path] = _extreme(kind, d)
        note.append(f"extreme {kind} on {path}")
    if rng.random() < 0.10:
        path, t = tables[int(rng.integers(len(tables)))]
        changes[path] = draw_table(rng, t)
        note.append(f"table {path}")
    for path, opts in choices:
        if isinstance(opts[0], bool) and rng.random() < 0.25:   # a flag (the freewheel): on
            changes[path] = True
            note.append(f"{path} on")
    r = rng.random()
    if r < 0.25:
        changes.update({"model.body": "paper", "model.battery": "paper"})
    elif r < 0.27:
        path, opts = choices[int(rng.integers(len(choices)))]
        changes[path] = "nonsense"
    return changes, note


def build_car(changes):
    from mvm_env import CarParams
    from mvm_env.params import Table

    ch = {k: (Table(tuple(v["x"]), tuple(v["y"])) if isinstance(v, dict) and set(v) == {"x", "y"}
              else v) for k, v in changes.items()}
    return CarParams().replace(**ch)


# ----------------------------------------------------------------------------------------------
# schedules
# ----------------------------------------------------------------------------------------------
def draw_segments(rng, n_ctrl):
    """[(n_intervals, V / V_batt, M_brake / M_brake_max), ...]: launch, then cruise, coast,
    brake (also to a lock), relaunch in random order, summing to n_ctrl."""
    segs = []
    left = n_ctrl
    first = True
    while left > 0:
        n = min(left, int(rng.integers(3, 16)))
        kind = "launch" if first else str(rng.choice(("launch", "cruise", "coast", "brake",
                                                      "lock")))
        first = False
        V = {"launch": rng.uniform(0.6, 1.0), "cruise": rng.uniform(0.1, 0.6)}.get(kind, 0.0)
        M = {"brake": rng.uniform(0.02, 0.6), "lock": 1.0}.get(kind, 0.0)
        segs.append((n, round(float(V), 6), round(float(M), 6)))
        left -= n
    return segs


def expand(segs, V_batt, M_max):
    V = np.concatenate([np.full(n, v * V_batt) for n, v, _ in segs])
    M = np.concatenate([np.full(n, m * M_max) for n, _, m in segs])
    return np.minimum(V, V_batt), np.minimum(M, M_max)


# ----------------------------------------------------------------------------------------------
# case specs (pure functions of seed and index)
# ----------------------------------------------------------------------------------------------
def car_case(seed, i):
    rng = np.random.default_rng([seed, 1, i])
    u = rng.random()
    spec = {"id": f"car-{i}", "timeout": None}
    if u < SIM_SHARE:
        changes, note = draw_car(rng)
        duration = round(float(rng.uniform(2.0, 5.0)), 1)
        spec.update(kind="sim", changes=changes, note=note, sim={
            "duration": duration, "control_dt": 0.1, "dt": None, "record_dt": None, "y0": None,
            "track": "silesia_ring_2025" if rng.random() < 0.10 else None,
            "segments": draw_segments(rng, round(duration / 0.1)), "schedule": "segments"})
    elif u < SIM_SHARE + SIM_CFG_SHARE:
        changes, note = draw_car(rng, "mild") if rng.random() < 0.7 else ({}, [])
        sim = {"duration": 1.0, "control_dt": 0.1, "dt": None, "record_dt": None, "y0": None,
               "track": None, "schedule": "segments", "base_segments": draw_segments(rng, 10)}
        key = str(rng.choice(("dt", "control_dt", "record_dt", "duration", "schedule", "y0",
                              "track"), p=(0.3, 0.2, 0.1, 0.1, 0.15, 0.1, 0.05)))
        if key == "dt":
            sim["dt"] = _pick(rng, (1e-300, 1e-12, 1e-9, 1e-7, 1e-6, 1e-5, 5e-5, 1e-4, 2e-4,
                                    4e-4, 1e-3, 2e-3, 5e-3, 0.01, 0.02, 0.05, 0.1, 0.0, -1e-4,
                                    math.nan, math.inf, 1e300, 3e-4, 7e-5))
        elif key == "control_dt":
            sim["control_dt"] = _pick(rng, (1e-300, 1e-4, 2e-4, 1e-3, 0.01, 0.05, 0.2, 0.5,
                                            1.0, 2.5, 0.0, -0.1, math.nan, math.inf, 1e300,
                                            0.00030000000000000003))
        elif key == "record_dt":
            sim["record_dt"] = _pick(rng, (2e-4, 1e-3, 0.05, 0.2, 1.0, 0.0, -0.1, math.nan,
                                           math.inf, 1e-300, 1e300))
        elif key == "duration":
            sim["duration"] = _pick(rng, (1e-300, 1e-6, 0.05, 0.1, 10.0, 0.0, -1.0, math.nan,
                                          math.inf, 1e300, 1e5))
        elif key == "schedule":
            sim["schedule"] = _pick(rng, ("nan_V", "inf_V", "neg_V", "over_V", "nan_M", "neg_M",
                                          "over_M", "short", "2d", "callable", "callable_nan",
                                          "scalar_full"))
        elif key == "y0":
            sim["y0"] = [int(rng.integers(5 if rng.random() < 0.6 else 22)),
                         _pick(rng, (math.nan, math.inf, -math.inf, 1e300, -1e300, -1.0, 1e6,
                                     30.0))]
        else:
            sim["track"] = _pick(rng, ("silesia_ring_2025", "straight", "no_such_track", 5))
        if sim["schedule"] == "segments" or sim["schedule"].startswith(("nan", "inf", "neg",
                                                                         "over")):
            n = _n_ctrl(sim["duration"], sim["control_dt"])
            sim["segments"] = draw_segments(rng, n) if n else None
        spec.update(kind="sim_cfg", changes=changes, note=note + [f"fuzzed {key}"], sim=sim)
        if (rk4_steps_requested(spec) or 0) >= 1e7:
            spec["timeout"] = 5.0         # slow by request: the timeout is the finding
    else:
        spec.update(kind="env_cfg", **env_cfg_spec(rng))
    return spec


def _pick(rng, options):
    return options[int(rng.integers(len(options)))]


def _n_ctrl(duration, control_dt):
    try:
        n = max(1, round(duration / control_dt))
    except (ValueError, OverflowError, ZeroDivisionError, TypeError):
        return None
    return n if 0 < n <= 200 else None


def env_cfg_spec(rng):
    fmt = _pick(rng, FORMATS)
    config = {}
    keys = rng.choice(("format", "control_dt", "physics_dt", "randomize", "randomize_ranges",
                       "distance", "time_limit", "energy_budget_Wh", "car"),
                      size=int(rng.integers(1, 4)), replace=False)
    for key in keys:
        if key == "format":
            config["format"] = _pick(rng, FORMATS + ("Sprnt", "", 3))
        elif key == "control_dt":
            config["control_dt"] = _pick(rng, (0.1, 0.05, 0.01, 0.2, 0.5, 1.0, 10.0, 10.5, 1e-3,
                                               2e-4, 1e-4, 1e-300, 0.0, -0.1, math.nan,
                                               math.inf, 1e300, "0.1", None))
        elif key == "physics_dt":
            config["physics_dt"] = _pick(rng, (None, 2e-4, 1e-4, 5e-4, 1e-3, 2e-3, 5e-3, 0.01,
                                               0.02, 0.05, 0.1, 1.0, 1e-5, 1e-6, 1e-9, 1e-300,
                                               0.0, -1e-3, math.nan, math.inf, 1e300, "0.01",
                                               True, 3e-4))
        elif key == "randomize":
            config["randomize"] = _pick(rng, (True, False, True, 1, "yes", None))
        elif key == "randomize_ranges":
            name = _pick(rng, ("m_driver", "c1", "roll_scale", "v_wind", "V_batt_factor"))
            config["randomize"] = True
            config["randomize_ranges"] = {name: _pick(rng, (
                (0.0, 1e6), (-1.0, 1.0), (1.0, 0.5), (math.nan, 1.0), (0.5, 1.5), None,
                (0.0, 3.0), (1e-300, 1e300), "wide", (2.0, 2.0)))}
        elif key in ("distance", "time_limit", "energy_budget_Wh"):
            config[key] = _pick(rng, (None, 1e-300, 1e-3, 1.0, 50.0, 1e4, 1e300, 0.0, -5.0,
                                      math.nan, math.inf))
        else:
            config["car"] = "car-changes"
    changes, note = draw_car(rng, "fuzz" if rng.random() < 0.5 else "mild") \
        if "car" in config else ({}, [])
    if "car" in config and rng.random() < 0.1:
        config["car"] = _pick(rng, ("no_such_car.toml", 5, {"i12": 6.0}))
        changes = {}
    cdt = config.get("control_dt", 0.1)
    pdt = config.get("physics_dt")
    n_steps = int(rng.integers(20, 120))
    timeout = None
    try:
        ratio = float(cdt) / float(pdt) if pdt else float(cdt) / 2e-4
        if ratio > 2e4:
            n_steps, timeout = 2, 5.0
    except (TypeError, ValueError, ZeroDivisionError, OverflowError):
        pass
    return {"changes": changes, "note": note, "timeout": timeout,
            "env": {"format": fmt, "config": config, "vec": 4 if rng.random() < 0.3 else 0,
                    "steps": n_steps, "nan_prob": 0.01}}


def env_case(seed, j, steps=ENV_CASE_STEPS):
    rng = np.random.default_rng([seed, 2, j])
    fmt = _pick(rng, FORMATS)
    config = {"control_dt": _pick(rng, (0.1,) * 8 + (0.05, 0.05, 0.2, 0.2))}
    if rng.random() < 0.7:
        config["randomize"] = True
        changes = {}
    else:
        changes, _ = draw_car(rng, "mild")
        config["car"] = "car-changes"
        config["randomize"] = bool(rng.random() < 0.3)
    if rng.random() < 0.1:
        config["physics_dt"] = float(10.0 ** rng.uniform(-4.0, math.log10(0.05)))
    vec = 4 if rng.random() < 0.25 else 0
    return {"id": f"env-{j}", "kind": "env", "changes": changes, "note": [],
            "timeout": None,
            "env": {"format": fmt, "config": config, "vec": vec, "steps": steps,
                    "nan_prob": 0.002}}


def spec_for(seed, case_id, env_steps=ENV_CASE_STEPS):
    """The spec of a case id (car-<i>, env-<j>, or <id>/only:<key>, <id>/episode:<e>)."""
    base, _, sub = case_id.partition("/")
    kind, _, idx = base.rpartition("-")
    spec = car_case(seed, int(idx)) if kind == "car" else env_case(seed, int(idx), env_steps)
    if sub:
        spec = derive(spec, sub)
    return spec


def derive(spec, sub):
    """A sub-case: "only:<key>" keeps one change (a car field or a config key), the rest
    default; "episode:<e>" replays one episode of an env case in a fresh process."""
    spec = copy.deepcopy(spec)
    what, _, key = sub.partition(":")
    spec["id"] = f"{spec['id']}/{sub}"
    if what == "only":
        if key in spec["changes"]:
            spec["changes"] = {key: spec["changes"][key]}
            if spec.get("env"):
                spec["env"]["config"] = {k: v for k, v in spec["env"]["config"].items()
                                         if k == "car"}
            if spec.get("sim"):
                spec["sim"] = _default_sim_args(spec["sim"])
        elif key == "car":
            spec["env"]["config"] = {"car": spec["env"]["config"]["car"]}
        elif key.startswith("sim."):
            spec["changes"] = {}
            arg = key[4:]
            sim = _default_sim_args(spec["sim"])
            sim[arg] = spec["sim"][arg]
            if arg in ("duration", "control_dt", "schedule"):
                sim["segments"] = spec["sim"].get("segments")
            spec["sim"] = sim
        else:
            spec["changes"] = {}
            spec["env"]["config"] = {key: spec["env"]["config"][key]}
            if key == "randomize_ranges":
                spec["env"]["config"]["randomize"] = True
    elif what == "episode":
        spec["env"]["first_episode"] = int(key)
        spec["env"]["max_episodes"] = 1
    return spec


def _default_sim_args(sim):
    """The simulate arguments of a case with its fuzzed arguments back at their defaults."""
    out = dict(sim, dt=None, record_dt=None, y0=None, schedule="segments")
    if "base_segments" in sim:        # sim_cfg: 1 s at control_dt 0.1 on the straight
        out.update(duration=1.0, control_dt=0.1, track=None, segments=sim["base_segments"])
    return out


def rk4_steps_requested(spec):
    """RK4 steps the case asks for at the step it sets (None if not a finite count): a timeout
    of a case asking for >= 1e7 steps is slowness by request rather than a hang."""
    try:
        if spec["kind"] in ("sim", "sim_cfg"):
            sim = spec["sim"]
            return float(sim["duration"]) / float(sim["dt"] or 2e-4)
        if spec["kind"] == "env_cfg":
            cfg = spec["env"]["config"]
            cdt = float(cfg.get("control_dt", 0.1))
            pdt = float(cfg.get("physics_dt") or 2e-4)
            return spec["env"]["steps"] * max(1.0, cdt / pdt)
    except (TypeError, ValueError, ZeroDivisionError, OverflowError):
        return None
    return None


def change_keys(spec):
    """The separately revertible changes of a case (for the one-at-a-time re-runs)."""
    keys = [k for k in spec.get("changes", {}) if not k.startswith("model.")]
    if spec["kind"] == "sim_cfg":
        sim = spec["sim"]
        for arg, default in (("dt", None), ("control_dt", 0.1), ("record_dt", None),
                             ("duration", 1.0), ("y0", None), ("track", None),
                             ("schedule", "segments")):
            if sim.get(arg) != default:
                keys.append(f"sim.{arg}")
    if spec["kind"] == "env_cfg":
        cfg = spec["env"]["config"]
        keys += [k for k in cfg if k != "car"]
        if "car" in cfg and not spec["changes"]:
            keys.append("car")
    return keys


# ----------------------------------------------------------------------------------------------
# checks
# ----------------------------------------------------------------------------------------------
def names_something(msg, spec):
    """True if an error message names a field, a config key / argument, or the car."""
    if not msg or not msg.strip():
        return False
    scalars, tables, choices = fields_cached()
    words = set(ARG_WORDS)
    for path, *_ in scalars + tables + choices:
        words.add(path)
        words.add(path.split(".", 1)[1])
    words.update(str(k).split(".")[-1] for k in spec.get("changes", {}))
    cfg = (spec.get("env") or {}).get("config", {})
    words.update(v for v in cfg.values() if isinstance(v, str) and v and v != "car-changes")
    return any(re.search(rf"(?<![A-Za-z0-9_]){re.escape(w)}(?![A-Za-z0-9_])", msg)
               for w in words)


def names_changed(msg, spec):
    keys = [str(k).split(".")[-1] for k in spec.get("changes", {})]
    return any(re.search(rf"(?<![A-Za-z0-9_]){re.escape(k)}(?![A-Za-z0-9_])", msg) for k in keys)


def classify_exception(e, spec):
    from mvm_env import PhysicsError

    msg = f"{type(e).__name__}: {e}"
    if isinstance(e, (ValueError, PhysicsError)) and not _numpy_internal(e):
        cls = "clear_error" if names_something(str(e), spec) else "unclear_error"
    else:
        cls = "other_exception"
    return {"cls": cls, "sub": type(e).__name__, "msg": msg[:2000],
            "names_changed": names_changed(str(e), spec),
            "where": _where(e)}


def _numpy_internal(e):
    # ValueErrors that come out of numpy / the interpreter rather than from a check
    return bool(re.match(r"(cannot convert float|could not convert|math domain error|"
                         r"operands could not|setting an array element)", str(e)))


def _where(e):
    tb = traceback.extract_tb(e.__traceback__)
    for fr in reversed(tb):
        if "mvm_env" in fr.filename:
            return f"{Path(fr.filename).name}:{fr.lineno} {fr.name}"
    return f"{Path(tb[-1].filename).name}:{tb[-1].lineno}" if tb else ""


def audit_problems(audit, v_wind, atol=AUDIT_ATOL, rtol=AUDIT_TOL):
    """Why an energy audit is not a correct result ([] if it is).

    |residual| <= atol + rtol * scale with scale = max(|E_batt|, |kinetic|, |potential|,
    sum |losses|); every loss >= -1e-9 max(1, E_batt) (aero may be negative in a tail wind).
    """
    out = []
    vals = [audit.E_batt, audit.kinetic, audit.potential, audit.magnetic, audit.residual,
            *audit.losses.values()]
    if not all(math.isfinite(v) for v in vals):
        return [f"non-finite audit (E_batt = {audit.E_batt}, residual = {audit.residual})"]
    scale = max(abs(audit.E_batt), abs(audit.kinetic), abs(audit.potential),
                sum(abs(v) for v in audit.losses.values()))
    if abs(audit.residual) > atol + rtol * scale:
        rel = abs(audit.residual) / max(scale, 1e-300)
        out.append(f"audit residual {audit.residual:.4g} J = {rel:.3g} of {scale:.4g} J")
    floor = -NEG_LOSS_TOL * max(1.0, abs(audit.E_batt))
    for k, v in audit.losses.items():
        if v < floor and not (k == "aero" and v_wind < 0):
            out.append(f"negative loss {k} = {v:.4g} J")
    return out


def residual_rel(audit):
    scale = max(abs(audit.E_batt), abs(audit.kinetic), abs(audit.potential),
                sum(abs(v) for v in audit.losses.values()))
    return abs(audit.residual) / max(scale, 1e-300) if math.isfinite(audit.residual) else math.inf


# ----------------------------------------------------------------------------------------------
# running one case (in a worker)
# ----------------------------------------------------------------------------------------------
def run_case(spec, hb=None):
    """Run one case; returns {"id", "cls", "sub", "msg", ...}. hb(dict): heartbeat callback."""
    t0, c0 = time.perf_counter(), time.process_time()
    if spec["kind"] == "selftest":     # the harness's own tests: crash, hang or answer
        return _selftest(spec)
    try:
        if spec["kind"] in ("sim", "sim_cfg"):
            res = _run_sim(spec)
        else:
            res = _quiet_gym(_run_env, spec, hb)
    except _HarnessError as e:
        res = {"cls": "harness_error", "sub": "harness", "msg": str(e)}
    res["id"] = spec["id"]
    res["kind"] = spec["kind"]
    res["time"] = time.perf_counter() - t0
    res["cpu"] = time.process_time() - c0
    return res


class _HarnessError(Exception):
    pass


def _selftest(spec):
    action = spec["action"]
    if action == "segv":
        import ctypes
        ctypes.string_at(0)
    elif action == "hang":
        time.sleep(3600)
    elif action == "exit":
        os._exit(3)
    return {"id": spec["id"], "kind": "selftest", "cls": "ok", "sub": "ok", "msg": "", "time": 0.0}


def _build(spec):
    try:
        return build_car(spec.get("changes", {})), None
    except Exception as e:    # noqa: BLE001 - classified
        r = classify_exception(e, spec)
        r["stage"] = "car"
        return None, r


def _schedule(spec, car):
    sim = spec["sim"]
    V_b, M_b = car.battery.V_batt, car.brakes.M_brake_max
    kind = sim["schedule"]
    segs = sim.get("segments")
    if kind == "scalar_full":
        return V_b, 0.0
    if kind == "callable":
        return (lambda t: V_b if t < 1.0 else 0.3 * V_b), (lambda t: 0.0 if t < 1.5 else 0.5 * M_b)
    if kind == "callable_nan":
        return (lambda t: V_b if t < 0.5 else math.nan), 0.0
    if kind in ("short", "2d"):
        n = _n_ctrl(sim["duration"], sim["control_dt"]) or 10
        V = np.full(n - 1 if kind == "short" else (n, 2), V_b)
        return V, 0.0
    if segs is None:
        return V_b, 0.0
    V, M = expand(segs, V_b, M_b)
    j = len(V) // 2
    bad = {"nan_V": ("V", math.nan), "inf_V": ("V", math.inf), "neg_V": ("V", -1.0),
           "over_V": ("V", 1.5 * V_b), "nan_M": ("M", math.nan), "neg_M": ("M", -1.0),
           "over_M": ("M", 1.5 * M_b)}.get(kind)
    if bad:
        (V if bad[0] == "V" else M)[j] = bad[1]
    return V, M


def _run_sim(spec):
    from mvm_env import simulate
    from mvm_env.physics import N_STATE

    car, err = _build(spec)
    if err:
        return err
    sim = spec["sim"]
    try:
        V, M = _schedule(spec, car)
    except Exception as e:    # noqa: BLE001
        raise _HarnessError(f"schedule: {type(e).__name__}: {e}") from e
    y0 = None
    if sim.get("y0") is not None:
        y0 = np.zeros(N_STATE)
        y0[int(sim["y0"][0])] = sim["y0"][1]
    kw = dict(params=car, control_dt=sim["control_dt"])
    for k in ("dt", "record_dt", "track"):
        if sim.get(k) is not None:
            kw[k] = sim[k]
    if y0 is not None:
        kw["y0"] = y0
    try:
        tel = simulate(sim["duration"], V, M, **kw)
    except Exception as e:    # noqa: BLE001
        r = classify_exception(e, spec)
        r["stage"] = "simulate"
        return r
    return _check_tel(tel, car)


def _check_tel(tel, car):
    problems = []
    for name in ("states", "outputs"):
        a = getattr(tel, name)
        if not np.all(np.isfinite(a)):
            problems.append(f"non-finite {name}")
    try:
        d = tel.as_dict()
        bad = [k for k, a in d.items() if not np.all(np.isfinite(np.asarray(a, float)))]
        if bad:
            problems.append(f"non-finite telemetry: {', '.join(bad[:8])}")
        with np.errstate(all="ignore"):
            audit = tel.energy_audit()
    except Exception as e:    # noqa: BLE001 - a telemetry method raising is itself a bug
        return {"cls": "other_exception", "sub": type(e).__name__, "stage": "telemetry",
                "msg": f"{type(e).__name__}: {e}"[:2000], "where": _where(e)}
    problems += audit_problems(audit, car.air.v_wind)
    rr = residual_rel(audit)
    out = {"residual_rel": rr, "E_batt": audit.E_batt, "x_end": float(tel.x[-1]),
           "v_max": float(np.max(tel.v)) if len(tel.v) else 0.0}
    if problems:
        sub = ("nonfinite" if any("non-finite" in p for p in problems) else
               "negative_loss" if all(p.startswith("negative") for p in problems) else "audit")
        out.update(cls="silent_wrong", sub=sub, msg="; ".join(problems)[:2000])
    else:
        out.update(cls="ok", sub="ok", msg="")
    return out


# --- env -------------------------------------------------------------------------------------
def _env_config(spec):
    cfg = dict(spec["env"]["config"])
    if cfg.get("car") == "car-changes":
        car, err = _build(spec)
        if err:
            return None, err
        cfg["car"] = car
    return cfg, None


def _actions(rng, mode, n, k, nan_prob, held):
    """Actions (n, 2) for step k of an episode in the given mode; some entries may be NaN."""
    if mode == "uniform":
        a = rng.uniform(-1.0, 1.0, (n, 2))
    elif mode == "wide":
        a = rng.uniform(-3.0, 3.0, (n, 2))
    elif mode == "sticky":
        if held[0] is None or rng.random() < 0.1:
            held[0] = rng.uniform(-1.0, 1.0, (n, 2))
        a = held[0].copy()
    elif mode == "full":
        a = np.tile([1.0, -1.0], (n, 1))
    else:   # launch_brake: full throttle, then the brakes on hard from a random step
        if held[0] is None:
            held[0] = int(rng.integers(10, 300))
        a = np.tile([1.0, -1.0] if k < held[0] else [-1.0, 1.0], (n, 1))
    bad = None
    if rng.random() < nan_prob:
        j, c = int(rng.integers(n)), int(rng.integers(2))
        a[j, c] = (math.nan, math.inf, -math.inf)[int(rng.integers(3))]
        bad = (j, c)
    return a.astype(np.float32), bad


MODES = ("uniform", "sticky", "full", "launch_brake", "wide")
MODE_P = (0.35, 0.25, 0.15, 0.15, 0.10)


def _audit_env(env, rows, spec):
    """Energy audit of the cars in rows from their episode's start (exact rest, zero energy).

    Reads the env's car state (env.unwrapped._cars); returns [] when the env has none.
    """
    from mvm_env.physics import OUTPUT_NAMES
    from mvm_env.simulate import Telemetry

    cars = getattr(getattr(env, "unwrapped", env), "_cars", None)
    if cars is None or not hasattr(cars, "Y"):
        return []
    out = []
    for j in rows:
        y = np.asarray(cars.Y[j], float)
        car = cars.cars[j]
        Y = np.vstack([np.zeros_like(y), y])
        try:
            tel = Telemetry(np.array([0.0, 1.0]), Y, np.zeros((2, len(OUTPUT_NAMES))), car,
                            np.asarray(cars.P[j], float))
            with np.errstate(all="ignore"):
                probs = audit_problems(tel.energy_audit(), car.air.v_wind)
        except Exception as e:    # noqa: BLE001
            probs = [f"audit failed: {type(e).__name__}: {e}"]
        if not np.all(np.isfinite(y)):
            probs.append("non-finite state")
        if probs:
            out.append((j, "; ".join(probs)))
    return out


def _quiet_gym(fn, *args):
    """fn(*args) with gymnasium's warnings off, restored after (a case may run in-process)."""
    import gymnasium as gym

    level, gym.logger.min_level = gym.logger.min_level, 50
    try:
        return fn(*args)
    finally:
        gym.logger.min_level = level


def _run_env(spec, hb):
    import gymnasium as gym

    import mvm_env  # noqa: F401 - registers the ids

    e = spec["env"]
    cfg, err = _env_config(spec)
    if err:
        return err
    n = e["vec"] or 1
    counts = collections.Counter()
    anomalies = []
    stats = {"steps": 0, "episodes": 0, "finished": 0, "nan_actions": 0}

    def note(cls, sub, msg, **where):
        counts[cls] += 1
        counts[f"{cls}: {sub}"] += 1
        if len(anomalies) < 5 or (cls in FAILURE_CLASSES and
                                  sum(a["cls"] == cls for a in anomalies) < 2):
            anomalies.append({"cls": cls, "sub": sub, "msg": msg[:1000], **where})

    try:
        if e["vec"]:
            env = gym.make_vec(ENV_IDS[e["format"]], num_envs=n, config=cfg)
        else:
            env = gym.make(ENV_IDS[e["format"]], config=cfg)
    except Exception as ex:    # noqa: BLE001
        r = classify_exception(ex, spec)
        r["stage"] = "make"
        return r
    low = env.single_observation_space.low if e["vec"] else env.observation_space.low
    high = env.single_observation_space.high if e["vec"] else env.observation_space.high
    seed = spec.get("seed", 0)
    ep = e.get("first_episode", 0)
    max_ep = e.get("max_episodes", 10 ** 9)
    budget = e["steps"]
    episodes_run = 0
    attempts = 0          # steps tried, failed ones included (an error every episode ends it)
    failed_in_row = 0     # episodes in a row that ended in an error
    while stats["steps"] < budget and attempts < budget and episodes_run < max_ep \
            and failed_in_row < 20:
        ep_key = [seed, 3, int(spec["id"].split("/")[0].rpartition("-")[2]),
                  0 if spec["kind"] == "env" else 1, ep]
        rng = np.random.default_rng(ep_key)
        mode = str(rng.choice(MODES, p=MODE_P))
        where = {"episode": ep, "mode": mode}
        if hb:
            hb({"episode": ep, "steps": stats["steps"], "mode": mode})
        try:
            obs, info = env.reset(seed=int(rng.integers(2 ** 31)))
        except Exception as ex:    # noqa: BLE001
            r = classify_exception(ex, spec)
            note(r["cls"], r["sub"], r["msg"], step=-1, **where)
            break
        episodes_run += 1
        held = [None]
        k = 0
        alive = np.ones(n, bool)      # vec: envs whose episode has not ended in this round
        resetting = np.zeros(n, bool)  # vec: envs whose action this step is ignored (autoreset)
        failed_in_row += 1
        while stats["steps"] < budget and attempts < budget:
            a, bad = _actions(rng, mode, n, k, e["nan_prob"], held)
            act = a if e["vec"] else a[0]
            attempts += n
            try:
                obs, rew, term, trunc, info = env.step(act)
            except Exception as ex:    # noqa: BLE001
                r = classify_exception(ex, spec)
                if bad is not None and isinstance(ex, ValueError) and "action" in str(ex):
                    stats["nan_actions"] += 1
                    counts["nan_action_refused"] += 1
                    k += 1
                    continue
                note(r["cls"], r["sub"], r["msg"], step=k, **where)
                break
            if bad is not None and resetting[bad[0]]:
                counts["nan_action_ignored_at_autoreset"] += 1    # gymnasium's next-step mode
            elif bad is not None:
                stats["nan_actions"] += 1
                note("silent_wrong", "nan_action_accepted",
                     f"action {a[bad[0]].tolist()} was accepted without ValueError",
                     step=k, **where)
            k += 1
            stats["steps"] += n
            o = np.asarray(obs, float)
            if not np.all(np.isfinite(o)):
                note("silent_wrong", "nonfinite_obs", f"obs {o.tolist()}"[:400], step=k, **where)
                break
            if np.any(o < low - 1e-6) or np.any(o > high + 1e-6):
                note("silent_wrong", "obs_outside_box", f"obs {o.tolist()}"[:400], step=k,
                     **where)
            r_ = np.atleast_1d(np.asarray(rew, float))
            if not np.all(np.isfinite(r_)):
                note("silent_wrong", "nonfinite_reward", f"reward {r_.tolist()}", step=k, **where)
                break
            nonfin = [key for key in ("t", "x", "v", "E_batt", "V", "M_brake")
                      if key in info and not np.all(np.isfinite(np.asarray(info[key], float)))]
            if nonfin:
                note("silent_wrong", "nonfinite_info", f"info {nonfin}", step=k, **where)
                break
            failed_in_row = 0
            done = np.atleast_1d(np.asarray(term) | np.asarray(trunc))
            resetting = done.copy()
            if done.any():
                rows = [int(j) for j in np.flatnonzero(done & alive)]
                for j, why in _audit_env(env, rows, spec):
                    note("silent_wrong", "audit", f"car {j}: {why}", step=k, **where)
                stats["episodes"] += len(rows)
                if "race" in info:
                    fin = info["race"]["finished"]
                    stats["finished"] += int(np.sum(np.atleast_1d(fin)[rows] if e["vec"]
                                                    else bool(fin)))
                alive &= ~done
                if not e["vec"] or not alive.any():
                    break
        ep += 1
    env.close()
    worst = max((c for c in counts if c in CLASS_ORDER), key=CLASS_ORDER.index, default="ok")
    first = next((a for a in anomalies if a["cls"] == worst), None)
    return {"cls": worst, "sub": first["sub"] if first else "ok", "stage": "episode",
            "msg": first["msg"] if first else "",
            "counts": dict(counts), "anomalies": anomalies, **stats}


# ----------------------------------------------------------------------------------------------
# fixed inputs: each once accepted, or refused without naming what was wrong
# ----------------------------------------------------------------------------------------------
#: (id, kind, input, expect). kind: "config" (gym.make of Sprint, reset, one step), "vec_config"
#: (gym.make_vec, 2 cars), "action" (a step of the single env), "vec_action" (of 2 cars),
#: "car" (CarParams().replace(**input), then a step), "toml" (the written default car cut
#: after the input text), "track" (a track file: "figure_eight"). expect: a word the error
#: must name, "ok" (accepted) or "warn:<word>" (accepted with a TrackWarning naming it).
INPUT_CASES = (
    ("time_limit-1e308", "config", {"time_limit": 1e308}, "time_limit"),
    ("control_dt-1e-300", "config", {"control_dt": 1e-300}, "control_dt"),
    ("control_dt-1e-7", "config", {"control_dt": 1e-7}, "control_dt"),
    ("action-str", "action", "ab", "action"),
    ("action-dict", "action", {"v": 1}, "action"),
    ("action-complex", "action", np.array([0.5 + 2j, -1.0]), "action"),
    ("action-strings", "action", np.array(["1", "-1"]), "action"),
    ("action-bool", "action", np.array([True, False]), "action"),
    ("actions-complex", "vec_action", np.array([[0.5 + 2j, -1.0]] * 2), "actions"),
    ("actions-strings", "vec_action", np.array([["1", "-1"]] * 2), "actions"),
    ("reward_weights-float32", "config", {"reward_weights": {"time": np.float32(1.0)}}, "ok"),
    ("toml-cut-in-a-number", "toml", "M_brake_max = 5", "cut off"),
    ("toml-cut-at-a-line-end", "toml", "balance = 0.6  # -, estimate, allowed [0, 1]\n",
     "cut off"),
    ("M_res-one-knot", "car", {"motor.M_res": {"x": [0.0], "y": [0.3]}}, "motor.M_res"),
    ("distance-1e300-vec", "vec_config", {"distance": 1e300}, "distance"),
    ("distance-unreachable", "config", {"distance": 5000.0}, "distance"),
    ("track-figure-eight", "track", "figure_eight", "warn:crosses itself"),
)


def _figure_eight_file(path):
    """A Shell Eco-marathon layout file of a figure-eight lap (crosses itself once)."""
    u = np.linspace(0.3, 0.3 + 2 * np.pi, 20001)
    x, y = 100.0 * np.sin(u), 50.0 * np.sin(2 * u)
    d = np.concatenate(([0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))))
    s = np.arange(0.0, d[-1] - 0.5, 1.0)
    rows = ["Distance from Lap Line (m),Elevation (m),UTMX,UTMY,LongX,LatY"] + [
        f"{a:.3f},200.0,{500000 + e:.3f},{5600000 + n:.3f},18.1,50.5"
        for a, e, n in zip(s, np.interp(s, d, x), np.interp(s, d, y))]
    path.write_text("\n".join(rows) + "\n")
    return path


def _input_run(kind, value, tmp):
    import gymnasium as gym

    import mvm_env  # noqa: F401 - registers the ids
    from mvm_env import CarParams
    from mvm_env.track import load_track

    if kind in ("config", "vec_config", "car"):
        cfg = {"car": CarParams().replace(**value)} if kind == "car" else value
        if kind == "vec_config":
            env = gym.make_vec(ENV_IDS["Sprint"], num_envs=2, config=cfg)
            env.reset(seed=0)
            env.step(np.zeros((2, 2)))
        else:
            env = gym.make(ENV_IDS["Sprint"], config=cfg)
            env.reset(seed=0)
            env.step(np.zeros(2))
    elif kind in ("action", "vec_action"):
        vec = kind == "vec_action"
        env = gym.make_vec(ENV_IDS["Sprint"], num_envs=2) if vec else gym.make(ENV_IDS["Sprint"])
        env.reset(seed=0)
        env.step(value)
    elif kind == "toml":
        text = CarParams().to_toml_string()
        path = tmp / "car.toml"
        path.write_text(text[:text.index(value) + len(value)])
        CarParams.from_toml(path)
    else:
        load_track(_figure_eight_file(tmp / f"{value}.csv"))


def run_input(case) -> dict:
    """One of INPUT_CASES in this process: {"id", "cls", "msg"}; cls "ok" when it went as
    expected (a clear error naming the word, or accepted), else a failure class."""
    import tempfile
    import warnings

    from mvm_env.track import TrackWarning

    cid, kind, value, expect = case
    spec = {"id": f"input-{cid}", "kind": "input", "changes": {}}
    with tempfile.TemporaryDirectory() as d, warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        try:
            _quiet_gym(_input_run, kind, value, Path(d))
        except Exception as e:    # noqa: BLE001 - classified
            r = classify_exception(e, spec)
            if r["cls"] == "clear_error" and expect in str(e):
                r["cls"] = "ok"
            elif r["cls"] == "clear_error":
                r["cls"] = "unclear_error"       # names something, not what was wrong
            return {"id": spec["id"], "cls": r["cls"], "msg": r["msg"]}
    warned = [str(w.message) for w in seen if issubclass(w.category, TrackWarning)]
    if expect == "ok" or (expect.startswith("warn:") and any(expect[5:] in m for m in warned)):
        return {"id": spec["id"], "cls": "ok", "msg": "; ".join(warned)}
    return {"id": spec["id"], "cls": "silent_wrong", "msg": f"accepted without naming {expect}"}


# ----------------------------------------------------------------------------------------------
# worker processes
# ----------------------------------------------------------------------------------------------
def _worker(conn, mem_gb):
    try:
        import resource
        lim = int(mem_gb * 2 ** 30)
        resource.setrlimit(resource.RLIMIT_AS, (lim, lim))
    except (ImportError, ValueError, OSError):
        pass
    import warnings
    warnings.filterwarnings("ignore")
    import gymnasium as gym

    from mvm_env import simulate
    gym.logger.min_level = 50
    simulate(0.2, 10.0, control_dt=0.1)           # load the compiled kernels before any clock
    env = gym.make(ENV_IDS["Sprint"])
    env.reset(seed=0)
    env.step(np.zeros(2, np.float32))
    conn.send(("ready", None))
    while True:
        spec = conn.recv()
        if spec is None:
            return
        res = run_case(spec, hb=lambda d: conn.send(("hb", d)))
        conn.send(("done", res))


class _Worker:
    def __init__(self, ctx, mem_gb):
        self.parent, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker, args=(child, mem_gb), daemon=True)
        self.proc.start()
        child.close()
        self.ready = False
        self.spec = None
        self.deadline = None
        self.hb = None
        self.started = None

    def kill(self):
        try:
            self.proc.kill()
        except (OSError, AttributeError):
            pass
        self.proc.join(5)
        self.parent.close()


def run_pool(specs, workers, timeout, mem_gb=6.0, progress=None):
    """Run specs in worker processes; returns {id: result} (crashes and hangs included)."""
    ctx = mp.get_context("spawn")
    pending = collections.deque(specs)
    results = {}
    pool = [_Worker(ctx, mem_gb) for _ in range(min(workers, max(1, len(specs))))]
    startup_deadline = time.monotonic() + 600
    while pending or any(w.spec is not None for w in pool):
        for w in pool:
            if w.ready and w.spec is None and pending:
                w.spec = pending.popleft()
                w.parent.send(w.spec)
                w.started = time.monotonic()
                w.deadline = w.started + (w.spec.get("timeout") or timeout)
                w.hb = None
        conns = [w.parent for w in pool]
        now = time.monotonic()
        nxt = min([w.deadline for w in pool if w.spec is not None] + [now + 5.0])
        ready = mp_wait(conns, timeout=max(0.0, nxt - now))
        for i, w in enumerate(list(pool)):
            died = None
            if w.parent in ready:
                try:
                    kind, payload = w.parent.recv()
                except (EOFError, OSError):
                    died = "eof"
                else:
                    if kind == "ready":
                        w.ready = True
                    elif kind == "hb":
                        w.hb = payload
                        w.deadline = time.monotonic() + (w.spec.get("timeout") or timeout)
                    else:
                        results[payload["id"]] = payload
                        w.spec = None
                        if progress:
                            progress(len(results), payload)
            if died is None and not w.proc.is_alive() and w.parent not in ready:
                died = "dead"
            if died is None and w.spec is not None and time.monotonic() > w.deadline:
                died = "timeout"
            if died is None and not w.ready and time.monotonic() > startup_deadline:
                raise RuntimeError("fuzz worker did not start within 600 s")
            if died is None:
                continue
            if died == "timeout":
                w.kill()
                code = None
            else:
                w.proc.join(10)
                code = w.proc.exitcode
                w.kill()
            if w.spec is not None:
                spec = w.spec
                if died == "timeout":
                    cls, msg = "timeout", (f"no answer within {spec.get('timeout') or timeout:g}"
                                           " s")
                elif code is not None and code < 0:
                    sig = -code
                    name = signal.Signals(sig).name if sig in signal.Signals._value2member_map_ \
                        else str(sig)
                    cls = "segfault" if sig in (signal.SIGSEGV, signal.SIGBUS) else "crash"
                    msg = f"worker killed by {name} (exit code {code})"
                else:
                    cls, msg = "crash", f"worker exited with code {code}"
                res = {"id": spec["id"], "kind": spec["kind"], "cls": cls, "sub": cls,
                       "msg": msg, "exitcode": code, "last_heartbeat": w.hb,
                       "time": time.monotonic() - w.started}
                results[spec["id"]] = res
                if progress:
                    progress(len(results), res)
            elif not w.ready:
                raise RuntimeError(f"fuzz worker died at startup (exit code {code})")
            pool[i] = _Worker(ctx, mem_gb)
    for w in pool:
        try:
            w.parent.send(None)
        except (OSError, BrokenPipeError):
            pass
        w.proc.join(5)
        if w.proc.is_alive():
            w.kill()
    return results


# ----------------------------------------------------------------------------------------------
# reporting
# ----------------------------------------------------------------------------------------------
def _json_default(o):
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, tuple):
        return list(o)
    return repr(o)


def _json_hook(d):
    if set(d) == {"$float"}:
        return float(d["$float"])
    if set(d) == {"$int"}:
        return int(d["$int"])
    return d


def jsonable(o):
    """Non-finite floats and huge ints as {"$float": "nan"} / {"$int": "..."} (strict JSON)."""
    if isinstance(o, float):
        return o if math.isfinite(o) else {"$float": repr(o)}
    if isinstance(o, bool) or o is None or isinstance(o, str):
        return o
    if isinstance(o, int):
        return o if abs(o) < 2 ** 63 else {"$int": str(o)}
    if isinstance(o, (np.floating, np.integer)):
        return jsonable(o.item())
    if isinstance(o, dict):
        return {str(k): jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple, np.ndarray)):
        return [jsonable(v) for v in o]
    return repr(o)


def py_repr(v):
    if isinstance(v, float):
        if math.isnan(v):
            return 'float("nan")'
        if math.isinf(v):
            return 'float("inf")' if v > 0 else '-float("inf")'
        return repr(v)
    if isinstance(v, int) and not isinstance(v, bool) and abs(v) >= 2 ** 63:
        return f"10 ** {len(str(abs(v))) - 1}" if str(abs(v)).strip("0") == "1" else repr(v)
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k!r}: {py_repr(x)}" for k, x in v.items()) + "}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(py_repr(x) for x in v) + "]"
    return repr(v)


def snippet(spec, seed):
    """A Python reproducer of a case (the replay CLI reproduces it exactly)."""
    lines = ["import numpy as np, gymnasium as gym, mvm_env",
             "from mvm_env import CarParams, simulate"]
    ch = spec.get("changes", {})
    tables = {k for k, v in ch.items() if isinstance(v, dict)}
    if tables:
        lines.append("from mvm_env.params import Table")
    car = "CarParams().replace(**{" + ", ".join(
        f"{k!r}: " + (f"Table({tuple(v['x'])!r}, {tuple(v['y'])!r})" if k in tables and
                      set(v) == {"x", "y"} else py_repr(v)) for k, v in ch.items()) + "})"
    if spec["kind"] in ("sim", "sim_cfg"):
        sim = spec["sim"]
        lines.append(f"car = {car}")
        segs = sim.get("segments")
        if sim["schedule"] == "segments" and segs:
            lines.append(f"segs = {segs!r}  # (intervals, V / V_batt, M / M_brake_max)")
            lines.append("V = np.concatenate([np.full(n, v * car.battery.V_batt) for n, v, _ in "
                         "segs]); M = np.concatenate([np.full(n, m * car.brakes.M_brake_max) "
                         "for n, _, m in segs])")
            args = "V, M"
        else:
            args = f"... (schedule {sim['schedule']!r}: see benchmarks/fuzz.py _schedule)"
        kw = [f"control_dt={py_repr(sim['control_dt'])}"]
        for k in ("dt", "record_dt", "track"):
            if sim.get(k) is not None:
                kw.append(f"{k}={py_repr(sim[k])}")
        if sim.get("y0") is not None:
            lines.append("from mvm_env.physics import N_STATE")
            lines.append(f"y0 = np.zeros(N_STATE); y0[{sim['y0'][0]}] = "
                         f"{py_repr(sim['y0'][1])}")
            kw.append("y0=y0")
        lines.append(f"tel = simulate({py_repr(sim['duration'])}, {args}, params=car, "
                     f"{', '.join(kw)})")
        lines.append("print(tel.energy_audit().residual_rel)")
    else:
        e = spec["env"]
        cfg = dict(e["config"])
        cfg_s = "{" + ", ".join(f"{k!r}: " + ("car" if v == "car-changes" else py_repr(v))
                                for k, v in cfg.items()) + "}"
        if cfg.get("car") == "car-changes":
            lines.append(f"car = {car}")
        mk = (f"gym.make_vec({ENV_IDS[e['format']]!r}, num_envs={e['vec']}, config={cfg_s})"
              if e["vec"] else f"gym.make({ENV_IDS[e['format']]!r}, config={cfg_s})")
        lines.append(f"env = {mk}")
        lines.append("# random actions: benchmarks/fuzz.py --replay "
                     f"{spec['id']} --seed {seed} runs the exact episode(s)")
    return "\n".join(lines)


def _norm(msg):
    m = re.sub(r"car-\d+", "car-#", msg or "")
    m = re.sub(r"[-+]?\d+(\.\d+)?(e[-+]?\d+)?", "#", m)
    m = re.sub(r"\[[^\]]{40,}\]", "[...]", m)
    return m[:140]


def signature(res, spec, alone=()):
    """Failures of one kind: class, subclass and the message with its numbers blanked; for a
    silent wrong result (no message to go by) the change that alone reproduces it."""
    if res["cls"] == "silent_wrong" and spec["kind"] != "env":
        ch = [k for k in spec.get("changes", {}) if not k.startswith("model.")]
        what = ", ".join(alone) if alone else ", ".join(ch) if len(ch) <= 2 else "several changes"
        return f"{res['cls']} | {res.get('sub', '')} | {what or 'default car'}"
    if res["cls"] == "timeout":
        n = rk4_steps_requested(spec)
        return (f"timeout | {spec['kind']} | " + (f"asks for >= 1e7 RK4 steps ({', '.join(alone)})"
                                                  if n and n >= 1e7 else "hang"))
    return f"{res['cls']} | {res.get('sub', '')} | {_norm(res.get('msg', ''))}"


RESIDUAL_BINS = (1e-12, 1e-9, 1e-6, 1e-5, 1e-3, 1.0)


def _bin(v):
    for b in RESIDUAL_BINS:
        if v <= b:
            return f"<= {b:g}"
    return f"> {RESIDUAL_BINS[-1]:g}"


def summarize(results, specs, args, timing):
    by_id = {s["id"]: s for s in specs}
    car_res = [r for r in results if r["id"].startswith("car-") and "/" not in r["id"]]
    env_res = [r for r in results if r["id"].startswith("env-") and "/" not in r["id"]]
    sub_res = {r["id"]: r for r in results if "/" in r["id"]}

    def counts(rs, key="cls"):
        c = collections.Counter(r[key] for r in rs)
        return {k: c.get(k, 0) for k in CLASS_ORDER if c.get(k, 0)} if key == "cls" else dict(c)

    per_kind = {k: counts([r for r in car_res if r["kind"] == k])
                for k in ("sim", "sim_cfg", "env_cfg")}
    ok_rr = [r["residual_rel"] for r in car_res
             if "residual_rel" in r and r["cls"] in ("ok", "silent_wrong")]
    bins = collections.Counter(_bin(v) for v in ok_rr)
    bins = {k: bins[k] for k in [f"<= {b:g}" for b in RESIDUAL_BINS] + [f"> {RESIDUAL_BINS[-1]:g}"]
            if bins.get(k)}
    clear = [r for r in car_res if r["cls"] == "clear_error"]
    clear_stage = collections.Counter(f"{r.get('stage', '?')}: {r.get('sub', '')}" for r in clear)
    not_named = sum(1 for r in clear if r.get("stage") == "car" and not r.get("names_changed")
                    and by_id[r["id"]].get("changes"))
    env_tot = collections.Counter()
    for r in env_res:
        for k in ("steps", "episodes", "finished", "nan_actions"):
            env_tot[k] += r.get(k, 0)
        for k, v in r.get("counts", {}).items():
            env_tot["events: " + k] += v
    failures = []
    groups = collections.defaultdict(list)
    for r in car_res + env_res:
        if r["cls"] in ("ok", "clear_error"):
            continue
        spec = by_id[r["id"]]
        alone = []
        for key in change_keys(spec) if r["id"].startswith("car-") else []:
            s = sub_res.get(f"{r['id']}/only:{key}")
            if s is not None and s["cls"] == r["cls"]:
                alone.append(key)
        ep_rep = None
        if r["id"].startswith("env-"):
            eps = sorted({a["episode"] for a in r.get("anomalies", []) if a["cls"] == r["cls"]})
            if r["cls"] in ("segfault", "crash", "timeout") and r.get("last_heartbeat"):
                eps = [r["last_heartbeat"]["episode"]]
            for e_ in eps[:1]:
                s = sub_res.get(f"{r['id']}/episode:{e_}")
                if s is not None:
                    ep_rep = {"episode": e_, "replay_class": s["cls"], "replay_id":
                              f"{r['id']}/episode:{e_}"}
        item = {"id": r["id"], "kind": r["kind"], "cls": r["cls"], "sub": r.get("sub"),
                "msg": r.get("msg", ""), "where": r.get("where"), "stage": r.get("stage"),
                "changes": spec.get("changes"), "note": spec.get("note"),
                "sim": spec.get("sim"), "env": spec.get("env"),
                "reproduces_alone": alone, "episode_replay": ep_rep,
                "residual_rel": r.get("residual_rel"), "anomalies": r.get("anomalies"),
                "rk4_steps_requested": rk4_steps_requested(spec),
                "last_heartbeat": r.get("last_heartbeat"),
                "replay": f"python benchmarks/fuzz.py --seed {args.seed} --replay {r['id']}",
                "snippet": snippet(spec, args.seed)}
        failures.append(item)
        groups[signature(r, spec, alone)].append(item)
    digest = hashlib.sha256(json.dumps(
        [[r["id"], r["cls"], r.get("msg", "")] for r in sorted(
            results, key=lambda r: _sort_key(r["id"])) if r["cls"] != "timeout"],
        default=str).encode()).hexdigest()
    slow = sorted(results, key=lambda r: -r.get("time", 0))[:10]
    return {
        "command": " ".join(sys.argv), "args": vars(args), "timing": timing,
        "digest": digest,
        "cars": {"n": len(car_res), "counts": counts(car_res), "per_kind": per_kind,
                 "residual_rel_bins": bins,
                 "clear_error_stage": dict(clear_stage.most_common()),
                 "clear_errors_not_naming_a_changed_field": not_named},
        "env": {"cases": len(env_res), "case_counts": counts(env_res), **dict(env_tot)},
        "groups": [{"signature": sig, "count": len(items), "ids": [i["id"] for i in items][:50],
                    "example": items[0]["id"]}
                   for sig, items in sorted(groups.items(), key=lambda kv: -len(kv[1]))],
        "failures": failures,
        "slowest": [{"id": r["id"], "time": round(r.get("time", 0), 2), "cls": r["cls"]}
                    for r in slow],
    }


def _sort_key(case_id):
    base, _, sub = case_id.partition("/")
    kind, _, i = base.rpartition("-")
    return (kind, int(i), sub)


def markdown(s):
    L = ["# Fuzz run\n", f"`{s['command']}`\n",
         f"Wall time {s['timing']['total_s']:.0f} s (cars {s['timing']['cars_s']:.0f} s, "
         f"env {s['timing']['env_s']:.0f} s, one-change re-runs {s['timing']['isolate_s']:.0f} s)"
         f" on {s['args']['workers']} workers; digest `{s['digest'][:16]}`. CPU time in the "
         f"cases: cars {s['timing'].get('cars_cpu_s', 0):.0f} s, env "
         f"{s['timing'].get('env_cpu_s', 0):.0f} s; wall spent in timeouts / crashes: cars "
         f"{s['timing'].get('cars_timeouts_s', 0):.0f} s, env "
         f"{s['timing'].get('env_timeouts_s', 0):.0f} s.\n",
         "## Cars and configs\n", "| class | all | sim | sim_cfg | env_cfg |",
         "|---|---:|---:|---:|---:|"]
    for c in CLASS_ORDER:
        row = [s["cars"]["counts"].get(c, 0)] + [s["cars"]["per_kind"][k].get(c, 0)
                                                 for k in ("sim", "sim_cfg", "env_cfg")]
        if any(row):
            L.append(f"| {c} | " + " | ".join(map(str, row)) + " |")
    L.append(f"| total | {s['cars']['n']} | " + " | ".join(
        str(sum(s['cars']['per_kind'][k].values())) for k in ("sim", "sim_cfg", "env_cfg")) + " |")
    L.append("\nAudit residual / energy scale of the runs that finished without error:\n")
    L.append("| residual | runs |\n|---|---:|")
    for k, v in s["cars"]["residual_rel_bins"].items():
        L.append(f"| {k} | {v} |")
    L.append(f"\nClear errors that do not name a changed field: "
             f"{s['cars']['clear_errors_not_naming_a_changed_field']}. Where the clear errors came "
             "from:\n")
    for k, v in list(s["cars"]["clear_error_stage"].items())[:12]:
        L.append(f"- {k}: {v}")
    e = s["env"]
    L += ["\n## Env steps\n",
          f"{e.get('steps', 0)} car-steps in {e['cases']} cases, {e.get('episodes', 0)} episodes "
          f"({e.get('finished', 0)} finished), {e.get('nan_actions', 0)} NaN/inf actions.\n",
          "| case class | cases |", "|---|---:|"]
    for c, v in e["case_counts"].items():
        L.append(f"| {c} | {v} |")
    ev = {k[8:]: v for k, v in e.items() if k.startswith("events: ")}
    if ev:
        L += ["\n| event | count |", "|---|---:|"] + [f"| {k} | {v} |" for k, v in
                                                      sorted(ev.items())]
    L.append("\n## Failure groups\n")
    fid = {f["id"]: f for f in s["failures"]}
    for g in s["groups"]:
        f = fid[g["example"]]
        L.append(f"### {g['count']} x {g['signature']}\n")
        L.append(f"e.g. `{f['id']}` ({f['kind']}): {f['msg'][:300]}\n")
        if f.get("reproduces_alone"):
            L.append(f"reproduces alone: {', '.join(f['reproduces_alone'])}\n")
        if f.get("episode_replay"):
            L.append(f"episode replay: {f['episode_replay']}\n")
        L.append("```python\n" + f["snippet"] + "\n```\n")
        L.append(f"`{f['replay']}`; ids: {', '.join(g['ids'][:20])}"
                 + (" ..." if g["count"] > 20 else "") + "\n")
    if s.get("inputs"):
        L += ["\n## Fixed inputs (INPUT_CASES)\n", "| input | class | message |", "|---|---|---|"]
        L += [f"| {r['id']} | {r['cls']} | {r['msg'][:160].replace('|', '/')} |"
              for r in s["inputs"]]
    L.append("\n## Slowest cases\n")
    for r in s["slowest"]:
        L.append(f"- {r['id']}: {r['time']} s ({r['cls']})")
    return "\n".join(L) + "\n"


# ----------------------------------------------------------------------------------------------
# CLI
# ----------------------------------------------------------------------------------------------
def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cars", type=int, default=10000, help="car / config cases")
    ap.add_argument("--env-steps", type=float, default=1e6, help="env car-steps in total")
    ap.add_argument("--env-case-steps", type=int, default=ENV_CASE_STEPS)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="out/fuzz")
    ap.add_argument("--timeout", type=float, default=60.0,
                    help="[s] per case (5 s for cases asking for >= 1e7 RK4 steps), or since "
                         "the last episode started in an env case")
    ap.add_argument("--no-isolate", action="store_true",
                    help="skip the one-change-at-a-time re-runs of failing cases")
    ap.add_argument("--max-isolate", type=int, default=3000)
    ap.add_argument("--replay", help="run one case id in this process and print it")
    ap.add_argument("--show", help="print one case's spec and Python snippet")
    args = ap.parse_args(argv)

    if args.show or args.replay:
        spec = spec_for(args.seed, args.show or args.replay, args.env_case_steps)
        spec["seed"] = args.seed
        print(json.dumps(jsonable(spec), indent=1))
        print(snippet(spec, args.seed))
        if args.replay:
            import warnings
            warnings.filterwarnings("ignore")
            os.environ.setdefault("MVM_FUZZ_TRACEBACK", "1")
            res = run_case(spec, hb=lambda d: print("episode", d, flush=True))
            print(json.dumps(jsonable(res), indent=1))
        return 0

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t_all = time.perf_counter()
    inputs = [run_input(c) for c in INPUT_CASES]
    print(f"fixed inputs: {sum(r['cls'] == 'ok' for r in inputs)}/{len(inputs)} as expected",
          flush=True)
    specs = [car_case(args.seed, i) for i in range(args.cars)]
    n_env = math.ceil(args.env_steps / args.env_case_steps) if args.env_steps > 0 else 0
    env_specs = [env_case(args.seed, j, args.env_case_steps) for j in range(n_env)]
    for s in specs + env_specs:
        s["seed"] = args.seed

    def progress_fn(total, label):
        t0 = time.perf_counter()
        tally = collections.Counter()

        def progress(n, res):
            tally[res["cls"]] += 1
            if n % max(1, total // 20) == 0 or n == total:
                el = time.perf_counter() - t0
                print(f"  {label} {n}/{total} {el:.0f} s  " +
                      " ".join(f"{k}={v}" for k, v in sorted(tally.items())), flush=True)
        return progress

    print(f"fuzz: {len(specs)} car/config cases, {len(env_specs)} env cases x "
          f"{args.env_case_steps} steps, {args.workers} workers, seed {args.seed}", flush=True)
    t0 = time.perf_counter()
    res = run_pool(specs, args.workers, args.timeout, progress=progress_fn(len(specs), "cars"))
    t_cars = time.perf_counter() - t0
    t0 = time.perf_counter()
    res.update(run_pool(env_specs, args.workers, args.timeout,
                        progress=progress_fn(len(env_specs), "env")) if env_specs else {})
    # episodes that end in an error give fewer steps than asked: top up with more cases
    for _ in range(5):
        done = sum(res[s["id"]].get("steps", 0) for s in env_specs)
        if not env_specs or done >= args.env_steps:
            break
        n_more = math.ceil((args.env_steps - done) / args.env_case_steps)
        more = [env_case(args.seed, j, args.env_case_steps)
                for j in range(len(env_specs), len(env_specs) + n_more)]
        for s in more:
            s["seed"] = args.seed
        print(f"  env: {done} steps, {len(more)} more cases", flush=True)
        res.update(run_pool(more, args.workers, args.timeout))
        env_specs += more
    t_env = time.perf_counter() - t0
    t0 = time.perf_counter()
    subs = []
    if not args.no_isolate:
        by_id = {s["id"]: s for s in specs + env_specs}
        for rid in sorted(res, key=_sort_key):
            r = res[rid]
            if r["cls"] in ("ok", "clear_error"):
                continue
            spec = by_id[rid]
            if r["cls"] == "timeout" and (rk4_steps_requested(spec) or 0) >= 1e7:
                continue              # slow by request: the request is the cause
            if rid.startswith("car-"):
                keys = change_keys(spec)
                if len(keys) > 1 or (len(keys) == 1 and spec["kind"] != "sim"):
                    subs += [derive(spec, f"only:{k}") for k in keys]
            else:
                eps = sorted({a["episode"] for a in r.get("anomalies", [])
                              if a["cls"] == r["cls"]})
                if r["cls"] in ("segfault", "crash", "timeout") and r.get("last_heartbeat"):
                    eps = [r["last_heartbeat"]["episode"]]
                subs += [derive(spec, f"episode:{e}") for e in eps[:1]]
        subs = subs[:args.max_isolate]
        for s in subs:
            s["seed"] = args.seed
        if subs:
            print(f"re-running {len(subs)} one-change / one-episode sub-cases", flush=True)
            res.update(run_pool(subs, args.workers, args.timeout,
                                progress=progress_fn(len(subs), "isolate")))
    t_iso = time.perf_counter() - t0
    timing = {"total_s": time.perf_counter() - t_all, "cars_s": t_cars, "env_s": t_env,
              "isolate_s": t_iso,
              "per_car_case_ms": 1e3 * t_cars * args.workers / max(1, len(specs)),
              "per_env_step_us": 1e6 * t_env * args.workers / max(1, args.env_steps)}
    results = [res[k] for k in sorted(res, key=_sort_key)]
    for part, prefix in (("cars", "car-"), ("env", "env-")):
        rs = [r for r in results if r["id"].startswith(prefix) and "/" not in r["id"]]
        timing[f"{part}_cpu_s"] = sum(r.get("cpu", 0.0) for r in rs)
        timing[f"{part}_timeouts_s"] = sum(r.get("time", 0.0) for r in rs
                                           if r["cls"] in ("timeout", "segfault", "crash"))
    summary = summarize(results, specs + env_specs + subs, args, timing)
    summary["inputs"] = inputs
    (out / "summary.json").write_text(json.dumps(jsonable(summary), indent=1))
    (out / "results.jsonl").write_text("\n".join(json.dumps(jsonable(r)) for r in results) + "\n")
    (out / "summary.md").write_text(markdown(summary))
    print(f"\ncars: {summary['cars']['counts']}")
    print(f"env: {summary['env']['case_counts']}, steps {summary['env'].get('steps', 0)}")
    print(f"wall {timing['total_s']:.0f} s; written {out / 'summary.json'}, {out / 'summary.md'}")
    bad = sum(summary["cars"]["counts"].get(c, 0) + summary["env"]["case_counts"].get(c, 0)
              for c in FAILURE_CLASSES)
    bad += sum(r["cls"] != "ok" for r in inputs)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
