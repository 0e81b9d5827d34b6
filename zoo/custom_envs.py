"""Registers the mvm_env ids in every RL Baselines3 Zoo process: ``PYTHONPATH=zoo``.

rl_zoo3.import_envs does ``try: import custom_envs``, so with this folder on PYTHONPATH the
ids exist in the processes that ``--gym-packages mvm_env`` does not reach: rl_zoo3.record_video
(which has no --gym-packages), and the AsyncEval workers of ARS with n_envs > 1. Not part of
the wheel: a top-level module of this generic name must not be installed.
"""

import mvm_env  # noqa: F401  (registers the ids)
