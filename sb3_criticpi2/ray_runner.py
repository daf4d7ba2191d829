"""
Run the benchmark's cells as Ray tasks (``python -m sb3_criticpi2.benchmark --backend ray``).

Each (algo, env, seed) cell is one task with one CPU (or one GPU with ``gpus_per_run=1``) that runs
:mod:`sb3_criticpi2.train` in a subprocess on whichever node Ray picks. The log folder is assumed
to be shared by all nodes (a network file system): runs land there in rl-zoo3's layout, and each
run's output goes to ``<folder>/benchmark/<algo>_<env>_seed<seed>.log`` as with the local backend.
Every run gets a folder of its own (rl-zoo3's ``--uuid``: ``<env>_<N>_<uuid>``), so cells of one
algorithm and env can run at once on any nodes without racing for a run number. A failed cell is
reported by name with the tail of its log and does not stop the others; Ctrl-C cancels the tasks
not yet finished.

Needs the ``ray`` extra: ``pip install "sb3-criticpi2[ray]"``.
"""

import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from sb3_criticpi2.benchmark import Run

LOG_TAIL_LINES = 20


def _import_ray() -> Any:
    try:
        import ray
    except ImportError as e:
        raise SystemExit('error: --backend ray needs Ray: pip install "sb3-criticpi2[ray]"') from e
    return ray


def _run_cell(command: list[str], log_path: str) -> tuple[int, str]:
    """
    Body of one Ray task: run ``command`` (its first element is replaced by this node's Python).

    :param command: the train command line
    :param log_path: where its output goes (on the shared log folder)
    :return: exit status and the last lines of its output
    """
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    Path(log_path).parent.mkdir(parents=True, exist_ok=True)
    with open(log_path, "w") as log:
        rc = subprocess.call([sys.executable, *command[1:]], stdout=log, stderr=subprocess.STDOUT)
    with open(log_path) as log:
        tail = "".join(log.readlines()[-LOG_TAIL_LINES:])
    return rc, tail


def run_matrix_ray(
    runs: "list[Run]",
    commands: "Callable[[Run], list[str]]",
    log_dir: Path,
    address: str | None = None,
    gpus_per_run: float = 0.0,
) -> "dict[Run, int]":
    """
    Run the cells as Ray tasks on a running cluster (``address``) or on a local one.

    :param runs: the cells to run
    :param commands: the train command line of a cell (it must include ``--uuid``)
    :param log_dir: folder of the per-run logs, on the shared log folder
    :param address: Ray cluster address (``"auto"``, ``"ray://host:10001"``, ...); None starts a local
        cluster unless this process is connected to one already
    :param gpus_per_run: GPUs each task asks for (0: one CPU each)
    :return: exit status of each run
    """
    ray = _import_ray()
    if not ray.is_initialized():
        ray.init(address=address, log_to_driver=False)
    resources: dict[str, float] = {"num_cpus": 1}
    if gpus_per_run:
        resources["num_gpus"] = gpus_per_run
    task = ray.remote(**resources)(_run_cell)
    pending: dict[Any, tuple[Run, float]] = {}
    for run in runs:
        log_path = log_dir / f"{run.algo}_{run.env}_seed{run.seed}.log"
        pending[task.remote(commands(run), str(log_path))] = (run, time.time())
        print(f"queued {run.algo} {run.env} seed {run.seed} (log: {log_path})", flush=True)
    status: dict[Run, int] = {}
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                run, start = pending.pop(ref)
                try:
                    rc, tail = ray.get(ref)
                except ray.exceptions.RayError as e:  # the task itself died (node lost, out of memory, ...)
                    rc, tail = -1, f"{type(e).__name__}: {e}"
                status[run] = rc
                if rc == 0:
                    print(f"done   {run.algo} {run.env} seed {run.seed}: {time.time() - start:.0f} s", flush=True)
                else:
                    print(f"FAILED {run.algo} {run.env} seed {run.seed} (exit {rc}); log tail:\n{tail}", flush=True)
    except KeyboardInterrupt:
        for ref in pending:
            ray.cancel(ref, force=True)
        print(f"cancelled {len(pending)} unfinished run(s)", flush=True)
        raise
    return status
