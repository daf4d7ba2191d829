"""
Planning cost per env step of ``predict`` on InvertedDoublePendulum-v5, one process, one torch thread.

Times Critic PI2 at its defaults, its actor-only path, PI2 with horizon 50 (same K and M, open-loop
sequences, Monte Carlo scoring), random-shooting MPC with horizon 50 and K = 1000, and SB3's DDPG,
all on the same observations, interleaved round by round so machine noise hits each alike; then
Critic PI2 with 1, 4 and 16 envs in one batched call. Networks are untrained: the cost of a step does
not depend on the weights.

Example::

    python benchmarks/planning_latency.py --steps 300 --output benchmarks/results/planning_latency.json
"""

import argparse
import dataclasses
import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import DDPG

from sb3_criticpi2 import CriticPI2


def observations(env_id: str, n: int, seed: int = 0) -> np.ndarray:
    env = gym.make(env_id)
    obs, _ = env.reset(seed=seed)
    out = []
    for _ in range(n):
        out.append(obs)
        obs, _, term, trunc, _ = env.step(env.action_space.sample())
        if term or trunc:
            obs, _ = env.reset()
    return np.array(out, dtype=np.float32)


def time_calls(fn, inputs: list, warmup: int = 20) -> np.ndarray:
    for x in inputs[:warmup]:
        fn(x)
    times = []
    for x in inputs:
        start = time.perf_counter()
        fn(x)
        times.append(1000.0 * (time.perf_counter() - start))
    return np.array(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="InvertedDoublePendulum-v5")
    parser.add_argument("--steps", type=int, default=300, help="timed steps per variant")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--output", default=None, help="write the table as JSON here")
    args = parser.parse_args()
    th.set_num_threads(args.threads)

    env_id = args.env
    obs = observations(env_id, args.steps)
    cpi2 = CriticPI2("MlpPolicy", env_id, seed=0)
    base = cpi2.policy.planner_config
    horizon = 50
    variants = {
        "criticpi2": base,
        "pi2_h50": dataclasses.replace(base, horizon=horizon, open_loop=True, use_critic=False, greedy=False),
        "mpc_h50_k1000": dataclasses.replace(
            base,
            horizon=horizon,
            open_loop=True,
            use_critic=False,
            greedy=True,
            sampling="uniform",
            n_samples=1000,
            n_iterations=1,
        ),
    }
    policy = cpi2.policy
    ddpg = DDPG("MlpPolicy", env_id, seed=0)

    def planner_step(config):
        def step(x):
            policy.planner_config = config
            policy.plan(th.as_tensor(x[None]), deterministic=False)

        return step

    def actor_step(x):
        with th.inference_mode():
            policy.actor(th.as_tensor(x[None]))

    fns = {name: planner_step(cfg) for name, cfg in variants.items()}
    fns["criticpi2_actor_only"] = actor_step
    fns["ddpg"] = lambda x: ddpg.predict(x, deterministic=True)
    rows = {}
    for name, fn in fns.items():
        n = args.steps if not name.startswith(("pi2", "mpc")) else max(30, args.steps // 10)
        t = time_calls(fn, list(obs[:n]), warmup=min(10, n // 3))
        rows[name] = dict(median_ms=float(np.median(t)), p90_ms=float(np.percentile(t, 90)), mean_ms=float(t.mean()), n=n)
    policy.planner_config = base
    for n_envs in (1, 4, 16):
        batch = [obs[i : i + n_envs] for i in range(0, len(obs) - n_envs, max(1, n_envs // 4))][: args.steps]

        def batched(x):
            policy.plan(th.as_tensor(x), deterministic=False)

        t = time_calls(batched, batch) / n_envs
        rows[f"criticpi2_{n_envs}envs_per_env"] = dict(
            median_ms=float(np.median(t)), p90_ms=float(np.percentile(t, 90)), mean_ms=float(t.mean()), n=len(batch)
        )

    cfg = dataclasses.asdict(base)
    print(f"{env_id}, torch threads {args.threads}, Critic PI2 planner {cfg}")
    print("| variant | median ms/step | p90 ms/step | mean ms/step |\n|---|---|---|---|")
    for name, r in rows.items():
        print(f"| {name} | {r['median_ms']:.3f} | {r['p90_ms']:.3f} | {r['mean_ms']:.3f} |")
    ref = rows["criticpi2"]["median_ms"]
    print(f"ratio PI2-50 / Critic PI2: {rows['pi2_h50']['median_ms'] / ref:.1f}x (paper 78x)")
    print(f"ratio MPC-50 / Critic PI2: {rows['mpc_h50_k1000']['median_ms'] / ref:.1f}x (paper 88x)")
    if args.output:
        Path(args.output).parent.mkdir(parents=True, exist_ok=True)
        with open(args.output, "w") as f:
            json.dump({"env": env_id, "threads": args.threads, "planner": cfg, "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()
