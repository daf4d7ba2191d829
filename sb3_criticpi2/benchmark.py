"""
Run the matrix algorithms x envs x seeds through :mod:`sb3_criticpi2.train`, one process per run.

Runs land in rl-zoo3's layout (``<folder>/<algo>/<env>_<run>/``: ``evaluations.npz``, monitor csv,
``<env>/config.yml``, the final model) and each run's output goes to
``<folder>/benchmark/<algo>_<env>_seed<seed>.log``. A run counts as finished when its final model
exists and holds at least the requested number of env steps; finished runs are skipped, so an
interrupted benchmark resumes where it stopped. Runs of one algorithm and env start one after the
other, each once the one before it has made its run folder (the zoo numbers them as they start),
and then run side by side.

``--backend ray`` runs every cell as a Ray task instead, on a local cluster or on the one at
``--address`` (:mod:`sb3_criticpi2.ray_runner`): the log folder must be shared by the nodes, and each
run gets a folder of its own (``<env>_<N>_<uuid>``), so any cells may run at once.

Example::

    python -m sb3_criticpi2.benchmark --algos criticpi2 pi2 mpc ddpg sac \\
        --envs InvertedPendulum-v5 InvertedDoublePendulum-v5 --seeds 0 1 2 3 4 --n-jobs 2 -f logs
    python -m sb3_criticpi2.benchmark --backend ray --address auto --algos criticpi2 sac \\
        --envs InvertedDoublePendulum-v5 --seeds 0 1 2 3 4 -f /shared/logs
"""

import argparse
import itertools
import json
import os
import subprocess
import sys
import threading
import time
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import yaml
from rl_zoo3.utils import get_latest_run_id

from sb3_criticpi2.suite import SUITE, SUITE_ALGOS
from sb3_criticpi2.zoo import check_config, default_config, hyperparams_entry, load_hyperparams, register


@dataclass(frozen=True)
class Run:
    """One cell of the matrix."""

    algo: str
    env: str
    seed: int


@dataclass(frozen=True)
class RunRecord:
    """A run folder of the zoo layout and what it says about itself."""

    path: Path
    algo: str
    env: str
    seed: int
    n_timesteps: int  # env steps the run was asked for
    done_timesteps: int | None  # env steps held by its final model; None: no final model


def _model_timesteps(model_path: Path) -> int | None:
    """:return: ``num_timesteps`` stored in an SB3 zip, or None when missing or unreadable."""
    try:
        with zipfile.ZipFile(model_path) as archive:
            data = json.loads(archive.read("data"))
        return int(data["num_timesteps"])
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        return None


def find_runs(folder: str | Path) -> list[RunRecord]:
    """
    Every zoo run folder under ``folder`` (``<folder>/<algo>/<env>_<run>/<env>/args.yml``).

    :param folder: the log folder (``-f``)
    :return: the runs found, sorted by path
    """
    records = []
    for args_path in sorted(Path(folder).glob("*/*/*/args.yml")):
        run_dir = args_path.parent.parent
        try:
            with open(args_path) as f:
                args = yaml.load(f, Loader=yaml.UnsafeLoader)
            with open(args_path.parent / "config.yml") as f:
                config = yaml.load(f, Loader=yaml.UnsafeLoader)
        except (OSError, yaml.YAMLError):
            continue
        if not isinstance(args, dict):
            continue
        env_id = str(args["env"])
        requested = int(args.get("n_timesteps", -1))
        if requested <= 0:
            requested = int(float(dict(config).get("n_timesteps", 0)))
        records.append(
            RunRecord(
                path=run_dir,
                algo=str(args["algo"]),
                env=env_id,
                seed=int(args["seed"]),
                n_timesteps=requested,
                done_timesteps=_model_timesteps(run_dir / f"{env_id}.zip"),
            )
        )
    return records


def is_finished(record: RunRecord) -> bool:
    """:return: whether the run's final model holds the env steps it was asked for."""
    return record.done_timesteps is not None and record.done_timesteps >= record.n_timesteps


def finished_runs(folder: str | Path) -> dict[Run, RunRecord]:
    """:return: the latest finished run folder of each (algo, env, seed): the one whose final model was saved last."""
    out: dict[Run, RunRecord] = {}
    saved: dict[Run, float] = {}
    for record in find_runs(folder):
        if is_finished(record):
            run = Run(record.algo, record.env, record.seed)
            mtime = (record.path / f"{record.env}.zip").stat().st_mtime
            if run not in out or mtime >= saved[run]:
                out[run], saved[run] = record, mtime
    return out


