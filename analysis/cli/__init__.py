"""The ``bcirl`` command line: one module per command, assembled in :mod:`.main`.

Each command module defines ``register(subparsers)`` and a frozen config
dataclass; :func:`analysis.cli.main.main` parses, dispatches and turns bad input
into one line on stderr and exit status 2.
"""

import sys

try:
    from analysis.cli.main import (
        EXIT_BAD_INPUT,
        EXIT_INTERRUPTED,
        EXIT_TERMINATED,
        build_parser,
        main,
    )
except KeyboardInterrupt:
    # ``python -m analysis.cli`` loads this package (numpy, numba, pandas: a
    # few seconds) before its ``__main__`` runs; a Ctrl-C then ends as it does
    # in the ``bcirl`` script (:mod:`analysis.console`). Python sets
    # ``sys.argv[0]`` to ``"-m"`` while it locates a ``-m`` module.
    if sys.argv[:1] != ["-m"]:
        raise
    from analysis.console import EXIT_INTERRUPTED as _INTERRUPTED

    sys.stderr.write("bcirl: interrupted\n")
    raise SystemExit(_INTERRUPTED) from None

__all__ = [
    "EXIT_BAD_INPUT",
    "EXIT_INTERRUPTED",
    "EXIT_TERMINATED",
    "build_parser",
    "main",
]
