"""Cross-simulator check: do clusters learned in SUMO transfer to highway-env?

``bcirl reproduce cross-sim``: its options (:func:`add_arguments`), their
resolution into a validated :class:`~analysis.experiments.cross_sim.CrossSimConfig`
(:func:`config_from_args`) and :func:`run`, which runs
:func:`analysis.experiments.cross_sim.run_experiment` with a bar of its stages
and prints the accuracies and purities (:mod:`._options`).
"""

from __future__ import annotations

import argparse

from analysis.cli.reproduce._options import (
    add_fit_arguments,
    add_resolution_arguments,
    add_run_arguments,
    add_scenario_arguments,
    fit_values,
    names,
    print_summary,
    resolution_values,
    stage_bars,
)
from analysis.experiments.cross_sim import CrossSimConfig, run_experiment


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``bcirl reproduce cross-sim``."""
    d = CrossSimConfig()
    add_run_arguments(
        parser,
        d,
        "comma-separated styles (aggressive,evasive[,passive])",
        "demonstrations per style and simulator",
    )
    parser.add_argument(
        "--controllers",
        default=",".join(d.controllers),
        help="comma-separated controller families (rule,potential)",
    )
    add_scenario_arguments(
        parser,
        d,
        "course length of both simulators [m]",
        "other vehicles per episode",
    )
    add_fit_arguments(parser, d)
    add_resolution_arguments(parser, d)
    parser.add_argument(
        "--workers",
        type=int,
        default=d.workers,
        help="generation worker processes, then held-out folds at a time",
    )


def config_from_args(args: argparse.Namespace) -> CrossSimConfig:
    """The resolved config of the parsed arguments (validated)."""
    config = CrossSimConfig(
        out=args.out,
        seed=args.seed,
        styles=names(args.styles),
        controllers=names(args.controllers),
        n_per_style=args.n_per_style,
        course_length_m=args.course_length,
        n_vehicles=args.n_vehicles,
        vehicle_speed_mps=args.vehicle_speed,
        **fit_values(args),
        **resolution_values(args),
        workers=args.workers,
    )
    config.validate()
    return config


def run(args: argparse.Namespace) -> int:
    """Handler of ``bcirl reproduce cross-sim``; prints accuracies and purities."""
    config = config_from_args(args)
    with stage_bars(args) as bars:
        summary = run_experiment(config, progress=bars)
    keys = ("accuracy", "purity", "n_clusters", "seconds")
    print_summary("cross-sim", summary, keys, config.out)
    return 0
