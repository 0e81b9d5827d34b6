# TD3 hyperparameters per env id (RL Baselines3 Zoo format: rl_zoo3.train and train.py).
# Plain RL; InitialAction starts the policy brisk with the brake well off (agents.rl.zoo_callbacks).
default: &td3_default
  n_envs: 4
  n_timesteps: !!float 1e5
  policy: MlpPolicy
  callback:
    - agents.rl.zoo_callbacks.InitialAction: {action: [0.8, -1.0]}
  normalize: "dict(norm_obs=True, norm_reward=False)"
  learning_rate: !!float 1e-3
  buffer_size: 300000
  batch_size: 256
  learning_starts: 2000
  gamma: 0.999
  train_freq: 1
  gradient_steps: 1
  noise_type: normal
  noise_std: 0.1
  policy_kwargs: "dict(net_arch=[64, 64])"

mvm_env/Sprint-v3:
  <<: *td3_default
