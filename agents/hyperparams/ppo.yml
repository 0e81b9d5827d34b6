# PPO hyperparameters per env id, in RL Baselines3 Zoo's format: `python -m rl_zoo3.train
# --algo ppo --env mvm_env/Sprint-v3 --gym-packages mvm_env -conf agents/hyperparams/ppo.yml`
# runs this file unmodified, and so does `python train.py --algo ppo` (agents.rl.experiment).
#
# Residual RL (agents.rl.residual.ResidualWrapper, an env_wrapper): the agent learns a
# correction of at most 0.2 action units of voltage (5 V) and 0.02 of brake on top of the
# format's strong tuned baseline (the circuits: below). The InitialAction callback starts it
# at no voltage correction and the brake correction at -1 (weights zeroed: exactly that for
# every observation), so the car drives exactly the base. Exploration noise std 0.01
# (log_std_init -4.6; 0.05 V): noise costs in proportion to its size, since the optimum
# drives at full voltage, on the bound, most of the race (benchmarks/rl_sensitivity.py).
# gamma ~ 1 - 1/(race steps): 0.99 would discount the finish bonus of a 600-1440-step race
# to nothing. Plain RL: drop env_wrapper and callback (docs/experiments/straight_formats.md, "Default PPO").
default: &ppo_default
  n_envs: 16
  n_timesteps: !!float 2e5
  policy: MlpPolicy
  env_wrapper:
    - agents.rl.residual.ResidualWrapper: {base: strong, scale: [0.2, 0.02]}
  callback:
    - agents.rl.zoo_callbacks.InitialAction: {action: [0.0, -1.0], exact: true}
  normalize: "dict(norm_obs=True, norm_reward=True)"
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

mvm_env/Sprint-v3:
  <<: *ppo_default

mvm_env/TimeTrial-v3:
  <<: *ppo_default
  n_timesteps: !!float 3e5
  n_steps: 256

mvm_env/EnergyBudget-v3:
  <<: *ppo_default
  n_timesteps: !!float 3e5
  n_steps: 256
  gamma: 0.9995

mvm_env/Eco-v3:
  <<: *ppo_default
  n_timesteps: !!float 3e5
  n_steps: 256
  gamma: 0.9995

# Circuits: trained as the ARS learner is (ars.yml): random conditions, residual on the race
# plan followed closed loop (plan_tracker), voltage only (the circuit bases return a1 = 0 when
# they do not brake; brake scale 0). No PairedConditions: its end-of-episode subtraction of
# the base's return suits ARS's undiscounted episode returns; PPO's critic is its baseline.
# gamma 0.9995 (1909-step laps), 16 envs x 256 steps = 4096 per update; 1e5 steps ~ 25 updates.
mvm_env/SilesiaLap-v3: &ppo_circuit
  <<: *ppo_default
  env_kwargs:
    config: {randomize: true}
  env_wrapper:
    - agents.rl.residual.ResidualWrapper: {base: plan_tracker, scale: [0.2, 0.0]}
  n_timesteps: !!float 1e5
  n_steps: 256
  gamma: 0.9995

mvm_env/SilesiaStop-v3:
  <<: *ppo_circuit

mvm_env/SilesiaRace-v3:   # 21000-step race
  <<: *ppo_circuit
  n_timesteps: !!float 2e6
  n_steps: 1024
  gamma: 0.99995
