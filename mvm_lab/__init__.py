"""Agents for mvm_env: baselines, reference optimum, Stable-Baselines3 tooling.

Nothing heavy is imported here: ``import mvm_lab`` needs neither torch nor Stable-Baselines3.
Modules that need them (``mvm_lab.sb3_vec_env``) import them themselves; the SB3 VecEnv adapter
is also reachable lazily as ``mvm_lab.MVMRaceSB3VecEnv``.
"""

__all__ = ["MVMRaceSB3VecEnv", "make_sb3_vec_env"]


def __getattr__(name):
    if name in ("MVMRaceSB3VecEnv", "make_sb3_vec_env"):
        from . import sb3_vec_env
        return getattr(sb3_vec_env, name)
    raise AttributeError(f"module 'mvm_lab' has no attribute {name!r}")
