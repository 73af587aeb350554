"""Placeholder: subcommands registered here are added by later work."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    """Add this module's subcommands to the ``bcirl`` parser."""
    return None
