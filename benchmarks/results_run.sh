#!/usr/bin/env bash
# The runs behind docs/results.md at the budgets that answer the paper's questions, sized for a
# 2-core CPU machine: three chains side by side, each (algo, env) in one chain only (the zoo numbers
# run folders when a run starts), each about 100 core-minutes of work. Resumable: run it again and
# finished runs are skipped.
# Then: python -m sb3_criticpi2.report -f logs -o docs/results
# Usage: bash benchmarks/results_run.sh [log folder]
#
# Budgets (K, M and H of every planner as in hyperparams/):
# - Critic PI2 to 20,000 steps on both pendulums, seeds 0-4; DDPG and SAC likewise.
# - The ablations to 20,000 on InvertedDoublePendulum: the paper's greedy keep-best on seeds 0-4,
#   the others on 0-2.
# - PI2 (H = 50) and MPC (H = 50, K = 1000) to 10,000 on both pendulums, seeds 0-2. Each of their
#   evaluations plans every step of 3 episodes with the horizon-50 planner, so they evaluate every
#   2,000 steps on 3 episodes (the others every 500 or 1,000 on 5).
# About 2 h 30 min on 2 cores (2026-12-17: these runs, spread over up to five processes, with other work on the machine).
set -u
LOGS=${1:-logs}
IP=InvertedPendulum-v5
IDP=InvertedDoublePendulum-v5
B="python -m sb3_criticpi2.benchmark -f $LOGS --n-jobs 1"
E5="--eval-episodes 5 --n-eval-envs 5"
E3="--eval-episodes 3 --n-eval-envs 3"
(
  $B --algos criticpi2 --envs $IP $IDP --seeds 0 1 2 3 4 -n 20000 --eval-freq 500 $E5
  $B --algos criticpi2_greedy --envs $IDP --seeds 0 1 2 3 4 -n 20000 --eval-freq 500 $E5
) > "$LOGS.chain_a.out" 2>&1 &
(
  $B --algos ddpg --envs $IP $IDP --seeds 0 1 2 3 4 -n 20000 --eval-freq 1000 $E5
  $B --algos criticpi2_nocritic criticpi2_noactor --envs $IDP --seeds 0 1 2 -n 20000 --eval-freq 500 $E5
  $B --algos pi2 --envs $IP $IDP --seeds 0 1 2 -n 10000 --eval-freq 2000 $E3
) > "$LOGS.chain_b.out" 2>&1 &
(
  $B --algos mpc --envs $IP $IDP --seeds 0 1 2 -n 10000 --eval-freq 2000 $E3
  $B --algos sac --envs $IP $IDP --seeds 0 1 2 3 4 -n 20000 --eval-freq 1000 $E5
) > "$LOGS.chain_c.out" 2>&1 &
wait
