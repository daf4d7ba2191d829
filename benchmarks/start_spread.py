"""
How much of an evaluation's return is the episode starts: train SAC (SB3's defaults), then score it on
many deterministic episodes from random starts and group them as the harness does (5 episodes per
evaluation).

A bar such as "every evaluation from 2,500 steps on scores >= -250 on Pendulum-v1" counts bad starts
as well as bad learning; this says how often a well-trained policy misses it by its starts alone.

Example::

    python benchmarks/start_spread.py --env Pendulum-v1 --steps 20000 --episodes 400 --threshold -250 \
        --output benchmarks/results/start_spread_pendulum.json
"""

import argparse

import gymnasium as gym
import numpy as np
import torch
from planner_settings import play  # this folder's script: the same deterministic, per-seed episodes
from stable_baselines3 import SAC

from sb3_criticpi2.provenance import write_results


def main() -> None:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="Pendulum-v1")
    parser.add_argument("--steps", type=int, default=20_000, help="SAC's training steps")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episodes", type=int, default=400, help="a multiple of --group")
    parser.add_argument("--group", type=int, default=5, help="episodes per evaluation, as in the harness")
    parser.add_argument("--threshold", type=float, default=-250.0, help="count evaluations below this mean")
    parser.add_argument("--output", default=None, help="write the results as JSON here")
    args = parser.parse_args()
    if args.episodes % args.group:
        raise SystemExit(f"error: --episodes ({args.episodes}) must be a multiple of --group ({args.group})")
    torch.set_num_threads(1)
    model = SAC("MlpPolicy", args.env, learning_starts=1000, seed=args.seed)  # hyperparams/sac.yml's default
    model.learn(args.steps)
    returns = np.array(play(model, gym.make(args.env), args.episodes, reset_seed=10_000)[0])  # (episodes,)
    groups = returns.reshape(-1, args.group).mean(axis=1)  # (episodes / group,)
    results = {
        "episode_mean": float(returns.mean()),
        "episode_min": float(returns.min()),
        "episode_p10": float(np.percentile(returns, 10)),
        "evaluation_min": float(groups.min()),
        "evaluations": len(groups),
        "evaluations_below_threshold": int((groups < args.threshold).sum()),
    }
    for key, value in results.items():
        print(f"{key}: {value:.1f}" if isinstance(value, float) else f"{key}: {value}")
    if args.output:
        write_results(args.output, {"args": vars(args), "results": results, "returns": returns.tolist()})


if __name__ == "__main__":
    main()
