# SAC hyperparameters per env id (RL Baselines3 Zoo format: rl_zoo3.train and train.py).
#
# Residual RL on the strong tuned baseline, as in ppo.yml (agents.rl.residual.ResidualWrapper),
# with the same start (InitialAction: no voltage correction, the brake correction at -1) and
# the same small exploration noise: log_std -4.6 (SB3's SAC starts at std 1 before the tanh)
# and a target entropy of -7 (about that std in both dimensions). One gradient step per
# vector step of n_envs transitions keeps the CPU cost per transition down (the simulator is
# cheap, the update is not). ent_coef starts at 1e-3: with auto_1.0 the entropy bonus
# outweighs rewards of ~1e-3 per step. Plain RL: drop env_wrapper, set the callback's action
# to [0.8, -1.0] without exact and log_std, and target_entropy: auto.
default: &sac_default
  n_envs: 8
  n_timesteps: !!float 6e4
  policy: MlpPolicy
  env_wrapper:
    - agents.rl.residual.ResidualWrapper: {base: strong, scale: [0.2, 0.02]}
  callback:
    - agents.rl.zoo_callbacks.InitialAction: {action: [0.0, -1.0], exact: true, log_std: -4.6}
  target_entropy: -7.0
  normalize: "dict(norm_obs=True, norm_reward=False)"
  learning_rate: !!float 1e-4
  buffer_size: 300000
  batch_size: 256
  # random actions, no gradient step before it: train.py --timesteps below n_timesteps scales
  # it (5000 steps: 416); the Zoo reads it as it is (a short -n: -params learning_starts:500)
  learning_starts: 5000
  gamma: 0.999
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  ent_coef: auto_0.001
  policy_kwargs: "dict(net_arch=[64, 64])"

mvm_env/Sprint-v3:
  <<: *sac_default

mvm_env/TimeTrial-v3:
  <<: *sac_default

mvm_env/EnergyBudget-v3:
  <<: *sac_default
  gamma: 0.9995

mvm_env/Eco-v3:
  <<: *sac_default
  gamma: 0.9995

# Circuits: trained as the PPO and ARS learners are (ppo.yml, ars.yml): random conditions,
# residual on the race plan followed closed loop (plan_tracker), voltage only, no
# PairedConditions. gamma 0.9995 (1909-step laps); 8 envs x 7500 vector steps = 6e4 steps
# (31 laps), one gradient step per vector step.
mvm_env/SilesiaLap-v3: &sac_circuit
  <<: *sac_default
  env_kwargs:
    config: {randomize: true}
  env_wrapper:
    - agents.rl.residual.ResidualWrapper: {base: plan_tracker, scale: [0.2, 0.0]}
  gamma: 0.9995

mvm_env/SilesiaStop-v3:
  <<: *sac_circuit
