"""The env configuration: a frozen dataclass, each option defined once (default, unit, rule, doc).

    >>> cfg = EnvConfig.from_dict({"format": "Eco", "control_dt": 0.05})
    >>> cfg.control_dt, cfg.to_dict()["format"]
    (0.05, 'Eco')

Fields are declared with the car parameters' helper (``mvm_env.params``: unit, rule and doc in
the field's metadata, numeric rules as ``params.Range``), so a value is checked and an error is
worded the way a car parameter's is: the key, the value and what is allowed. ``config=`` dicts
(gym.make, reset options) go through ``EnvConfig.from_dict``, which rejects unknown keys with a
did-you-mean. ``config_table()`` renders the table in the MVMRaceEnv docstring (a test keeps
them equal). Rules that need the car (randomisation extremes, a distance reachable within the
time limit at the car's top speed) or the task (the time limit is a whole number of control
steps) are checked when ``mvm_env.fleet.resolve_config`` resolves it. Numbers may be Python's
or numpy's (np.float32, np.int64: ``numbers.Real``), never bool.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from . import conditions
from .params import (
    BUILTIN_CARS,
    CarParams,
    ParameterError,
    Range,
    check_scalar,
    param_field,
    load_car,
)
from .physics.step_size import H_MIN
from .tasks import CIRCUIT_FORMATS, FORMATS, MAX_WEIGHT, RaceFormat, RewardWeights, get_format

__all__ = ["BUDGET_RANGE_WH", "CONTROL_DT_MIN", "DISTANCE_MAX", "EnvConfig", "RANDOMIZE_FIELDS",
           "RANDOMIZE_RANGES", "TIME_LIMIT_MAX", "car_params", "config_table", "default_config",
           "unknown_key"]

#: Domain randomisation: uniform ranges drawn at every reset, in this order.
RANDOMIZE_RANGES = {
    "m_driver": (60.0, 90.0),       # [kg] driver mass (default 75)
    "c1": (0.75, 1.0),              # [-] Pacejka peak friction (default 0.9): wet to grippy
    "roll_scale": (0.8, 1.25),      # [-] multiplier on the rolling resistance table
    "v_wind": (-3.0, 3.0),          # [m/s] head (> 0) or tail (< 0) wind
    "V_batt_factor": (0.94, 1.02),  # [-] battery EMF as a fraction of the car's V_batt
}
#: randomised name -> the CarParams field it sets
RANDOMIZE_FIELDS = {"m_driver": "m_driver", "c1": "c1", "roll_scale": "roll_scale",
                    "v_wind": "v_wind", "V_batt_factor": "V_batt"}
_WEIGHTS = tuple(f.name for f in fields(RewardWeights))
#: [s] the shortest control step, 100 H_MIN: a control step near an energy budget is cut into
#: 100 parts (``fleet.resolve_config``), and the integrator takes no RK4 step below H_MIN
CONTROL_DT_MIN = 1e-4
#: [s] the longest time limit (11.6 days; SilesiaRace is 35 min, 1000 of its laps 53 h)
TIME_LIMIT_MAX = 1e6
#: [m] the longest goal distance; the time limit bounds it further (``fleet.resolve_config``:
#: reachable at the car's top speed)
DISTANCE_MAX = 1e8
#: [Wh] energy budgets: 3.6 mJ to 1 MWh (an 800 V EV pack holds ~100 kWh)
BUDGET_RANGE_WH = (1e-6, 1e6)


def _opt(default, unit, rule, doc, none=None):
    """A config field: params' field helper plus "none", what None means (None: not allowed)."""
    f = param_field(default, unit, "config", rule, doc)
    return field(default=f.default, metadata={**f.metadata, "none": none})


