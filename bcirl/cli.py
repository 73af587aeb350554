"""Library subcommands: ``fit``, ``classify`` (``bcirl.fit_cli``) and ``bench``."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    """Add the library's subcommands to the ``bcirl`` parser."""
    from bcirl import bench, fit_cli

    fit_cli.register(sub)
    bench.register(sub)
