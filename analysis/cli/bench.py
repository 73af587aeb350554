"""``bcirl bench``: speed of the library; prints JSON (see :mod:`analysis.bench`).

A bar of its stages goes to stderr (``--quiet``: none), the JSON to stdout.
``--scaling`` measures the scaling tables, the cold start, threads and the
peer instead of the default problem (:func:`analysis.bench.run_scaling`).
"""

from __future__ import annotations

import argparse
import json

from analysis.bench import (
    BenchConfig,
    ScalingConfig,
    run_bench,
    run_scaling,
)
from analysis.cli._parser import add_seed
from analysis.cli._progress import Bars, add_quiet, is_quiet
from bcirl.driving.road import VEHICLE_LENGTH_M

#: the --scaling options, by their ScalingConfig field
_SCALING_LISTS = {
    "demonstrations": ("--demonstrations", int),
    "course_m": ("--courses-m", float),
    "clusters": ("--clusters", int),
}


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``bench`` to the ``bcirl`` parser."""
    parser = sub.add_parser("bench", help="benchmark the library; prints JSON")
    defaults = BenchConfig()
    parser.add_argument(
        "--n-mdps", type=int, default=defaults.n_mdps, help="demonstration MDPs"
    )
    parser.add_argument(
        "--n-cells", type=int, default=defaults.n_cells, help="cells along the road"
    )
    parser.add_argument(
        "--horizon",
        type=int,
        default=defaults.horizon,
        help="decisions per demonstration",
    )
    parser.add_argument(
        "--iterations",
        type=int,
        default=defaults.bcirl_iterations,
        help="nonparametric BCIRL iterations timed",
    )
    parser.add_argument(
        "--reference-pairs",
        type=int,
        default=defaults.reference_pairs,
        help="(MDP, cluster) pairs timed with the dense reference",
    )
    add_seed(parser, defaults.seed, "seed of the problem")
    scaling = ScalingConfig()
    parser.add_argument(
        "--scaling",
        action="store_true",
        help="scaling tables (seconds per iteration, peak memory), cold start, "
        "1 against 2 threads, imitation if installed; --n-mdps and --n-cells "
        "set the problem the tables start from",
    )
    for field, (flag, kind) in _SCALING_LISTS.items():
        parser.add_argument(
            flag,
            default=",".join(str(v) for v in getattr(scaling, field)),
            help=f"--scaling: comma-separated {kind.__name__}s",
        )
    parser.add_argument(
        "--no-cold-start",
        action="store_true",
        help="--scaling: skip the cold start (it compiles every kernel)",
    )
    parser.add_argument(
        "--scaling-iterations",
        type=int,
        default=scaling.iterations,
        help="--scaling: fit iterations timed per point",
    )
    add_quiet(parser)
    parser.set_defaults(func=_main)


def _values(flag: str, text: str, kind: type) -> tuple:
    """A comma-separated list of positive numbers, or one line of error."""
    try:
        values = tuple(kind(v) for v in text.split(","))
    except ValueError:
        raise ValueError(
            f"{flag} must be comma-separated numbers, got {text!r}"
        ) from None
    if not values or min(values) <= 0:
        raise ValueError(f"{flag} values must be > 0, got {text!r}")
    return values


def _main(args: argparse.Namespace) -> int:
    for name in ("n_mdps", "n_cells", "horizon", "iterations", "reference_pairs"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 1")
    if args.scaling_iterations < 1:
        raise ValueError("--scaling-iterations must be >= 1")
    if args.scaling:
        lists = {
            field: _values(flag, getattr(args, flag[2:].replace("-", "_")), kind)
            for field, (flag, kind) in _SCALING_LISTS.items()
        }
        cfg = ScalingConfig(
            **lists,
            n_mdps=args.n_mdps,
            base_course_m=args.n_cells * VEHICLE_LENGTH_M,
            iterations=args.scaling_iterations,
            cold_start=not args.no_cold_start,
            seed=args.seed,
        )
        with Bars("bench", "stage", quiet=is_quiet(args), one_bar=True) as bars:
            figures = run_scaling(cfg, progress=bars)
        print(json.dumps(figures, indent=2))
        return 0
    cfg = BenchConfig(
        n_mdps=args.n_mdps,
        n_cells=args.n_cells,
        horizon=args.horizon,
        bcirl_iterations=args.iterations,
        reference_pairs=args.reference_pairs,
        seed=args.seed,
    )
    with Bars("bench", "stage", quiet=is_quiet(args), one_bar=True) as bars:
        figures = run_bench(cfg, progress=bars)
    print(json.dumps(figures, indent=2))
    return 0