def train_command(run: Run, folder: str, config: str | None, extra: list[str]) -> list[str]:
    """
    :param run: the cell
    :param folder: log folder
    :param config: hyperparameter file; None: the package's own (resolved where the run starts)
    :param extra: further zoo flags
    :return: the command line of one run
    """
    return [
        sys.executable,
        "-m",
        "sb3_criticpi2.train",
        "--algo",
        run.algo,
        "--env",
        run.env,
        "--seed",
        str(run.seed),
        "-f",
        folder,
        *(["-conf", config] if config is not None else []),
        *extra,
    ]


def run_matrix(
    runs: list[Run],
    commands: Callable[[Run], list[str]],
    folder: str,
    n_jobs: int,
) -> dict[Run, int]:
    """
    Run the given cells, ``n_jobs`` at a time, in order.

    The zoo numbers a run's folder (``<env>_<N>``) when the run sets up, so two runs of one algorithm
    and env started together would take the same number: the next such run starts once the one
    before it has made its folder (or exited). Then they run side by side.

    :param runs: the cells to run
    :param commands: the train command line of a cell
    :param folder: log folder
    :param n_jobs: parallel processes
    :return: exit status of each run
    """
    log_dir = Path(folder) / "benchmark"
    log_dir.mkdir(parents=True, exist_ok=True)
    pending = list(runs)
    starting: set[tuple[str, str]] = set()  # (algo, env) whose run has not made its folder yet
    status: dict[Run, int] = {}
    lock = threading.Condition()

    def take() -> Run | None:
        with lock:
            while True:
                if not pending:
                    return None
                for i, run in enumerate(pending):
                    if (run.algo, run.env) not in starting:
                        starting.add((run.algo, run.env))
                        return pending.pop(i)
                lock.wait()

    def started(run: Run) -> None:
        with lock:
            starting.discard((run.algo, run.env))
            lock.notify_all()

    def worker() -> None:
        while (run := take()) is not None:
            log_path = log_dir / f"{run.algo}_{run.env}_seed{run.seed}.log"
            start = time.time()
            print(f"start  {run.algo} {run.env} seed {run.seed} (log: {log_path})", flush=True)
            runs_dir = str(Path(folder) / run.algo)
            before = get_latest_run_id(runs_dir, run.env)  # the zoo's own numbering of run folders
            with open(log_path, "w") as log:
                process = subprocess.Popen(commands(run), stdout=log, stderr=subprocess.STDOUT)
                try:
                    while process.poll() is None and get_latest_run_id(runs_dir, run.env) == before:
                        time.sleep(0.2)
                finally:
                    started(run)
                rc = process.wait()
            outcome = "done" if rc == 0 else f"FAILED (exit {rc})"
            print(f"{outcome} {run.algo} {run.env} seed {run.seed}: {time.time() - start:.0f} s", flush=True)
            with lock:
                status[run] = rc

    threads = [threading.Thread(target=worker) for _ in range(max(1, n_jobs))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return status


def main(argv: list[str] | None = None) -> None:
    """
    Command-line entry point.

    :param argv: command-line arguments (default: ``sys.argv[1:]``)
    """
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algos", nargs="+", default=None, help="algorithm names (see sb3_criticpi2.zoo)")
    parser.add_argument("--envs", nargs="+", default=None, help="gymnasium env ids")
    parser.add_argument(
        "--suite",
        action="store_true",
        help="the six-env suite (sb3_criticpi2.suite): its budgets and evaluation intervals per env; "
        "default --algos criticpi2 sac and every suite env",
    )
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    parser.add_argument("--n-jobs", type=int, default=1, help="runs in parallel (one process each)")
    parser.add_argument("-f", "--log-folder", default="logs")
    parser.add_argument("--conf-dir", default=None, help="folder of <algo>.yml files (default: hyperparams/)")
    parser.add_argument("-n", "--n-timesteps", type=int, default=-1, help="env steps per run (default: the yaml's)")
    parser.add_argument("--eval-freq", type=int, default=None, help="env steps between evaluations (default 1000)")
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument("--n-eval-envs", type=int, default=5, help="evaluation envs (one batched planner call)")
    parser.add_argument("--dry-run", action="store_true", help="print what would run")
    parser.add_argument(
        "--backend",
        choices=("local", "ray"),
        default="local",
        help="local: subprocesses on this machine; ray: one Ray task per run (needs the ray extra)",
    )
    parser.add_argument("--address", default=None, help="Ray cluster address (e.g. auto); default: a local cluster")
    parser.add_argument("--gpus-per-run", type=float, default=0.0, help="GPUs each Ray task asks for (ray backend)")
    args, zoo_extra = parser.parse_known_args(argv)
    if args.suite:
        args.algos = args.algos or list(SUITE_ALGOS)
        args.envs = args.envs or list(SUITE)
        outside = sorted(set(args.envs) - set(SUITE))
        if outside:
            raise SystemExit(f"error: --suite: {outside} not in the suite {sorted(SUITE)}")
    if not args.algos or not args.envs:
        raise SystemExit("error: give --algos and --envs (or --suite)")

    if args.backend == "local" and (args.address or args.gpus_per_run):
        raise SystemExit("error: --address and --gpus-per-run need --backend ray")
    register()
    configs: dict[str, str | None] = {}
    targets: dict[tuple[str, str], int] = {}  # env steps each (algo, env) is asked for
    for algo in args.algos:
        config = os.path.join(args.conf_dir, f"{algo}.yml") if args.conf_dir else default_config(algo)
        if config is None:
            raise SystemExit(f"error: no hyperparams/{algo}.yml for algorithm {algo!r}; give --conf-dir")
        for env_id in args.envs:
            try:
                check_config(algo, env_id, config, n_timesteps_given=args.n_timesteps > 0 or args.suite)
                _, entry = hyperparams_entry(load_hyperparams(config), env_id, config)
            except (ValueError, FileNotFoundError) as e:
                raise SystemExit(f"error: {e}") from e
            if args.n_timesteps > 0:
                targets[algo, env_id] = args.n_timesteps
            elif args.suite:
                targets[algo, env_id] = SUITE[env_id].budget
            else:
                targets[algo, env_id] = int(float(entry["n_timesteps"]))
        # The package's own file is left to each run to find: on a cluster it lies elsewhere on every node.
        configs[algo] = None if not args.conf_dir else os.path.abspath(config)

    extra = [
        "--eval-episodes",
        str(args.eval_episodes),
        "--n-eval-envs",
        str(args.n_eval_envs),
        *zoo_extra,
    ]

    def run_flags(run: Run) -> list[str]:
        """The budget and evaluation interval of one cell."""
        steps = targets[run.algo, run.env] if args.suite or args.n_timesteps > 0 else -1
        freq = args.eval_freq or (SUITE[run.env].eval_freq if args.suite else 1000)
        return ["-n", str(steps), "--eval-freq", str(freq)]

    done = finished_runs(args.log_folder)
    todo = []
    for algo, env_id, seed in itertools.product(args.algos, args.envs, args.seeds):
        run = Run(algo, env_id, seed)
        if run in done and done[run].done_timesteps >= targets[algo, env_id]:
            print(f"skip   {algo} {env_id} seed {seed}: finished in {done[run].path}")
        else:
            todo.append(run)
    where = "as Ray tasks" if args.backend == "ray" else f"{args.n_jobs} at a time"
    print(f"{len(todo)} runs to do, {where}")
    folder = args.log_folder
    if args.backend == "ray":
        folder = os.path.abspath(folder)  # the same path on every node of the shared file system
        extra = [*extra, "--uuid"]  # a run folder of its own: no two runs race for a run number

    def command(run: Run) -> list[str]:
        return train_command(run, folder, configs[run.algo], [*run_flags(run), *extra])

    if args.dry_run:
        for run in todo:
            print(" ".join(command(run)))
        return
    if not todo:
        return
    if args.backend == "ray":
        from sb3_criticpi2.ray_runner import run_matrix_ray

        status = run_matrix_ray(todo, command, Path(folder) / "benchmark", args.address, args.gpus_per_run)
    else:
        status = run_matrix(todo, command, folder, args.n_jobs)
    failed = [run for run, rc in status.items() if rc != 0]
    if failed:
        raise SystemExit(f"{len(failed)} run(s) failed: " + ", ".join(f"{r.algo}/{r.env}/seed{r.seed}" for r in failed))


if __name__ == "__main__":
    main()
