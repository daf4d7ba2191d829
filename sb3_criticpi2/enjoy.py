"""
Run a trained agent with rl-zoo3's ``enjoy`` (every zoo flag works unchanged), our algorithms registered.

``--num-threads`` defaults to 1 (pass ``--num-threads -1`` for torch's default).

Example::

    python -m sb3_criticpi2.enjoy --algo criticpi2 --env InvertedPendulum-v5 -f logs --no-render -n 2000
"""

import sys

from sb3_criticpi2.zoo import register


def main(argv: list[str] | None = None) -> None:
    """
    Run rl-zoo3's ``enjoy`` with our algorithms registered.

    :param argv: command-line arguments (default: ``sys.argv[1:]``)
    """
    from rl_zoo3.enjoy import enjoy

    register()
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--num-threads" not in argv:
        argv += ["--num-threads", "1"]
    sys.argv = [sys.argv[0], *argv]
    enjoy()


if __name__ == "__main__":
    main()
