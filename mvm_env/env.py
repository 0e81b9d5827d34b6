"""MVMRaceEnv: the race car as a Gymnasium environment (one car).

    >>> import gymnasium as gym
    >>> env = gym.make("mvm_env:mvm_env/Eco-v3", config={"randomize": True})
    >>> obs, info = env.reset(seed=0)
    >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    >>> decode_obs(obs, env)["v"]             # [m/s]

The race logic (rewards, episode end, observation) lives in ``mvm_env.tasks`` as batch
functions, the configuration in ``mvm_env.config`` and the action mapping in
``mvm_env.actions``; ``mvm_env.fleet.Cars`` runs them with the physics kernels for N cars and
is shared by this env (N = 1), ``MVMRaceVectorEnv`` and the SB3 adapter in ``agents``.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .actions import ACTION_NAMES
from .config import RANDOMIZE_RANGES, EnvConfig, car_params, default_config
from .fleet import Cars, Configured, ResetNeeded, action_array, make_renderer, render_modes
from .fleet import reset_config, resolve_config
from .params import CarParams
from .tasks import CIRCUIT_OBS_NAMES, CIRCUIT_OBS_UNITS, OBS_NAMES, OBS_UNITS

__all__ = ["MVMRaceEnv", "OBS_NAMES", "OBS_UNITS", "CIRCUIT_OBS_NAMES", "CIRCUIT_OBS_UNITS",
           "ACTION_NAMES", "RANDOMIZE_RANGES", "EnvConfig", "ResetNeeded", "car_params",
           "decode_obs", "default_config", "obs_scales", "resolve_config"]


def obs_scales(config: dict | None = None, params: CarParams | None = None) -> np.ndarray:
    """Scales (float64, one per entry) with physical value = obs * scale (units OBS_UNITS; the
    circuit formats: CIRCUIT_OBS_NAMES, CIRCUIT_OBS_UNITS).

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
        task = resolve_config(env_or_config).task
    else:
        target = getattr(env_or_config, "unwrapped", env_or_config)
        task = target._setup.task
    obs = np.asarray(obs, dtype=np.float64)
    phys = obs * task.scales
    return {name: phys[..., i] if phys.ndim > 1 else float(phys[i])
            for i, name in enumerate(task.names)}


