"""
What produced a measurement: the command, the code's commit, the date, the CPU and the torch build.

Every benchmark script and :mod:`sb3_criticpi2.report` write their JSON through :func:`write_results`,
so a results file says where it came from without its name having to.
"""

import datetime
import json
import platform
import subprocess
import sys
from pathlib import Path
from typing import Any

import torch as th


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(
            ["git", *args], cwd=Path(__file__).resolve().parent, capture_output=True, text=True, timeout=10, check=True
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip()


def cpuinfo(field: str) -> str:
    """:return: a field of the first CPU in ``/proc/cpuinfo`` (Linux), ``""`` where there is none"""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.split(":", 1)[0].strip() == field:
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return ""


def cpu_model() -> str:
    """:return: the CPU's model name (``/proc/cpuinfo`` on Linux, else what :mod:`platform` knows)"""
    return cpuinfo("model name") or platform.processor() or platform.machine()


def run_record() -> dict[str, Any]:
    """
    :return: the command line, commit (with ``-dirty`` when the work tree has uncommitted changes; None
        outside a git checkout), UTC date, CPU model, family (``/proc/cpuinfo``: AMD's model name does
        not tell an EPYC's generations apart) and the vector extension torch dispatches to, whether it
        has AMX tiles, what ``bf16_training="auto"`` resolves to on it, torch version, torch threads,
        Python version and platform of the running process
    """
    from sb3_criticpi2.planning_networks import bf16_training_pays  # which imports this module

    commit = _git("rev-parse", "--short=12", "HEAD")
    if commit is not None and _git("status", "--porcelain", "--untracked-files=no"):
        commit += "-dirty"
    return {
        "command": " ".join([Path(sys.executable).name, *sys.argv]),
        "commit": commit,
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "cpu": cpu_model(),
        "cpu_family": cpuinfo("cpu family"),
        "cpu_capability": th.backends.cpu.get_cpu_capability(),
        "amx": bool(getattr(th.cpu, "_is_amx_tile_supported", lambda: False)()),
        "bf16_training_auto": bf16_training_pays(th.device("cpu")),
        "torch": th.__version__,
        "threads": th.get_num_threads(),
        "python": platform.python_version(),
        "platform": platform.platform(),
    }


def write_results(path: str | Path, results: dict[str, Any]) -> None:
    """
    Write a results file: ``{"provenance": run_record(), **results}`` as indented JSON.

    :param path: the JSON file (its folder is created)
    :param results: what the script measured
    """
    if "provenance" in results:
        raise ValueError("results must not hold a 'provenance' key: write_results adds it")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"provenance": run_record(), **results}, indent=1, default=str))
