# PPO hyper-parameters per env id, in the RL Baselines3 Zoo's layout (rl-zoo3 reads this file as
# it is, e.g. python -m rl_zoo3.train --algo ppo --env capri_gym/CapriArm-Ideal-v0 --gym-packages
# capri_gym --conf-file configs/rl/hyperparams/ppo.yml). `capri rl train --algo ppo --variant ID`
# reads the entry of ID; an option given on its command line wins (capri_gym/rl/zoo.py).

# The published Ideal-rung baseline (results/rl/leaderboard.md): 20M steps within a 600 s wall
# budget (--wall-budget 600 on the command line: not a Zoo key), 32 lanes.
capri_gym/CapriArm-Ideal-v0: &ladder
  n_envs: 32
  n_timesteps: !!float 2e7
  policy: 'MlpPolicy'
  learning_rate: !!float 3e-4
  n_steps: 64
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: !!float 1e9
  target_kl: 0.02
  policy_kwargs: "dict(net_arch=[64, 64], log_std_init=-1)"

# The baselines of every rung (results/rl/baselines, `capri rl baselines`): the Ideal recipe
# above, unchanged, on the noisy rungs; the step budget of every rung (1M steps of 5 ms, five
# training seeds) is the baselines' --timesteps, so the same for every algorithm.
capri_gym/CapriArm-Rig-v0:
  <<: *ladder
  n_timesteps: !!float 1e6
capri_gym/CapriArm-Random-v0:
  <<: *ladder
  n_timesteps: !!float 1e6
capri_gym/CapriArm-Transfer-v0:
  <<: *ladder
  n_timesteps: !!float 1e6

# The unregistered default env of the RL ladder's first runs (results/rl/README.md).
capri_gym/CapriArm-v0:
  n_envs: 8
  n_timesteps: 40000
  policy: 'MlpPolicy'
  policy_kwargs: "dict(net_arch=[64, 64])"
