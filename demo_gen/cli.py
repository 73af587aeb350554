"""Subcommands of ``demo_gen``: ``generate``, ``import`` and ``export``."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    """Add the demonstration subcommands to the ``bcirl`` parser."""
    from demo_gen import generate_cli, import_cli

    generate_cli.register(sub)
    import_cli.register(sub)
