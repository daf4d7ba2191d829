"""
Train Critic PI2 on one env, evaluate it, and say where the model and the logs went.

Example::

    python -m sb3_criticpi2.quickstart --env InvertedPendulum-v5 --n-timesteps 5000 --output runs/quickstart
"""

import argparse
from pathlib import Path

import gymnasium as gym
import torch as th
import yaml
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

from sb3_criticpi2.criticpi2 import CriticPI2
from sb3_criticpi2.zoo import preprocess_schedules

HYPERPARAMS = Path(__file__).resolve().parent.parent / "hyperparams" / "criticpi2.yml"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="InvertedPendulum-v5", help="gymnasium env id")
    parser.add_argument("--n-timesteps", type=int, default=5000, help="env steps to train")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument("--output", default="runs/quickstart", help="folder for the model and tensorboard logs")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1 is fastest for these small MLPs)")
    args = parser.parse_args()

    th.set_num_threads(args.threads)
    try:
        gym.spec(args.env)
    except gym.error.Error as e:
        raise SystemExit(f"Unknown env id {args.env!r}: {e}") from e
    params: dict = {}
    if HYPERPARAMS.exists():
        with open(HYPERPARAMS) as f:
            params = dict((yaml.safe_load(f) or {}).get(args.env, {}))
    for key in ("n_timesteps", "policy", "n_envs"):
        params.pop(key, None)
    params = preprocess_schedules(params)  # "lin_0.5" as the zoo reads it: over this run's --n-timesteps

    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    model = CriticPI2("MlpPolicy", args.env, seed=args.seed, verbose=1, tensorboard_log=str(out / "tb"), **params)
    model.learn(args.n_timesteps, progress_bar=False)
    model.save(out / "criticpi2")
    eval_env = Monitor(gym.make(args.env))
    eval_env.reset(seed=args.seed + 10_000)
    mean, std = evaluate_policy(model, eval_env, n_eval_episodes=args.eval_episodes, deterministic=True)
    print(
        f"\n{args.env}: evaluation return {mean:.1f} +- {std:.1f} over {args.eval_episodes} episodes "
        f"after {args.n_timesteps} steps"
    )
    print(f"model: {out / 'criticpi2.zip'}")
    print(f"tensorboard logs: {out / 'tb'}  (tensorboard --logdir {out / 'tb'})")


if __name__ == "__main__":
    main()
