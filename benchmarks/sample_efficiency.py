"""
Sample efficiency of Critic PI2: seeds x envs, deterministic evaluation at fixed env steps, steps-to-threshold table.

Example::

    python benchmarks/sample_efficiency.py --envs InvertedPendulum-v5 --seeds 0 1 2 3 4 --n-jobs 2 \
        --output benchmarks/results/sample_efficiency_ip.json

Each run is a separate process with ``torch.set_num_threads(1)``. Hyperparameters come from
the package's ``hyperparams/criticpi2.yml`` (the env's entry), overridable with ``--params key:value``; schedules
are written as in rl-zoo3 (``learning_rate: lin_0.001``, ``exploration_noise: lin_0.5``). Every run
is one ``learn(n_timesteps)`` call, as a user runs it (so schedules see the whole run); the model is
evaluated after the update that follows each evaluation step, and a ``--max-steps`` cut stops the
run there.
"""

import argparse
import ast
import multiprocessing as mp
import os
import time

import numpy as np

from sb3_criticpi2.provenance import write_results

THRESHOLDS = {"InvertedPendulum-v5": 1000.0, "InvertedDoublePendulum-v5": 9300.0}
# Evaluation points: dense where the bars are, sparse later (an evaluation of 5 full episodes plans 5,000 steps).
SCHEDULES = {
    "InvertedPendulum-v5": [250, 500, 750, 1000, 1250, 1500, 1750, 2000, 3000, 5000, 10_000],
    "InvertedDoublePendulum-v5": [500, 1000, 1500, 2000, 2500, 3000, 3500, 4000, 4500, 5000, 10_000, 15_000, 20_000],
}


def load_hyperparams(env_id: str, overrides: dict) -> tuple[dict, int]:
    """
    The env's entry of the package's ``hyperparams/criticpi2.yml`` (read and checked as the zoo CLI does),
    with overrides.

    :param env_id: gymnasium env id
    :param overrides: constructor arguments that replace the file's
    :return: keyword arguments for :class:`CriticPI2` (see :func:`sb3_criticpi2.zoo.model_arguments`)
        and the entry's ``n_timesteps``
    """
    from sb3_criticpi2.zoo import model_arguments

    params, n_timesteps, source = model_arguments("criticpi2", env_id, overrides=overrides)
    if n_timesteps is None:
        raise SystemExit(f"{source}: no n_timesteps")
    return params, n_timesteps


def parse_overrides(items: list[str]) -> dict:
    """
    :param items: ``key:value`` strings; values are Python literals, or strings when they do not parse
    :return: constructor arguments
    """
    overrides = {}
    for item in items:
        key, sep, value = item.partition(":")
        if not sep:
            raise SystemExit(f"--params takes key:value pairs, got {item!r}")
        try:
            overrides[key] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            overrides[key] = value
    return overrides


def run_one(job: tuple[str, int, list[int], dict, int]) -> dict:
    env_id, seed, schedule, overrides, n_eval_episodes = job
    import gymnasium as gym
    import torch
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.evaluation import evaluate_policy

    from sb3_criticpi2 import CriticPI2

    torch.set_num_threads(1)
    params, n_timesteps = load_hyperparams(env_id, overrides)
    if schedule[-1] > n_timesteps:
        raise SystemExit(f"{env_id}: evaluation at {schedule[-1]} steps after the run's n_timesteps {n_timesteps}")
    env = gym.make(env_id)
    # One env per evaluation episode: the planner plans them all in one batched call.
    eval_env = make_vec_env(env_id, n_envs=n_eval_episodes, seed=10_000 + seed)
    model = CriticPI2("MlpPolicy", env, seed=seed, **params)
    returns, times, steps = [], [], []
    start = time.perf_counter()

    def evaluate() -> None:
        mean, _ = evaluate_policy(model, eval_env, n_eval_episodes=n_eval_episodes, deterministic=True)
        steps.append(model.num_timesteps)  # the evaluation step unless train_freq does not divide it
        returns.append(float(mean))
        times.append(time.perf_counter() - start)
        print(f"{env_id} seed {seed} step {steps[-1]}: {mean:.1f} ({times[-1]:.0f}s)", flush=True)

    class Evaluation(BaseCallback):
        """Evaluates at a rollout's start, so after the update of the steps before it; stops after the last."""

        def _on_rollout_start(self) -> None:
            if len(returns) < len(schedule) and self.num_timesteps >= schedule[len(returns)]:
                evaluate()

        def _on_step(self) -> bool:
            return len(returns) < len(schedule)

    model.learn(n_timesteps, callback=Evaluation())
    if len(returns) < len(schedule):  # the last evaluation step is n_timesteps: after the final update
        evaluate()
    return {"env": env_id, "seed": seed, "steps": steps, "returns": returns, "wall_s": times}


def steps_to(result: dict, threshold: float) -> int | None:
    for step, ret in zip(result["steps"], result["returns"], strict=True):
        if ret >= threshold:
            return step
    return None


def table(results: list[dict]) -> str:
    lines = ["| env | seed | first step >= threshold | return at last step | returns |", "|---|---|---|---|---|"]
    for r in sorted(results, key=lambda r: (r["env"], r["seed"])):
        hit = steps_to(r, THRESHOLDS.get(r["env"], np.inf))
        series = ", ".join(f"{s}:{v:.0f}" for s, v in zip(r["steps"], r["returns"], strict=True))
        lines.append(
            f"| {r['env']} | {r['seed']} | {hit if hit is not None else 'not reached'} | {r['returns'][-1]:.0f} | {series} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", nargs="+", default=list(SCHEDULES))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    parser.add_argument("--n-jobs", type=int, default=2)
    parser.add_argument("--n-eval-episodes", type=int, default=5)
    parser.add_argument("--max-steps", type=int, default=None, help="cut every schedule at this many env steps")
    parser.add_argument("--params", nargs="*", default=[], help="hyperparameter overrides, key:value")
    parser.add_argument("--output", type=str, default=None, help="write the results as JSON here")
    args = parser.parse_args()

    overrides = parse_overrides(args.params)
    for env_id in args.envs:
        if env_id not in SCHEDULES:
            raise SystemExit(f"Unknown env {env_id!r}; choose from {sorted(SCHEDULES)}")
    jobs = []
    for env_id in args.envs:
        schedule = [s for s in SCHEDULES[env_id] if args.max_steps is None or s <= args.max_steps]
        jobs += [(env_id, seed, schedule, overrides, args.n_eval_episodes) for seed in args.seeds]
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    with mp.get_context("spawn").Pool(args.n_jobs) as pool:
        results = pool.map(run_one, jobs, chunksize=1)
    print(table(results))
    for env_id in args.envs:
        hits = [steps_to(r, THRESHOLDS[env_id]) for r in results if r["env"] == env_id]
        print(
            f"{env_id}: threshold {THRESHOLDS[env_id]} reached by "
            f"{sum(h is not None for h in hits)}/{len(hits)} seeds at {hits}"
        )
    if args.output:
        write_results(args.output, {"overrides": overrides, "results": results})


if __name__ == "__main__":
    main()
