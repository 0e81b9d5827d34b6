"""Residual RL: the agent learns a bounded correction to a tuned baseline driver.

    env action = clip(base(obs) + scale * agent action, -1, 1)

The races are decided by very little: on Sprint the tuned traction launch is 0.106 s faster
than full voltage and 0.010 s slower than the reference optimum, which is below what a policy
learned from scratch resolves in 10^5-10^6 steps (docs/experiments/straight_formats.md).
Starting from the baseline and learning only the correction (residual policy learning, Silver
et al. 2018; Johannink et al. 2019) keeps the search where the good policies are. With the
agent's output at 0 the car drives exactly the baseline, so training starts from the
baseline's score.

In a hyperparameter file (RL Baselines3 Zoo and train.py alike) it is an ``env_wrapper``:
``agents.rl.residual.ResidualWrapper: {base: strong, scale: [0.2, 0.02]}``, base a baseline
name (``strong``, ``traction``, ``pulse_glide``, ``constant``, ``full``), scale one number
or [voltage, brake] in action units. train.py writes the base's family and its tuned
parameters into the run's config.yml, so a run folder drives the same car later even if
the baseline cache is re-tuned. ``ResidualPolicy`` is the same sum for evaluation.

The brake channel (v3 mapping: brake = max(a1, 0) M_max). The straight formats' bases hold
a1 = -1, so a brake correction below 1 never brakes there (braking never pays in them). The
circuit bases (``agents.drivers.circuit_baselines``: adaptive_cruise, launch_cruise, pulse_glide,
constant with a stop) return a1 = 0 when they do not brake: the same car, but any positive
brake correction brakes (into a corner, into the stop zone) and a negative one does
nothing. So the circuit entries of the hyperparameter files correct the voltage only
(scale [0.2, 0.0]); on the straight formats PPO's InitialAction bias -1 (x scale 0.02:
a1 = -0.02) starts it at no brake.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from agents.baselines import build, get_baseline
from agents.drivers.policy import BasePolicy, ConstantPolicy, ObsDecoder
from mvm_env.env import car_params


def scale_vector(scale) -> np.ndarray:
    s = np.asarray(scale, dtype=np.float64)
    if s.ndim > 1 or s.size not in (1, 2):
        s = np.full(2, np.nan)
    s = np.broadcast_to(s, (2,)).copy()
    if not np.all(np.isfinite(s)) or np.any(s < 0.0) or np.any(s > 2.0) or not s.any():
        raise ValueError(f"residual_scale = {scale!r}: must be one number or [voltage, brake] "
                         "in [0, 2] action units, not all 0 (0: no correction of that one)")
    return s


def residual_spec(name, scale, fmt, config=None) -> dict | None:
    """The config.yml entry of a residual run: base family, its parameters, scale."""
    if name in (None, False, "none", "None", "null"):
        return None

    try:
        base = get_baseline(str(name), fmt, config=config,
                            params=car_params((config or {}).get("car")))
    except ValueError as e:
        raise ValueError(f"residual: {e}") from None
    tuned = getattr(base, "tuned", None)
    return {"base": base.name, "params": dict(tuned["params"]) if tuned else {},
            "scale": [float(x) for x in scale_vector(scale)]}


def base_policy(spec: dict, fmt: str, config=None) -> BasePolicy:
    """The base driver of a residual spec (from its stored parameters, not the cache)."""
    name = spec["base"]
    if name in ("idle", "full"):
        return ConstantPolicy(1.0 if name == "full" else -1.0, -1.0, name=name)
    cfg = {k: v for k, v in dict(config or {}).items() if k != "format"}
    cfg["format"] = fmt
    return build(name, dict(spec["params"]), ObsDecoder(cfg))


def combine(base_action, residual_action, scale) -> np.ndarray:
    return np.clip(np.asarray(base_action, dtype=np.float64)
                   + np.asarray(scale) * np.clip(residual_action, -1.0, 1.0), -1.0, 1.0)


class ResidualWrapper(gym.Wrapper):
    """Gymnasium wrapper: the agent's action is a correction to a tuned baseline driver.

    As an RL Baselines3 Zoo ``env_wrapper`` (applied to every sub-env, under VecNormalize, so
    the base sees raw observations)::

        env_wrapper:
          - agents.rl.residual.ResidualWrapper: {base: strong, scale: [0.2, 0.02]}

    base: a baseline name (agents.baselines); it is built from the env's own config (format,
    car, distance overrides; randomisation aside: the base is tuned on the nominal car).
    params: the base family's tuned parameters; given (train.py pins them in the run's
    config.yml), base must be the family (``traction``, not ``strong``) and the cache is not
    read, so a run folder drives the same car after the cache is re-tuned.
    """

    def __init__(self, env, base: str = "strong", scale=0.2, params: dict | None = None):
        super().__init__(env)
        cfg = env_config(env)
        fmt = cfg["format"]
        if params is None:
            spec = residual_spec(base, scale, fmt, cfg)
            if spec is None:
                raise ValueError(f"ResidualWrapper: base = {base!r}: plain RL has no "
                                 "env_wrapper entry (drop it)")
        else:
            spec = {"base": str(base), "params": dict(params),
                    "scale": [float(x) for x in scale_vector(scale)]}
        self.residual_kwargs = spec      # what rebuilds this wrapper (evaluation, run folders)
        self.base = base_policy(spec, fmt, cfg)
        self.scale = np.asarray(spec["scale"])
        self._obs = None

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._obs = obs
        self.base.reset()
        return obs, info

    def step(self, action):
        if self._obs is None:
            raise RuntimeError("ResidualWrapper: reset() before step()")
        a = combine(self.base(self._obs), action, self.scale).astype(np.float32)
        obs, reward, terminated, truncated, info = self.env.step(a)
        self._obs = obs
        return obs, reward, terminated, truncated, info


def env_config(env) -> dict:
    """The env's config without randomisation (the base is tuned on the nominal car)."""
    cfg = dict(env.unwrapped.config)
    return {k: v for k, v in cfg.items() if k not in ("randomize", "randomize_ranges")}


class ResidualPolicy(BasePolicy):
    """base(obs) + scale * agent(obs), as the Policy interface (evaluate.py, rollouts)."""

    def __init__(self, base: BasePolicy, agent: BasePolicy, scale, name=None):
        self.base, self.agent = base, agent
        self.scale = scale_vector(scale)
        self.name = name or f"{agent.name}+{base.name}"

    def act(self, obs):
        return combine(self.base.act(obs), self.agent.act(obs), self.scale).astype(np.float32)

    def reset(self):
        self.base.reset()
        self.agent.reset()
