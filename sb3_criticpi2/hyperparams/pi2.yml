# PI2 baseline (sb3_criticpi2.PI2): open-loop sequences of horizon 50, Monte Carlo scoring, no critic,
# no greedy keep-best; same K, M, sampling std and model learning as Critic PI2 (criticpi2.yml).
default: &default
  # Any other Box env (learned reward and termination for the planners) uses this entry.
  policy: "MlpPolicy"
  n_timesteps: 20000
  horizon: 50
  use_critic: false
  greedy: false
  open_loop: true
  n_samples: 32
  n_iterations: 3
  sample_decay: 0.5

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

Hopper-v5:
  <<: *default
  n_timesteps: 50000
  gamma: 0.995
  policy_kwargs: "dict(net_arch=dict(reward=[128, 128]))"
