"""Circuit races as the circuit optimum sees them: ``CircuitRace``, one description of a race.

Two sources of races: the env's circuit formats (``race_from_env``, below: the env's
``mvm_env.tasks.RaceFormat`` and config, read instead of restated; the per-episode optimum and
the held-out metrics use only these), and ``SPEC_TABLE_CASES`` below, the cases of the
circuit specification's table (lap 1319.6 m, a stop at 1000 m) that ``dp`` reproduces. The
latter are not the env's races: do not compare their J* with an env episode.

A race is ``laps`` laps of ``lap_length`` metres on a closed ``track`` within ``time_limit``
seconds, least battery energy. It starts at lap coordinate ``start_at`` either from rest
("standing") or on a periodic lap ("flying": the speed at the end equals the speed at the
start, the steady state of a long race). ``stops`` are lap coordinates where the car must come
to a full stop every lap (v = 0 there; no dwell time). ``end_stop``: the race ends at rest.
Wind: a steady wind of ``wind_speed`` m/s blowing from bearing ``wind_from_deg`` (clockwise
from north); its head component at s is w sin(beta + heading(s)), heading counter-clockwise
from east, so it changes around the lap. ``gust_head``: an optional known head wind [m/s] on top
of it along the driven distance, ((x...), (w...)) with x increasing over [0, distance] (the
gusts an episode will meet, for the reference that knows them: ``optimal.episode``).

    >>> spec = SPEC_TABLE_CASES["lap"]; spec.distance
    1319.6

The env's race (``race_from_env``; the env, ``mvm_env.tasks``, is the rule book):

* lap length = the track's own length (1319.695 m for silesia_ring_2025), laps from the config;
* time limit = the compiled task's (laps x L / v_pace, rounded down to a whole control step:
  190.9 s for one lap, 2100 s for 11);
* standing start from rest at the lap line (every env episode starts so), the end free;
* a stop zone (a, b) [m into the lap]: the env needs v <= 0.01 m/s at the end of a control
  step inside it, every lap. The NLP needs a point: ``stop_at`` (default ``STOP_POINT``: the
  zone's end minus ``STOP_MARGIN``; docs/circuit_metrics.md measures how J* moves over the
  zone, and ``best_stop`` lets the optimum choose on a few points);
* the objective: the format's ranking, battery energy (the only one a CircuitRace has);
* wind = the episode's steady wind (mean speed and direction; the gusts are not known in
  advance, ``agents.optimal.episode`` documents what the optimum knows).

    >>> race = race_from_env("SilesiaStop", wind_speed=2.0, wind_from_deg=90.0)
    >>> race.lap_length, race.time_limit, race.stops

``CircuitRace.wind_*`` uses the same convention as ``mvm_env.conditions.wind_components``
(head = -w.d); tests/test_episode_optimum.py checks it along the track.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from mvm_env import ENV_IDS, tasks
from mvm_env.config import EnvConfig
from mvm_env.fleet import resolve_config

#: the Silesia Ring lap of the specification table (the builtin track, and the env, use 1319.695 m)
SILESIA_LAP = 1319.6
#: the env's SilesiaRace (Shell Eco-marathon Europe 2025): RACE_LAPS laps within RACE_TIME
#: [s], 35 min, on its track; RACE_TIME / RACE_LAPS a lap
_RACE = tasks.get_format("SilesiaRace")
RACE_TIME = _RACE.time_limit
RACE_LAPS = _RACE.circuit.laps
#: the env's Eco format (1 km within 144 s on the flat road): the table's flat case
_ECO = tasks.get_format("Eco")
#: the NLP's stop point inside the env's zone (a, b): b - STOP_MARGIN [m]. The closed-loop
#: drivers (agents.optimal.circuit.replay, agents.plan_drivers.plan_tracker) brake to rest within
#: about a metre of the point, so a margin of 5 m keeps the stop inside the zone; J* varies by
#: < 0.05 % over the zone (docs/circuit_metrics.md): the point is a detail, not a strategy.
STOP_MARGIN = 5.0
STOP_POINT = "end"       # "end": b - margin; "start": a + margin + 3 m; or metres into the lap


class CircuitSpecError(ValueError):
    """A circuit race spec that cannot be raced; the message names the field and the rule."""


@dataclass(frozen=True)
class CircuitRace:
    """One circuit race (SI units); see the module docstring."""

    name: str
    laps: int = 1
    lap_length: float = SILESIA_LAP
    time_limit: float = RACE_TIME / RACE_LAPS
    start: str = "standing"            # standing | flying
    start_at: float = 0.0              # lap coordinate of the start [m]
    stops: tuple = ()                  # lap coordinates of the stops [m]
    end_stop: bool = False             # finish at rest
    wind_speed: float = 0.0            # [m/s]
    wind_from_deg: float = 0.0         # bearing the wind blows from [deg, clockwise from north]
    track: str = _RACE.circuit.track   # a builtin name or a track file
    gust_head: tuple = ()              # ((x [m]...), (head wind [m/s]...)) added, or ()

    def __post_init__(self):
        def bad(field, value, rule):
            raise CircuitSpecError(f"{self.name}.{field} = {value!r}: {rule}")

        if not isinstance(self.laps, (int, np.integer)) or isinstance(self.laps, bool) \
                or not 1 <= self.laps <= 1000:
            bad("laps", self.laps, "must be an integer in [1, 1000]")
        for f in ("lap_length", "time_limit"):
            v = getattr(self, f)
            if not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                bad(f, v, "must be a positive finite number")
        if self.start not in ("standing", "flying"):
            bad("start", self.start, "must be 'standing' or 'flying'")
        if not (math.isfinite(self.start_at) and 0 <= self.start_at < self.lap_length):
            bad("start_at", self.start_at, f"must be in [0, lap_length = {self.lap_length})")
        for s in self.stops:
            if not (math.isfinite(s) and 0 <= s < self.lap_length):
                bad("stops", self.stops, f"each stop must be in [0, {self.lap_length})")
        if self.start == "flying" and (self.end_stop or (self.start_at in self.stops)):
            bad("start", self.start, "a flying (periodic) lap cannot start or end at rest; "
                "use start='standing' with end_stop=True for a stop-to-stop lap")
        if not (math.isfinite(self.wind_speed) and 0 <= self.wind_speed <= 30):
            bad("wind_speed", self.wind_speed, "must be in [0, 30] m/s")
        if self.gust_head:
            self._check_gust_head(bad)
        v_avg = self.distance / self.time_limit
        if v_avg > 15.0:
            bad("time_limit", self.time_limit, f"asks for an average of {v_avg:.1f} m/s; this "
                "car's top speed is about 15.5 m/s")

    def _check_gust_head(self, bad):
        try:
            gx, gw = (np.asarray(a, float) for a in self.gust_head)
        except (TypeError, ValueError):
            bad("gust_head", type(self.gust_head).__name__, "must be ((x...), (w...))")
        if gx.ndim != 1 or gx.shape != gw.shape or gx.size < 2:
            bad("gust_head", f"{gx.shape} and {gw.shape} samples",
                "x and w must be 1-d of the same length >= 2")
        if not (np.all(np.isfinite(gx)) and np.all(np.isfinite(gw))):
            bad("gust_head", "a non-finite sample", "x and w must be finite")
        if np.any(np.diff(gx) <= 0) or gx[0] > 0 or gx[-1] < self.distance:
            bad("gust_head", f"x in [{gx[0]:g}, {gx[-1]:g}]",
                f"x must increase and cover [0, distance = {self.distance:g}] m")
        if np.max(np.abs(gw)) > 30:
            bad("gust_head", f"|w| up to {np.max(np.abs(gw)):g}", "must be within 30 m/s")

    @property
    def distance(self) -> float:
        """Race distance [m]."""
        return self.laps * self.lap_length

    def stop_positions(self) -> list:
        """Driven distances x in (0, distance) where v = 0 is required (sorted)."""
        out = []
        for lap in range(self.laps + 1):
            for s in self.stops:
                x = lap * self.lap_length + s - self.start_at
                if 1e-9 < x < self.distance - 1e-9:
                    out.append(x)
        return sorted(out)

    def with_(self, **changes) -> "CircuitRace":
        return replace(self, **changes)


#: the specification table's cases (and the race), by key: NOT the env's formats (see above)
SPEC_TABLE_CASES = {
    "flying": CircuitRace("flying lap", start="flying"),
    # the wind along the circuit's long axis (from 112 deg, ESE): the bearing that maximises
    # the lap mean of the squared head component (0.70 w^2), i.e. the costliest steady wind
    "wind": CircuitRace("flying lap, 3 m/s wind", start="flying", wind_speed=3.0,
                        wind_from_deg=112.0),
    "lap": CircuitRace("standing-start lap"),
    "race": CircuitRace(f"{RACE_LAPS} laps, {RACE_TIME:g} s", laps=RACE_LAPS,
                        time_limit=RACE_TIME),
    "stop": CircuitRace("stop every lap (at 1000 m)", start_at=1000.0, stops=(1000.0,),
                        end_stop=True),
    "stop_race": CircuitRace(f"{RACE_LAPS} laps, stop at 1000 m", laps=RACE_LAPS,
                             time_limit=RACE_TIME, stops=(1000.0,)),
    "eco": CircuitRace(f"Eco {_ECO.distance / 1000:g} km <= {_ECO.time_limit:g} s (flat)",
                       lap_length=_ECO.distance, time_limit=_ECO.time_limit, track="straight"),
}


# --- the env's race -------------------------------------------------------------------------
def env_setup(env, config=None):
    """(Setup, format name) of an env id, a format name, an env config dict or an EnvConfig."""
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
    if task.format.ranking != "energy":
        raise CircuitSpecError(f"{fmt}: ranked by {task.format.ranking}; a CircuitRace is "
                               "the least battery energy")
    # the config's track as given (a builtin name, a file, a Track): course.course gets it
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
