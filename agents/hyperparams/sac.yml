# SAC hyperparameters per env id (RL Baselines3 Zoo format).
# One gradient step per vector step of n_envs transitions keeps the CPU cost per
# transition down (the simulator is cheap, the update is not).
default: &sac_default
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
  ent_coef: auto_0.001   # initial 1e-3: the entropy bonus of auto_1.0 outweighs rewards of ~1e-3 per step and pays for not finishing
  policy_kwargs: "dict(net_arch=[64, 64])"

mvm_env/Sprint-v0:
  <<: *sac_default

mvm_env/TimeTrial-v0:
  <<: *sac_default
  n_timesteps: !!float 2e5

mvm_env/EnergyBudget-v0:
  <<: *sac_default
  initial_action: [-0.2, -1.0]
  n_timesteps: !!float 3e5

mvm_env/Eco-v0:
  <<: *sac_default
  initial_action: [-0.2, -1.0]
  n_timesteps: !!float 3e5
