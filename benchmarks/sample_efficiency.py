"""
Sample efficiency of Critic PI2 on the paper's pendulums: the first evaluation step at the threshold, per seed.

A thin front for the suite harness: it runs ``python -m sb3_criticpi2.benchmark --suite`` (one
process per run, the suite's budget and evaluation interval per env: every 250 steps on
InvertedPendulum-v5 to 10,000, every 500 on InvertedDoublePendulum-v5 to 20,000, 5 deterministic
episodes on 5 envs in one batched call, each evaluation after the update that follows its step) into
a log folder, then reads the runs' ``evaluations.npz`` and prints the steps to 1000 / 9,300.

Example::

    python benchmarks/sample_efficiency.py --envs InvertedPendulum-v5 --seeds 0 1 2 3 4 --n-jobs 2 \
        -f logs/sample_efficiency --output benchmarks/results/sample_efficiency_ip.json

Hyperparameters come from the package's ``hyperparams/criticpi2.yml`` (the env's entry) or
``--conf-dir``, overridable with ``--params key:value``; schedules are written as in rl-zoo3
(``learning_rate: lin_0.001``, ``exploration_noise: lin_0.5``). ``--max-steps`` ends every run
earlier. The harness resumes: finished runs in the log folder are read, not rerun, whatever settings
they ran with, so give every setting a log folder of its own.
"""

import argparse
import ast

import numpy as np

from sb3_criticpi2.provenance import write_results
from sb3_criticpi2.report import THRESHOLDS as REPORT_THRESHOLDS
from sb3_criticpi2.report import load_curve, steps_to_threshold
from sb3_criticpi2.suite import SUITE

# The suite's envs with a threshold: the paper's two pendulums.
THRESHOLDS = {env_id: REPORT_THRESHOLDS[env_id] for env_id in SUITE if env_id in REPORT_THRESHOLDS}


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


def zoo_params(overrides: dict) -> list[str]:
    """:return: ``overrides`` as the zoo's ``-params`` values (which it reads with ``eval``)"""
    return [f"{key}:{value!r}" for key, value in overrides.items()]


def collect_results(folder: str, algo: str, envs: list[str], seeds: list[int]) -> list[dict]:
    """
    :param folder: the harness's log folder
    :param algo: algorithm name
    :param envs: env ids
    :param seeds: seeds
    :return: one record per finished (env, seed): evaluation steps and mean returns
    """
    from sb3_criticpi2.benchmark import Run, finished_runs

    done = finished_runs(folder)
    results = []
    for env_id in envs:
        for seed in seeds:
            record = done.get(Run(algo, env_id, seed))
            if record is None:
                raise SystemExit(f"{folder}: no finished {algo} run of {env_id} seed {seed}")
            steps, returns = load_curve(record)
            results.append(
                {"env": env_id, "seed": seed, "steps": steps.tolist(), "returns": returns.tolist(), "run": str(record.path)}
            )
    return results


def steps_to(result: dict, threshold: float) -> int | None:
    """:return: the first evaluation step whose mean return reaches ``threshold``, or None"""
    return steps_to_threshold(np.asarray(result["steps"]), np.asarray(result["returns"]), threshold)


def table(results: list[dict]) -> str:
    """:return: a markdown table of every run's first step at the threshold and its returns"""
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
    parser.add_argument("--envs", nargs="+", default=list(THRESHOLDS))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    parser.add_argument("--n-jobs", type=int, default=2)
    parser.add_argument("--algo", default="criticpi2", help="algorithm name (an ablation, for instance)")
    parser.add_argument("-f", "--log-folder", default="logs/sample_efficiency", help="the harness's log folder")
    parser.add_argument("--conf-dir", default=None, help="folder of <algo>.yml files (default: the package's)")
    parser.add_argument("--max-steps", type=int, default=None, help="end every run at this many env steps")
    parser.add_argument("--params", nargs="*", default=[], help="hyperparameter overrides, key:value")
    parser.add_argument("--output", type=str, default=None, help="write the results as JSON here")
    args = parser.parse_args()

    from sb3_criticpi2 import benchmark

    overrides = parse_overrides(args.params)
    for env_id in args.envs:
        if env_id not in THRESHOLDS:
            raise SystemExit(f"Unknown env {env_id!r}; choose from {sorted(THRESHOLDS)}")
    if args.max_steps is not None and args.max_steps <= 0:
        raise SystemExit(f"--max-steps must be positive, got {args.max_steps}")
    argv = ["--suite", "--algos", args.algo, "--envs", *args.envs, "--seeds", *map(str, args.seeds)]
    argv += ["--n-jobs", str(args.n_jobs), "-f", args.log_folder]
    argv += ["--conf-dir", args.conf_dir] if args.conf_dir else []
    argv += ["-n", str(args.max_steps)] if args.max_steps else []
    argv += ["-params", *zoo_params(overrides)] if overrides else []
    benchmark.main(argv)
    results = collect_results(args.log_folder, args.algo, args.envs, args.seeds)
    print(table(results))
    for env_id in args.envs:
        hits = [steps_to(r, THRESHOLDS[env_id]) for r in results if r["env"] == env_id]
        print(
            f"{env_id}: threshold {THRESHOLDS[env_id]} reached by "
            f"{sum(h is not None for h in hits)}/{len(hits)} seeds at {hits}"
        )
    if args.output:
        write_results(args.output, {"algo": args.algo, "overrides": overrides, "results": results})


if __name__ == "__main__":
    main()
