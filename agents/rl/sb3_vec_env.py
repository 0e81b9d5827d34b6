"""A Stable-Baselines3 VecEnv over the mvm_env batch kernel (SB3 cannot take a Gymnasium VectorEnv).

    >>> from agents.rl.sb3_vec_env import make_sb3_vec_env
    >>> venv = make_sb3_vec_env("mvm_env/Eco-v3", n_envs=64, seed=0)   # -> VecMonitor(...)
    >>> model = PPO("MlpPolicy", venv)

Same cars, rewards and episode ends as ``MVMRaceEnv``: an adapter over the public N-car core
``mvm_env.fleet`` (``Cars``, ``resolve_config``, ``reset_config``, ...), with SB3's
conventions, exactly as ``DummyVecEnv`` of ``gym.make(id)`` envs produces them: immediate
autoreset (the returned obs of a done env is already its reset obs), the last obs of the
episode in ``info["terminal_observation"]``, ``info["TimeLimit.truncated"] = truncated and
not terminated`` on every step, rewards float32, per-env seeds ``seed + i`` set by ``seed()``
and used once at the next ``reset()``. Episode statistics (``info["episode"]``) come from
wrapping in SB3's ``VecMonitor``, as ``make_sb3_vec_env`` does.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from stable_baselines3.common.vec_env import VecEnv, VecMonitor

from mvm_env import ENV_IDS
from mvm_env.fleet import (Cars, action_array, kernel_for, make_renderer, reset_config,
                           resolve_config)

__all__ = ["MVMRaceSB3VecEnv", "make_sb3_vec_env"]


def _format_of(env_id: str) -> str:
    key = env_id.split(":", 1)[-1]
    if key not in ENV_IDS:
        raise ValueError(f"env_id = {env_id!r}: unknown (valid: {', '.join(ENV_IDS)})")
    return ENV_IDS[key]


class MVMRaceSB3VecEnv(VecEnv):
    """n_envs cars in one batch kernel behind SB3's VecEnv API.

    Args:
        n_envs: number of cars.
        config: as for MVMRaceEnv (a dict of ``mvm_env.config.EnvConfig`` keys, or one).
        race_format: default format when config has no "format".
        max_episode_steps: truncation step count (default: as the registered ids, time limit /
            control_dt + 10; the race's own limit terminates first).
        render_mode: "rgb_array" or None.
        parallel: True / False / "auto" (numba prange kernel for n_envs >= 64).
    """

    def __init__(self, n_envs: int = 1, config: dict | None = None, *,
                 race_format: str | None = None, max_episode_steps: int | None = None,
                 render_mode: str | None = None, parallel="auto"):
        if isinstance(n_envs, bool) or not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
            raise ValueError(f"n_envs = {n_envs!r}: must be an integer >= 1")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode = {render_mode!r}: allowed are 'rgb_array' or None")
        self.render_mode = render_mode
        self._setup = resolve_config(config, race_format)
        self.max_episode_steps = (self._setup.max_episode_steps if max_episode_steps is None
                                  else int(max_episode_steps))
        self.kernel = kernel_for(parallel, int(n_envs))
        self._cars = Cars(int(n_envs), self._setup, kernel=self.kernel)
        task = self._setup.task
        obs_space = spaces.Box(task.obs_low, task.obs_high, dtype=np.float32)
        act_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        super().__init__(int(n_envs), obs_space, act_space)
        self.metadata = {"render_modes": ["rgb_array"] if render_mode else [],
                         "render_fps": 1.0 / self._setup.control_dt}
        self._rngs: list[np.random.Generator | None] = [None] * self.num_envs
        self.steps = np.zeros(self.num_envs, dtype=np.int64)
        self._actions = None
        self._renderers = None

    @property
    def config(self) -> dict:
        return self._setup.config.to_dict()

    # --- SB3 VecEnv API --------------------------------------------------------------------
    def reset(self):
        for j in range(self.num_envs):
            reset_config(self, self._options[j])   # applies to all cars: they share one batch
        for j in range(self.num_envs):
            s = self._seeds[j]
            if s is not None or self._rngs[j] is None:
                self._rngs[j], _ = seeding.np_random(s)
            self._cars.reset_row(j, self._rngs[j])
            self.reset_infos[j] = self._cars.reset_info(j)
        self.steps[:] = 0
        self._reset_seeds()
        self._reset_options()
        return self._cars.obs.copy()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        cars = self._cars
        cars.A[:] = action_array(self._actions, (self.num_envs, 2), "actions")
        cars.step(batch=True)
        self.steps += 1
        rewards = cars.reward.astype(np.float32)
        terminated = cars.term
        truncated = self.steps >= self.max_episode_steps
        dones = terminated | truncated
        infos = []
        obs = cars.obs.copy()
        for j in range(self.num_envs):
            info = cars.info(j)
            if terminated[j]:
                info["race"] = cars.race(j)
            info["TimeLimit.truncated"] = bool(truncated[j] and not terminated[j])
            if dones[j]:
                info["terminal_observation"] = obs[j].copy()
                cars.reset_row(j, self._rngs[j])
                self.reset_infos[j] = cars.reset_info(j)
                obs[j] = cars.obs[j]
                self.steps[j] = 0
            infos.append(info)
        return obs, rewards, dones.copy(), infos

    def close(self) -> None:
        if self._renderers is not None:
            for r in self._renderers:
                r.close()
            self._renderers = None

    def get_images(self) -> Sequence[np.ndarray | None]:
        if self.render_mode != "rgb_array":
            return [None] * self.num_envs
        if self._renderers is None:
            self._renderers = [make_renderer("rgb_array", self._setup)
                               for _ in range(self.num_envs)]
        return [r.render(self._cars.readout(j)) for j, r in enumerate(self._renderers)]

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        """Attributes are those of this adapter (all cars share one config)."""
        return [getattr(self, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs):
        return [getattr(self, method_name)(*method_args, **method_kwargs)
                for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_renderers"] = None
        return state


def make_sb3_vec_env(env_id: str = "mvm_env/Sprint-v3", n_envs: int = 8, *,
                     config: dict | None = None, seed: int | None = None,
                     monitor: bool = True, **kwargs) -> VecEnv:
    """An SB3 VecEnv of n_envs cars of a registered id, seeded (seed + i), in a VecMonitor."""
    venv = MVMRaceSB3VecEnv(n_envs, config, race_format=_format_of(env_id), **kwargs)
    if seed is not None:
        venv.seed(seed)
    return VecMonitor(venv) if monitor else venv
