# Critic PI2 (rl-zoo3 format: env-id keys, n_timesteps, policy, constructor arguments).
# The default entry is the class defaults written out; the env entries add what measured better there. The figures in docs/results.md
# ran before greedy became false, with the settings of criticpi2_greedy.yml (docs/results.md).
default: &default
  # Any other Box env (learned reward and termination for the planners) uses this entry.
  policy: "MlpPolicy"
  n_timesteps: 20000
  learning_rate: 0.001
  batch_size: 256
  learning_starts: 250
  train_freq: 250
  gradient_steps: 250
  tau: 0.005
  # From the episode limit T: clip(1 - 5 / T, 0.9, 0.99), so 0.99 on the 1000-step MuJoCo envs,
  # 0.975 on Pendulum-v1 (200) and 0.9 on Reacher-v5 (50) (docs/experiments.md).
  gamma: "auto"
  n_samples: 32
  n_iterations: 3
  horizon: 3
  temperature: 0.1
  init_std: 0.5
  std_decay: 0.5
  # K_m = 32, 16, 8 candidates in iterations 1-3 (the std halves each time): 0.56x the network
  # FLOPs of 32, 32, 32. InvertedDoublePendulum-v5 learned as well (docs/experiments.md).
  sample_decay: 0.5
  # Execute the last iteration's weighted mean, not the best candidate seen (the paper's keep-best,
  # criticpi2_greedy.yml): the critic's errors decide the ranking, so the best-scored candidate is partly
  # the one with the largest error. Seeds 0-4: HalfCheetah-v5 2,794 against 1,863 at 50k, Hopper-v5
  # 935 against 720 (behind it until 30,000 steps), InvertedPendulum-v5 at 1000 within 1,500 steps
  # on 5 of 5 against 2 of 5 (docs/results.md).
  greedy: false
  actor_std: 0.1
  # The actor also climbs the model's one-step Q = r + gamma V(s') where the action has two or more
  # dimensions (2.5, TD3+BC's weight; 0 for one). HalfCheetah-v5 (6-D) 3,612 at 50k against 2,456 with
  # imitation only, higher on each of seeds 0-4; Reacher-v5 (2-D) -5.3 against -5.4; Hopper-v5 (3-D)
  # 636 against 856, lower on 3 of 5. On InvertedPendulum-v5 (1-D) it delayed the take-off
  # (docs/algorithm.md).
  actor_value_gradient: "auto"
  # ... on every row of each batch (an int n: every k-th row, k = ceil(batch_size / n)). 64 rows
  # trained at 0.99x SAC's throughput on HalfCheetah-v5 instead of 0.81x, but scored 2,640 at 50k
  # on seeds 0-4 (every row: 3,612) (docs/algorithm.md).
  value_gradient_batch_size: null
  # ... on every update (an int d: every d-th update at d times the weight). An update with it costs
  # 23.9 ms on HalfCheetah-v5, 20.2 with d = 2, 16.2 without it. With d = 2 at the budget's end:
  # HalfCheetah-v5 seeds 0-9 3,767 against 3,585 (seeds 5-9 2,762 against 3,557), Hopper-v5's entry
  # seeds 0-8 1,506 against 2,352 (lower on 6 of 9), Reacher-v5's entry seeds 0-4 -5.4 against -4.4
  # (docs/algorithm.md).
  value_gradient_delay: 1
  # The dynamics model and the reward and termination heads train on every update (an int d: on every
  # d-th update only; the actor and critic on every one). With d = 2 an update costs 15 % less and
  # Hopper-v5's entry trains at 0.99x SAC's throughput instead of 0.88x, but HalfCheetah-v5 seeds 0-2
  # ended at 4,582, 3,420, 1,155 against 5,183, 3,706, 5,380 (lower on 3 of 3) and Hopper-v5's entry
  # seeds 0-6 at a mean of 1,780 against 2,006, higher on 3 of 7 (docs/experiments.md).
  model_delay: 1
  # Exploration noise from the episode limit T: 0.5 * min(1, T / 200) falling linearly to 0 over the
  # run (0.5 on 200-step and longer episodes, 0.125 on Reacher's 50). More early exploration breaks
  # InvertedPendulum-v5's lean-and-drift habit (pole held at a constant tilt, cart accelerating into
  # the rail); the decay keeps late episodes long, so late evaluations stay in states the critic saw.
  # With the class defaults otherwise: IP at 1000 within 1,500 steps on 8 of seeds 0-9 (0.1: 0 of 5),
  # Pendulum-v1 -175 from 2,500 steps on, 8 of 80 evaluations below -250 (0.1: -192, 15 of 80), seeds
  # 0-4. Short episodes want less: Reacher-v5 -5.4 at 20k with 0.125, -7.1 with 0.5 (seeds 0-4)
  # (docs/experiments.md).
  exploration_noise: "auto"
  vtrace_steps: 5
  rho_bar: 1.0
  c_bar: 1.0
  vtrace_target: "behaviour"

