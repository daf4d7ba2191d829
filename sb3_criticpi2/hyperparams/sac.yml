# SB3's SAC at the settings of the reference figures (DESIGN.md sec. 5): its defaults (256x256 nets,
# lr 3e-4, automatic entropy) with 1000 random steps first.
default: &default
  # Any other Box env (learned reward and termination for the planners) uses this entry.
  policy: "MlpPolicy"
  n_timesteps: 20000
  learning_starts: 1000

InvertedPendulum-v5:
  <<: *default
  n_timesteps: 20000

InvertedDoublePendulum-v5:
  <<: *default
  n_timesteps: 20000
