"""The N-car core behind every env adapter; the contract for vector adapters.

``MVMRaceEnv`` (one car), ``MVMRaceVectorEnv`` (Gymnasium's VectorEnv) and the SB3 VecEnv in
``agents.rl.sb3_vec_env`` are thin adapters over the pieces here, so all of them run the same
physics, rewards and episode ends bit for bit:

* ``resolve_config(config, race_format) -> Setup``: a config (dict or ``EnvConfig``) resolved
  against the car, the race task and the RK4 step; immutable, shared by all cars.
* ``Cars(n, setup, kernel)``: n cars' state (``Y``), race state (``R``), packed parameters
  (``P``). A step: write actions (n, 2) into ``cars.A``, call ``cars.step(batch)``, read
  ``cars.obs`` (float32), ``cars.reward``, ``cars.term`` (race over: finished, time limit or
  crash) and per car ``info(j)``, ``race(j)`` (after term), ``readout(j)`` (for a renderer).
  ``reset_row(j, rng)`` restarts car j (a new randomised car when the config says so);
  ``reset_info(j)`` is its reset info. ``set_setup(setup)`` switches the config.
* ``kernel_for(parallel, n)``: "batch" or "parallel" (numba prange, n >= PARALLEL_MIN_ENVS).
* ``action_array(action, shape, where)``: an adapter's action(s) checked (real numbers of the
  shape) and as float64, for ``cars.A`` (a float ndarray of the right shape may go in directly).
* ``reset_config(adapter, options)``: reset(options={"config": {...}}) for an adapter that
  keeps ``_setup``, ``_cars`` and ``metadata``.
* ``make_renderer(render_mode, setup)`` and ``render_modes(declared, render_mode)``.
* ``Configured``: the ``config`` / ``task`` properties of an adapter holding ``_setup``.

The adapter owns the rest: its API's autoreset convention, step counters and truncation,
seeding (one ``np.random.Generator`` per car for ``reset_row``) and the info layout.
"""

from __future__ import annotations

import functools
import importlib.util
import math
import numbers
from dataclasses import dataclass

import numpy as np
from gymnasium.error import ResetNeeded as _GymResetNeeded

from . import conditions, tasks
from .actions import ACTION_NAMES
from .compile_notice import announce
from .config import RANDOMIZE_FIELDS, EnvConfig, car_params, unknown_key
from .params import CarParams, ParameterError
from .physics import N_STATE, pack, rk4_period, rk4_period_batch, rk4_period_batch_parallel
from .physics import layout as L
from .tasks import N_RACE, R_CUT, R_E, R_K, R_M, R_PARTS, R_T, R_V, R_VS, R_X, WH

__all__ = ["PARALLEL_MIN_ENVS", "Cars", "Configured", "ResetNeeded", "Setup", "action_array",
           "kernel_for", "make_renderer", "render_modes", "reset_config", "resolve_config"]

#: With this many cars or more the batch is spread over the cores (numba prange) by default.
PARALLEL_MIN_ENVS = 64


class ResetNeeded(_GymResetNeeded, RuntimeError):
    """step() was called before reset() or after the episode ended."""


@dataclass(frozen=True)
class Setup:
    """A validated config resolved against the car and the physics step."""

    config: EnvConfig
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
    # circuits (None / () for the straight formats)
    track: object = None           # mvm_env.track.Track
    wind: object = None            # conditions.Wind: a fixed wind (None: drawn or calm)
    wind_ranges: tuple = ()        # ((name, (low, high) or None), ...) drawn if randomize

    @property
    def circuit(self) -> bool:
        return self.track is not None

    def draw_params(self, rng: np.random.Generator) -> CarParams:
        changes = {}
        for name, lo, hi in self.ranges:
            value = float(rng.uniform(lo, hi))
            if name == "V_batt_factor":
                value *= self.params.battery.V_batt
            changes[RANDOMIZE_FIELDS[name]] = value
        return self.params.replace(**changes)

    def pack(self, car: CarParams) -> np.ndarray:
        """A car's packed parameters on this setup's road."""
        return pack(car, track=self.track)[0]

    def draw_wind(self, rng: np.random.Generator) -> conditions.Wind:
        """The episode's wind: the configured one, else drawn (randomize), else calm."""
        if self.wind is not None:
            return self.wind
        if self.wind_ranges:
            return conditions.draw_wind(rng, self.wind_ranges)
        return conditions.Wind()


