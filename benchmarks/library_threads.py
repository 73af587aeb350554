"""A fit with the numerical libraries' thread pools at their default and at one thread.

The fit's kernels run on numba's threads, one per core; numpy's and scipy's
OpenBLAS and scikit-learn's OpenMP start pools of their own, one thread per
core too. The pipeline holds those at one thread while it fits
(:func:`analysis.parallel.one_library_thread`). This times
:func:`analysis.pipeline.fit_gridded` as ``bcirl fit DATASET --heldout-folds 0``
runs it (the prior scale's choice, the model with its partition search, the
MaxEnt baseline; gridded once, kernels compiled before) both ways,
alternating, ``--rounds`` times in one process (the default pools: with the
pipeline's hold replaced by a no-op), and checks that both give the same
rewards, bit for bit.

    python benchmarks/library_threads.py results/driving-sumo/dataset
"""

from __future__ import annotations

import argparse
import contextlib
import time

import numpy as np

import analysis.pipeline
from analysis.config import FitConfig
from analysis.parallel import one_library_thread
from bcirl import causal, softvi
from bcirl.driving.dataset import read_dataset
from bcirl.driving.mdps import grid_any


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset")
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    config = FitConfig(heldout_folds=0)
    gridded = grid_any(read_dataset(args.dataset), **config.gridding())
    softvi.compile_kernels(gridded.batch, gridded.demos)
    causal.compile_kernels(gridded.batch, gridded.demos)
    ways = {"default pools": contextlib.nullcontext, "one thread": one_library_thread}
    seconds: dict[str, list[float]] = {name: [] for name in ways}
    rewards: dict[str, np.ndarray] = {}
    for _ in range(args.rounds):
        for name, hold in ways.items():
            analysis.pipeline.one_library_thread = hold
            start = time.perf_counter()
            out = analysis.pipeline.fit_gridded(
                gridded,
                config.method,
                alpha=config.alpha,
                seed=config.seed,
                **config.estimator_params(),
            )
            seconds[name].append(time.perf_counter() - start)
            rewards[name] = np.vstack(
                [out.model.reward_weights, out.baseline.reward_weights]
            )
    analysis.pipeline.one_library_thread = one_library_thread
    print(f"dataset: {args.dataset} ({gridded.demos.n_demos} demonstrations)")
    for name, times in seconds.items():
        print(f"{name}: {np.round(times, 2).tolist()} s, median {np.median(times):.2f}")
    ratio = np.median(seconds["default pools"]) / np.median(seconds["one thread"])
    print(f"default / one thread (medians): {ratio:.2f}")
    same = np.array_equal(rewards["default pools"], rewards["one thread"])
    print(f"same rewards, bit for bit: {same}")


if __name__ == "__main__":
    main()
