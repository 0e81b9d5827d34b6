# ARS (Augmented Random Search, Mania et al. 2018; sb3-contrib) per env id, in RL Baselines3
# Zoo's format (rl_zoo3.train and train.py).
#
# Residual RL on the strong tuned baseline (agents.rl.residual.ResidualWrapper), voltage only
# (the brake is never worth a correction in these races: benchmarks/rl_sensitivity.py). ARS
# needs no critic and no action noise: it compares antithetic parameter perturbations by
# their deterministic episode returns and scales its step by their spread, so differences of
# 1e-5 of the return count as much as large ones. A linear policy (with bias) on the
# normalised observation, starting at zero (zero_policy): the car drives exactly the base.
# n_envs 1: with more, the Zoo evaluates in AsyncEval worker processes, which import the
# env ids only through a custom_envs module (PYTHONPATH=zoo, docs/env.md).
default: &ars_default
  n_envs: 1
  n_timesteps: !!float 3e5
  policy: LinearPolicy
  policy_kwargs: "dict(with_bias=True)"
  env_wrapper:
    - agents.rl.residual.ResidualWrapper: {base: strong, scale: [0.2, 0.0]}
  normalize: "dict(norm_obs=True, norm_reward=False)"
  n_delta: 16
  n_top: 8
  learning_rate: 0.002
  delta_std: 0.003
  zero_policy: true

mvm_env/Sprint-v3:
  <<: *ars_default

mvm_env/TimeTrial-v3:
  <<: *ars_default
  n_timesteps: !!float 6e5

mvm_env/EnergyBudget-v3:   # 1200-step episodes: 8 directions per update keep it affordable
  <<: *ars_default
  n_timesteps: !!float 6e5
  n_delta: 8

mvm_env/Eco-v3:   # a smoother race than the launch ones: larger perturbations and steps
  <<: *ars_default
  n_timesteps: !!float 1e6
  delta_std: 0.01
  learning_rate: 0.005

# Circuits (1909-step laps; a single env steps ~280 steps/s with the residual base on a
# shared core), trained on random conditions (car, wind, gusts: env_kwargs randomize) drawn
# from a pool of 16 condition seeds, with the base driver's return on the same seed
# subtracted at each episode's end (agents.rl.control_variate: the conditions move a lap's energy by
# +-10 %, a strategy by tenths of a per cent; the subtraction keeps the objective and
# removes that noise). The base is the race plan followed closed loop (agents.plan_drivers.plan_tracker:
# the nominal optimum's speed profile with feed-forward, PI and a schedule term), the best
# closed-loop rival on held-out conditions (docs/circuit_metrics.md). Voltage only: the
# circuit bases return a1 = 0 when they do not brake, so any brake correction > 0 brakes, and
# ARS's perturbations of a linear policy then drag a brake half the time (+4.6 % energy on
# held-out seeds in a run with brake scale 0.2 on the adaptive cruise).
# 4 directions per update (8 laps, 15 k steps): a one-lap run gets ~8 updates in 1.2e5 steps.
mvm_env/SilesiaLap-v3: &ars_circuit
  <<: *ars_default
  env_kwargs:
    config: {randomize: true}
  env_wrapper:
    - agents.rl.residual.ResidualWrapper: {base: plan_tracker, scale: [0.2, 0.0]}
    - agents.rl.control_variate.PairedConditions: {pool: 16}
  n_timesteps: !!float 1.2e5
  n_delta: 4
  n_top: 2
  delta_std: 0.01
  learning_rate: 0.005

mvm_env/SilesiaStop-v3:
  <<: *ars_circuit

mvm_env/SilesiaRace-v3:   # 21000-step races: 2 directions, 4 races per update (hours)
  <<: *ars_circuit
  n_timesteps: !!float 1e6
  n_delta: 2
  n_top: 1
