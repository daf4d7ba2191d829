"""
Train Critic PI2 on one env with its entry of the package's ``hyperparams/criticpi2.yml`` (the env's
own, else ``default``), evaluate it, and say where the model and the logs went.

Example::

    python -m sb3_criticpi2.quickstart --env InvertedPendulum-v5 --n-timesteps 10000 --output runs/quickstart
"""

import argparse
import warnings
from pathlib import Path

import gymnasium as gym
import torch as th
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from tqdm import TqdmExperimentalWarning

from sb3_criticpi2.criticpi2 import CriticPI2
from sb3_criticpi2.zoo import model_arguments


def main(argv: list[str] | None = None) -> None:
    """
    Command-line entry point.

    :param argv: command-line arguments (default: ``sys.argv[1:]``)
    """
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="InvertedPendulum-v5", help="gymnasium env id")
    parser.add_argument("--n-timesteps", type=int, default=10000, help="env steps to train")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument("--output", default="runs/quickstart", help="folder for the model and tensorboard logs")
    parser.add_argument("-conf", "--conf-file", default=None, help="zoo yaml file (default: the package's criticpi2.yml)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1 is fastest for these small MLPs)")
    parser.add_argument("--verbose", type=int, default=0, help="1: SB3's log tables instead of the progress bar")
    args = parser.parse_args(argv)

    try:
        gym.spec(args.env)
    except gym.error.Error as e:
        raise SystemExit(f"Unknown env id {args.env!r}: {e}") from e
    try:
        # "lin_0.5" as the zoo reads it: over this run's --n-timesteps.
        params, _, source = model_arguments("criticpi2", args.env, args.conf_file)
    except (ValueError, FileNotFoundError) as e:
        raise SystemExit(f"error: {e}") from e
    th.set_num_threads(args.threads)
    print(f"hyperparameters: {source}")

    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    model = CriticPI2("MlpPolicy", args.env, seed=args.seed, verbose=args.verbose, tensorboard_log=str(out / "tb"), **params)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TqdmExperimentalWarning)  # SB3's progress bar is tqdm.rich
        model.learn(args.n_timesteps, progress_bar=args.verbose == 0)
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
