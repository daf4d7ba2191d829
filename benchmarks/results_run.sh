#!/usr/bin/env bash
# The runs behind docs/results.md, sized for a 2-core CPU machine: three chains side by side, each
# (algo, env) in one chain only (the zoo numbers run folders when a run starts). Resumable: run it
# again and finished runs are skipped. Then: python -m sb3_criticpi2.report -f logs -o docs/results
# Usage: bash benchmarks/results_run.sh [log folder]
set -u
LOGS=${1:-logs}
IP=InvertedPendulum-v5
IDP=InvertedDoublePendulum-v5
B="python -m sb3_criticpi2.benchmark -f $LOGS --n-jobs 1"
E5="--eval-episodes 5 --n-eval-envs 5"
(
  # The yaml's 10,000 steps: its exploration-noise schedule (lin_0.5) runs over -n.
  $B --algos criticpi2 --envs $IP --seeds 0 1 2 3 4 -n 10000 --eval-freq 500 $E5
  $B --algos criticpi2 --envs $IDP --seeds 0 1 2 3 4 -n 5000 --eval-freq 500 $E5
  $B --algos sac --envs $IP $IDP --seeds 0 1 2 3 4 -n 20000 --eval-freq 1000 $E5
) > "$LOGS.chain_a.out" 2>&1 &
(
  $B --algos ddpg --envs $IP $IDP --seeds 0 1 2 3 4 -n 20000 --eval-freq 1000 $E5
  $B --algos criticpi2_nocritic criticpi2_nogreedy criticpi2_noactor --envs $IDP --seeds 0 1 2 -n 5000 --eval-freq 500 $E5
  # Horizon-50 MPC with K = 1000 costs ~0.1 s per step on one thread (more when 3 envs are evaluated
  # at once): short budgets and 3 evaluation episodes.
  $B --algos mpc --envs $IP $IDP --seeds 0 1 2 -n 1000 --eval-freq 500 --eval-episodes 3 --n-eval-envs 3
) > "$LOGS.chain_b.out" 2>&1 &
(
  $B --algos pi2 --envs $IP --seeds 0 1 2 -n 2000 --eval-freq 500 $E5
  $B --algos pi2 --envs $IDP --seeds 0 1 2 -n 2000 --eval-freq 1000 --eval-episodes 3 --n-eval-envs 3
) > "$LOGS.chain_c.out" 2>&1 &
wait
