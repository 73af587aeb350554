"""The executor options every command with independent tasks takes.

``--workers W --executor local|ray [--ray-address HOST:PORT]``: ``bcirl
generate`` (episodes, :mod:`demo_gen.batch`), ``bcirl fit`` (held-out
folds; on Ray also the fit's demonstrations, sharded), ``bcirl reproduce
gridworld`` (trials) and ``bcirl reproduce driving-grid`` (held-out folds,
alpha sweep, the sharded fit; :mod:`analysis.parallel`).
The defaults are those of the command's config (``workers``, ``executor``,
``ray_address``). Without ``--ray-address`` the executor ``ray`` connects to
the cluster of ``$RAY_ADDRESS`` when it is set, and otherwise starts a Ray
instance of its own with ``W`` CPUs (:mod:`demo_gen.ray_cluster`).
"""

from __future__ import annotations

import argparse
from typing import Any

from analysis.parallel import Parallel
from demo_gen.ray_cluster import ADDRESS_ENV, EXECUTORS


def add_executor_arguments(
    parser: argparse.ArgumentParser, defaults: Any, tasks: str, sharded: bool = False
) -> None:
    """Add ``--workers --executor --ray-address`` with ``defaults``.

    Args:
        parser: the command's parser.
        defaults: its config instance (``workers``, ``executor``,
            ``ray_address``).
        tasks: what runs in parallel (for the help).
        sharded: the command's fit shards its demonstrations on Ray
            (:meth:`analysis.parallel.Executor.sharded_batch`; for the help).
    """
    shard_help = (
        "; ray also splits the fit's demonstrations over the cluster's CPUs, "
        "one Ray worker each, for the same fit bit for bit"
        if sharded
        else ""
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=defaults.workers,
        help=f"{tasks} at a time: worker processes (1: in this process), or "
        "the CPUs of a Ray instance started here (default %(default)s)",
    )
    parser.add_argument(
        "--executor",
        default=defaults.executor,
        choices=EXECUTORS,
        help=f"where they run: local processes or Ray{shard_help} "
        "(default %(default)s)",
    )
    parser.add_argument(
        "--ray-address",
        default=defaults.ray_address,
        metavar="HOST:PORT",
        help=f"an existing Ray cluster to run on (executor ray; default: "
        f"${ADDRESS_ENV}, and without it a Ray instance started here)",
    )


def parallel_from_args(args: argparse.Namespace) -> Parallel:
    """The validated :class:`analysis.parallel.Parallel` of the parsed options."""
    parallel = Parallel(
        workers=args.workers, executor=args.executor, ray_address=args.ray_address
    )
    parallel.validate()
    return parallel
