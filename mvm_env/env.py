"""MVMRaceEnv: the race car as a Gymnasium environment (one car), plus its configuration.

    >>> import gymnasium as gym
    >>> env = gym.make("mvm_env:mvm_env/Eco-v2", config={"randomize": True})
    >>> obs, info = env.reset(seed=0)
    >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    >>> decode_obs(obs, env)["v"]             # [m/s]

The race logic (rewards, episode end, observation) lives in ``mvm_env.tasks`` as batch
functions; ``_Cars`` here runs them with the physics kernels for N cars and is shared by this
env (N = 1), ``MVMRaceVectorEnv`` and the SB3 adapter in ``agents``.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded as _GymResetNeeded

from . import tasks
from .params import CarParams, ParameterError
from .physics import N_STATE, pack, rk4_period, rk4_period_batch, rk4_period_batch_parallel
from .physics.step_size import H_MIN
from .physics import layout as L
from .tasks import (
    N_OBS,
    N_RACE,
    OBS_HIGH,
    OBS_LOW,
    OBS_NAMES,
    OBS_UNITS,
    R_CUT,
    R_E,
    R_K,
    R_M,
    R_PARTS,
    R_T,
    R_V,
    R_VS,
    R_X,
    WH,
)

__all__ = ["MVMRaceEnv", "OBS_NAMES", "OBS_UNITS", "ACTION_NAMES", "RANDOMIZE_RANGES",
           "ResetNeeded", "car_params", "decode_obs", "default_config", "obs_scales"]

ACTION_NAMES = ("voltage", "brake")

#: Domain randomisation: uniform ranges drawn at every reset, in this order.
RANDOMIZE_RANGES = {
    "m_driver": (60.0, 90.0),       # [kg] driver mass (default 75)
    "c1": (0.75, 1.0),              # [-] Pacejka peak friction (default 0.9): wet to grippy
    "roll_scale": (0.8, 1.25),      # [-] multiplier on the rolling resistance table
    "v_wind": (-3.0, 3.0),          # [m/s] head (> 0) or tail (< 0) wind
    "V_batt_factor": (0.94, 1.02),  # [-] battery EMF as a fraction of the car's V_batt
}
_RANDOMIZE_FIELD = {"m_driver": "m_driver", "c1": "c1", "roll_scale": "roll_scale",
                    "v_wind": "v_wind", "V_batt_factor": "V_batt"}


def default_config() -> dict:
    """A fresh dict of every configuration key with its default (units in the comments)."""
    return {
        "format": "Sprint",          # race format: Sprint, TimeTrial, EnergyBudget, Eco
        "control_dt": 0.1,           # [s] an action is held this long (policy period)
        "physics_dt": None,          # [s] RK4 step (shrunk to the nearest step dividing
                                     #     control_dt); None: chosen per control step
        "car": None,                 # CarParams, a path to a TOML car file, or None (default)
        "randomize": False,          # draw a new car from randomize_ranges at every reset
        "randomize_ranges": dict(RANDOMIZE_RANGES),  # name -> (low, high) or None (fixed)
        "reward_weights": {},        # overrides: progress, time, energy, finish, dnf [-]
        "distance": None,            # [m] goal distance (None: the format's)
        "time_limit": None,          # [s] race time limit (None: the format's)
        "energy_budget_Wh": None,    # [Wh] battery energy budget (None: the format's)
    }


class ResetNeeded(_GymResetNeeded, RuntimeError):
    """step() was called before reset() or after the episode ended."""


def _unknown(what, key, valid):
    close = difflib.get_close_matches(str(key), list(valid), n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    return f"{what}: unknown key {key!r}{hint} (valid: {', '.join(valid)})"


def _number(name, value, *, lo=None, lo_open=True, allow_none=False, unit=""):
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        in_unit = f" in {unit}" if unit else ""
        raise ValueError(f"config[{name!r}] = {value!r}: must be a number{in_unit}"
                         + (" or None" if allow_none else ""))
    value = float(value)
    if not math.isfinite(value) or (lo is not None and (value <= lo if lo_open else value < lo)):
        rule = f"finite and {'>' if lo_open else '>='} {lo}" if lo is not None else "finite"
        raise ValueError(f"config[{name!r}] = {value} {unit}: must be {rule}")
    return value


@dataclass(frozen=True)
class _Setup:
    """A validated config resolved against the car and the physics step."""

    config: dict
    format_name: str
    task: tasks.Task
    params: CarParams      # the nominal car
    p: np.ndarray          # its packed parameters
    tab: np.ndarray
    control_dt: float      # [s]
    dt: float | None       # [s] explicit RK4 step actually used (divides control_dt), or None
    n_fixed: int           # its RK4 steps per control step; 0: the step is chosen per step
    budget_parts: tuple    # ((T [s], n_fixed), ...): a control step near the energy budget,
                           #   cut into 100 parts with a cut-out check before each
    ranges: tuple          # ((name, low, high), ...) drawn at reset if randomize
    max_episode_steps: int  # default truncation: a little above the race time limit

    def draw_params(self, rng: np.random.Generator) -> CarParams:
        changes = {}
        for name, lo, hi in self.ranges:
            value = float(rng.uniform(lo, hi))
            if name == "V_batt_factor":
                value *= self.params.battery.V_batt
            changes[_RANDOMIZE_FIELD[name]] = value
        return self.params.replace(**changes)


def resolve_config(config: dict | None = None, race_format: str | None = None) -> _Setup:
    """Validate a (partial) config over the defaults; unknown keys raise a ValueError."""
    cfg = default_config()
    if race_format is not None:
        cfg["format"] = race_format
    if config is not None:
        if not isinstance(config, dict):
            raise ValueError(f"config = {config!r}: must be a dict (see default_config())")
        for key in config:
            if key not in cfg:
                raise ValueError(_unknown("config", key, list(cfg)))
        cfg.update(config)

    fmt = tasks.get_format(cfg["format"])
    cdt = _number("control_dt", cfg["control_dt"], lo=0.0, unit="s")
    if cdt > 10.0:
        raise ValueError(f"config['control_dt'] = {cdt} s: must be <= 10 s")
    dt_req = _number("physics_dt", cfg["physics_dt"], lo=0.0, allow_none=True, unit="s")
    if dt_req is None:
        dt, n_fixed = None, 0
        budget_parts = ((cdt / 100, 0),) * 100
    else:
        if not H_MIN <= dt_req <= cdt:
            raise ValueError(f"config['physics_dt'] = {dt_req} s: must be None (a step chosen "
                             f"per control step) or in [{H_MIN}, control_dt = {cdt}] s")
        n_fixed = max(1, math.ceil(cdt / dt_req - 1e-9))
        dt = cdt / n_fixed
        k, m = divmod(n_fixed, 100)
        parts = [k + 1] * m + [k] * (100 - m) if k else [1] * n_fixed
        budget_parts = tuple((n * dt, n) for n in parts if n)

    params = car_params(cfg["car"])

    if not isinstance(cfg["randomize"], (bool, np.bool_)):
        raise ValueError(f"config['randomize'] = {cfg['randomize']!r}: must be True or False")
    rr = cfg["randomize_ranges"]
    if not isinstance(rr, dict):
        raise ValueError(f"config['randomize_ranges'] = {rr!r}: must be a dict name -> "
                         f"(low, high) over {', '.join(RANDOMIZE_RANGES)}")
    ranges = []
    merged = dict(RANDOMIZE_RANGES)
    for key, value in rr.items():
        if key not in RANDOMIZE_RANGES:
            raise ValueError(_unknown("config['randomize_ranges']", key, list(RANDOMIZE_RANGES)))
        merged[key] = value
    for key, value in merged.items():
        if value is None:
            continue
        try:
            lo, hi = (float(v) for v in value)
        except (TypeError, ValueError):
            raise ValueError(f"config['randomize_ranges'][{key!r}] = {value!r}: must be "
                             "(low, high) or None") from None
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise ValueError(f"config['randomize_ranges'][{key!r}] = {value!r}: must be finite "
                             "with low <= high")
        ranges.append((key, lo, hi))
    ranges = tuple(ranges) if cfg["randomize"] else ()
    V_max_bound = params.battery.V_batt
    for key, lo, hi in ranges:   # check the extremes now rather than at some later reset
        for v in (lo, hi):
            value = v * params.battery.V_batt if key == "V_batt_factor" else v
            try:
                params.replace(**{_RANDOMIZE_FIELD[key]: value})
            except ParameterError as e:
                raise ValueError(f"config['randomize_ranges'][{key!r}] = {(lo, hi)}: the "
                                 f"extreme {v} gives an invalid car ({e})") from None
        if key == "V_batt_factor":
            V_max_bound = max(V_max_bound, hi * params.battery.V_batt)

    if not isinstance(cfg["reward_weights"], dict):
        raise ValueError(f"config['reward_weights'] = {cfg['reward_weights']!r}: must be a dict "
                         "over progress, time, energy, finish, dnf")
    D = _number("distance", cfg["distance"], lo=0.0, allow_none=True, unit="m")
    T = _number("time_limit", cfg["time_limit"], lo=0.0, allow_none=True, unit="s")
    B = _number("energy_budget_Wh", cfg["energy_budget_Wh"], lo=0.0, allow_none=True, unit="Wh")
    p, tab = pack(params)
    task = tasks.compile_task(fmt, p, control_dt=cdt, V_max_bound=V_max_bound, distance=D,
                              time_limit=T, energy_budget_Wh=B, weights=cfg["reward_weights"])
    cfg["randomize_ranges"] = dict(merged)
    cfg["reward_weights"] = dict(cfg["reward_weights"])
    return _Setup(cfg, fmt.name, task, params, p, tab, cdt, dt, n_fixed, budget_parts,
                  ranges, task.n_limit + 10)


def car_params(car) -> CarParams:
    """config["car"] -> CarParams: a CarParams, a path to a TOML car file, or None (default)."""
    if car is None:
        return CarParams()
    if isinstance(car, CarParams):
        return car
    if isinstance(car, (str, Path)):
        return CarParams.from_toml(car)
    raise ValueError(f"config['car'] = {car!r}: must be a CarParams, a path to a TOML car "
                     "file, or None (the default car)")


def obs_scales(config: dict | None = None, params: CarParams | None = None) -> np.ndarray:
    """Scales (float64, len(OBS_NAMES)) with physical value = obs * scale (units OBS_UNITS).

    Scales depend on the config's format and nominal car, never on randomisation, so an
    observation means the same in every episode. ``params`` overrides config["car"].
    """
    cfg = dict(config or {})
    if params is not None:
        cfg["car"] = params
    return resolve_config(cfg).task.scales.copy()


def decode_obs(obs, env_or_config=None) -> dict:
    """Observation(s) -> {name: physical value in OBS_UNITS}; accepts a (batch of) obs.

    ``env_or_config`` is an MVMRaceEnv (wrapped or not), an MVMRaceVectorEnv, an SB3 adapter
    or a config dict (None: the default config). Remaining distance / energy are 0 for
    formats without a goal distance / budget.
    """
    if env_or_config is None or isinstance(env_or_config, dict):
        scales = obs_scales(env_or_config)
    else:
        target = getattr(env_or_config, "unwrapped", env_or_config)
        scales = target._setup.task.scales
    obs = np.asarray(obs, dtype=np.float64)
    phys = obs * scales
    return {name: phys[..., i] if phys.ndim > 1 else float(phys[i])
            for i, name in enumerate(OBS_NAMES)}


class _Cars:
    """N cars of one config: state, parameters, race state and the step through the kernels."""

    def __init__(self, n: int, setup: _Setup, kernel: str = "batch"):
        self.n = n
        self.kernel = kernel   # "single" (rk4_period, n == 1), "batch" or "parallel"
        self.Y = np.zeros((n, N_STATE))
        self.R = np.zeros((n, N_RACE))
        self.A = np.zeros((n, 2))
        self.V = np.zeros(n)
        self.M = np.zeros(n)
        self.obs = np.zeros((n, N_OBS), dtype=np.float32)
        self.reward = np.zeros(n)
        self.term = np.zeros(n, dtype=np.bool_)
        self.n_used = np.zeros(n, dtype=np.int64)   # RK4 steps of each car's last control step
        self.set_setup(setup)

    def set_setup(self, setup: _Setup):
        self.setup = setup
        self.tab = setup.tab
        self.task = setup.task.vector
        self.P = np.tile(setup.p, (self.n, 1))
        self.cars = [setup.params] * self.n
        self._y0, self._p0 = self.Y[0], self.P[0]

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._y0, self._p0 = self.Y[0], self.P[0]   # views again into the unpickled arrays

    def reset_row(self, j: int, rng: np.random.Generator) -> None:
        s = self.setup
        if s.ranges:
            car = s.draw_params(rng)
            self.P[j] = pack(car)[0]
            self.cars[j] = car
        else:
            self.P[j] = s.p
            self.cars[j] = s.params
        self.Y[j] = 0.0                # standing start from exact rest
        self.R[j] = 0.0
        sl = slice(j, j + 1)
        tasks.observe(self.Y[sl], self.P[sl], self.task, self.R[sl], self.obs[sl])

    def randomized(self, j: int) -> dict:
        car = self.cars[j]
        vals = {"m_driver": car.body.m_driver, "c1": car.tyre.c1,
                "roll_scale": car.tyre.roll_scale, "v_wind": car.air.v_wind,
                "V_batt_factor": car.battery.V_batt / self.setup.params.battery.V_batt}
        return {name: vals[name] for name, _, _ in self.setup.ranges}

    def _advance(self, T: float, n_fixed: int) -> None:
        """Every car over T [s]: n_fixed steps of T / n_fixed, or (0) the step per period."""
        s = self.setup
        if self.kernel == "single":
            self.n_used[0] += rk4_period(self._y0, self.V[0], self.M[0], self._p0, self.tab, T,
                                         n_fixed)
            return
        n_used = np.zeros(self.n, dtype=np.int64)
        kernel = rk4_period_batch_parallel if self.kernel == "parallel" else rk4_period_batch
        kernel(self.Y, self.V, self.M, self.P, s.tab, T, n_fixed, n_used)
        self.n_used += n_used

    def step(self, batch: bool) -> None:
        """Advance every car by one control step with the actions in self.A.

        A car that crashes (tasks: a fault in layout.RACE_FAULTS) ends its race as a DNF; any
        other fault raises PhysicsError naming the car, the time and the likely cause.
        """
        code = tasks.apply_actions(self.A, self.Y, self.P, self.task, self.R, self.V, self.M)
        if code >= 0:
            j, c = divmod(code, 2)
            where = f"actions[{j}, {c}]" if batch else f"action[{c}]"
            raise ValueError(f"{where} ({ACTION_NAMES[c]}) = {self.A[j, c]}: must be finite "
                             "(the Box is [-1, 1]; finite out-of-range values are clipped)")
        s = self.setup
        self.n_used[:] = 0
        if code == -2:   # a budget may run out inside this step: check it 100 times in it
            for T, n in s.budget_parts:
                tasks.cut_supply(self.Y, self.task, self.R, self.V)
                self._advance(T, n)
        else:
            self._advance(s.control_dt, s.n_fixed)
        faults = self.Y[:, L.FAULT]
        if faults.any():
            bad = (faults != 0.0) & ~np.isin(faults, L.RACE_FAULTS)
            if bad.any():
                from .simulate import PhysicsError, fault_message

                j = int(np.argmax(bad))
                who = f"car {j} of the vector env" if batch else "the car"
                t0 = self.R[j, tasks.R_K] * s.control_dt
                raise PhysicsError(fault_message(faults[j], t0, self.Y[j], who,
                                                 span=s.control_dt))
        tasks.finish_step(self.Y, self.P, self.task, self.R, self.obs, self.reward, self.term)

    def info(self, j: int) -> dict:
        """info of car j after a step (physical values; the reward parts)."""
        r = self.R[j].tolist()
        return {"V": r[R_V], "M_brake": r[R_M], "t": r[R_T], "x": r[R_X], "v": r[R_VS],
                "E_batt": r[R_E], "battery_cut": r[R_CUT] > 0.5,
                "rewards": {"progress": r[R_PARTS], "time": r[R_PARTS + 1],
                            "energy": r[R_PARTS + 2], "finish": r[R_PARTS + 3],
                            "dnf": r[R_PARTS + 4]}}

    def reset_info(self, j: int) -> dict:
        info = {"V": 0.0, "M_brake": 0.0, "t": 0.0, "x": 0.0, "v": 0.0, "E_batt": 0.0,
                "battery_cut": False}
        if self.setup.ranges:
            info["car"] = self.randomized(j)
        return info

    def race(self, j: int) -> dict:
        return tasks.race_result(self.R[j], self.setup.format_name)

    def readout(self, j: int) -> dict:
        """What the Renderer draws."""
        y, r, car, t = self.Y[j], self.R[j], self.cars[j], self.setup.task
        return {"t": float(r[R_K] * t.vector[tasks.K_CDT]), "x": float(y[L.X]),
                "v": float(y[L.V_S]), "I": float(y[L.I_M]), "V": float(r[R_V]),
                "M_brake": float(r[R_M]), "E_batt_Wh": float(y[L.E_BATT]) / WH,
                "distance_goal": t.distance, "time_limit": t.time_limit,
                "format": self.setup.format_name, "omega_b": float(y[L.OMEGA_B]),
                "slip_b": float(self.obs[j, 7]), "V_max": car.battery.V_batt,
                "M_brake_max": car.brakes.M_brake_max}


def _make_renderer(render_mode, setup: _Setup):
    try:
        from .render import Renderer
    except ImportError as e:   # pragma: no cover - the module ships with the package
        raise gym.error.DependencyNotInstalled(
            f"render_mode={render_mode!r} needs mvm_env.render ({e}); "
            "install the extra: pip install 'mvm-env[plot]'") from e
    car = setup.params
    return Renderer(render_mode, V_max=car.battery.V_batt, M_brake_max=car.brakes.M_brake_max,
                    R=car.tyre.R)


def _reset_config(env, options) -> bool:
    """Apply reset(options={"config": {...}}) to an env or vector env; True if it changed."""
    if not options:
        return False
    extra = set(options) - {"config"}
    if extra:
        raise ValueError(_unknown("reset options", sorted(extra)[0], ["config"]))
    new = options.get("config")
    if not new:
        return False
    if not isinstance(new, dict):
        raise ValueError(f"options['config'] = {new!r}: must be a dict of config "
                         "changes (see default_config())")
    env._setup = resolve_config({**env._setup.config, **new})
    env._cars.set_setup(env._setup)
    env.metadata = dict(env.metadata, render_fps=1.0 / env._setup.task.vector[tasks.K_CDT])
    return True


def _action_array(action) -> np.ndarray:
    a = np.asarray(action, dtype=np.float64)
    if a.shape != (2,):
        if a.size != 2:
            raise ValueError(f"action = {action!r}: must have 2 components (voltage, brake), "
                             f"got shape {a.shape}")
        a = a.reshape(2)
    return a


class _Configured:
    """The resolved configuration of an env or vector env (``self._setup``)."""

    @property
    def config(self) -> dict:
        """The resolved configuration (a copy)."""
        return dict(self._setup.config)

    @property
    def task(self) -> tasks.Task:
        return self._setup.task


class MVMRaceEnv(_Configured, gym.Env):
    """
    ## Description

    The University of Debrecen electric prototype race car of the MVM Energy Race (Szántó,
    Hajdu, Sziki: *Dynamic Simulation of a Prototype Race Car Driven by Series Wound DC
    Motor in Matlab-Simulink*) on a straight, flat track. The agent sets the chopper's supply
    voltage of the series wound DC motor and the braking torque; the car must win a race
    format: **Sprint** (200 m in the least time), **TimeTrial** (longest distance in 60 s),
    **EnergyBudget** (longest distance in 120 s on 20 Wh; the supply is cut when the budget
    is spent) or **Eco** (1 km at >= 25 km/h average, i.e. within 144 s, on the least battery
    energy; not finishing in time is a DNF).

    ## Action Space

    `Box(-1, 1, (2,), float32)`, held for `control_dt` (default 0.1 s):

    | Num | Action | Maps to | Unit |
    |-----|--------|---------|------|
    | 0 | voltage | V = (a0 + 1) / 2 * V_batt, in [0, V_batt] (50.9 V default car) | V |
    | 1 | brake   | M_brake = (a1 + 1) / 2 * M_brake_max, in [0, 550] (60/40 front/rear) | N*m |

    Finite values outside [-1, 1] are clipped; NaN or inf raises a ValueError naming the
    component. The applied physical values are in `info["V"]` and `info["M_brake"]` (V is 0
    once an energy budget is spent).

    ## Observation Space

    `Box(low, high, (13,), float32)`; physical value = obs * scale (`obs_scales(config)`,
    `decode_obs(obs, env)`); every observation is clipped into the Box:

    | Num | Observation | Min | Max | Scale | Unit |
    |-----|-------------|-----|-----|-------|------|
    | 0 | v: vehicle speed | 0 | 2 | 20 m/s | m/s |
    | 1 | x: distance covered | 0 | 3 | goal distance D, else x_ref (1000 m) | m |
    | 2 | x_remaining: D - x (0 without a goal distance) | 0 | 1 | as x | m |
    | 3 | t: time elapsed | 0 | 1 | time limit T | s |
    | 4 | t_remaining: T - t | 0 | 1 | T | s |
    | 5 | I: motor current | 0 | 1.5 | V_batt / R_total (476 A) | A |
    | 6 | omega_motor: motor speed (i12 omega_b) | 0 | 2 | i12 * 20 m/s / R (640 rad/s) | rad/s |
    | 7 | slip_b: rear (driven) wheel slip | -1 | 1 | 1 | - |
    | 8 | slip_f: front wheel slip | -1 | 1 | 1 | - |
    | 9 | E_used: battery energy drawn | 0 | 50 | budget, else E_ref | J |
    | 10 | E_remaining: budget - E_used (0 without a budget) | 0 | 1 | budget | J |
    | 11 | a_voltage: last action[0] (clipped) | -1 | 1 | 1 | - |
    | 12 | a_brake: last action[1] (clipped) | -1 | 1 | 1 | - |

    E_ref: Sprint 20 Wh, TimeTrial 60 Wh, Eco 40 Wh; EnergyBudget scales by its 20 Wh budget.
    Names and units: `OBS_NAMES`, `OBS_UNITS`.

    ## Transition Dynamics

    The paper's model (equations I-XII: motor current with current-dependent inductances,
    chain drive, driven rear and free front wheels with Pacejka slip, body with the exact
    algebraic load-transfer loop, air drag, rolling resistance) compiled with numba and
    integrated by fixed-step RK4 at `physics_dt` (default `mvm_env.physics.DEFAULT_DT`) for
    `control_dt / physics_dt` steps per action. Energies (battery, every loss) are states
    of the integration; "energy used" is the state's E_batt.

    ## Rewards

    One formula for all formats (`mvm_env.tasks`, where the ranking argument is written
    out): per step

        r = w_p dx / x_s - w_t dt / T - w_E dE / E_s + [finished] w_f - [DNF] w_dnf

    with the finishing step cut at the line (crossing interpolated inside the step), so a
    finisher's return is w_p + w_f - w_t t_finish / T - w_E E_finish / E_s. Weights:

    | Format | w_p | w_t | w_E | w_f (base) | w_dnf |
    |--------|-----|-----|-----|------------|-------|
    | Sprint | 1 | 1 | 0 | 1 | 1 |
    | TimeTrial | 1 | 0 | 0 | - | - |
    | EnergyBudget | 1 | 0 | 0 | - | - |
    | Eco | 1 | 0 | 1 | 1 + w_E E_bound / E_s (= 27.6) | 1 |

    E_bound = 1.1 V_max^2 / R_total T bounds any race's battery energy, so every finisher
    outscores every non-finisher; finishing earlier (Sprint) or on less energy (Eco) always
    scores higher; TimeTrial / EnergyBudget pay exactly the distance. The parts are in
    `info["rewards"]` (progress, time, energy, finish, dnf; they sum to the reward).

    ## Starting State

    Exact rest: x = v = omega = I = 0, no energy drawn. With `randomize=True` each reset
    draws a car: driver mass U(60, 90) kg, tyre peak friction c1 U(0.75, 1.0), rolling
    resistance scale U(0.8, 1.25), wind U(-3, 3) m/s, battery EMF U(0.94, 1.02) x V_batt,
    from `self.np_random` (reproducible by seed); the draw is in the reset info["car"].

    ## Episode End

    `terminated` when the car crosses the goal distance (Sprint, Eco), the race time limit
    is reached (all formats; in Sprint / Eco unfinished = DNF), or the car crashes: a wheel
    lifts, it leaves the road in a corner, or it rolls back (a DNF in every format, charged
    the rest of the clock). The time limit is a rule of the race, observable through
    t_remaining. The ids register no `max_episode_steps`, so `truncated` is always False
    unless you ask for a TimeLimit (`gym.make(..., max_episode_steps=N)`, or `mvm_env.make`,
    which fits it to the config). At episode end `info["race"] = {finished, time [s],
    distance [m], energy_Wh, m_per_Wh, format, dnf_reason}` (for finishers time, distance and
    energy are taken at the line; dnf_reason is None, "time limit" or the crash).
    Any other fault (a non-finite state, an energy audit that does not close, a car too
    stiff to integrate, an explicit physics_dt beyond RK4's stability limit) raises
    `mvm_env.PhysicsError`, naming the car, the time and the likely cause.

    ## Arguments

    `gym.make("mvm_env:mvm_env/Sprint-v2", config={...}, render_mode=None)` with the ids
    mvm_env/Sprint-v2, mvm_env/TimeTrial-v2, mvm_env/EnergyBudget-v2, mvm_env/Eco-v2.
    `config` overrides `default_config()` (unknown keys raise a ValueError listing the valid
    ones): format, control_dt [s], physics_dt [s], car (CarParams or TOML path), randomize,
    randomize_ranges, reward_weights, distance [m], time_limit [s], energy_budget_Wh [Wh].
    `reset(options={"config": {...}})` changes the config for this and later episodes.
    `render_mode`: "human" or "rgb_array" (mvm_env.render, matplotlib).

    ## Vectorized environment

    `gym.make_vec(id, num_envs=N)` builds `mvm_env.vector.MVMRaceVectorEnv`: all cars in one
    numba batch kernel (parallel over cores for N >= 64), next-step autoreset, per-env
    seeding, bit-identical to N single envs. For Stable-Baselines3 use
    `agents.sb3_vec_env.MVMRaceSB3VecEnv`.

    ## Version History

    * v2: the RK4 step is chosen per control step from the state (config physics_dt = None;
      an explicit physics_dt keeps a fixed step, now checked against RK4's stability limit
      and the energy audit); a crash (wheel lift, off track, roll-back) ends the race as a
      DNF with info["race"]["dnf_reason"] instead of raising; the ids register no
      max_episode_steps (the race ends itself), so make_vec fits its step counter to the
      config.
    * v1: physics v2 (docs/physics.md): the body takes the whole car's moment balance (chain
      couple and brake reactions, not the paper's IX alone), the battery sits behind an averaged
      buck chopper (R_batt carries d I), the motor tables continue from their analytic forms past
      the paper's range, non-friction Pacejka curves are refused, and a wheel lift, a roll-back
      or a non-finite state raises PhysicsError instead of going on silently.
    * v0: initial release (the paper's IX and R_batt on the full motor current).
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10}

    def __init__(self, config: dict | None = None, render_mode: str | None = None, *,
                 race_format: str | None = None):
        self._race_format = race_format
        self._setup = resolve_config(config, race_format)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode = {render_mode!r}: allowed are "
                             f"{self.metadata['render_modes']} or None")
        self.render_mode = render_mode
        self.metadata = dict(self.metadata, render_fps=1.0 / self._setup.task.vector[tasks.K_CDT])
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.observation_space = spaces.Box(OBS_LOW, OBS_HIGH, dtype=np.float32)
        self._cars = _Cars(1, self._setup, kernel="single")
        self._needs_reset = True
        self._renderer = None

    # --- configuration: config and task from _Configured ------------------------------------

    @property
    def car(self) -> CarParams:
        """The car of the current episode (randomised or nominal)."""
        return self._cars.cars[0]

    # --- gymnasium API ------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        _reset_config(self, options)
        self._cars.reset_row(0, self.np_random)
        self._needs_reset = False
        if self.render_mode == "human":
            self.render()
        return self._cars.obs[0].copy(), self._cars.reset_info(0)

    def step(self, action):
        if self._needs_reset:
            raise ResetNeeded("MVMRaceEnv: call reset() before step() (the episode has not "
                              "started or has ended)")
        cars = self._cars
        if type(action) is np.ndarray and action.shape == (2,):
            cars.A[0] = action            # fast path: converts float32 -> float64 in place
        else:
            cars.A[0] = _action_array(action)
        cars.step(batch=False)
        terminated = bool(cars.term[0])
        info = cars.info(0)
        if terminated:
            info["race"] = cars.race(0)
            self._needs_reset = True
        if self.render_mode == "human":
            self.render()
        return cars.obs[0].copy(), float(cars.reward[0]), terminated, False, info

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("MVMRaceEnv.render() called without a render_mode; pass "
                            "render_mode='rgb_array' or 'human' to gym.make")
            return None
        if self._renderer is None:
            self._renderer = _make_renderer(self.render_mode, self._setup)
        return self._renderer.render(self._cars.readout(0))

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_renderer"] = None   # windows and figures do not pickle; re-created lazily
        return state
