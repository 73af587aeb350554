"""Command-line options shared by the driving experiments."""

from __future__ import annotations

import argparse
from typing import Any


def add_fit_arguments(parser: argparse.ArgumentParser, defaults: Any) -> None:
    """Add ``--features --alpha --lr --prior-scale --max-iter`` with ``defaults``.

    Args:
        parser: the experiment's parser.
        defaults: its config dataclass instance (``features``, ``alpha``,
            ``learning_rate``, ``prior_scale``, ``max_iter``).
    """
    parser.add_argument("--features", default=defaults.features, help="paper or rich")
    parser.add_argument(
        "--alpha", type=float, default=defaults.alpha, help="CRP concentration"
    )
    parser.add_argument(
        "--lr", type=float, default=defaults.learning_rate, help="learning rate"
    )
    parser.add_argument(
        "--prior-scale",
        type=float,
        default=defaults.prior_scale,
        help="std of a fresh cluster's reward weights",
    )
    parser.add_argument(
        "--max-iter",
        type=int,
        default=defaults.max_iter,
        help="iteration budget per fit",
    )
