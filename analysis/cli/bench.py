"""``bcirl bench``: speed of the library; prints JSON (see :mod:`analysis.bench`).

A bar of its stages goes to stderr (``--quiet``: none), the JSON to stdout.
"""

from __future__ import annotations

import argparse
import json

from analysis.bench import BenchConfig, run_bench
from analysis.cli._progress import Bars, add_quiet, is_quiet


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
    parser.add_argument(
        "--seed", type=int, default=defaults.seed, help="seed of the problem"
    )
    add_quiet(parser)
    parser.set_defaults(func=_main)


def _main(args: argparse.Namespace) -> int:
    for name in ("n_mdps", "n_cells", "horizon", "iterations", "reference_pairs"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 1")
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