def unknown_key(what, key, valid) -> str:
    """The message for an unknown key, with a did-you-mean and the valid keys."""
    close = difflib.get_close_matches(str(key), list(valid), n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    return f"{what}: unknown key {key!r}{hint} (valid: {', '.join(valid)})"


@dataclass(frozen=True)
class EnvConfig:
    """The configuration of MVMRaceEnv and its vector adapters (see ``config_table()``).

    Validated on construction (also by ``dataclasses.replace``); dicts are accepted for
    randomize_ranges and reward_weights and kept as tuples of pairs, so the config is
    immutable. ``to_dict()`` gives the plain dict that ``env.config`` shows.
    """

    format: str = _opt("Sprint", "-", tuple(FORMATS), "race format (or a RaceFormat)")
    control_dt: float = _opt(0.1, "s", Range(CONTROL_DT_MIN, 10.0, why=(
        f"a step near an energy budget is cut into 100 parts, none below the integrator's "
        f"smallest RK4 step {H_MIN:g} s")), "an action is held this long")
    physics_dt: float | None = _opt(None, "s", Range(H_MIN, 10.0), "fixed RK4 step",
                                    none="chosen per step")
    car: object = _opt(None, "-", "car", "shipped car or TOML file",
                      none="the default car")   # names: params.BUILTIN_CARS
    randomize: bool = _opt(False, "-", "bool", "draw a car from randomize_ranges at reset")
    randomize_ranges: tuple = _opt(tuple(RANDOMIZE_RANGES.items()), "-", "ranges",
                                   "uniform; None: fixed")
    reward_weights: tuple = _opt((), "-", "weights", "overrides of the format's weights")
    distance: float | None = _opt(None, "m", Range(0.0, DISTANCE_MAX, lo_open=True, why=(
        "also reachable within the time limit at the car's top speed")), "goal distance",
        none="the format's")
    time_limit: float | None = _opt(None, "s", Range(0.0, TIME_LIMIT_MAX, lo_open=True, why=(
        "11.6 days; a whole number of control steps")), "race time limit", none="the format's")
    energy_budget_Wh: float | None = _opt(None, "Wh", Range(*BUDGET_RANGE_WH, why=(
        "3.6 mJ to 1 MWh")), "energy budget", none="the format's")
    track: object = _opt(None, "-", "track", "circuits: the road", none="the format's")
    laps: int | None = _opt(None, "-", "laps", "circuits: laps to race", none="the format's")
    stop_zone: tuple | None = _opt(None, "m", "stop_zone", "circuits: stop in it each lap",
                                   none="the format's")
    wind: tuple | None = _opt(None, "-", "wind", "circuits: a fixed wind",
                              none="drawn or calm")
    wind_ranges: tuple = _opt(tuple(conditions.WIND_RANGES.items()), "-", "wind_ranges",
                              "circuits: uniform draws; None: fixed")

    def __post_init__(self):
        for f in fields(self):
            object.__setattr__(self, f.name, _check(f, getattr(self, f.name)))
        if self.physics_dt is not None and self.physics_dt > self.control_dt:
            raise ValueError(f"config['physics_dt'] = {self.physics_dt} s: must be None (a step "
                             f"chosen per control step) or in [{H_MIN}, control_dt = "
                             f"{self.control_dt}] s")
        circuit = get_format(self.format).circuit is not None
        for key in ("track", "laps", "stop_zone", "wind"):
            value = getattr(self, key)
            if value is not None and not circuit:
                name = getattr(self.format, "name", self.format)
                raise ValueError(f"config[{key!r}] = {_short(value)}: only the circuit formats "
                                 f"({', '.join(CIRCUIT_FORMATS)}) take it; format {name!r} "
                                 "races the straight, flat road")
        if circuit and self.distance is not None:
            raise ValueError(f"config['distance'] = {self.distance} m: a circuit race's "
                             "distance is laps x the track's length; set 'laps' instead "
                             "(or None)")

    @classmethod
    def from_dict(cls, config: dict | EnvConfig | None = None,
                  race_format: str | None = None) -> EnvConfig:
        """A (partial) config dict over the defaults; race_format: the default format.

        An EnvConfig is returned as it is (its format wins over race_format).
        """
        if isinstance(config, EnvConfig):
            return config
        values = {} if race_format is None else {"format": race_format}
        if config is not None:
            if not isinstance(config, dict):
                raise ValueError(f"config = {config!r}: must be a dict (see default_config())")
            names = [f.name for f in fields(cls)]
            for key in config:
                if key not in names:
                    raise ValueError(unknown_key("config", key, names))
            values.update(config)
        return cls(**values)

    def to_dict(self) -> dict:
        """A fresh dict of every key (randomize_ranges and reward_weights as dicts)."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["randomize_ranges"] = dict(self.randomize_ranges)
        out["reward_weights"] = dict(self.reward_weights)
        out["wind_ranges"] = dict(self.wind_ranges)
        if self.wind is not None:
            out["wind"] = dict(self.wind)
        return out

    def replace(self, **changes) -> EnvConfig:
        return replace(self, **changes)


def default_config() -> dict:
    """A fresh dict of every configuration key with its default (see ``config_table()``)."""
    return EnvConfig().to_dict()


def car_params(car) -> CarParams:
    """config["car"] -> CarParams: a CarParams, a shipped car's name (``params.BUILTIN_CARS``:
    "default", "freewheel"), a path to a TOML car file, or None (the default car)."""
    try:
        return load_car(car)
    except ParameterError:
        if isinstance(car, (CarParams, str, Path)) or car is None:
            raise                    # the file's or the name's own error
        raise ValueError(f"config['car'] = {car!r}: must be a CarParams, a path to a TOML car "
                         f"file, a shipped car's name ({', '.join(BUILTIN_CARS)}), or None "
                         "(the default car)") from None


# --- the rules ---------------------------------------------------------------------------------
def _check(f, value):
    """The field's value checked and normalised (floats, bools, tuples of pairs)."""
    meta, path = f.metadata, f"config[{f.name!r}]"
    rule, none = meta["rule"], meta["none"]
    if value is None and none is not None:
        return None
    if isinstance(rule, Range):
        try:
            return check_scalar(path, value, meta)
        except ParameterError as e:   # a config error is a ValueError, not a car's
            raise ValueError(str(e) + (f"; or None ({none})" if none else "")) from None
    if isinstance(rule, tuple):   # choices: the format names
        if isinstance(value, RaceFormat) or value in rule:
            return value
        close = difflib.get_close_matches(str(value), rule, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ValueError(f"{path} = {value!r}: unknown race format{hint} (valid: "
                         f"{', '.join(rule)})")
    if rule == "bool":
        if not isinstance(value, (bool, np.bool_)):
            raise ValueError(f"{path} = {value!r}: must be True or False")
        return bool(value)
    if rule == "car":
        if not isinstance(value, (CarParams, str, Path)):
            car_params(value)   # raises, naming what is allowed
        return value
    checks = {"ranges": _ranges, "weights": _weights, "track": _track, "laps": _laps,
              "stop_zone": _stop_zone, "wind": _wind, "wind_ranges": _wind_ranges}
    if rule in checks:
        return checks[rule](path, value)
    raise AssertionError(f"no rule {rule!r}")   # pragma: no cover - a field without a rule


def _ranges(path, value) -> tuple:
    """name -> (low, high) or None, merged over RANDOMIZE_RANGES."""
    return _merged_ranges(path, value, RANDOMIZE_RANGES, repr)


def _merged_ranges(path, value, defaults: dict, show, limits: dict | None = None) -> tuple:
    """name -> (low, high) or None, merged over ``defaults``; with ``limits`` (name -> (lo,
    hi, unit, ...)) each range must also lie inside its limits."""
    if isinstance(value, tuple):
        value = dict(value)
    if not isinstance(value, dict):
        raise ValueError(f"{path} = {show(value)}: must be a dict name -> (low, high) over "
                         f"{', '.join(defaults)}")
    merged = dict(defaults)
    for key, r in value.items():
        if key not in defaults:
            raise ValueError(unknown_key(path, key, list(defaults)))
        merged[key] = r
    out = []
    for key, r in merged.items():
        if r is not None:
            try:
                lo, hi = (float(v) for v in r)
            except (TypeError, ValueError):
                raise ValueError(f"{path}[{key!r}] = {r!r}: must be (low, high) or None") from None
            if limits is None:
                if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                    raise ValueError(f"{path}[{key!r}] = {r!r}: must be finite with low <= high")
            else:
                lim_lo, lim_hi, unit = limits[key][:3]
                if not (math.isfinite(lo) and math.isfinite(hi) and lim_lo <= lo <= hi <= lim_hi):
                    raise ValueError(f"{path}[{key!r}] = {r!r}: must be finite with low <= high, "
                                     f"within [{lim_lo:g}, {lim_hi:g}] {unit}")
            r = (lo, hi)
        out.append((key, r))
    return tuple(out)


def _weights(path, value) -> tuple:
    """Overrides of RewardWeights (checked by it: known parts, finite, >= 0)."""
    if isinstance(value, tuple):
        value = dict(value)
    if not isinstance(value, dict):
        raise ValueError(f"{path} = {value!r}: must be a dict over {', '.join(_WEIGHTS)}")
    RewardWeights().replace(**value)
    return tuple((k, float(v)) for k, v in value.items())   # numpy's numbers too


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _track(path, value):
    """A Track, a builtin name or a path (loaded when the config is resolved)."""
    from .track import BUILTIN_TRACKS, Track

    if isinstance(value, (Track, str, Path)):
        return value
    raise ValueError(f"{path} = {_short(value)}: must be a Track, a builtin track name "
                     f"({', '.join(BUILTIN_TRACKS)}), a path to a track file, or None (the "
                     "format's track)")


MAX_LAPS = 1000


def _laps(path, value):
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) \
            or not 1 <= value <= MAX_LAPS:
        raise ValueError(f"{path} = {_short(value)}: must be a whole number of laps in [1, "
                         f"{MAX_LAPS}], or None (the format's)")
    return int(value)


