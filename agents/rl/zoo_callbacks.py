"""Stable-Baselines3 callbacks that RL Baselines3 Zoo files name under ``callback:``.

    callback:
      - agents.rl.zoo_callbacks.InitialAction: {action: [0.8, -1.0]}

The Zoo passes every other key of a hyperparameter file to the algorithm, so what is not an
algorithm argument (the starting action, stop-when-finished) has to be a callback or an
``env_wrapper`` (residual RL: ``agents.rl.residual.ResidualWrapper``). The Zoo instantiates
callbacks at train time, and for every trial of ``-optimize``; ``agents.rl.experiment``
(python train.py) reads the same key.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from agents.rl.residual import ResidualWrapper


def set_initial_action(model, action, exact: bool = False, log_std=None) -> None:
    """Start the deterministic policy at ``action`` (in [-1, 1]^2) by the output layer's bias.

    A fresh network outputs ~0 for every observation: half voltage. Starting at e.g.
    (0.8, -1) -- brisk, the brake well below its 0 threshold, so exploration noise does not
    brake -- is a prior, not a solution: the policy still learns everything else.
    exact: also zero the output layer's weights, so the policy starts at ``action`` for every
    observation (residual runs: the car then drives exactly the base driver). log_std: SAC /
    TQC only, the starting log standard deviation of the (pre-tanh) exploration noise for
    every observation (SB3 starts at ~0, i.e. std 1; PPO has log_std_init instead).
    PPO / A2C, SAC / TQC / TD3 and ARS (sb3-contrib) policies.
    """
    import torch

    a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    pol = model.policy
    with torch.no_grad():
        net = getattr(pol, "action_net", None)
        if isinstance(net, torch.nn.Sequential):           # ARS: Linear (+ Tanh if squashed)
            layer = [m for m in net if isinstance(m, torch.nn.Linear)][-1]
            if layer.bias is None:
                raise ValueError("initial_action: ARS policy without bias "
                                 "(policy_kwargs: dict(with_bias=True))")
            squashed = getattr(pol, "squash_output", False)
            out = np.arctanh(np.clip(a, -0.95, 0.95)) if squashed else a
            layer.weight.mul_(0.0 if exact else 0.1)
            layer.bias.copy_(torch.as_tensor(out, dtype=torch.float32))
            # ARS keeps its own flat copy of the parameters and perturbs that one
            model.weights = torch.nn.utils.parameters_to_vector(pol.parameters()).detach()
        elif net is not None:                               # PPO / A2C: Gaussian mean, clipped
            net.bias.copy_(torch.as_tensor(a, dtype=torch.float32))
            if exact:
                net.weight.zero_()
        elif hasattr(pol, "actor") and hasattr(pol.actor, "mu"):   # SAC / TQC / TD3
            mu = pol.actor.mu
            layer = ([m for m in mu if isinstance(m, torch.nn.Linear)][-1]
                     if isinstance(mu, torch.nn.Sequential) else mu)   # TD3: an MLP + tanh
            squashed = np.arctanh(np.clip(a, -0.95, 0.95))   # the output is tanh(mu)
            layer.weight.mul_(0.0 if exact else 0.1)   # PyTorch's default init is not small
            layer.bias.copy_(torch.as_tensor(squashed, dtype=torch.float32))
            if log_std is not None and hasattr(pol.actor, "log_std"):
                pol.actor.log_std.weight.zero_()
                pol.actor.log_std.bias.fill_(float(log_std))
            if hasattr(pol, "actor_target"):
                pol.actor_target.load_state_dict(pol.actor.state_dict())
        else:
            raise ValueError(f"initial_action: unsupported policy {type(pol).__name__}")


class InitialAction(BaseCallback):
    """``set_initial_action`` when training starts from step 0.

    A callback rather than a policy argument because the Zoo's -optimize replaces the whole
    policy_kwargs, and a continued run (Zoo ``-i``, ``train.py --resume``) must keep what it
    learned: from a non-zero step count this does nothing.
    """

    def __init__(self, action, exact: bool = False, log_std=None, verbose: int = 0):
        super().__init__(verbose)
        self.action, self.exact, self.log_std = action, exact, log_std

    def _on_training_start(self) -> None:
        if self.model.num_timesteps == 0:
            set_initial_action(self.model, self.action, exact=self.exact, log_std=self.log_std)

    def _on_step(self) -> bool:
        return True


class StopWhenFinished(BaseCallback):
    """Every ``eval_freq`` env steps, ``n_episodes`` deterministic races; stop once all finish.

    The races are on a fresh env of the training env's id and config (and its residual base,
    if any), observations normalised with the training VecNormalize statistics, rewards raw.
    Each evaluation is one JSON line in ``log`` (if given): timesteps, finished, episodes,
    mean return, the returns and the first episode's ``info["race"]``.
    stop: False only records (no early stop). at_start: also evaluate the untrained policy
    (recorded, never a reason to stop: it shows what training added).
    """

    def __init__(self, eval_freq: int = 50_000, n_episodes: int = 5, log=None,
                 stop: bool = True, at_start: bool = False, seed: int = 0, verbose: int = 1):
        super().__init__(verbose)
        self.eval_freq, self.n_episodes = int(eval_freq), int(n_episodes)
        self.log, self.stop, self.at_start, self.seed = log, stop, at_start, seed
        self._next = self.eval_freq
        self._env = None

    def _make_env(self):
        import gymnasium as gym

        base = self.training_env.get_attr("unwrapped", [0])[0]
        env = gym.make(base.spec.id, **base.spec.kwargs)
        try:
            kw = self.training_env.get_attr("residual_kwargs", [0])[0]
        except AttributeError:
            kw = None
        return ResidualWrapper(env, **kw) if kw else env

    def evaluate(self) -> dict:
        if self._env is None:
            self._env = self._make_env()
        vn = self.model.get_vec_normalize_env()
        returns, finished, race = [], [], None
        for i in range(self.n_episodes):
            obs, _ = self._env.reset(seed=self.seed + i)
            total, done, info = 0.0, False, {}
            while not done:
                o = vn.normalize_obs(obs[None]) if vn is not None else obs[None]
                a, _ = self.model.predict(o, deterministic=True)
                obs, r, term, trunc, info = self._env.step(a[0])
                total += float(r)
                done = term or trunc
            returns.append(total)
            finished.append(bool(info.get("race", {}).get("finished", False)))
            race = race or info.get("race")
        return {"timesteps": int(self.num_timesteps), "finished": int(sum(finished)),
                "episodes": self.n_episodes, "return": float(np.mean(returns)),
                "returns": returns, "race": race}

    def _record(self) -> dict:
        res = self.evaluate()
        self.logger.record("eval/finished", res["finished"] / res["episodes"])
        if self.log:
            with open(Path(self.log), "a") as fh:
                fh.write(json.dumps(res) + "\n")
        if self.verbose:
            print(f"StopWhenFinished: {res['timesteps']} steps, {res['finished']}/"
                  f"{res['episodes']} finished, return {res['return']:.5f}", flush=True)
        return res

    def _on_training_start(self) -> None:
        self._next = self.num_timesteps + self.eval_freq
        if self.at_start:
            self._record()

    def _on_step(self) -> bool:
        if self.num_timesteps < self._next:
            return True
        self._next += self.eval_freq
        res = self._record()
        return not (self.stop and res["finished"] == res["episodes"])

    def _on_training_end(self) -> None:
        if self._env is not None:
            self._env.close()
            self._env = None
