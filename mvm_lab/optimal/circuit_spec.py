"""Circuit races as the circuit optimum sees them.

Two sources of races: the env's circuit formats (``mvm_lab.optimal.env_race.race_from_env``:
the track's own lap length, the env's time limit and stop zone; the per-episode optimum and
the held-out metrics use only these), and ``ISSUE_TABLE_SPECS`` below, the cases of issue
11's "Why" table (lap 1319.6 m, a stop at 1000 m) that ``qs`` reproduces. The latter are not
the env's races: do not compare their J* with an env episode.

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

    >>> spec = ISSUE_TABLE_SPECS["lap"]; spec.distance
    1319.6
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

#: the Silesia Ring lap of issue 11's table (the builtin track, and the env, use 1319.695 m)
SILESIA_LAP = 1319.6
#: 11 laps within 35 min (the issue's Shell Eco-marathon Europe 2025 reading); 2100/11 s a lap
RACE_TIME = 2100.0


class CircuitSpecError(ValueError):
    """A circuit race spec that cannot be raced; the message names the field and the rule."""


@dataclass(frozen=True)
class CircuitRace:
    """One circuit race (SI units); see the module docstring."""

    name: str
    laps: int = 1
    lap_length: float = SILESIA_LAP
    time_limit: float = RACE_TIME / 11
    start: str = "standing"            # standing | flying
    start_at: float = 0.0              # lap coordinate of the start [m]
    stops: tuple = ()                  # lap coordinates of the stops [m]
    end_stop: bool = False             # finish at rest
    wind_speed: float = 0.0            # [m/s]
    wind_from_deg: float = 0.0         # bearing the wind blows from [deg, clockwise from north]
    track: str = "silesia_ring_2025"   # a builtin name or a track file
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


_LAP_T = RACE_TIME / 11
#: the cases of issue 11's table (and the race), by key: NOT the env's formats (see above)
ISSUE_TABLE_SPECS = {
    "flying": CircuitRace("flying lap", start="flying"),
    # the wind along the circuit's long axis (from 112 deg, ESE): the bearing that maximises
    # the lap mean of the squared head component (0.70 w^2), i.e. the costliest steady wind
    "wind": CircuitRace("flying lap, 3 m/s wind", start="flying", wind_speed=3.0,
                        wind_from_deg=112.0),
    "lap": CircuitRace("standing-start lap"),
    "race": CircuitRace("11 laps, 2100 s", laps=11, time_limit=RACE_TIME),
    "stop": CircuitRace("stop every lap (at 1000 m)", start_at=1000.0, stops=(1000.0,),
                        end_stop=True),
    "stop_race": CircuitRace("11 laps, stop at 1000 m", laps=11, time_limit=RACE_TIME,
                             stops=(1000.0,)),
    "eco": CircuitRace("Eco 1 km <= 144 s (flat)", lap_length=1000.0, time_limit=144.0,
                       track="straight"),
}
#: the old name of ISSUE_TABLE_SPECS (kept for code written against it)
CIRCUIT_SPECS = ISSUE_TABLE_SPECS
