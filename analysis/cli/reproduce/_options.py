"""The options the driving experiments share, and the printing of their summary.

Each driving experiment's module in :mod:`analysis.cli.reproduce` builds its
parser from these helpers, with the defaults of its config instance
(:mod:`analysis.experiments`), and prints its summary with
:func:`print_summary`.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

#: the summary keys a driving experiment prints when it is done
PRINTED_KEYS = (
    "n_demos",
    "main_clusters",
    "n_clusters",
    "purity",
    "ari",
    "mean_loglik_bcirl",
    "mean_loglik_maxent",
    "sec_per_iter_bcirl",
    "sec_per_iter_maxent",
    "iterations",
    "exact_step_share",
)


def add_run_arguments(
    parser: argparse.ArgumentParser,
    defaults: Any,
    styles_help: str,
    per_style_help: str = "demonstrations per style",
) -> None:
    """Add ``--out --seed --styles --n-per-style`` with ``defaults``.

    Args:
        parser: the experiment's parser.
        defaults: its config instance (``out``, ``seed``, ``styles``,
            ``n_per_style``).
        styles_help: help of ``--styles``.
        per_style_help: help of ``--n-per-style``.
    """
    parser.add_argument(
        "--out", default=defaults.out, help="results folder (new or empty)"
    )
    parser.add_argument("--seed", type=int, default=defaults.seed, help="random seed")
    parser.add_argument("--styles", default=",".join(defaults.styles), help=styles_help)
    parser.add_argument(
        "--n-per-style", type=int, default=defaults.n_per_style, help=per_style_help
    )


def add_fit_arguments(parser: argparse.ArgumentParser, defaults: Any) -> None:
    """Add ``--mdp --features --alpha --lr --prior-scale --max-iter``.

    Args:
        parser: the experiment's parser.
        defaults: its config instance (the fit fields,
            :data:`analysis.experiments._common.FIT_FIELDS`).
    """
    parser.add_argument(
        "--mdp", default=defaults.mdp, help="driving MDP: kinematic or paper"
    )
    parser.add_argument(
        "--features",
        default=defaults.features,
        help="kinematic (kinematic MDP); paper or rich (paper MDP)",
    )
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


def add_scenario_arguments(
    parser: argparse.ArgumentParser,
    defaults: Any,
    vehicles_flag: str,
    course_help: str,
    vehicles_help: str,
) -> None:
    """Add ``--course-length``, the vehicles option and ``--vehicle-speed``.

    Args:
        parser: the experiment's parser.
        defaults: its config instance (``course_length_m``, ``n_vehicles``,
            ``vehicle_speed_mps``).
        vehicles_flag: the option that sets ``n_vehicles``.
        course_help: help of ``--course-length``.
        vehicles_help: help of the vehicles option.
    """
    parser.add_argument(
        "--course-length",
        type=float,
        default=defaults.course_length_m,
        help=course_help,
    )
    parser.add_argument(
        vehicles_flag,
        type=int,
        default=defaults.n_vehicles,
        dest="n_vehicles",
        help=vehicles_help,
    )
    parser.add_argument(
        "--vehicle-speed",
        type=float,
        default=defaults.vehicle_speed_mps,
        help="speed of the other vehicles [m/s]",
    )


def names(text: str) -> tuple[str, ...]:
    """The comma-separated names of ``text``, stripped, empty ones left out."""
    return tuple(s.strip() for s in str(text).split(",") if s.strip())


def print_summary(
    summary: dict[str, Any], keys: tuple[str, ...], indent: int | None
) -> None:
    """Print the ``keys`` of an experiment's summary as JSON."""
    print(json.dumps({k: summary.get(k) for k in keys}, indent=indent))