def _stop_zone(path, value):
    """(start, end) [m into the lap], 0 < start < end (end < the lap length: at resolve)."""
    try:
        a, b = (float(v) for v in value)
        ok = math.isfinite(a) and math.isfinite(b) and 0.0 < a < b
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f"{path} = {_short(value)}: must be (start, end) in metres into the "
                         "lap with 0 < start < end < the lap length (a standing start at 0 is "
                         "no stop), or None (the format's)")
    return (a, b)


def _number(path, v, lo, hi, unit, lo_open=False):
    ends = f"{'(' if lo_open else '['}{lo:g}, {hi:g}]"
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer,
                                                             np.floating)):
        raise ValueError(f"{path} = {v!r}: must be a number in {unit}, in {ends}")
    v = float(v)
    if not (math.isfinite(v) and (v > lo if lo_open else v >= lo) and v <= hi):
        raise ValueError(f"{path} = {v!r} {unit}: must be finite and in {ends}")
    return v


def _wind(path, value) -> tuple | None:
    """None, or a dict over WIND_KEYS (speed and from_deg required) -> pairs."""
    keys = conditions.WIND_KEYS
    if value is None:
        return None
    if isinstance(value, conditions.Wind):
        value = {k: getattr(value, k) for k in keys}
    if isinstance(value, tuple):
        value = dict(value)
    if not isinstance(value, dict):
        raise ValueError(f"{path} = {_short(value)}: must be None (calm, or drawn from "
                         f"wind_ranges when randomize) or a dict over {', '.join(keys)} (speed "
                         "[m/s] and from_deg [deg] required)")
    for key in value:
        if key not in keys:
            raise ValueError(unknown_key(path, key, keys))
    for key in ("speed", "from_deg"):
        if key not in value:
            raise ValueError(f"{path} = {value!r}: needs {key!r} (keys: {', '.join(keys)})")
    out = {**conditions.WIND_DEFAULTS, **value}
    for key in keys:
        lo, hi, unit, lo_open = conditions.WIND_LIMITS[key]
        out[key] = _number(f"{path}[{key!r}]", out[key], lo, hi, unit, lo_open)
    return tuple((k, out[k]) for k in keys)


