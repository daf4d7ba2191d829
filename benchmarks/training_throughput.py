"""
Training throughput: env steps per second of a full ``learn()`` on InvertedDoublePendulum-v5, Critic PI2
beside SAC, in one process with ``torch.set_num_threads(1)``.

Critic PI2 runs with its yaml entry (``hyperparams/criticpi2.yml``, overridable with ``--params
key:value``), SAC with SB3's defaults; ``--variant key:value`` adds a third model, Critic PI2 with
those overrides on top. They alternate in chunks of ``--chunk`` steps, so machine noise hits all
alike; the table gives the throughput of each over the whole run and the median over chunks after
learning starts.

Example::

    python benchmarks/training_throughput.py --steps 5000 --output benchmarks/results/training_throughput.json

Profile one of them with py-spy (``--only`` runs a single algorithm)::

    py-spy record -o profile.txt -f raw -- python benchmarks/training_throughput.py --only criticpi2

Two Critic PI2 settings beside SAC in one process::

    python benchmarks/training_throughput.py --env HalfCheetah-v5 --variant bf16_training:False
"""

import argparse
import time

import gymnasium as gym
import numpy as np
import torch as th
from sample_efficiency import load_hyperparams, parse_overrides  # same folder: the env's yaml entry, as there
from stable_baselines3 import SAC

from sb3_criticpi2 import CriticPI2
from sb3_criticpi2.provenance import write_results


def make_models(env_id: str, seed: int, only: str | None, overrides: dict, variant: dict | None = None) -> dict:
    models = {}
    if only in (None, "criticpi2"):
        params, _ = load_hyperparams(env_id, overrides)
        models["criticpi2"] = CriticPI2("MlpPolicy", gym.make(env_id), seed=seed, **params)
        if variant:
            params, _ = load_hyperparams(env_id, {**overrides, **variant})
            models["criticpi2_variant"] = CriticPI2("MlpPolicy", gym.make(env_id), seed=seed, **params)
    if only in (None, "sac"):
        models["sac"] = SAC("MlpPolicy", gym.make(env_id), seed=seed)
    return models


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="InvertedDoublePendulum-v5")
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--chunk", type=int, default=500, help="env steps per alternation")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1 on a shared CPU)")
    parser.add_argument("--only", choices=["criticpi2", "sac"], default=None)
    parser.add_argument("--params", nargs="*", default=[], help="Critic PI2 hyperparameter overrides, key:value")
    parser.add_argument("--variant", nargs="*", default=[], help="a second Critic PI2 with these overrides on top, key:value")
    parser.add_argument("--output", default=None, help="write the table as JSON here")
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    overrides = parse_overrides(args.params)
    variant = parse_overrides(args.variant)
    if variant and args.only == "sac":
        parser.error("--variant is a Critic PI2 setting; --only sac runs none")
    models = make_models(args.env, args.seed, args.only, overrides, variant)
    chunks: dict[str, list[float]] = {name: [] for name in models}
    for _ in range(0, args.steps, args.chunk):
        for name, model in models.items():
            start = time.perf_counter()
            model.learn(args.chunk, reset_num_timesteps=False)
            chunks[name].append(time.perf_counter() - start)
    rows = {}
    for name, times in chunks.items():
        t = np.array(times)
        learning_starts = models[name].learning_starts
        later = t[np.arange(len(t)) * args.chunk >= learning_starts]
        rows[name] = dict(
            steps=args.steps,
            wall_s=float(t.sum()),
            steps_per_s=float(args.steps / t.sum()),
            median_steps_per_s_after_learning_starts=float(args.chunk / np.median(later)) if len(later) else None,
            ms_per_step=float(1000.0 * t.sum() / args.steps),
        )
    print(f"{args.env}, {args.steps} env steps, torch threads {args.threads}")
    print("| algorithm | wall s | env steps/s | ms/step | median steps/s after learning starts |\n|---|---|---|---|---|")
    for name, r in rows.items():
        median = r["median_steps_per_s_after_learning_starts"]
        print(f"| {name} | {r['wall_s']:.1f} | {r['steps_per_s']:.1f} | {r['ms_per_step']:.2f} | {median:.1f} |")
    if "sac" in rows:
        for name in ("criticpi2", "criticpi2_variant"):
            if name in rows:
                print(f"{name} / SAC throughput: {rows[name]['steps_per_s'] / rows['sac']['steps_per_s']:.2f}")
    if args.output:
        results = {"env": args.env, "threads": args.threads, "overrides": overrides, "variant": variant, "rows": rows}
        write_results(args.output, results)


if __name__ == "__main__":
    main()
