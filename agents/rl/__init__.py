"""Reinforcement learning on the env: residual and control-variate wrappers, the SB3 VecEnv
adapter, the experiment runner on RL Zoo hyperparameter files, and the Zoo callbacks."""
