"""The scripts of ``benchmarks/`` as modules, for the tests of their logic."""

import importlib
import sys
from pathlib import Path
from types import ModuleType

BENCHMARKS = Path(__file__).resolve().parent.parent / "benchmarks"


def load(name: str) -> ModuleType:
    """
    :param name: a script's name without ``.py``
    :return: the script as a module (with its folder on ``sys.path``, as when run, for the scripts that
        import a sibling)
    """
    if str(BENCHMARKS) not in sys.path:
        sys.path.insert(0, str(BENCHMARKS))
    return importlib.import_module(name)
