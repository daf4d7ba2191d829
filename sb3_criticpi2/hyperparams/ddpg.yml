# SB3's DDPG at the settings of the reference figures (DESIGN.md sec. 5): 256x256 nets, lr 1e-3,
# 1000 random steps first, Gaussian exploration noise 0.1.
default: &default
  # Any other Box env (learned reward and termination for the planners) uses this entry.
  policy: "MlpPolicy"
  n_timesteps: 20000
  learning_rate: 0.001
  learning_starts: 1000
  noise_type: "normal"
  noise_std: 0.1
  policy_kwargs: "dict(net_arch=[256, 256])"

InvertedPendulum-v5:
  <<: *default
  n_timesteps: 20000

InvertedDoublePendulum-v5:
  <<: *default
  n_timesteps: 20000
