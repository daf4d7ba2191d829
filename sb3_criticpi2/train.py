"""
Train any of our algorithms (or rl-zoo3's own) with rl-zoo3's ``train``: every zoo flag works unchanged.

Two defaults differ from the zoo's: ``-conf`` is the package's ``hyperparams/<algo>.yml``
(:data:`sb3_criticpi2.zoo.HYPERPARAMS_DIR`, the same from any working directory) when not given, and
``--num-threads`` is 1 (small MLPs on a few shared cores are many times faster on one torch thread;
pass ``--num-threads -1`` for torch's default).
The hyperparameter file is checked first: an unknown algorithm, env id, yaml error or misspelt key
fails with a message naming it, before any env or model is built.

Example::

    python -m sb3_criticpi2.train --algo criticpi2 --env InvertedDoublePendulum-v5 \\
        -conf hyperparams/criticpi2.yml --seed 0 -f logs -tb tb --eval-freq 1000 --eval-episodes 5
"""

import argparse
import difflib
import sys

import gymnasium as gym

from sb3_criticpi2.zoo import check_config, default_config, register


def _zoo_arguments(argv: list[str]) -> argparse.Namespace:
    """The few zoo flags we look at before handing over (parsed the way the zoo parses them)."""
    from rl_zoo3.utils import StoreDict

    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument("--algo", default="ppo")
    parser.add_argument("--env", default="CartPole-v1")
    parser.add_argument("-conf", "--conf-file", default=None)
    parser.add_argument("-params", "--hyperparams", nargs="+", action=StoreDict, default=None)
    parser.add_argument("--num-threads", type=int, default=None)
    parser.add_argument("-n", "--n-timesteps", type=int, default=-1)
    parser.add_argument("--gym-packages", nargs="+", default=[])
    parser.add_argument("-h", "--help", action="store_true")
    return parser.parse_known_args(argv)[0]


def prepare_arguments(argv: list[str]) -> list[str]:
    """
    Check the run's configuration and fill in our defaults.

    :param argv: command-line arguments (without the program name)
    :return: the arguments to give rl-zoo3's ``train``
    """
    import importlib

    args = _zoo_arguments(argv)
    if args.help:
        return argv
    argv = list(argv)
    if args.num_threads is None:
        argv += ["--num-threads", "1"]
    for module in args.gym_packages:
        importlib.import_module(module)
    import rl_zoo3.import_envs  # noqa: F401  (the zoo's env registrations, as its train does)

    if args.env not in gym.envs.registry:
        close = difflib.get_close_matches(args.env, list(gym.envs.registry), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise SystemExit(f"Unknown env id {args.env!r}{hint}")
    config = args.conf_file
    if config is None:
        config = default_config(args.algo)
        if config is not None:
            argv += ["-conf", config]
    try:
        # Without a yaml file of ours the zoo falls back to its own; only the algorithm name is checked then.
        check_config(args.algo, args.env, config or "", args.hyperparams, n_timesteps_given=args.n_timesteps > 0)
    except (ValueError, FileNotFoundError) as e:
        raise SystemExit(f"error: {e}") from e
    return argv


def main(argv: list[str] | None = None) -> None:
    """
    Run rl-zoo3's ``train`` with our algorithms registered.

    :param argv: command-line arguments (default: ``sys.argv[1:]``)
    """
    from rl_zoo3.train import train

    register()
    argv = prepare_arguments(list(sys.argv[1:] if argv is None else argv))
    sys.argv = [sys.argv[0], *argv]
    train()


if __name__ == "__main__":
    main()
