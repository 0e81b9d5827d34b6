"""MVMRaceVectorEnv: N race cars stepped together by the numba batch kernel.

    >>> import gymnasium as gym
    >>> envs = gym.make_vec("mvm_env:mvm_env/Eco-v3", num_envs=256)   # vector_entry_point
    >>> obs, info = envs.reset(seed=0)                                  # env i gets seed 0 + i
    >>> obs, rew, term, trunc, info = envs.step(envs.action_space.sample())

Same physics, rewards, action mapping and episode ends as N ``MVMRaceEnv`` (the shared
``mvm_env.fleet.Cars`` core and ``mvm_env.tasks`` batch functions), bit-identical to them.
Autoreset is Gymnasium's default next-step mode: the step after a sub-env terminates or
truncates returns its reset observation with reward 0 and both flags False, and ignores its
action. Truncation comes from this env's own step counter (``max_episode_steps``, default:
the race time limit / control_dt + 10). info holds arrays over the envs ("V", "M_brake", "t",
"x", "v", "E_batt", "battery_cut", "rewards": {part: array}; circuits also "lap", "s_lap",
"stop_due", "wind_head", "wind_cross") with "_key" masks, and "race" (a dict of arrays) with
the "_race" mask for the envs whose episode ended this step. On a circuit the reset info (and
a step's, for the envs it reset) holds "conditions" (a dict of arrays, "_conditions" mask).
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .fleet import (
    PARALLEL_MIN_ENVS,
    Cars,
    Configured,
    ResetNeeded,
    action_array,
    kernel_for,
    make_renderer,
    render_modes,
    reset_config,
    resolve_config,
)
from .tasks import (
    R_CUT,
    R_DUE,
    R_E,
    R_M,
    R_PARTS,
    R_T,
    R_V,
    R_VS,
    R_W_CROSS,
    R_W_HEAD,
    R_X,
    REWARD_PARTS,
)

__all__ = ["MVMRaceVectorEnv", "PARALLEL_MIN_ENVS", "seed_list"]


def seed_list(seed, num_envs: int) -> list:
    """Per-env seeds: None -> all None, int s -> s + i, a sequence -> itself."""
    if seed is None:
        return [None] * num_envs
    if isinstance(seed, (int, np.integer)):
        return [int(seed) + i for i in range(num_envs)]
    seeds = list(seed)
    if len(seeds) != num_envs:
        raise ValueError(f"seed = {seed!r}: needs one seed per env ({num_envs}), got {len(seeds)}")
    return seeds


class MVMRaceVectorEnv(Configured, VectorEnv):
    """N independent cars of one config (see the module docstring and ``MVMRaceEnv``).

    Args:
        num_envs: number of cars.
        config: as for MVMRaceEnv (``default_config()`` keys).
        race_format: default format when config has no "format" (set by the registered ids).
        max_episode_steps: truncation step count (default: time limit / control_dt + 10).
        render_mode: "rgb_array" (a tuple of frames, one per car) or None.
        parallel: True / False / "auto" (numba prange kernel when num_envs >= 64).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10,
                "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, config: dict | None = None, *,
                 race_format: str | None = None, max_episode_steps: int | None = None,
                 render_mode: str | None = None, parallel="auto"):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) \
                or num_envs < 1:
            raise ValueError(f"num_envs = {num_envs!r}: must be an integer >= 1")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode = {render_mode!r}: allowed are "
                             f"{self.metadata['render_modes']} or None")
        self.num_envs = int(num_envs)
        self._setup = resolve_config(config, race_format)
        self._max_steps_arg = max_episode_steps
        self.max_episode_steps = self._max_steps(self._setup)
        self.render_mode = render_mode
        self.kernel = kernel_for(parallel, self.num_envs)
        self.metadata = dict(self.metadata, render_fps=1.0 / self._setup.control_dt,
                             render_modes=render_modes(self.metadata["render_modes"],
                                                       render_mode))
        self.single_action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        task = self._setup.task
        self.single_observation_space = spaces.Box(task.obs_low, task.obs_high,
                                                   dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._cars = Cars(self.num_envs, self._setup, kernel=self.kernel)
        self._rngs = [None] * self.num_envs
        self.steps = np.zeros(self.num_envs, dtype=np.int64)
        self.prev_done = np.zeros(self.num_envs, dtype=np.bool_)
        self._started = False
        self._renderers = None

    def _max_steps(self, setup):
        if self._max_steps_arg is None:
            return setup.max_episode_steps
        m = self._max_steps_arg
        if isinstance(m, bool) or not isinstance(m, (int, np.integer)) or m < 1:
            raise ValueError(f"max_episode_steps = {m!r}: must be an integer >= 1")
        return int(m)

    def reset(self, *, seed=None, options: dict | None = None):
        """Reset every car; seed int s gives env i the seed s + i, or pass a list of seeds."""
        super().reset(seed=seed if isinstance(seed, (int, np.integer)) or seed is None else None)
        seeds = seed_list(seed, self.num_envs)
        if reset_config(self, options):
            self.max_episode_steps = self._max_steps(self._setup)
        for j, s in enumerate(seeds):
            if s is not None or self._rngs[j] is None:
                self._rngs[j], _ = seeding.np_random(s)
            self._cars.reset_row(j, self._rngs[j])
        self.steps[:] = 0
        self.prev_done[:] = False
        self._started = True
        info = {}
        if self._setup.ranges:
            info["car"] = {name: np.array([self._cars.randomized(j)[name]
                                           for j in range(self.num_envs)])
                           for name, _, _ in self._setup.ranges}
            info["_car"] = np.ones(self.num_envs, dtype=np.bool_)
        if self._cars.circuit:
            every = np.ones(self.num_envs, dtype=np.bool_)
            info.update(self._lap_arrays())
            info["_lap"] = info["_s_lap"] = every
            info["conditions"] = self._conditions_arrays(range(self.num_envs))
            info["_conditions"] = every
        return self._cars.obs.copy(), info

    def _lap_arrays(self) -> dict:
        laps = [self._cars._lap_info(j) for j in range(self.num_envs)]
        return {"lap": np.array([d["lap"] for d in laps], dtype=np.int64),
                "s_lap": np.array([d["s_lap"] for d in laps])}

    def _conditions_arrays(self, idx) -> dict:
        out = None
        for j in idx:
            c = self._cars.conditions(j)
            if out is None:
                out = {k: np.zeros(self.num_envs, dtype=np.int64 if k == "gust_seed"
                                   else np.float64) for k in c}
            for k, v in c.items():
                out[k][j] = v
        return out

    def step(self, actions):
        if not self._started:
            raise ResetNeeded("MVMRaceVectorEnv: call reset() before step()")
        cars = self._cars
        shape = (self.num_envs, 2)
        if type(actions) is np.ndarray and actions.shape == shape and actions.dtype.kind == "f":
            cars.A[:] = actions           # fast path: float32 -> float64 in place
        else:
            cars.A[:] = action_array(actions, shape, "actions")
        resetting = self.prev_done
        any_reset = bool(resetting.any())
        if any_reset:
            cars.A[resetting] = -1.0      # ignored (next-step autoreset): 0 V, no brake
        cars.step(batch=True)
        self.steps += 1
        reward = cars.reward.copy()
        terminated = cars.term.copy()
        truncated = self.steps >= self.max_episode_steps
        done = terminated | truncated
        R = cars.R
        info = {"V": R[:, R_V].copy(), "M_brake": R[:, R_M].copy(), "t": R[:, R_T].copy(),
                "x": R[:, R_X].copy(), "v": R[:, R_VS].copy(), "E_batt": R[:, R_E].copy(),
                "battery_cut": R[:, R_CUT] > 0.5,
                "rewards": {name: R[:, R_PARTS + i].copy() for i, name in enumerate(REWARD_PARTS)}}
        mask = np.ones(self.num_envs, dtype=np.bool_)
        for key in ("V", "M_brake", "t", "x", "v", "E_batt", "battery_cut"):
            info["_" + key] = mask
        info["_rewards"] = mask
        circuit = cars.circuit
        if circuit:
            info.update(self._lap_arrays())
            info["stop_due"] = R[:, R_DUE] > 0.5
            info["wind_head"], info["wind_cross"] = R[:, R_W_HEAD].copy(), R[:, R_W_CROSS].copy()
            for key in ("lap", "s_lap", "stop_due", "wind_head", "wind_cross"):
                info["_" + key] = mask
        ended = done & ~resetting
        if ended.any():
            info["race"] = self._race_arrays(np.flatnonzero(ended))
            info["_race"] = ended
        if any_reset:
            idx = np.flatnonzero(resetting)
            for j in idx:
                cars.reset_row(j, self._rngs[j])
                for key in ("V", "M_brake", "t", "x", "v", "E_batt"):
                    info[key][j] = 0.0
                info["battery_cut"][j] = False
                if circuit:
                    lap = cars._lap_info(j)
                    info["lap"][j], info["s_lap"][j] = lap["lap"], lap["s_lap"]
                    info["stop_due"][j] = cars.R[j, R_DUE] > 0.5
                    info["wind_head"][j] = info["wind_cross"][j] = 0.0
            info["_rewards"] = ~resetting
            for name in REWARD_PARTS:
                info["rewards"][name][idx] = 0.0
            reward[idx] = 0.0
            terminated[idx] = False
            truncated[idx] = False
            self.steps[idx] = 0
            if self._setup.ranges:
                info["car"] = {name: np.zeros(self.num_envs) for name, _, _ in self._setup.ranges}
                for j in idx:
                    for name, value in self._cars.randomized(j).items():
                        info["car"][name][j] = value
                info["_car"] = resetting.copy()
            if circuit:
                info["conditions"] = self._conditions_arrays(idx)
                info["_conditions"] = resetting.copy()
        self.prev_done = terminated | truncated
        return cars.obs.copy(), reward, terminated, truncated, info

    def _race_arrays(self, idx) -> dict:
        n = self.num_envs
        out = {"finished": np.zeros(n, dtype=np.bool_), "time": np.zeros(n),
               "distance": np.zeros(n), "energy_Wh": np.zeros(n), "m_per_Wh": np.zeros(n),
               "format": np.full(n, None, dtype=object),
               "dnf_reason": np.full(n, None, dtype=object)}
        if self._cars.circuit:
            out["laps"] = np.zeros(n, dtype=np.int64)
            out["stops"] = np.zeros(n, dtype=np.int64)
        for j in idx:
            for k, v in self._cars.race(j).items():
                out[k][j] = v
        return out

    def render(self):
        if self.render_mode is None:
            return None
        if self._renderers is None:
            self._renderers = [make_renderer(self.render_mode, self._setup)
                               for _ in range(self.num_envs)]
        return tuple(r.render(self._cars.readout(j)) for j, r in enumerate(self._renderers))

    def close_extras(self, **kwargs):
        if self._renderers is not None:
            for r in self._renderers:
                r.close()
            self._renderers = None

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_renderers"] = None
        return state

