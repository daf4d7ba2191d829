# Random-shooting MPC (sb3_criticpi2.MPC, Nagabandi et al. 2018): K = 1000 uniform sequences of
# horizon 50, one iteration, best sequence's first action; same model learning as Critic PI2.
default: &default
  # Any other Box env (learned reward and termination for the planners) uses this entry.
  policy: "MlpPolicy"
  n_timesteps: 20000
  n_samples: 1000
  n_iterations: 1
  horizon: 50
  use_critic: false
  greedy: true
  open_loop: true
  sampling: "uniform"

InvertedPendulum-v5:
  <<: *default
  n_timesteps: 10000
  recent_window: 500
  recent_growth: 0.3
  vtrace_steps: 10

InvertedDoublePendulum-v5:
  <<: *default
  n_timesteps: 20000

Hopper-v5:
  <<: *default
  n_timesteps: 50000
  gamma: 0.995
  policy_kwargs: "dict(net_arch=dict(reward=[128, 128]))"
