# PPO hyperparameters per env id (RL Baselines3 Zoo format; agents.sb3_factory reads them).
#
# Residual RL (agents.residual): the agent learns a correction of at most 0.2 action units
# of voltage (5 V) and 0.02 of brake (5.5 N m) on top of the format's strong tuned baseline.
# It starts at no voltage correction and the brake correction at -1, i.e. clipped away: the
# car drives exactly the base, and output noise below 1 brakes nothing (a 0.2 N m drag costs
# more than the whole gap to the optimum: benchmarks/rl_sensitivity.py). Exploration noise
# std 0.01 (log_std_init -4.6; 0.05 V): noise costs in proportion to its size, since the
# optimum drives at full voltage, on the bound, most of the race. Plain RL --
# `--hyperparams residual=None initial_action=[1.0,-1.0] 'policy_kwargs=...'` -- never beat
# constant voltage (README, "What was tried").
default: &ppo_default
  n_envs: 16
  n_timesteps: !!float 2e5
  policy: MlpPolicy
  residual: strong
  residual_scale: [0.2, 0.02]
  initial_action: [0.0, -1.0]   # the car drives the base exactly (see above)
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  n_steps: 128
  batch_size: 512
  n_epochs: 10
  gamma: 0.999
  gae_lambda: 0.9
  learning_rate: !!float 1e-4
  ent_coef: 0.0
  clip_range: 0.2
  max_grad_norm: 0.5
  policy_kwargs: "dict(log_std_init=-4.6, net_arch=dict(pi=[64, 64], vf=[64, 64]))"

mvm_env/Sprint-v2:
  <<: *ppo_default

mvm_env/TimeTrial-v2:
  <<: *ppo_default
  n_timesteps: !!float 3e5
  n_steps: 256

mvm_env/EnergyBudget-v2:
  <<: *ppo_default
  n_timesteps: !!float 3e5
  n_steps: 256
  gamma: 0.9995

mvm_env/Eco-v2:
  <<: *ppo_default
  n_timesteps: !!float 3e5
  n_steps: 256
  gamma: 0.9995
