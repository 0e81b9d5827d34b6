"""Race formats as the optimiser sees them (RaceSpec), and the replay of a schedule through
the env, whose race result is J*.

A format's numbers are the env's (``mvm_env.tasks.RaceFormat``, read by ``race_spec``): the
goal distance, time limit and energy budget, and the objective its ranking gives.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from mvm_env import CarParams, tasks
from mvm_env.actions import brake_to_action, volts_to_action
from mvm_env.env import MVMRaceEnv

#: the straight formats (the circuits are ``agents.optimal.circuit``'s)
FORMATS = tuple(k for k, f in tasks.FORMATS.items() if f.circuit is None)
OBJECTIVES = ("min_time", "max_distance", "min_energy")
#: the objective of each ``RaceFormat.ranking``: least time, most distance, least energy
OBJECTIVE_OF_RANKING = {"time": "min_time", "distance": "max_distance", "energy": "min_energy"}
ENERGY_MARGIN = 1e-5     # fraction of the budget kept unused (the battery cuts out when spent)
DISTANCE_MARGIN = 0.01   # [m] beyond the Eco distance, so rounding cannot miss the deadline


# --- race formats -----------------------------------------------------------------------------
@dataclass(frozen=True)
class RaceSpec:
    """What the optimiser needs of a race format (SI units)."""

    name: str
    objective: str                  # min_time | max_distance | min_energy
    distance: float | None = None   # [m] goal (min_time, min_energy)
    time_limit: float | None = None  # [s] horizon (max_distance, min_energy)
    energy_budget: float | None = None  # [J] (max_distance under a budget)
    control_dt: float = 0.1         # [s] control period

    def __post_init__(self):
        if self.objective not in OBJECTIVES:
            raise ValueError(f"objective = {self.objective!r}: must be one of {OBJECTIVES}")
        need = {"min_time": ("distance",), "max_distance": ("time_limit",),
                "min_energy": ("distance", "time_limit")}[self.objective]
        for f in need + (("energy_budget",) if self.energy_budget is not None else ()):
            v = getattr(self, f)
            if v is None or not (math.isfinite(v) and v > 0):
                raise ValueError(f"{self.name}.{f} = {v}: must be a positive number for "
                                 f"objective {self.objective}")
        if not (self.control_dt > 0 and math.isfinite(self.control_dt)):
            raise ValueError(f"control_dt = {self.control_dt} s: must be > 0")


def race_spec(fmt, **overrides) -> RaceSpec:
    """The RaceSpec of a format name: the env's ``mvm_env.tasks.RaceFormat`` (distance, time
    limit, budget [Wh -> J], the objective of its ranking), with overrides."""
    if isinstance(fmt, RaceSpec):
        return replace(fmt, **overrides) if overrides else fmt
    if fmt not in FORMATS:
        raise ValueError(f"format = {fmt!r}: must be one of {FORMATS}")
    f = tasks.get_format(fmt)
    E = None if f.energy_budget_Wh is None else float(f.energy_budget_Wh) * tasks.WH
    spec = RaceSpec(f.name, OBJECTIVE_OF_RANKING[f.ranking],
                    distance=None if f.distance is None else float(f.distance),
                    time_limit=float(f.time_limit), energy_budget=E)
    return replace(spec, **overrides) if overrides else spec


# --- replay through the env ------------------------------------------------------------------
def env_config(spec: RaceSpec, params: CarParams | None = None, physics_dt=None) -> dict:
    """The MVMRaceEnv config that runs this race (format numbers passed explicitly)."""
    cfg = {"format": spec.name, "control_dt": spec.control_dt, "car": params or CarParams(),
           "physics_dt": physics_dt}
    if spec.distance is not None:
        cfg["distance"] = spec.distance
    if spec.time_limit is not None:
        cfg["time_limit"] = spec.time_limit
    if spec.energy_budget is not None:
        cfg["energy_budget_Wh"] = spec.energy_budget / 3600.0
    return cfg


def replay(V, M_brake, spec: RaceSpec, params: CarParams | None = None, dt=None) -> dict:
    """Drive the schedule through ``mvm_env.env.MVMRaceEnv`` and return its info["race"].

    Actions are float64 (``mvm_env.actions``: a0 = 2 V / V_batt - 1, a1 = M_brake / M_brake_max;
    the env keeps float64 actions, so V and M_brake arrive to rounding); after the schedule the
    car coasts (a = -1, -1: no voltage, no brake) until the race ends.
    Adds "objective": time [s] (min_time), distance [m] (max_distance) or energy [J]
    (min_energy) of the env's result, and "steps".
    """
    params = params or CarParams()
    env = MVMRaceEnv(config=env_config(spec, params, physics_dt=dt))
    env.reset(seed=0)
    Vm, Mm = params.battery.V_batt, params.brakes.M_brake_max
    A = np.c_[volts_to_action(V, Vm), brake_to_action(M_brake, Mm)]
    coast = np.array([-1.0, -1.0])
    k, info = 0, {}
    while True:
        a = A[k] if k < len(A) else coast
        _, _, term, trunc, info = env.step(np.array(a, dtype=np.float64))
        k += 1
        if term or trunc or k > 10 * len(A) + 100000:
            break
    env.close()
    race = dict(info.get("race", {}))
    race["steps"] = k
    race["battery_cut"] = bool(info.get("battery_cut", False))
    race["objective"] = {"min_time": race.get("time"), "max_distance": race.get("distance"),
                         "min_energy": race.get("energy_Wh", math.nan) * 3600.0}[spec.objective]
    return race
