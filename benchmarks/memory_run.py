"""
A long Critic PI2 run that watches for NaN and memory growth (one process, one torch thread).

Trains on InvertedDoublePendulum-v5 for ``--steps`` env steps with a replay buffer of ``--buffer-size``
transitions (smaller than the run, so it fills and wraps), checks every network and the buffer for
non-finite values at every checkpoint, and records the resident memory (RSS) of the process. Growth
after the buffer filled means a leak. Ends with a deterministic evaluation.

Example::

    python benchmarks/memory_run.py --steps 20000 --buffer-size 10000 --output benchmarks/results/memory_run.json
"""

import argparse
import resource
import time

import numpy as np
import torch as th
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_criticpi2 import CriticPI2
from sb3_criticpi2.provenance import write_results


def rss_mib() -> float:
    """:return: current resident memory of this process, MiB (Linux)."""
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * resource.getpagesize() / 2**20


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="InvertedDoublePendulum-v5")
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--buffer-size", type=int, default=10_000)
    parser.add_argument("--chunk", type=int, default=1000, help="env steps between checks")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--output", default=None, help="write the rows as JSON here")
    parser.add_argument("--eval-episodes", type=int, default=5, help="deterministic episodes evaluated at the end")
    args = parser.parse_args()
    th.set_num_threads(args.threads)

    model = CriticPI2("MlpPolicy", args.env, seed=args.seed, buffer_size=args.buffer_size, gradient_steps=500)
    rows = []
    start = time.time()
    while model.num_timesteps < args.steps:
        model.learn(args.chunk, reset_num_timesteps=False)
        finite = all(th.isfinite(p).all().item() for p in model.policy.parameters())
        stored = model.replay_buffer.size()
        buffer_finite = bool(np.isfinite(model.replay_buffer.observations[:stored]).all())
        row = {
            "steps": model.num_timesteps,
            "rss_mib": round(rss_mib(), 1),
            "peak_rss_mib": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
            "buffer_full": bool(model.replay_buffer.full),
            "finite_weights": finite,
            "finite_buffer": buffer_finite,
            "wall_s": round(time.time() - start),
        }
        rows.append(row)
        print(row, flush=True)
        if not (finite and buffer_finite):
            raise SystemExit("non-finite values found")
    eval_env = make_vec_env(args.env, n_envs=args.eval_episodes, seed=1000 + args.seed)
    final_return, _ = evaluate_policy(model, eval_env, n_eval_episodes=args.eval_episodes, deterministic=True)
    print(f"evaluation return after {model.num_timesteps} steps: {final_return:.1f}")
    after_full = [r["rss_mib"] for r in rows if r["buffer_full"]]
    growth = after_full[-1] - after_full[0] if len(after_full) > 1 else float("nan")
    print(f"peak RSS {rows[-1]['peak_rss_mib']} MiB; RSS growth after the buffer filled: {growth:+.1f} MiB")
    if args.output:
        summary = {"args": vars(args), "rows": rows, "growth_after_full_mib": growth, "final_return": final_return}
        write_results(args.output, summary)


if __name__ == "__main__":
    main()
