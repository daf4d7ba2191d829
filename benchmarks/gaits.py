"""
How trained Critic PI2 models move on a MuJoCo planar runner (HalfCheetah-v5, Hopper-v5, Walker2d-v5).

Each saved model plays deterministic evaluation episodes (reset seeds ``--reset-seed``,
``--reset-seed + 1``, ...) with its planner, as the benchmark evaluates it. Per episode it records the
return, the length, the forward distance and the share of steps with the torso upside down: the
torso's pitch is the root's third coordinate, ``qpos[2]``, so ``cos(qpos[2]) < 0`` means the runner is
on its back. A return that stays low while the runner covers ground on its back is the flipped gait,
a local optimum of HalfCheetah; a short episode that ends after a fast start is a dive into a fall.

Example::

    python benchmarks/gaits.py logs/suite/criticpi2/HalfCheetah-v5_*/HalfCheetah-v5.zip \\
        --env HalfCheetah-v5 --output benchmarks/results/gaits_halfcheetah.json
"""

import argparse

import gymnasium as gym
import numpy as np
import torch as th

from sb3_criticpi2 import CriticPI2
from sb3_criticpi2.provenance import write_results

PLANAR_RUNNERS = ("HalfCheetah-v5", "Hopper-v5", "Walker2d-v5")


def play(model: CriticPI2, env: gym.Env, reset_seed: int) -> dict[str, float]:
    """
    :param model: a trained model, acting deterministically
    :param env: a planar runner (its ``qpos[0]`` is the forward position, ``qpos[2]`` the torso's pitch)
    :param reset_seed: the episode's reset seed
    :return: the episode's return, length, forward distance and share of steps on its back
    """
    obs, _ = env.reset(seed=reset_seed)
    data = env.unwrapped.data
    start_x, total, upside_down, steps = float(data.qpos[0]), 0.0, 0, 0
    done = False
    while not done:
        action, _ = model.predict(obs, deterministic=True)
        obs, reward, terminated, truncated, _ = env.step(action)
        total += float(reward)
        upside_down += int(np.cos(data.qpos[2]) < 0)
        steps += 1
        done = terminated or truncated
    return {
        "return": total,
        "length": steps,
        "distance": float(data.qpos[0]) - start_x,
        "upside_down": upside_down / steps,
        "terminated": bool(terminated),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("models", nargs="+", help="saved Critic PI2 models (.zip)")
    parser.add_argument("--env", required=True, choices=PLANAR_RUNNERS, help="gymnasium id the models were trained on")
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--reset-seed", type=int, default=1000)
    parser.add_argument("--output", required=True)
    args = parser.parse_args()
    if args.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
    th.set_num_threads(1)
    env = gym.make(args.env)
    per_model = []
    for path in args.models:
        model = CriticPI2.load(path, device="cpu")
        episodes = [play(model, env, args.reset_seed + i) for i in range(args.episodes)]
        row = {"model": path, "episodes": episodes}
        for key in ("return", "length", "distance", "upside_down"):
            row[key] = float(np.mean([episode[key] for episode in episodes]))
        per_model.append(row)
        print(
            f"{path}: return {row['return']:.0f}, length {row['length']:.0f}, distance {row['distance']:.1f}, "
            f"on its back {100 * row['upside_down']:.0f} % of steps",
            flush=True,
        )
    write_results(
        args.output,
        {"env": args.env, "episodes": args.episodes, "reset_seed": args.reset_seed, "models": per_model},
    )


if __name__ == "__main__":
    main()
