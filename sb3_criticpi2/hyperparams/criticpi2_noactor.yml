# Ablation of Critic PI2 (paper Fig. 4): criticpi2.yml with train_actor set to false.
default: &default
  # Any other Box env uses this entry: the class defaults but train_actor.
  policy: "MlpPolicy"
  n_timesteps: 20000
  train_actor: false

InvertedPendulum-v5:
  <<: *default
  n_timesteps: 10000
  recent_window: 500
  recent_growth: 0.3
  vtrace_steps: 10
  sample_decay: 1.0

InvertedDoublePendulum-v5:
  <<: *default
  n_timesteps: 20000
  value_expansion: 5

Reacher-v5:
  <<: *default
  n_timesteps: 20000
  horizon: 10
  value_expansion: 3

Hopper-v5:
  <<: *default
  n_timesteps: 50000
  gamma: 0.995
  policy_kwargs: "dict(net_arch=dict(reward=[128, 128]))"