def resolve_config(config: dict | EnvConfig | None = None,
                   race_format: str | None = None) -> Setup:
    """Validate a (partial) config over the defaults (``EnvConfig.from_dict``) and resolve it.

    Unknown keys and bad values raise a ValueError naming the key, the value and what is
    allowed; so do randomisation extremes that give an invalid car.
    """
    cfg = EnvConfig.from_dict(config, race_format)
    fmt = tasks.get_format(cfg.format)
    cdt = cfg.control_dt
    if cfg.physics_dt is None:
        dt, n_fixed = None, 0
        budget_parts = ((cdt / 100, 0),) * 100
    else:
        n_fixed = max(1, math.ceil(cdt / cfg.physics_dt - 1e-9))
        dt = cdt / n_fixed
        k, m = divmod(n_fixed, 100)
        parts = [k + 1] * m + [k] * (100 - m) if k else [1] * n_fixed
        budget_parts = tuple((n * dt, n) for n in parts if n)

    params = car_params(cfg.car)
    ranges = tuple((key, *r) for key, r in cfg.randomize_ranges if r is not None)
    ranges = ranges if cfg.randomize else ()
    course = _course(cfg, fmt)
    if course is not None:   # the wind field replaces the car's constant head wind
        ranges = tuple(r for r in ranges if r[0] != "v_wind")
    V_max_bound = params.battery.V_batt
    for key, lo, hi in ranges:   # check the extremes now rather than at some later reset
        for v in (lo, hi):
            value = v * params.battery.V_batt if key == "V_batt_factor" else v
            try:
                params.replace(**{RANDOMIZE_FIELDS[key]: value})
            except ParameterError as e:
                raise ValueError(f"config['randomize_ranges'][{key!r}] = {(lo, hi)}: the "
                                 f"extreme {v} gives an invalid car ({e})") from None
        if key == "V_batt_factor":
            V_max_bound = max(V_max_bound, hi * params.battery.V_batt)

    track = None if course is None else course.track
    p, tab = pack(params, track=track)
    task = tasks.compile_task(fmt, p, control_dt=cdt, V_max_bound=V_max_bound,
                              distance=cfg.distance, time_limit=cfg.time_limit,
                              energy_budget_Wh=cfg.energy_budget_Wh,
                              weights=dict(cfg.reward_weights), course=course)
    if cfg.distance is not None:
        v_top, why = _top_speed(params, ranges)
        reach = v_top * task.time_limit
        if not cfg.distance <= reach * (1.0 + 1e-12):
            raise ValueError(f"config['distance'] = {cfg.distance} m: unreachable within the "
                             f"time limit of {task.time_limit:g} s: at the car's top speed "
                             f"{v_top:.3g} m/s ({why}) it covers at most {reach:.4g} m; must be "
                             f"<= {reach:.4g} m")
    wind = None if cfg.wind is None else conditions.Wind(**dict(cfg.wind))
    wind_ranges = cfg.wind_ranges if (course is not None and cfg.randomize) else ()
    return Setup(cfg, fmt.name, task, params, p, tab, cdt, dt, n_fixed, budget_parts,
                 ranges, task.n_limit + 10, track, wind, wind_ranges)


def action_array(action, shape: tuple, where: str = "action") -> np.ndarray:
    """An action (shape (2,)) or a batch (shape (n, 2)) as float64, or a ValueError naming
    ``where``, the value, the expected shape and the Box.

    Real numbers only: Python and numpy ints and floats (also an object array of them, and
    anything np.asarray turns into such an array); not bool (a flag is no level), complex,
    strings or other objects. A single action may come in any shape of 2 entries ((1, 2),
    (2, 1)); a batch must have ``shape``. Finiteness is checked in the step
    (``tasks.apply_actions``), which names the component.
    """
    per_env = " per env" if len(shape) > 1 else ""
    box = (f"real numbers (voltage, brake{per_env}) of shape {shape} in the Box [-1, 1] "
           "(finite values outside are clipped)")
    head = f"{where} = {_short(action)}: must be {box}"
    try:
        a = np.asarray(action)
    except (ValueError, TypeError) as e:      # ragged lists
        raise ValueError(f"{head}; got a {type(action).__name__} that is not an array of "
                         f"numbers ({e})") from None
    kind = a.dtype.kind
    if a.ndim == 0 and kind in "OSU":
        raise ValueError(f"{head}; got a {type(action).__name__}")
    if kind == "O":   # numbers numpy keeps as objects (huge ints, mixed types): each a real
        for v in a.flat:
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real):
                raise ValueError(f"{head}; got a {type(v).__name__} ({_short(v)}) in it")
        try:
            a = a.astype(np.float64)
        except OverflowError:
            raise ValueError(f"{head}; got a number too large for a float") from None
    elif kind not in "iuf":
        raise ValueError(f"{head}; got dtype {a.dtype}")
    if a.shape != shape:
        if len(shape) > 1 or a.size != 2:
            need = "have 2 components, " if len(shape) == 1 else ""
            raise ValueError(f"{where} = {_short(action)}: must {need}be {box}; got shape "
                             f"{a.shape}")
        a = a.reshape(shape)
    return a.astype(np.float64, copy=False)


