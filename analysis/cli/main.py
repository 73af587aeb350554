"""The ``bcirl`` console script: one parser, one module per command.

* :mod:`analysis.cli.generate`: ``generate``
* :mod:`analysis.cli.imports`: ``import``, ``export``
* :mod:`analysis.cli.fit`: ``fit``
* :mod:`analysis.cli.classify`: ``classify``
* :mod:`analysis.cli.bench`: ``bench``
* :mod:`analysis.cli.report`: ``report``
* :mod:`analysis.cli.reproduce`: ``reproduce``

Every handler takes the parsed ``argparse.Namespace`` and returns an exit
status. Bad input raises ``ValueError`` (or a subclass); :func:`main` turns it
into a one-line error on stderr and exit status 2 (docs/ARCHITECTURE.md,
"Conventions").
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence

from analysis.cli import bench, classify, fit, generate, imports, report, reproduce

EXIT_BAD_INPUT = 2


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line and exit with status 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"bcirl: error: {message}\n")
        raise SystemExit(EXIT_BAD_INPUT)


def build_parser() -> argparse.ArgumentParser:
    """Build the full ``bcirl`` parser with every package's subcommands."""
    parser = _Parser(
        prog="bcirl",
        description="Driving demonstrations, behaviour-clustering IRL and reports.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log INFO")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for command in (generate, imports, fit, classify, bench, report, reproduce):
        command.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``bcirl`` command line; returns the exit status.

    Args:
        argv: arguments without the program name; ``None`` reads ``sys.argv``.

    Returns:
        0 on success, 2 on bad input (with a one-line message on stderr).
    """
    parser = build_parser()
    try:
        args = parser.parse_args(None if argv is None else list(argv))
    except SystemExit as exc:  # argparse exits on --help and on errors
        return int(exc.code or 0)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        return int(args.func(args))
    except (ValueError, FileNotFoundError, FileExistsError, NotADirectoryError) as exc:
        message = str(exc).strip().splitlines()[0] if str(exc).strip() else repr(exc)
        sys.stderr.write(f"bcirl: error: {message}\n")
        return EXIT_BAD_INPUT
