# PPO hyperparameters per env id (RL Baselines3 Zoo format; agents.sb3_factory reads them).
# Episodes are long (Sprint ~175, TimeTrial 600, EnergyBudget 1200, Eco 1440 steps of 0.1 s)
# and the race result is paid at the end, hence gamma close to 1. Small exploration noise
# (log_std_init -2.5: std 0.08) and gae_lambda 0.9: with std 0.37 (log_std -1) the noise of
# ~175 actions swamps the effect of any one of them, and the evaluations fell from the
# initial prior (1.69 -> 1.63 on Sprint within 1e5 steps, 3 seeds); with std 0.08 they stay
# at the prior and improve (notes: agents.md). initial_action starts at full voltage, brake
# off (Sprint, TimeTrial) or a moderate voltage (Eco, EnergyBudget).
default: &ppo_default
  n_envs: 8
  n_timesteps: !!float 2e5
  policy: MlpPolicy
  initial_action: [1.0, -1.0]   # full voltage, brake off (agents.sb3_factory.set_initial_action)
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  n_steps: 256
  batch_size: 256
  n_epochs: 10
  gamma: 0.999
  gae_lambda: 0.9
  learning_rate: !!float 3e-4
  ent_coef: 0.0
  clip_range: 0.2
  max_grad_norm: 0.5
  policy_kwargs: "dict(log_std_init=-2.5, net_arch=dict(pi=[64, 64], vf=[64, 64]))"

mvm_env/Sprint-v0:
  <<: *ppo_default

mvm_env/TimeTrial-v0:
  <<: *ppo_default
  n_timesteps: !!float 5e5
  n_steps: 512

mvm_env/EnergyBudget-v0:
  <<: *ppo_default
  initial_action: [-0.2, -1.0]
  n_timesteps: !!float 1e6
  n_steps: 512
  gamma: 0.9995

mvm_env/Eco-v0:
  <<: *ppo_default
  initial_action: [-0.2, -1.0]
  n_timesteps: !!float 1e6
  n_steps: 512
  gamma: 0.9995
