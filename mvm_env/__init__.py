"""mvm-env: the University of Debrecen electric prototype race car as a Gymnasium environment."""

from .params import CarParams, ParameterError
from .simulate import PhysicsError, Telemetry, simulate

__all__ = ["CarParams", "ParameterError", "PhysicsError", "Telemetry", "simulate", "ENV_IDS",
           "make", "register_envs"]
__version__ = "0.1.0"

#: Registered ids -> race format; max_episode_steps = time limit / 0.1 s + 10 (never pre-empts
#: the race's own time limit, which terminates).
ENV_IDS = {
    "mvm_env/Sprint-v1": ("Sprint", 610),
    "mvm_env/TimeTrial-v1": ("TimeTrial", 610),
    "mvm_env/EnergyBudget-v1": ("EnergyBudget", 1210),
    "mvm_env/Eco-v1": ("Eco", 1450),
}


def register_envs() -> None:
    """Register the ids with gymnasium (idempotent; runs on ``import mvm_env``).

    Only gymnasium is imported here: no torch, no Stable-Baselines3.
    """
    import gymnasium

    for env_id, (fmt, max_steps) in ENV_IDS.items():
        if env_id in gymnasium.registry:
            continue
        gymnasium.register(
            id=env_id,
            entry_point="mvm_env.env:MVMRaceEnv",
            vector_entry_point="mvm_env.vector:MVMRaceVectorEnv",
            max_episode_steps=max_steps,
            kwargs={"race_format": fmt},
        )


def make(env_id: str, config: dict | None = None, **kwargs):
    """``gym.make(env_id, config=config, **kwargs)`` with max_episode_steps fitted to the config.

    The registered max_episode_steps fit the default control_dt (0.1 s); a config with a
    smaller control_dt or a longer time limit needs more steps: this sets time limit /
    control_dt + 10 unless max_episode_steps is given.
    """
    import gymnasium

    from .env import resolve_config

    if "max_episode_steps" not in kwargs:
        key = env_id.split(":", 1)[-1]
        fmt = ENV_IDS[key][0] if key in ENV_IDS else None
        kwargs["max_episode_steps"] = resolve_config(config, fmt).max_episode_steps
    kwargs.setdefault("truncation_steps", kwargs["max_episode_steps"])
    if config is not None:
        kwargs["config"] = config
    return gymnasium.make(env_id, **kwargs)


register_envs()