def _short(value) -> str:
    """repr of a value for a message, long ones shortened."""
    text = " ".join(repr(value).split())
    return text if len(text) <= 80 else text[:77] + "..."


def _top_speed(params: CarParams, ranges: tuple) -> tuple[float, str]:
    """A bound on the car's speed [m/s] on the straight, flat road, and where it comes from.

    A coupled rotor turns with the rear wheels (faster than the car while driving), and the
    physics stops with a PhysicsError past the last knot of motor.M_res. A freewheel car's
    wheels may overrun the rotor: a tail wind (the car's, or its randomised extreme) pushes it
    up to the wind's speed.
    """
    omega = params.motor.M_res.x[-1]
    v = omega * params.tyre.R / params.powertrain.i12
    why = f"motor.M_res ends at {omega:g} rad/s, x tyre.R / powertrain.i12"
    if params.powertrain.freewheel:
        tail = -params.air.v_wind
        for key, lo, _ in ranges:
            if key == "v_wind":
                tail = max(tail, -lo)
        if tail > v:
            return tail, f"the tail wind of a freewheel car: air.v_wind = {-tail:g} m/s"
    return v, why


def _course(cfg: EnvConfig, fmt: tasks.RaceFormat) -> tasks.Course | None:
    """A circuit format's track, laps, stop zone and pace from the config (None: straight)."""
    from .track import TrackError, get_track

    c = fmt.circuit
    if c is None:
        return None
    spec = c.track if cfg.track is None else cfg.track
    try:
        track = get_track(spec)
    except (TrackError, OSError) as e:
        raise ValueError(f"config['track'] = {spec!r}: {e}") from None
    laps = c.laps if cfg.laps is None else cfg.laps
    if laps > 1 and not track.closed:
        raise ValueError(f"config['laps'] = {laps}: track {track.name!r} is an open road, it "
                         "has one lap only (laps = 1); give a closed track for more")
    zone = c.stop_zone if cfg.stop_zone is None else cfg.stop_zone
    if zone is not None and not zone[1] < track.length:
        raise ValueError(f"config['stop_zone'] = {zone}: must end before the lap line, inside "
                         f"(0, {track.length:.2f}) m on track {track.name!r}")
    ref = get_track(c.track).length
    pace = c.pace_laps * ref / c.pace_time
    table = np.stack([np.asarray(track.grade, float), np.asarray(track.kappa, float),
                      np.asarray(track.heading, float)])
    return tasks.Course(track, laps, zone, pace, table)