def _wind_ranges(path, value) -> tuple:
    """name -> (low, high) or None (the calm value), merged over WIND_RANGES."""
    return _merged_ranges(path, value, conditions.WIND_RANGES, _short, conditions.WIND_LIMITS)


# --- the docstring table -------------------------------------------------------------------------
_ALLOWED = {"bool": "True, False", "car": "CarParams, name, path",
            "ranges": "name -> (lo, hi) or None",
            "weights": f"part -> [0, {MAX_WEIGHT:g}]", "track": "Track, name, path",
            "laps": "[1, 1000]",
            "stop_zone": "(start, end) m", "wind": "dict", "wind_ranges":
            "name -> (lo, hi) or None"}


def _allowed(meta) -> str:
    rule, unit = meta["rule"], meta["unit"]
    if isinstance(rule, Range):
        text = str(rule) + ("" if unit == "-" else f" {unit}")
    elif rule == tuple(FORMATS):
        text = "a name in tasks.FORMATS"
    else:
        text = _ALLOWED.get(rule) or ", ".join(rule)
    return text + (", None" if meta["none"] else "")


def config_table() -> str:
    """The config keys as a Markdown table: key, default, allowed values (with unit), meaning."""
    rows = [("Key", "Default", "Allowed", "Meaning")]
    for f in fields(EnvConfig):
        meta = f.metadata
        default = {"randomize_ranges": "RANDOMIZE_RANGES", "reward_weights": "{}",
                   "wind_ranges": "WIND_RANGES"}.get(
            f.name, repr(f.default))
        meaning = meta["doc"] + (f" (None: {meta['none']})" if meta["none"] else "")
        rows.append((f.name, default, _allowed(meta), meaning))
    lines = ["| " + " | ".join(r) + " |" for r in rows]
    lines.insert(1, "|" + "|".join("-" * (len(c) + 2) for c in rows[0]) + "|")
    return "\n".join(lines)
