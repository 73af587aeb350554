"""Subcommands of ``demo_gen``: ``generate`` and ``import`` (filled in by later work)."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    """Add the demonstration-generation subcommands to the ``bcirl`` parser."""
    return None