InvertedPendulum-v5:
  <<: *default
  n_timesteps: 10000
  # The exploration noise is the default's (0.5 falling to 0 here), measured here first (see the default entry).
  # Half of every batch from the newest 500 steps (docs/algorithm.md): 4 of 5 seeds at 1000
  # within 1,500 steps (without: 3 of 5), all five at 1000 at 10k.
  recent_window: 500
  # 32 candidates in every iteration: with 32, 16, 8 seeds 0-4 reached 1000 within 1,500 steps on 2 of
  # 5 and held it at 10k on 3 (docs/experiments.md).
  sample_decay: 1.0
  # The window grows to 30 % of the data, 10-step critic targets. Seeds 0-14 reached
  # 1000 within 1,500 steps on 12 of 15 (without: 9 of 15); at 10k 9 of 10 at 1000 (without: 10).
  recent_growth: 0.3
  vtrace_steps: 10

InvertedDoublePendulum-v5:
  <<: *default
  n_timesteps: 20000
  # Critic targets from the actor's imagined 5-step return: the early noise (0.5) hides the balance
  # from the data's targets. Seeds 0-9 first reached >= 9,300 within 5,000 steps on 6 (the class
  # defaults: 0), all ten by 7,000, 9,272-9,359 at 20k, 13 of 210 evaluations from 10,000 steps on
  # below 9,000. The entry before (noise 0.1, 500 updates of 128, a recent window of 1,500 growing to
  # 30 %, 10-step targets), on the same code: 4 of 10 within 5,000 (median 6,000, one seed at
  # 12,000), 58 of 210 below 9,000, seed 0 at 7,513 at 20k (docs/experiments.md). Seeds 10-19: none
  # within 5,000 (7,803 the best), so 6 of 20; 9 of 10 by 7,000 (the class defaults: none), 9,270-9,359
  # at 20k. Adding two updates of 128 per env step (batch_size: 128, gradient_steps: 500): 15 of seeds
  # 0-24 within 5,000 (the entry: 9), but seed 3 ends at 4,811 and it trains at 0.88x SAC's throughput
  # against 1.01x.
  value_expansion: 5

Reacher-v5:
  <<: *default
  n_timesteps: 20000
  # Ten imagined steps instead of 3, as many as the discount's effective horizon here (0.9):
  # seeds 0-4 at 20k -3.9, -4.0, -4.7, -4.6, -4.9 (mean -4.4) against -5.6, -4.6, -4.9, -5.5, -6.0
  # (-5.3), higher on 5 of 5; the mean below SAC's at 8 of 20 evaluations instead of 12; seeds 5-9
  # -4.7, -4.0, -3.4, -5.1, -5.5 (-4.5) against -5.2, -4.7, -7.3, -6.4, -4.9 (-5.7), higher on 4 of
  # 5. Training at 0.77x SAC's throughput instead of 0.92x (planning costs 3.3x).
  # Not a default: in training, horizon 10 cost InvertedDoublePendulum-v5 its balance, Pendulum-v1
  # its swing-up and HalfCheetah-v5 its returns (docs/experiments.md).
  horizon: 10
  # Critic targets from the actor's imagined 3-step return instead of the data's: seeds 0-4 at 20k
  # -2.9, -3.6, -3.9, -4.0, -3.5 (mean -3.6) against the entry's -4.4 above, the mean at or above
  # SAC's at all 20 evaluations (without: below at 8), SAC's final mean reached at 3,000 steps;
  # seeds 5-9 -3.8, -3.2, -3.4, -3.8, -4.1 (-3.7) against -4.5. 5 imagined steps returned the same
  # (on both streams the five seeds' means within 0.2 at every evaluation) and trained at 0.52x SAC's
  # throughput; 3 train at 0.58x (docs/experiments.md, docs/benchmarks.md).
  value_expansion: 3

Hopper-v5:
  <<: *default
  n_timesteps: 50000
  # A longer discount than the rule's 0.99 for its 1000-step episodes: seeds 0-4 at 50k 3,008, 1,139,
  # 391, 477, 3,022 (mean 1,607) against 760, 529, 826, 333, 734 (636), higher on 4 of 5; with imitation
  # only, 1,475 against 856; seeds 5-8: 1,346 against 1,312, a draw. Not a default:
  # InvertedPendulum-v5 takes off later with it and HalfCheetah-v5 and InvertedDoublePendulum-v5
  # gain nothing (docs/algorithm.md).
  gamma: 0.995
  # Reward and termination heads of 2x128 (the class defaults: 2x256): at 50k, seeds 0-4 3,087, 2,966,
  # 503, 2,658, 2,109 (mean 2,265) against the 1,607 above, seeds 5-9 654, 2,066, 3,164, 1,965, 417
  # (mean 1,653) against 1,503, 3,075, 477, 327, 886 (1,254): seeds 0-9 1,959 against 1,430, higher
  # on 6 of 10, and 7 of 10 seeds hop (above 1,900) against 3; training at 0.86x SAC's throughput
  # instead of 0.72x. Not a default: Reacher-v5 scored lower with them on 4 of 4 seeds and
  # Pendulum-v1 fell below -250 more often; HalfCheetah-v5 drew (docs/experiments.md).
  policy_kwargs: "dict(net_arch=dict(reward=[128, 128]))"
