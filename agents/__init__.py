"""Agents for mvm_env: baselines, reference optimum, Stable-Baselines3 tooling.

Nothing heavy is imported here: ``import agents`` needs neither torch nor Stable-Baselines3.
Modules that need them (``agents.rl.sb3_vec_env``) import them themselves; the SB3 VecEnv adapter
is also reachable lazily as ``agents.MVMRaceSB3VecEnv``.
"""

__all__ = ["MVMRaceSB3VecEnv", "make_sb3_vec_env"]


def __getattr__(name):
    if name in ("MVMRaceSB3VecEnv", "make_sb3_vec_env"):
        from agents.rl import sb3_vec_env
        return getattr(sb3_vec_env, name)
    raise AttributeError(f"module 'agents' has no attribute {name!r}")
