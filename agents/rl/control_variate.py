"""Training under random conditions with the base driver's return as a control variate.

On a circuit the day's conditions move a race's energy by several per cent (wind, grip,
mass, EMF: docs/circuit_metrics.md), while a strategy worth learning changes it by tenths
of a per cent. An ARS update compares antithetic perturbations by their episode returns;
drawn on different conditions those differences are noise. So a training episode here is
drawn from a pool of ``pool`` condition seeds, and at its end the wrapper subtracts the
return the base driver (the residual's baseline, or any named baseline) gets on that same
seed: the same car, wind and gusts, since a reset with a seed fixes all three
(``mvm_env.conditions``). The subtracted term depends only on the seed, so for every
policy E[G - G_base] = E[G] - E[G_base]: the objective and its optimum are unchanged,
only the variance falls (common random numbers). Each seed's base return is computed
once, on a private copy of the env, and kept.

In a hyperparameter file, after the residual wrapper (wrappers apply in list order)::

    env_wrapper:
      - agents.rl.residual.ResidualWrapper: {base: strong, scale: [0.2, 0.2]}
      - agents.rl.control_variate.PairedConditions: {pool: 16}

with ``env_kwargs: {config: {randomize: true}}`` (or train.py --randomize). The pool's
seeds are ``first_seed .. first_seed + pool - 1``; the held-out evaluation seeds
(agents.evaluation.heldout) lie elsewhere. Evaluation uses the env's own reward: wrap only
training envs in this, or read ``info["paired"]`` for the raw return.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from agents.rl.residual import ResidualWrapper, base_policy, residual_spec
from mvm_env.env import MVMRaceEnv

__all__ = ["PairedConditions"]


class PairedConditions(gym.Wrapper):
    """Draw each episode's conditions from a seed pool; subtract the base's return at the end.

    pool: number of condition seeds; first_seed: the first of them; base: None for the
    residual wrapper's base (the env must be wrapped in ``ResidualWrapper``), else a
    baseline name (``agents.baselines``), tuned on the nominal car.
    """

    def __init__(self, env, pool: int = 16, first_seed: int = 0, base: str | None = None):
        super().__init__(env)
        if not isinstance(pool, int) or isinstance(pool, bool) or not 1 <= pool <= 100_000:
            raise ValueError(f"PairedConditions: pool = {pool!r}: must be an integer in "
                             "[1, 100000]")
        if not isinstance(first_seed, int) or first_seed < 0:
            raise ValueError(f"PairedConditions: first_seed = {first_seed!r}: must be an "
                             "integer >= 0")
        self.pool, self.first_seed = pool, first_seed
        self._base_name = base
        self._rng = np.random.default_rng(first_seed)
        self._base_return: dict[int, float] = {}
        self._shadow = None              # (env, base policy) that score the base, built once
        self._seed = None
        self._G = 0.0

    def _base_policy(self):
        if self._base_name is None:
            env = self.env
            while isinstance(env, gym.Wrapper) and not isinstance(env, ResidualWrapper):
                env = env.env
            if not isinstance(env, ResidualWrapper):
                raise ValueError("PairedConditions: base = None needs a ResidualWrapper inside "
                                 "it (list it after agents.rl.residual.ResidualWrapper) or a "
                                 "base name")
            spec = env.residual_kwargs
        else:
            spec = residual_spec(self._base_name, 0.2, self._config()["format"], self._config())
        return base_policy(spec, self._config()["format"], self._config())

    def _config(self) -> dict:
        return dict(self.env.unwrapped.config)

    def base_return(self, seed: int) -> float:
        """The base driver's episode return on condition seed ``seed`` (computed once)."""
        if seed not in self._base_return:
            if self._shadow is None:
                self._shadow = MVMRaceEnv(self._config()), self._base_policy()
            env, policy = self._shadow
            obs, _ = env.reset(seed=seed)
            policy.reset()
            G, done = 0.0, False
            while not done:
                obs, r, term, trunc, _ = env.step(policy(obs))
                G += float(r)
                done = term or trunc
            self._base_return[seed] = G
        return self._base_return[seed]

    def reset(self, *, seed=None, options=None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self._seed = self.first_seed + int(self._rng.integers(self.pool))
        self._G = 0.0
        return self.env.reset(seed=self._seed, options=options)

    def close(self):
        if self._shadow is not None:
            self._shadow[0].close()
        super().close()

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._G += float(reward)
        if terminated or truncated:
            G_base = self.base_return(self._seed)
            reward = float(reward) - G_base
            info = dict(info, paired={"seed": self._seed, "return": self._G,
                                      "base_return": G_base})
        return obs, reward, terminated, truncated, info
