"""Gridworld driving task: scripted drivers on the five-lane grid, clustered by BCIRL.

``bcirl reproduce driving-grid``: its options (:func:`add_arguments`), their
resolution into a validated
:class:`~analysis.experiments.driving_grid.DrivingGridConfig`
(:func:`config_from_args`) and :func:`run`, which runs
:func:`analysis.experiments.driving_grid.run_experiment` with a bar of its
stages and prints the summary (:mod:`._options`). The held-out folds and
the sweep's fits run where ``--workers``, ``--executor`` and
``--ray-address`` say (:mod:`analysis.cli._parallel`), with the same results
whichever.
"""

from __future__ import annotations

import argparse

from analysis.cli._parallel import add_executor_arguments, parallel_from_args
from analysis.cli.reproduce._options import (
    PRINTED_KEYS,
    add_fit_arguments,
    add_run_arguments,
    add_vehicles,
    fit_values,
    names,
    print_summary,
    stage_bars,
)
from analysis.experiments.driving_grid import DrivingGridConfig, run_experiment
from analysis.parallel import FOLD_WORKERS, Parallel, open_executor


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``bcirl reproduce driving-grid``."""
    d = DrivingGridConfig()
    add_run_arguments(
        parser, d, "comma-separated scripted styles (aggressive,evasive[,passive])"
    )
    add_fit_arguments(parser, d)
    parser.add_argument(
        "--alphas",
        default=",".join(f"{a:g}" for a in d.alphas),
        help="alpha sweep, comma-separated ('' for none)",
    )
    parser.add_argument(
        "--n-cells", type=int, default=d.n_cells, help="columns of the course"
    )
    add_vehicles(parser, d.n_vehicles, "other vehicles per episode")
    add_executor_arguments(
        parser,
        Parallel(FOLD_WORKERS),
        "held-out folds and sweep fits",
        sharded=True,
    )


def _floats(text: str, name: str) -> tuple[float, ...]:
    try:
        return tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise ValueError(f"{name} must be numbers and commas: {text!r}") from None


def config_from_args(args: argparse.Namespace) -> DrivingGridConfig:
    """The resolved config of the parsed arguments (validated)."""
    config = DrivingGridConfig(
        out=args.out,
        seed=args.seed,
        styles=names(args.styles),
        n_per_style=args.n_per_style,
        **fit_values(args),
        alphas=_floats(args.alphas, "alphas"),
        n_cells=args.n_cells,
        n_vehicles=args.n_vehicles,
    )
    config.validate()
    return config


def run(args: argparse.Namespace) -> int:
    """Handler of ``bcirl reproduce driving-grid``; prints the summary."""
    config = config_from_args(args)
    parallel = parallel_from_args(args)
    with open_executor(parallel) as executor, stage_bars(args) as bars:
        summary = run_experiment(config, progress=bars, executor=executor)
    print_summary("driving-grid", summary, PRINTED_KEYS, config.out)
    return 0
