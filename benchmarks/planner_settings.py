"""
Returns of trained Critic PI2 models when they act with other planner settings, or with the actor alone.

Each saved model plays the same deterministic evaluation episodes (reset seeds ``--reset-seed``,
``--reset-seed + 1``, ...) once per setting: the actor's mean action alone (``actor``), the planner it
was trained with (``trained``), and planners with more candidates, more iterations, a longer horizon
or a non-greedy pick. The networks stay fixed, so the difference between two settings is what the
planner itself adds on top of what the model, the critic and the actor know, paired over the same
starts. It does not show what the setting would give in training, where the planner also chooses
the data (its value there is judged by the suite).

A setting is ``name`` or ``name:key=value,key=value`` over :class:`sb3_criticpi2.planner.PlannerConfig`
fields, applied to the model's own planner settings; ``actor`` and ``trained`` are built in. Values
are Python literals; ``n_samples`` may be written ``<n>*A`` for n times the action dimension.

Example::

    python benchmarks/planner_settings.py logs/suite/criticpi2/HalfCheetah-v5_*/HalfCheetah-v5.zip \\
        --env HalfCheetah-v5 --episodes 3 --output benchmarks/results/planner_settings_halfcheetah.json
"""

import argparse
import ast
import dataclasses
import time

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_criticpi2 import CriticPI2
from sb3_criticpi2.planner import PlannerConfig
from sb3_criticpi2.provenance import write_results

DEFAULT_SETTINGS = (
    "actor",
    "trained",
    "k32A:n_samples=32*A",
    "m6:n_iterations=6",
    "m6_k32A:n_iterations=6,n_samples=32*A",
    "h10:horizon=10",
    "nongreedy:greedy=False",
    "std025:init_std=0.25",
)


def parse_setting(spec: str, act_dim: int) -> tuple[str, dict | None]:
    """
    :param spec: ``name`` or ``name:key=value,...`` (see the module docstring)
    :param act_dim: the action dimension A, for ``n_samples=<n>*A``
    :return: the setting's name and its planner overrides (None for the actor alone)
    """
    name, _, body = spec.partition(":")
    if name in ("actor", "trained"):
        if body:
            raise ValueError(f"setting {spec!r}: the built-in {name!r} takes no overrides")
        return name, None if name == "actor" else {}
    if not body:
        raise ValueError(f"setting {spec!r} has no overrides: write name:key=value,...")
    fields = {f.name for f in dataclasses.fields(PlannerConfig)}
    overrides = {}
    for item in body.split(","):
        key, sep, value = item.partition("=")
        if not sep or key not in fields:
            raise ValueError(f"setting {spec!r}: {item!r} is not key=value over PlannerConfig fields {sorted(fields)}")
        if key == "n_samples" and value.endswith("*A"):
            overrides[key] = int(value[:-2]) * act_dim
        else:
            overrides[key] = ast.literal_eval(value)
    return name, overrides


def play(model: BaseAlgorithm, env: gym.Env, episodes: int, reset_seed: int) -> tuple[list[float], float]:
    """
    :return: the undiscounted return of each deterministic episode, and the median ms per ``predict``
    """
    returns, times = [], []
    for episode in range(episodes):
        obs, _ = env.reset(seed=reset_seed + episode)
        total, done = 0.0, False
        while not done:
            start = time.perf_counter()
            action, _ = model.predict(obs, deterministic=True)
            times.append(time.perf_counter() - start)
            obs, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    return returns, 1e3 * float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("models", nargs="+", help="saved Critic PI2 models (.zip)")
    parser.add_argument("--env", required=True, help="gymnasium id the models were trained on")
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--reset-seed", type=int, default=1000)
    parser.add_argument("--settings", nargs="+", default=list(DEFAULT_SETTINGS))
    parser.add_argument("--output", required=True)
    args = parser.parse_args()
    th.set_num_threads(1)
    env = gym.make(args.env)
    act_dim = int(np.prod(env.action_space.shape))
    settings = [parse_setting(spec, act_dim) for spec in args.settings]  # bad specs fail before any episode
    names = [name for name, _ in settings]
    if len(set(names)) != len(names):
        raise ValueError(f"setting names must be unique, got {names}")
    if "trained" not in names:
        raise ValueError(f"the settings must include 'trained', which the others are compared with, got {names}")
    per_model = []
    for path in args.models:
        model = CriticPI2.load(path, device="cpu")
        base = model.policy.planner_config
        row = {"model": path, "settings": {}}
        for name, overrides in settings:
            model.policy.plan_in_predict = overrides is not None
            model.policy.planner_config = dataclasses.replace(base, **(overrides or {}))
            returns, ms = play(model, env, args.episodes, args.reset_seed)
            row["settings"][name] = {"returns": returns, "mean": float(np.mean(returns)), "ms_per_step": ms}
            print(f"{path} {name}: {np.mean(returns):.1f} ({ms:.2f} ms/step)", flush=True)
        per_model.append(row)
    summary = {}
    trained = np.array([row["settings"]["trained"]["mean"] for row in per_model])
    for name in names:
        means = np.array([row["settings"][name]["mean"] for row in per_model])
        summary[name] = {
            "mean": float(means.mean()),
            "mean_minus_trained": float((means - trained).mean()),
            "models_above_trained": int((means > trained).sum()),
            "ms_per_step": float(np.median([row["settings"][name]["ms_per_step"] for row in per_model])),
        }
    write_results(
        args.output,
        {
            "env": args.env,
            "episodes": args.episodes,
            "reset_seed": args.reset_seed,
            "settings": args.settings,
            "summary": summary,
            "models": per_model,
        },
    )
    for name, s in summary.items():
        above = f"{s['models_above_trained']}/{len(per_model)}"
        diff = f"{s['mean_minus_trained']:+8.1f}"
        print(f"{name:>12}: {s['mean']:9.1f}  vs trained {diff}  above on {above}  {s['ms_per_step']:.2f} ms")


if __name__ == "__main__":
    main()
