"""Subcommands of ``analysis``: ``report`` and ``reproduce``."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``report`` and ``reproduce`` to the ``bcirl`` parser."""
    from analysis import report_cli, reproduce

    report_cli.register(sub)
    reproduce.register(sub)