class Cars:
    """N cars of one config: state, parameters, race state and the step through the kernels."""

    def __init__(self, n: int, setup: Setup, kernel: str = "batch"):
        self.n = n
        self.kernel = kernel   # "single" (rk4_period, n == 1), "batch" or "parallel"
        self.Y = np.zeros((n, N_STATE))
        self.R = np.zeros((n, N_RACE))
        self.A = np.zeros((n, 2))
        self.V = np.zeros(n)
        self.M = np.zeros(n)
        self.obs = np.zeros((n, setup.task.n_obs), dtype=np.float32)
        self.reward = np.zeros(n)
        self.term = np.zeros(n, dtype=np.bool_)
        self.n_used = np.zeros(n, dtype=np.int64)   # RK4 steps of each car's last control step
        self.set_setup(setup)

    def set_setup(self, setup: Setup):
        if setup.task.n_obs != self.obs.shape[1]:
            raise ValueError(f"format {setup.format_name!r}: its observation has "
                             f"{setup.task.n_obs} entries, this env's {self.obs.shape[1]}; the "
                             "spaces cannot change on reset (make a new env for it)")
        self.setup = setup
        self.tab = setup.tab
        self.task = setup.task.vector
        self.circuit = setup.circuit
        self.course = (setup.task.course.table if self.circuit else np.zeros((3, 2)))
        self.P = np.tile(setup.p, (self.n, 1))
        self.cars = [setup.params] * self.n
        self.winds = [conditions.Wind()] * self.n
        self.gust_seeds = [0] * self.n
        self._y0, self._p0 = self.Y[0], self.P[0]

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._y0, self._p0 = self.Y[0], self.P[0]   # views again into the unpickled arrays

    def reset_row(self, j: int, rng: np.random.Generator) -> None:
        """Restart car j: a new car (randomize), then on a circuit the wind and gust seed, all
        drawn from rng in that order."""
        s = self.setup
        if s.ranges:
            car = s.draw_params(rng)
            self.P[j] = s.pack(car)
            self.cars[j] = car
        else:
            self.P[j] = s.p
            self.cars[j] = s.params
        self.Y[j] = 0.0                # standing start from exact rest
        self.R[j] = 0.0
        sl = slice(j, j + 1)
        if self.circuit:
            wind = s.draw_wind(rng)
            seed = int(rng.integers(0, 2 ** 53))
            self.winds[j], self.gust_seeds[j] = wind, seed
            tasks.reset_circuit_row(self.R[j], wind, seed, s.control_dt,
                                    s.task.course.stop_zone is not None)
            self.P[j, L.P_V_WIND] = 0.0    # written every control step from the wind field
        tasks.observe(self.Y[sl], self.P[sl], self.task, self.R[sl], self.obs[sl])
        if self.circuit:
            tasks.observe_circuit(self.Y[sl], self.task, self.R[sl], self.course, self.obs[sl])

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
            announce(rk4_period)
            self.n_used[0] += rk4_period(self._y0, self.V[0], self.M[0], self._p0, self.tab, T,
                                         n_fixed)
            return
        n_used = np.zeros(self.n, dtype=np.int64)
        kernel = rk4_period_batch_parallel if self.kernel == "parallel" else rk4_period_batch
        announce(kernel)
        kernel(self.Y, self.V, self.M, self.P, s.tab, T, n_fixed, n_used)
        self.n_used += n_used

    def step(self, batch: bool) -> None:
        """Advance every car by one control step with the actions in self.A.

        A car that crashes (tasks: a fault in layout.RACE_FAULTS) ends its race as a DNF; any
        other fault raises PhysicsError naming the car, the time and the likely cause.
        """
        if self.circuit:
            tasks.apply_wind(self.Y, self.P, self.task, self.R, self.course)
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
        if self.circuit:
            tasks.circuit_step(self.Y, self.task, self.R)
        tasks.finish_step(self.Y, self.P, self.task, self.R, self.obs, self.reward, self.term)
        if self.circuit:
            tasks.observe_circuit(self.Y, self.task, self.R, self.course, self.obs)

    def info(self, j: int) -> dict:
        """info of car j after a step (physical values; the reward parts; circuits: lap,
        s_lap, stop_due and the head / cross wind of the step)."""
        r = self.R[j].tolist()
        info = {"V": r[R_V], "M_brake": r[R_M], "t": r[R_T], "x": r[R_X], "v": r[R_VS],
                "E_batt": r[R_E], "battery_cut": r[R_CUT] > 0.5,
                "rewards": {"progress": r[R_PARTS], "time": r[R_PARTS + 1],
                            "energy": r[R_PARTS + 2], "finish": r[R_PARTS + 3],
                            "dnf": r[R_PARTS + 4]}}
        if self.circuit:
            info.update(self._lap_info(j))
            info["stop_due"] = r[tasks.R_DUE] > 0.5
            info["wind_head"], info["wind_cross"] = r[tasks.R_W_HEAD], r[tasks.R_W_CROSS]
        return info

    def _lap_info(self, j: int) -> dict:
        """lap (1-based, the one being driven; the last one once finished) and s_lap [m]."""
        x = float(self.Y[j, L.X])
        if not self.circuit:
            return {"lap": 1, "s_lap": x}
        course = self.setup.task.course
        length = course.track.length
        s_lap = x % length if course.track.closed else min(x, length)
        return {"lap": min(int(self.R[j, tasks.R_LAP]) + 1, course.laps), "s_lap": s_lap,
                "laps": course.laps, "wind_head": float(self.R[j, tasks.R_W_HEAD])}

    def conditions(self, j: int) -> dict:
        """Car j's conditions for this episode (circuits): the car's varied values and the
        steady wind, all a per-episode optimum needs to know in advance, plus the gust seed
        (``mvm_env.conditions.gust_series`` replays the gusts)."""
        car, wind = self.cars[j], self.winds[j]
        return {"m_driver": car.body.m_driver, "c1": car.tyre.c1,
                "roll_scale": car.tyre.roll_scale, "V_batt": car.battery.V_batt,
                "wind_speed": wind.speed, "wind_from_deg": wind.from_deg,
                "wind_intensity": wind.intensity, "wind_length_m": wind.length_m,
                "gust_seed": self.gust_seeds[j]}

    def reset_info(self, j: int) -> dict:
        info = {"V": 0.0, "M_brake": 0.0, "t": 0.0, "x": 0.0, "v": 0.0, "E_batt": 0.0,
                "battery_cut": False}
        if self.setup.ranges:
            info["car"] = self.randomized(j)
        if self.circuit:
            info.update(self._lap_info(j))
            info["conditions"] = self.conditions(j)
        return info

    def race(self, j: int) -> dict:
        return tasks.race_result(self.R[j], self.setup.format_name, circuit=self.circuit)

    def readout(self, j: int) -> dict:
        """What the Renderer draws."""
        y, r, car, t = self.Y[j], self.R[j], self.cars[j], self.setup.task
        return {"t": float(r[R_K] * t.vector[tasks.K_CDT]), "x": float(y[L.X]),
                "v": float(y[L.V_S]), "I": float(y[L.I_M]), "V": float(r[R_V]),
                "M_brake": float(r[R_M]), "E_batt_Wh": float(y[L.E_BATT]) / WH,
                "distance_goal": t.distance, "time_limit": t.time_limit,
                "format": self.setup.format_name, "omega_b": float(y[L.OMEGA_B]),
                "slip_b": float(self.obs[j, 7]), "V_max": car.battery.V_batt,
                "M_brake_max": car.brakes.M_brake_max, **self._lap_info(j)}


