"""The ``bcirl`` command line: one module per command, assembled in :mod:`.main`.

Each command module defines ``register(subparsers)`` and a frozen config
dataclass; :func:`analysis.cli.main.main` parses, dispatches and turns bad input
into one line on stderr and exit status 2.
"""

from analysis.cli.main import (
    EXIT_BAD_INPUT,
    EXIT_INTERRUPTED,
    EXIT_TERMINATED,
    build_parser,
    main,
)

__all__ = [
    "EXIT_BAD_INPUT",
    "EXIT_INTERRUPTED",
    "EXIT_TERMINATED",
    "build_parser",
    "main",
]
