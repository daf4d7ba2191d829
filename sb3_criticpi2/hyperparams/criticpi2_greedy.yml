# Ablation of Critic PI2 (paper Fig. 4): criticpi2.yml with greedy set to true, the paper's keep-best
# (execute the best candidate seen instead of the last weighted mean, the default).
default: &default
  # Any other Box env uses this entry: the class defaults but greedy.
  policy: "MlpPolicy"
  n_timesteps: 20000
  greedy: true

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
