"""A fit sharded over Ray workers against the same fit in this process.

Grids a dataset with the fit's defaults (:class:`analysis.config.FitConfig`,
held-out folds off: they are independent fits, not a sharded one), then fits
it twice in the same run:

* ``local``: in this process, numba's threads as the kernels choose;
* ``ray``: :func:`analysis.pipeline.fit_gridded` with ``--executor ray``: the
  demonstrations sharded over ``--workers`` Ray actors of one CPU each, on a
  Ray instance started here (:mod:`bcirl.sharded`).

It prints each fit's wall time, the sharded fit's round trips and the
transport's overhead (wall time beyond the busiest shard's compute) in
total and per model iteration, and whether the two fits are the same bit for
bit (they must be). Speed figures are ratios within the run.

    python benchmarks/sharded.py results/driving-sumo/dataset --workers 2
"""

from __future__ import annotations

import argparse
import logging
import re
import time

import numpy as np

from analysis.config import FitConfig
from analysis.parallel import Parallel, open_executor
from analysis.pipeline import fit_gridded
from bcirl.driving.dataset import read_dataset
from bcirl.driving.mdps import grid_any


class _Overhead(logging.Handler):
    """Keeps the sharded fit's log line (round trips and overhead)."""

    def __init__(self) -> None:
        super().__init__(logging.INFO)
        self.line = ""

    def emit(self, record: logging.LogRecord) -> None:
        message = record.getMessage()
        if message.startswith("sharded over"):
            self.line = message


def _same(a, b) -> bool:
    return all(
        np.array_equal(getattr(getattr(a, e), n), getattr(getattr(b, e), n))
        for e in ("model", "baseline")
        for n in ("reward_weights", "labels", "demo_loglik")
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    config = FitConfig(heldout_folds=0)
    gridded = grid_any(read_dataset(args.dataset), **config.gridding())
    params = dict(
        alpha=config.alpha, k=config.k, seed=config.seed, **config.estimator_params()
    )
    start = time.perf_counter()
    local = fit_gridded(gridded, config.method, **params)
    t_local = time.perf_counter() - start
    handler = _Overhead()
    logger = logging.getLogger("analysis.pipeline")
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    with open_executor(Parallel(workers=args.workers, executor="ray")) as executor:
        start = time.perf_counter()
        sharded = fit_gridded(gridded, config.method, executor=executor, **params)
        t_ray = time.perf_counter() - start
    iterations = local.model.history.iteration.size
    print(f"dataset: {args.dataset} ({gridded.n_demos} demonstrations)")
    n_clusters = local.model.reward_weights.shape[0]
    print(f"model: {n_clusters} clusters, {iterations} iterations")
    print(f"local fit: {t_local:.1f} s")
    print(f"ray fit, {args.workers} workers (actors' start included): {t_ray:.1f} s")
    print(f"ray / local: {t_ray / t_local:.2f}")
    print(handler.line or "(no sharded fit: one worker)")
    match = re.search(r"(\d+) round trips", handler.line)
    if match:
        print(
            f"round trips per model iteration: {int(match.group(1)) / iterations:.1f}"
        )
    print(f"same fit bit for bit: {_same(local, sharded)}")


if __name__ == "__main__":
    main()
