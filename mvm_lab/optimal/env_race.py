"""One race definition: a ``CircuitRace`` built from an env circuit format and its config.

The env (``mvm_env.tasks``) is the rule book; this module reads it instead of restating it:

* lap length = the track's own length (1319.695 m for silesia_ring_2025), laps from the config;
* time limit = the compiled task's (laps x L / v_pace, rounded down to a whole control step:
  190.9 s for one lap, 2100 s for 11);
* standing start from rest at the lap line (every env episode starts so), the end free;
* a stop zone (a, b) [m into the lap]: the env needs v <= 0.01 m/s at the end of a control
  step inside it, every lap. The NLP needs a point: ``stop_at`` (default ``STOP_POINT``: the
  zone's end minus ``STOP_MARGIN``; docs/circuit_metrics.md measures how J* moves over the
  zone, and ``best_stop`` lets the optimum choose on a few points);
* wind = the episode's steady wind (mean speed and direction; the gusts are not known in
  advance, ``mvm_lab.optimal.episode`` documents what the optimum knows).

    >>> race = race_from_env("SilesiaStop", wind_speed=2.0, wind_from_deg=90.0)
    >>> race.lap_length, race.time_limit, race.stops

``CircuitRace.wind_*`` uses the same convention as ``mvm_env.conditions.wind_components``
(head = -w.d); tests/test_episode_optimum.py checks it along the track.
"""

from __future__ import annotations

import math

import numpy as np

from .circuit_spec import CircuitRace, CircuitSpecError

#: the NLP's stop point inside the env's zone (a, b): b - STOP_MARGIN [m]. The closed-loop
#: drivers (mvm_lab.optimal.circuit.replay, mvm_lab.plan_tracker) brake to rest within about
#: a metre of the point, so a margin of 5 m keeps the stop inside the zone; J* varies by
#: < 0.05 % over the zone (docs/circuit_metrics.md): the point is a detail, not a strategy.
STOP_MARGIN = 5.0
#: the drivers' stop brake: the optimum carries its speed and brakes hard over its last 2 m,
#: so they brake once stopping at the point needs A_STOP [m/s^2], with m a R of the brake,
#: and at BRAKE_STOP of M_brake_max over the last 0.5 m (no wheel lifts even at full brake)
A_STOP = 3.5
BRAKE_STOP = 0.6
STOP_POINT = "end"       # "end": b - margin; "start": a + margin + 3 m; or metres into the lap


def env_setup(env, config=None):
    """(Setup, format name) of an env id, a format name, an env config dict or an EnvConfig."""
    from mvm_env import ENV_IDS
    from mvm_env.config import EnvConfig
    from mvm_env.fleet import resolve_config

    if isinstance(env, EnvConfig):
        setup = resolve_config(env)
    elif isinstance(env, dict):
        setup = resolve_config({**env, **(config or {})})
    else:
        name = str(env).split(":", 1)[-1]
        fmt = ENV_IDS.get(name) or ENV_IDS.get(f"mvm_env/{name}") or name
        setup = resolve_config({**(config or {}), "format": fmt})
    if not setup.circuit:
        raise CircuitSpecError(f"format {setup.format_name!r}: not a circuit format; the "
                               "circuit optimum races laps of a track")
    return setup, setup.format_name


def stop_point(zone, where=STOP_POINT, margin=STOP_MARGIN) -> float:
    """The NLP's stop point [m into the lap] in the env's zone (a, b)."""
    a, b = float(zone[0]), float(zone[1])
    if where == "end":
        s = b - margin
    elif where == "start":
        s = a + margin + 3.0            # the replay stops up to 3 m before the point
    else:
        s = float(where)
    if not a + 3.0 <= s <= b:
        raise CircuitSpecError(f"stop point {s} m: must be in [{a + 3.0}, {b}] (the zone "
                               f"({a}, {b}) and the replay's 3 m braking before the point)")
    return s


def stop_brake(v, to_stop, car):
    """(brake now, brake fraction of M_brake_max) of the drivers' stop brake (A_STOP):
    v [m/s], to_stop [m] to the stop point, car the CarParams (m a R of brake torque). Arrays
    or scalars; the caller applies it only while the stop is due."""
    a_req = v * v / (2.0 * np.maximum(to_stop, 0.2))
    now = (v > 0.0) & (to_stop < 20.0) & ((a_req >= A_STOP) | (to_stop < 0.5))
    per_a = car.m_total * car.tyre.R / car.brakes.M_brake_max           # [s^2/m]
    frac = np.where(to_stop < 0.5, BRAKE_STOP, np.minimum(per_a * a_req, BRAKE_STOP))
    return now, frac


def race_from_env(env="SilesiaLap", config=None, *, wind_speed=0.0, wind_from_deg=0.0,
                  stop_at=STOP_POINT, name=None) -> CircuitRace:
    """The env's circuit race as a ``CircuitRace`` (module docstring).

    env: an env id ("mvm_env/SilesiaStop-v3"), a format name, or a config dict / EnvConfig
    (track, laps, stop_zone, control_dt ... are read from it); config: overrides for an id
    or a name. wind_*: the episode's steady wind. stop_at: see ``stop_point``.
    """
    setup, fmt = env_setup(env, config)
    task = setup.task
    course = task.course
    track = course.track
    # the config's track as given (a builtin name, a file, a Track): qs reads it by get_track
    spec_track = setup.config.track if setup.config.track is not None else \
        task.format.circuit.track
    stops = ()
    if course.stop_zone is not None:
        stops = (stop_point(course.stop_zone, stop_at),)
    if not (math.isfinite(track.length) and abs(task.distance - course.laps * track.length)
            < 1e-6):
        raise CircuitSpecError(f"{fmt}: goal {task.distance} m is not laps x track length")
    return CircuitRace(name or f"{fmt} (env)", laps=int(course.laps),
                       lap_length=float(track.length), time_limit=float(task.time_limit),
                       start="standing", start_at=0.0, stops=stops, end_stop=False,
                       wind_speed=float(wind_speed), wind_from_deg=float(wind_from_deg) % 360.0,
                       track=spec_track)
