# SAC hyper-parameters per env id, in the RL Baselines3 Zoo's layout (see ppo.yml).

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
