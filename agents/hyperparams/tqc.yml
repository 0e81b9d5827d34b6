# TQC (sb3-contrib, optional: pip install sb3-contrib) per env id (RL Baselines3 Zoo format).
default: &tqc_default
  n_envs: 4
  n_timesteps: !!float 1e5
  policy: MlpPolicy
  initial_action: [0.8, -1.0]   # brisk, brake off (agents.sb3_factory.set_initial_action)
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  learning_rate: !!float 1e-3
  buffer_size: 300000
  batch_size: 256
  learning_starts: 2000
  gamma: 0.999
  tau: 0.01
  train_freq: 1
  gradient_steps: 1
  top_quantiles_to_drop_per_net: 2
  policy_kwargs: "dict(net_arch=[64, 64], n_critics=2)"

mvm_env/Sprint-v2:
  <<: *tqc_default
