"""Simulator driving task: SUMO demonstrations, gridded, clustered by BCIRL.

``bcirl reproduce driving-sumo``: its options (:func:`add_arguments`), their
resolution into a validated
:class:`~analysis.experiments.driving_sumo.DrivingSumoConfig`
(:func:`config_from_args`) and :func:`run`, which runs
:func:`analysis.experiments.driving_sumo.run_experiment` with a bar of its
stages and prints the summary (:mod:`._options`).
"""

from __future__ import annotations

import argparse

from analysis.cli.reproduce._options import (
    PRINTED_KEYS,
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
from analysis.experiments.driving_sumo import DrivingSumoConfig, run_experiment
from demo_gen.controllers import CONTROLLERS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``bcirl reproduce driving-sumo``."""
    d = DrivingSumoConfig()
    add_run_arguments(
        parser, d, "comma-separated styles (aggressive,evasive[,passive])"
    )
    parser.add_argument(
        "--controller",
        default=d.controller,
        choices=tuple(CONTROLLERS),
        help="ego controller family",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=d.workers,
        help="simulation processes, then held-out folds at a time",
    )
    add_fit_arguments(parser, d)
    add_resolution_arguments(parser, d)
    add_scenario_arguments(parser, d, "course length [m]", "other vehicles")


def config_from_args(args: argparse.Namespace) -> DrivingSumoConfig:
    """The resolved config of the parsed arguments (validated)."""
    config = DrivingSumoConfig(
        out=args.out,
        seed=args.seed,
        controller=args.controller,
        styles=names(args.styles),
        n_per_style=args.n_per_style,
        workers=args.workers,
        **fit_values(args),
        **resolution_values(args),
        course_length_m=args.course_length,
        n_vehicles=args.n_vehicles,
        vehicle_speed_mps=args.vehicle_speed,
    )
    config.validate()
    return config


def run(args: argparse.Namespace) -> int:
    """Handler of ``bcirl reproduce driving-sumo``; prints the summary."""
    config = config_from_args(args)
    with stage_bars(args) as bars:
        summary = run_experiment(config, progress=bars)
    print_summary("driving-sumo", summary, PRINTED_KEYS, config.out)
    return 0
