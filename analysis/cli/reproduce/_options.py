"""What the experiments' commands share: options, progress, the closing summary.

Each driving experiment's module in :mod:`analysis.cli.reproduce` builds its
parser from these helpers, with the defaults of its config instance
(:mod:`analysis.experiments`). Every experiment shows its stages (or trials)
as one progress bar on stderr (:func:`stage_bars`) and ends with the same
summary on stdout (:func:`print_summary`): ``key: value`` lines, the first
``experiment: NAME``, the last ``report: OUT/report.md``; nested results are
flattened with dots (``ten/bcirl.mean_ari: 0.865``), floats have four
significant digits and lists are comma-separated. ``summary.json`` in the
results folder holds every figure in full.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from analysis.cli._parser import (
    add_heldout_folds,
    add_old_name,
    add_prior_scale,
    add_resolution,
    add_seed,
)
from analysis.cli._progress import Bars, is_quiet
from bcirl.driving.mdps import ALL_FEATURE_SETS, MDPS

#: the summary keys a driving experiment prints when it is done (those it has)
PRINTED_KEYS = (
    "n_demos",
    "main_clusters",
    "n_clusters",
    "cluster_sizes",
    "purity",
    "ari",
    "nmi",
    "baseline_ari",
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
    per_style_help: str = "episodes (demonstrations) per style",
) -> None:
    """Add ``--out --seed --styles --episodes`` with ``defaults``.

    ``--episodes`` counts per style, as ``bcirl generate --episodes`` does;
    its older name ``--n-per-style`` is accepted, hidden.

    Args:
        parser: the experiment's parser.
        defaults: its config instance (``out``, ``seed``, ``styles``,
            ``n_per_style``).
        styles_help: help of ``--styles``.
        per_style_help: help of ``--episodes``.
    """
    parser.add_argument(
        "--out", default=defaults.out, help="results folder (new or empty)"
    )
    add_seed(parser, defaults.seed, "random seed")
    parser.add_argument("--styles", default=",".join(defaults.styles), help=styles_help)
    episodes = parser.add_argument(
        "--episodes",
        type=int,
        default=defaults.n_per_style,
        dest="n_per_style",
        metavar="N",
        help=per_style_help,
    )
    add_old_name(parser, "--n-per-style", episodes)


def add_fit_arguments(parser: argparse.ArgumentParser, defaults: Any) -> None:
    """Add ``--mdp --features --alpha --lr --prior-scale --max-iter --heldout-folds``.

    Args:
        parser: the experiment's parser.
        defaults: its config instance (the fit fields,
            :data:`analysis.experiments._common.FIT_FIELDS`).
    """
    parser.add_argument("--mdp", default=defaults.mdp, choices=MDPS, help="driving MDP")
    parser.add_argument(
        "--features",
        default=defaults.features,
        choices=ALL_FEATURE_SETS,
        help="feature set: kinematic (kinematic MDP); paper or rich (paper MDP)",
    )
    parser.add_argument(
        "--alpha", type=float, default=defaults.alpha, help="CRP concentration"
    )
    parser.add_argument(
        "--lr", type=float, default=defaults.learning_rate, help="learning rate"
    )
    add_prior_scale(parser, defaults.prior_scale)
    parser.add_argument(
        "--max-iter",
        type=int,
        default=defaults.max_iter,
        help="iteration budget of the EM per fit",
    )
    add_heldout_folds(parser, defaults.heldout_folds)


def add_resolution_arguments(parser: argparse.ArgumentParser, defaults: Any) -> None:
    """Add ``--cell-length`` and ``--dt`` with ``defaults``' ``cell_length_m``
    and ``dt_s`` (:func:`analysis.cli._parser.add_resolution`)."""
    add_resolution(parser, defaults.cell_length_m, defaults.dt_s)


def resolution_values(args: argparse.Namespace) -> dict[str, Any]:
    """``{cell_length_m, dt_s}`` from :func:`add_resolution_arguments`' options."""
    return {"cell_length_m": args.cell_length, "dt_s": args.dt}


def fit_values(args: argparse.Namespace) -> dict[str, Any]:
    """An experiment config's fit fields, from :func:`add_fit_arguments`'s options.

    Returns:
        ``{mdp, features, alpha, learning_rate, prior_scale, max_iter,
        heldout_folds}``
        (:data:`analysis.experiments._common.FIT_FIELDS`).
    """
    return {
        "mdp": args.mdp,
        "features": args.features,
        "alpha": args.alpha,
        "learning_rate": args.lr,
        "prior_scale": args.prior_scale,
        "max_iter": args.max_iter,
        "heldout_folds": args.heldout_folds,
    }


def add_scenario_arguments(
    parser: argparse.ArgumentParser,
    defaults: Any,
    course_help: str,
    vehicles_help: str,
) -> None:
    """Add ``--course-length``, ``--vehicles`` and ``--vehicle-speed``.

    ``--vehicles`` is named as in ``bcirl generate``; its older name
    ``--n-vehicles`` is accepted, hidden (:func:`add_vehicles`).

    Args:
        parser: the experiment's parser.
        defaults: its config instance (``course_length_m``, ``n_vehicles``,
            ``vehicle_speed_mps``).
        course_help: help of ``--course-length``.
        vehicles_help: help of ``--vehicles``.
    """
    parser.add_argument(
        "--course-length",
        type=float,
        default=defaults.course_length_m,
        help=course_help,
    )
    add_vehicles(parser, defaults.n_vehicles, vehicles_help)
    parser.add_argument(
        "--vehicle-speed",
        type=float,
        default=defaults.vehicle_speed_mps,
        help="speed of the other vehicles [m/s]",
    )


def add_vehicles(parser: argparse.ArgumentParser, default: int, help_text: str) -> None:
    """Add ``--vehicles`` (destination ``n_vehicles``), old name ``--n-vehicles``."""
    vehicles = parser.add_argument(
        "--vehicles",
        type=int,
        default=default,
        dest="n_vehicles",
        metavar="N",
        help=help_text,
    )
    add_old_name(parser, "--n-vehicles", vehicles)


def names(text: str) -> tuple[str, ...]:
    """The comma-separated names of ``text``, stripped, empty ones left out."""
    return tuple(s.strip() for s in str(text).split(",") if s.strip())


def stage_bars(args: argparse.Namespace, unit: str = "stage") -> Bars:
    """The progress bar of ``bcirl reproduce NAME`` (``--quiet``: none)."""
    return Bars(f"reproduce {args.experiment}", unit, is_quiet(args), one_bar=True)


def _text(value: Any) -> str:
    """One summary value as text."""
    if isinstance(value, bool) or value is None:
        return str(value).lower()
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, list | tuple):
        return ",".join(_text(v) for v in value)
    return str(value)


def summary_lines(values: Mapping[str, Any], prefix: str = "") -> Iterator[str]:
    """``key: value`` lines of ``values``; nested mappings as ``key.inner``."""
    for key, value in values.items():
        if isinstance(value, Mapping):
            yield from summary_lines(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}: {_text(value)}"


def print_summary(
    experiment: str,
    summary: Mapping[str, Any],
    keys: tuple[str, ...] | None,
    out: str | Path,
) -> None:
    """Print an experiment's closing summary (the module docstring's form).

    Args:
        experiment: its name.
        summary: what its ``run_experiment`` returned.
        keys: the entries to print, those the summary has (``None``: all).
        out: its results folder.
    """
    chosen = summary if keys is None else {k: summary[k] for k in keys if k in summary}
    print(f"experiment: {experiment}")
    for line in summary_lines(chosen):
        print(line)
    print(f"report: {Path(out) / 'report.md'}")
