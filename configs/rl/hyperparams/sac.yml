# SAC hyper-parameters per env id, in the RL Baselines3 Zoo's layout (see ppo.yml).

# The baselines of every rung (results/rl/baselines): SB3's SAC defaults except 32 lanes (one
# gradient step per 32 transitions: the throughput of PPO's lanes, 1M steps in minutes on one
# core) and 10k random steps first; 1M steps of 5 ms as PPO.
capri_gym/CapriArm-Ideal-v0: &ladder
  n_envs: 32
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  learning_rate: !!float 3e-4
  buffer_size: 1000000
  batch_size: 256
  learning_starts: 10000
  gamma: 0.99
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  policy_kwargs: "dict(net_arch=[64, 64])"
capri_gym/CapriArm-Rig-v0:
  <<: *ladder
capri_gym/CapriArm-Random-v0:
  <<: *ladder
capri_gym/CapriArm-Transfer-v0:
  <<: *ladder

# The first runs of the ladder on the default env (results/rl/README.md): 8000 steps.
capri_gym/CapriArm-v0:
  n_envs: 1
  n_timesteps: 8000
  policy: 'MlpPolicy'
  learning_rate: !!float 3e-4
  buffer_size: 200000
  batch_size: 256
  learning_starts: 1000
  gamma: 0.99
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  policy_kwargs: "dict(net_arch=[64, 64])"
