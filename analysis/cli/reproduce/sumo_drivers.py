"""Drivers the toolkit did not script: SUMO's own driver types, clustered by BCIRL.

``bcirl reproduce sumo-drivers``: its options (:func:`add_arguments`), their
resolution into a validated
:class:`~analysis.experiments.sumo_drivers.SumoDriversConfig`
(:func:`config_from_args`; ``--types`` through
:func:`sumo_scenarios.drivers.driver_types`) and :func:`run`, which runs
:func:`analysis.experiments.sumo_drivers.run_experiment` with a bar of its
stages and prints the summary (:mod:`._options`).
"""

from __future__ import annotations

import argparse

from analysis.cli._parser import add_heldout_folds, add_seed
from analysis.cli.reproduce._options import (
    PRINTED_KEYS,
    add_resolution_arguments,
    add_vehicles,
    print_summary,
    resolution_values,
    stage_bars,
)
from analysis.experiments.sumo_drivers import SumoDriversConfig, run_experiment
from sumo_scenarios.drivers import DRIVER_TYPES, driver_types


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``bcirl reproduce sumo-drivers``."""
    d = SumoDriversConfig()
    parser.add_argument("--out", default=d.out, help="results folder (new or empty)")
    add_seed(parser, d.seed, "random seed")
    parser.add_argument(
        "--types",
        default=str(len(d.types)),
        help="driver types: 2 or 3 (the built-in sets), names "
        f"({','.join(DRIVER_TYPES)}) or a vType file (FILE.xml)",
    )
    parser.add_argument(
        "--n-per-type",
        type=int,
        default=d.n_per_type,
        help="demonstrations per type, over all episodes",
    )
    parser.add_argument(
        "--episodes", type=int, default=d.episodes, help="SUMO runs (own seed each)"
    )
    add_vehicles(parser, d.n_vehicles, "vehicles per episode, demonstrators included")
    parser.add_argument(
        "--flow", type=float, default=d.flow_vph, help="vehicles entering per hour"
    )
    parser.add_argument(
        "--course-length", type=float, default=d.course_length_m, help="road [m]"
    )
    parser.add_argument("--lanes", type=int, default=d.lanes, help="lanes of the road")
    parser.add_argument(
        "--lane-width", type=float, default=d.lane_width_m, help="lane width [m]"
    )
    parser.add_argument(
        "--speed-limit",
        type=float,
        default=d.speed_limit_mps,
        help="speed limit [m/s] (the types' speedFactor multiplies it)",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=d.workers,
        help="SUMO processes at once, then held-out folds at a time",
    )
    parser.add_argument(
        "--max-iter",
        type=int,
        default=d.max_iter,
        help="iteration budget of the fit (default: the toolkit's)",
    )
    add_heldout_folds(parser, d.heldout_folds)
    add_resolution_arguments(parser, d)


def config_from_args(args: argparse.Namespace) -> SumoDriversConfig:
    """The resolved config of the parsed arguments (validated)."""
    config = SumoDriversConfig(
        out=args.out,
        seed=args.seed,
        types=driver_types(args.types),
        n_per_type=args.n_per_type,
        episodes=args.episodes,
        n_vehicles=args.n_vehicles,
        flow_vph=args.flow,
        course_length_m=args.course_length,
        lanes=args.lanes,
        lane_width_m=args.lane_width,
        speed_limit_mps=args.speed_limit,
        workers=args.workers,
        max_iter=args.max_iter,
        heldout_folds=args.heldout_folds,
        **resolution_values(args),
    )
    config.validate()
    return config


def run(args: argparse.Namespace) -> int:
    """Handler of ``bcirl reproduce sumo-drivers``; prints the summary."""
    config = config_from_args(args)
    with stage_bars(args) as bars:
        summary = run_experiment(config, progress=bars)
    keys = (*PRINTED_KEYS, "seconds_generation", "seconds_fit")
    print_summary("sumo-drivers", summary, keys, config.out)
    return 0