class MVMRaceEnv(Configured, gym.Env):
    """
    ## Description

    The University of Debrecen electric prototype race car of the MVM Energy Race (Szántó,
    Hajdu, Sziki: *Dynamic Simulation of a Prototype Race Car Driven by Series Wound DC
    Motor in Matlab-Simulink*). The agent sets the chopper's supply voltage of the series
    wound DC motor and the braking torque; the car must win a race format. The **straight
    formats** run on a straight, flat road (the paper's test bench): **Sprint** (200 m in the
    least time), **TimeTrial** (longest distance in 60 s), **EnergyBudget** (longest distance
    in 120 s on 20 Wh; the supply is cut when the budget is spent) or **Eco** (1 km at an
    average of >= 25 km/h, i.e. within 144 s, on the least battery energy; not finishing in
    time is a DNF). The **circuit formats** race laps of a `Track` (grade and curvature under
    the car, the packaged Shell Eco-marathon Europe 2025 lap of Silesia Ring by default) on
    the least energy: **SilesiaRace** (the real event: 11 laps within 35 min), **SilesiaLap**
    (one lap at that pace, 190.9 s) and **SilesiaStop** (one lap with a full stop in the stop
    zone, 320-370 m, on every lap), in a wind field with gusts (`mvm_env.conditions`).

    ## Action Space

    `Box(-1, 1, (2,), float32)`, held for `control_dt` (default 0.1 s):

    | Num | Action | Maps to | Unit |
    |-----|--------|---------|------|
    | 0 | voltage | V = (a0 + 1) / 2 * V_batt, in [0, V_batt] (50.9 V default car) | V |
    | 1 | brake   | M_brake = max(a1, 0) * M_brake_max, in [0, 550] (60/40 front/rear) | N*m |

    a1 <= 0 does not brake, so the zero action (half voltage, no brake) drives and a
    zero-mean policy finishes. Finite values outside [-1, 1] are clipped; NaN or inf raises a
    ValueError naming the component. An action is 2 real numbers: ints or floats, Python's or
    numpy's, in any container np.asarray reads (list, tuple, array of any shape with 2
    entries); bool (a flag is no level), complex, strings and other objects raise a ValueError
    naming the action, its value, the shape and the Box. The mapping and its inverses
    (`volts_to_action`, `brake_to_action`) are in `mvm_env.actions`. The applied physical
    values are in `info["V"]` and `info["M_brake"]` (V is 0 once an energy budget is spent).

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
    | 6 | omega_motor: motor speed (i12 omega_b; free rotor: its own) | 0 | 2 | 640 rad/s | rad/s |
    | 7 | slip_b: rear (driven) wheel slip | -1 | 1 | 1 | - |
    | 8 | slip_f: front wheel slip | -1 | 1 | 1 | - |
    | 9 | E_used: battery energy drawn | 0 | 50 | budget, else E_ref | J |
    | 10 | E_remaining: budget - E_used (0 without a budget) | 0 | 1 | budget | J |
    | 11 | a_voltage: last action[0] (clipped) | -1 | 1 | 1 | - |
    | 12 | a_brake: last action[1] (clipped) | -1 | 1 | 1 | - |

    E_ref: Sprint 20 Wh, TimeTrial 60 Wh, Eco 40 Wh; EnergyBudget scales by its 20 Wh budget.
    Names and units: `OBS_NAMES`, `OBS_UNITS`.

    The circuit formats: `Box(low, high, (32,), float32)`, the 13 above (D = laps x lap
    length, E_ref = 40 Wh per lap) and then (`CIRCUIT_OBS_NAMES`, `CIRCUIT_OBS_UNITS`):

    | Num | Observation | Min | Max | Scale | Unit |
    |-----|-------------|-----|-----|-------|------|
    | 13 | lap: laps completed | 0 | 1 | laps | - |
    | 14 | s_lap: distance into the lap | 0 | 1 | lap length L | m |
    | 15 | t_lap: time since the lap line | 0 | 5 | T / laps | s |
    | 16 | E_lap: battery energy drawn since the lap line | 0 | 50 | E_ref / laps (40 Wh) | J |
    | 17 | stop_due: a stop is still required on this lap (1) | 0 | 1 | 1 | - |
    | 18 | d_stop: stop zone start - position while due, else 0 | -1 | 1 | L | m |
    | 19-24 | grade_Dm: road grade D = 0, 10, 25, 50, 100, 200 m ahead | -6 | 6 | 0.05 | - |
    | 25-30 | kappa_Dm: curvature (> 0 left), same distances | -10 | 10 | 0.05 (R 20 m) | 1/m |
    | 31 | coupled: rotor drives the wheels (1; 0: freewheel open) | 0 | 1 | 1 | - |

    All of it is what a team's car can know: speed, current, motor speed and the joulemeter
    are its sensors; lap, s_lap and the preview come from the lap beacon, odometry and the
    track file the event hands to teams (`Track.at` of the track, exactly). The wind is not
    observed (a team measures no wind on the car); it shows in the car's response.

    ## Transition Dynamics

    The paper's model (equations I-XII: motor current with current-dependent inductances,
    chain drive, driven rear and free front wheels with Pacejka slip, body with the exact
    algebraic load-transfer loop, air drag, rolling resistance; on a circuit also the grade
    and the curvature under the car, with its cornering drag) compiled with numba and
    integrated by RK4. By default (`physics_dt = None`) the step is chosen for each control
    period from the state at its start (`mvm_env.physics.step_size`): the smaller of a
    stability limit (every damped mode of the linearised dynamics inside RK4's region, with a
    safety factor) and an accuracy limit (a shadow run's error in v and the battery energy per
    unit time), at most 5 ms and dividing `control_dt`; a period whose step guard trips, whose
    energy audit fails or that meets a fault is redone on a finer step
    (`mvm_env.physics.integrate`; the accuracy refinement stops at `DEFAULT_DT` = 0.2 ms, and
    a fault stands once that step or a finer one confirms it). An explicit `physics_dt` is
    fixed-step RK4 instead, `control_dt / physics_dt` steps per action, checked against the
    stability limit and the energy audit. Energies (battery, every loss) are states of the
    integration; "energy used" is the state's E_batt.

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
    | SilesiaRace, SilesiaLap, SilesiaStop | 1 | 0 | 1 | 1 + w_E E_bound / E_s | 1 |

    E_bound = 1.1 V_max^2 / R_total T bounds any race's battery energy, so every finisher
    outscores every non-finisher (on a circuit a missed stop is a DNF like a crash);
    finishing earlier (Sprint) or on less energy (Eco, the circuits) always scores higher;
    TimeTrial / EnergyBudget pay exactly the distance. The parts are in `info["rewards"]`
    (progress, time, energy, finish, dnf; they sum to the reward).

    ## Starting State

    Exact rest: x = v = omega = I = 0, no energy drawn. With `randomize=True` each reset
    draws a car: driver mass U(60, 90) kg, tyre peak friction c1 U(0.75, 1.0), rolling
    resistance scale U(0.8, 1.25), wind U(-3, 3) m/s, battery EMF U(0.94, 1.02) x V_batt,
    from `self.np_random` (reproducible by seed); the draw is in the reset info["car"].
    On a circuit the wind is a field instead of v_wind: a mean speed U(0, 4) m/s from a
    direction U(0, 360) deg with gusts of intensity U(0.22, 0.36) (`mvm_env.conditions`:
    `WIND_RANGES`, Ornstein-Uhlenbeck gusts, EN 1991-1-4 / IEC 61400-1 sources), drawn
    after the car when randomize is on (else calm, or the fixed config["wind"]); its head
    component at the car's heading is the car's head wind every control step, and the
    reset info["conditions"] holds the episode's car values, the steady wind and the gust
    seed. Step infos add lap (1-based), s_lap [m], stop_due, wind_head and wind_cross
    [m/s]; info["race"] adds laps and stops.

    ## Episode End

    `terminated` when the car crosses the goal distance (Sprint, Eco), the race time limit
    is reached (all formats; in Sprint / Eco unfinished = DNF), or the car crashes: a wheel
    lifts, it leaves the road in a corner, or it rolls back (a DNF in every format, charged
    the rest of the clock), or (SilesiaStop) it leaves the stop zone without a full stop
    (v <= 0.01 m/s at the end of a control step): dnf_reason "missed stop: ...", charged
    likewise. The time limit is a rule of the race, observable through
    t_remaining. The ids register no `max_episode_steps`, so `truncated` is always False
    unless you ask for a TimeLimit (`gym.make(..., max_episode_steps=N)`, or `mvm_env.make`,
    which fits it to the config). At episode end `info["race"] = {finished, time [s],
    distance [m], energy_Wh, m_per_Wh, format, dnf_reason}` (for finishers time, distance and
    energy are taken at the line; dnf_reason is None, "time limit" or the crash).
    Any other fault (a non-finite state, an energy audit that does not close, a car too
    stiff to integrate, an explicit physics_dt beyond RK4's stability limit) raises
    `mvm_env.PhysicsError`, naming the car, the time and the likely cause.

    ## Arguments

    `gym.make("mvm_env:mvm_env/Sprint-v3", config={...}, render_mode=None)` with the ids
    mvm_env/Sprint-v3, mvm_env/TimeTrial-v3, mvm_env/EnergyBudget-v3, mvm_env/Eco-v3 and the
    circuit ids mvm_env/SilesiaRace-v3, mvm_env/SilesiaLap-v3, mvm_env/SilesiaStop-v3.
    `config` (a dict, or an `EnvConfig`) overrides the defaults of `mvm_env.config.EnvConfig`;
    unknown keys and bad values raise a ValueError naming the key, the value and what is
    allowed:

    | Key | Default | Allowed | Meaning |
    |-----|---------|---------|---------|
    | format | 'Sprint' | a name in tasks.FORMATS | race format (or a RaceFormat) |
    | control_dt | 0.1 | [0.0001, 10] s | an action is held this long |
    | physics_dt | None | [1e-06, 10] s, None | fixed RK4 step (None: chosen per step) |
    | car | None | CarParams, name, path, None | shipped car or TOML file (None: the default car) |
    | randomize | False | True, False | draw a car from randomize_ranges at reset |
    | randomize_ranges | RANDOMIZE_RANGES | name -> (lo, hi) or None | uniform; None: fixed |
    | reward_weights | {} | part -> [0, 1e+06] | overrides of the format's weights |
    | distance | None | (0, 1e+08] m, None | goal distance (None: the format's) |
    | time_limit | None | (0, 1e+06] s, None | race time limit (None: the format's) |
    | energy_budget_Wh | None | [1e-06, 1e+06] Wh, None | energy budget (None: the format's) |
    | track | None | Track, name, path, None | circuits: the road (None: the format's) |
    | laps | None | [1, 1000], None | circuits: laps to race (None: the format's) |
    | stop_zone | None | (start, end) m, None | circuits: stop in it each lap (None: the format's) |
    | wind | None | dict, None | circuits: a fixed wind (None: drawn or calm) |
    | wind_ranges | WIND_RANGES | name -> (lo, hi) or None | circuits: uniform draws; None: fixed |

    An explicit physics_dt is shrunk to the nearest step dividing control_dt (and must not
    exceed it); time_limit must be a whole number of control steps; a distance must be
    reachable within the time limit at the car's top speed (the last knot of motor.M_res at
    the wheel, omega tyre.R / i12; a freewheel car: at least its tail wind). control_dt is at
    least 1e-4 s: a step near an energy budget is cut into 100 parts of at least the
    integrator's smallest step, 1e-6 s. Numbers may be numpy's (np.float32, np.int64, ...).
    `env.config` is the resolved config as a dict, `env.env_config` as the frozen EnvConfig.
    `reset(options={"config": {...}})` changes the config for this and later episodes.

    `render_mode`: "rgb_array" returns (H, W, 3) uint8 frames (needs matplotlib, `pip install
    'mvm-env[render]'`; without it render() raises an ImportError saying so, and an instance's
    `metadata["render_modes"]` leaves the mode out). "human" shows the frames in a window when
    a display and pygame (or a matplotlib GUI backend) are there; otherwise (headless, bare
    install) it writes a one-line read-out per frame to stdout, rewritten in place with "\\r".
    Both play at simulated speed (render_fps = 1 / control_dt).

    ## Vectorized environment

    `gym.make_vec(id, num_envs=N)` builds `mvm_env.vector.MVMRaceVectorEnv`: all cars in one
    numba batch kernel (parallel over cores for N >= 64), next-step autoreset, per-env
    seeding, bit-identical to N single envs. For Stable-Baselines3 use
    `agents.rl.sb3_vec_env.MVMRaceSB3VecEnv`.

    ## Version History

    * v3: brake = max(a1, 0) · M_brake_max, so action 0 does not brake (v2: (a1 + 1) / 2 ·
      M_brake_max, half brake at a1 = 0, which stalled any zero-mean policy).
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
        self.metadata = dict(self.metadata, render_fps=1.0 / self._setup.control_dt,
                             render_modes=render_modes(self.metadata["render_modes"],
                                                       render_mode))
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        task = self._setup.task
        self.observation_space = spaces.Box(task.obs_low, task.obs_high, dtype=np.float32)
        self._cars = Cars(1, self._setup, kernel="single")
        self._needs_reset = True
        self._renderer = None

    # --- configuration: config, env_config and task from Configured -----------------------

    @property
    def car(self) -> CarParams:
        """The car of the current episode (randomised or nominal)."""
        return self._cars.cars[0]

    # --- gymnasium API ------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        reset_config(self, options)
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
        if type(action) is np.ndarray and action.shape == (2,) and action.dtype.kind == "f":
            cars.A[0] = action            # fast path: converts float32 -> float64 in place
        else:
            cars.A[0] = action_array(action, (2,))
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
            self._renderer = make_renderer(self.render_mode, self._setup)
        return self._renderer.render(self._cars.readout(0))

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_renderer"] = None   # windows and figures do not pickle; re-created lazily
        return state