def kernel_for(parallel, n: int) -> str:
    """The batch kernel for n cars: parallel True / False / "auto" (parallel for n >= 64)."""
    if parallel == "auto":
        return "parallel" if n >= PARALLEL_MIN_ENVS else "batch"
    if parallel is True:
        return "parallel"
    if parallel is False:
        return "batch"
    raise ValueError(f"parallel = {parallel!r}: must be True, False or 'auto' (parallel for "
                     f"num_envs >= {PARALLEL_MIN_ENVS})")


def reset_config(env, options) -> bool:
    """Apply reset(options={"config": {...}}) to an adapter; True if the config changed.

    The adapter keeps ``_setup``, ``_cars`` and ``metadata``; the change applies to all its
    cars (they share one batch) and to later episodes.
    """
    if not options:
        return False
    extra = set(options) - {"config"}
    if extra:
        raise ValueError(unknown_key("reset options", sorted(extra)[0], ["config"]))
    new = options.get("config")
    if not new:
        return False
    if not isinstance(new, dict):
        raise ValueError(f"options['config'] = {new!r}: must be a dict of config "
                         "changes (see default_config())")
    setup = resolve_config({**env._setup.config.to_dict(), **new})
    env._cars.set_setup(setup)     # refuses a change of the observation's size
    env._setup = setup
    env.metadata = dict(env.metadata, render_fps=1.0 / env._setup.control_dt)
    return True


@functools.cache
def _installed(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):   # blocked by an import hook, or a broken install
        return False


def render_modes(declared, render_mode=None) -> list:
    """The declared render modes an instance can serve, for its ``metadata``.

    "rgb_array" needs matplotlib: without it the mode is not offered (so check_env, which
    tries every mode, passes in a bare install), unless it is the one asked for, whose
    render() then names the extra to install. "human" always works (a window or text).
    """
    return [m for m in declared
            if m != "rgb_array" or m == render_mode or _installed("matplotlib")]


def make_renderer(render_mode, setup: Setup):
    """A renderer of the setup's car: "rgb_array" frames, or "human" (window or text line)."""
    from .render import Renderer, human_renderer

    car = setup.params
    kw = dict(V_max=car.battery.V_batt, M_brake_max=car.brakes.M_brake_max, R=car.tyre.R,
              track=setup.track)                 # None: the straight formats' side view
    if render_mode == "human":
        return human_renderer(**kw)
    try:
        return Renderer(render_mode, **kw)
    except ImportError as e:
        raise ImportError(f"render_mode={render_mode!r} needs matplotlib, which is not "
                          "installed: pip install 'mvm-env[render]'") from e


class Configured:
    """The resolved configuration of an adapter (``self._setup``)."""

    @property
    def config(self) -> dict:
        """The resolved configuration as a dict (a copy)."""
        return self._setup.config.to_dict()

    @property
    def env_config(self) -> EnvConfig:
        """The resolved configuration (frozen)."""
        return self._setup.config

    @property
    def task(self) -> tasks.Task:
        return self._setup.task
