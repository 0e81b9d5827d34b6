"""One policy interface for baselines, replayed optima and trained SB3 models.

A ``Policy`` maps normalised observations to actions in [-1, 1]^2::

    a = policy(obs)        # obs (obs_dim,) -> a (2,);  obs (n, obs_dim) -> a (n, 2)
    policy.reset()         # before a new episode (stateful policies only do something)
    policy.name            # for tables and plot legends

``evaluate.py``, ``agents.evaluation.scores``, the vector env rollouts and the baseline tuners all
take any object of this shape. Controllers that need physical quantities decode the
observation with the env's own scales (``mvm_env.env.obs_scales``) through ``ObsDecoder``.
Per-row parameters: a baseline whose parameters are arrays of shape (n,) acts with row j's
parameters on row j of a batch, which is how candidates are tuned n at a time.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from mvm_env.actions import brake_to_action, volts_to_action
from mvm_env.env import resolve_config

__all__ = ["ACTION_DIM", "BasePolicy", "ConstantPolicy", "FunctionPolicy", "ObsDecoder", "Policy",
           "SB3Policy", "SchedulePolicy", "brake_to_action", "volts_to_action"]

ACTION_DIM = 2


@runtime_checkable
class Policy(Protocol):
    """obs (obs_dim,) or (n, obs_dim) -> action (2,) or (n, 2) in [-1, 1]."""

    name: str

    def __call__(self, obs: np.ndarray) -> np.ndarray: ...

    def reset(self) -> None: ...


class BasePolicy:
    """Shape handling for subclasses, which implement ``act(obs2d) -> (n, 2)``."""

    name = "policy"

    def __call__(self, obs):
        obs = np.asarray(obs, dtype=np.float32)
        if obs.ndim == 1:
            return self.act(obs[None, :])[0]
        if obs.ndim != 2:
            raise ValueError(f"obs: shape {obs.shape}; a policy takes (obs_dim,) or "
                             "(n, obs_dim)")
        return self.act(obs)

    def act(self, obs: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def reset(self) -> None:
        pass

    def __repr__(self):
        return f"<{type(self).__name__} {self.name!r}>"


class ObsDecoder:
    """Physical quantities from normalised observations, with the env's scales.

    ``decoder(obs2d)`` -> {name: array (n,)} in OBS_UNITS (v [m/s], x [m], t [s], I [A] ...);
    the circuit formats add CIRCUIT_OBS_NAMES' lap, s_lap, ..., grade_<d>m, kappa_<d>m.
    ``decoder.course``: the circuit (track, laps, stop_zone), None on the straight.
    """

    def __init__(self, config: dict | None = None, params=None):
        self.config = dict(config or {})
        if params is not None:
            self.config["car"] = params
        setup = resolve_config(self.config)
        self.scales = setup.task.scales.copy()
        self.names = tuple(setup.task.names)   # OBS_NAMES; CIRCUIT_OBS_NAMES on a circuit
        self.index = {n: i for i, n in enumerate(self.names)}
        self.task = setup.task
        self.params = setup.params
        self.format = setup.format_name
        self.control_dt = setup.control_dt
        self.course = setup.task.course

    def __call__(self, obs) -> dict:
        obs = np.atleast_2d(np.asarray(obs, dtype=np.float64))
        phys = obs * self.scales
        return {n: phys[:, i] for i, n in enumerate(self.names)}


class FunctionPolicy(BasePolicy):
    """Wrap a plain function obs2d -> (n, 2) (tests, quick experiments)."""

    def __init__(self, fn, name="function"):
        self.fn = fn
        self.name = name

    def act(self, obs):
        return np.clip(np.asarray(self.fn(obs), dtype=np.float32).reshape(len(obs), 2), -1, 1)


class ConstantPolicy(BasePolicy):
    """The same action always; (u_voltage, u_brake) may be arrays of shape (n,)."""

    def __init__(self, u_voltage=1.0, u_brake=-1.0, name="constant"):
        self.u_voltage = np.asarray(u_voltage, dtype=np.float64)
        self.u_brake = np.asarray(u_brake, dtype=np.float64)
        self.name = name

    def act(self, obs):
        n = len(obs)
        a = np.empty((n, 2), dtype=np.float32)
        a[:, 0] = np.broadcast_to(self.u_voltage, (n,))
        a[:, 1] = np.broadcast_to(self.u_brake, (n,))
        return np.clip(a, -1.0, 1.0)


class SchedulePolicy(BasePolicy):
    """Open-loop schedule (e.g. the reference optimum) replayed by the observation's clock.

    V [V] and M_brake [N*m] hold one value per control period of ``control_dt``; the period
    index is round(t / control_dt) with t decoded from the observation (elapsed time), so
    the replay needs no state and works on batches. After the schedule: its last value.
    """

    def __init__(self, V, M_brake, control_dt, decoder: ObsDecoder, name="schedule"):
        self.V = np.asarray(V, dtype=np.float64)
        self.M = np.asarray(M_brake, dtype=np.float64)
        if self.V.shape != self.M.shape or self.V.ndim != 1 or len(self.V) == 0:
            raise ValueError(f"schedule: V has shape {self.V.shape}, M_brake {self.M.shape}; "
                             "both must be 1-D, equal and non-empty")
        self.control_dt = float(control_dt)
        if abs(self.control_dt - decoder.control_dt) > 1e-12:
            raise ValueError(f"schedule control_dt = {control_dt} s but the env's control_dt "
                             f"is {decoder.control_dt} s: they must be equal")
        self.decoder = decoder
        car = decoder.params
        self._a0 = volts_to_action(self.V, car.battery.V_batt)
        self._a1 = brake_to_action(self.M, car.brakes.M_brake_max)
        self.name = name

    def act(self, obs):
        t = self.decoder(obs)["t"]
        k = np.clip(np.rint(t / self.control_dt).astype(int), 0, len(self.V) - 1)
        return np.stack([self._a0[k], self._a1[k]], axis=1).astype(np.float32)


class SB3Policy(BasePolicy):
    """A Stable-Baselines3 model (+ optional VecNormalize statistics) as a Policy.

    Observations are normalised with the saved VecNormalize running mean / variance (never
    updated here) before ``model.predict(deterministic=True)``.
    """

    def __init__(self, model, obs_rms=None, clip_obs=10.0, epsilon=1e-8, name=None):
        self.model = model
        self.obs_rms = obs_rms
        self.clip_obs = clip_obs
        self.epsilon = epsilon
        self.name = name or type(model).__name__.lower()

    @classmethod
    def from_vecnormalize(cls, model, vecnorm, name=None):
        if vecnorm is None or not getattr(vecnorm, "norm_obs", False):
            return cls(model, None, name=name)
        return cls(model, vecnorm.obs_rms, vecnorm.clip_obs, vecnorm.epsilon, name=name)

    def normalize(self, obs):
        if self.obs_rms is None:
            return obs
        z = (obs - self.obs_rms.mean) / np.sqrt(self.obs_rms.var + self.epsilon)
        return np.clip(z, -self.clip_obs, self.clip_obs).astype(np.float32)

    def act(self, obs):
        a, _ = self.model.predict(self.normalize(obs), deterministic=True)
        return np.clip(np.asarray(a, dtype=np.float32).reshape(len(obs), ACTION_DIM), -1, 1)
