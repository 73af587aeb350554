"""A fit with the numerical libraries' thread pools at their default and at one thread.

The fit's kernels run on numba's threads, one per core; numpy's and scipy's
OpenBLAS and scikit-learn's OpenMP start pools of their own, one thread per
core too. The pipeline holds those at one thread while it fits
(:func:`analysis.parallel.one_library_thread`). This times the fit of
``bcirl fit DATASET --heldout-folds 0`` (the prior scale's choice, the model
with its partition search, the MaxEnt baseline; gridded once, kernels
compiled before) both ways, alternating, ``--rounds`` times in one process,
and checks that both give the same rewards, bit for bit.

    python benchmarks/library_threads.py results/driving-sumo/dataset
"""

from __future__ import annotations

import argparse
import contextlib
import time

import numpy as np

from analysis.config import FitConfig
from analysis.parallel import one_library_thread
from analysis.pipeline import baseline_params, build_estimator, resolve_prior_scale
from bcirl import causal, softvi
from bcirl.driving.dataset import read_dataset
from bcirl.driving.mdps import grid_any


def _fit(batch, demos, config: FitConfig) -> np.ndarray:
    """The model's and the baseline's rewards, stacked."""
    params = resolve_prior_scale(dict(config.estimator_params()), batch, demos)
    params.update(alpha=config.alpha, random_state=config.seed)
    model = build_estimator(config.method, params).fit(batch, demos)
    base = build_estimator("maxent", baseline_params(model)).fit(batch, demos)
    return np.vstack([model.reward_weights_, base.reward_weights_])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset")
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    config = FitConfig(heldout_folds=0)
    gridded = grid_any(read_dataset(args.dataset), **config.gridding())
    batch, demos = gridded.batch, gridded.demos
    softvi.compile_kernels(batch, demos)
    causal.compile_kernels(batch, demos)
    ways = {"default pools": contextlib.nullcontext, "one thread": one_library_thread}
    seconds: dict[str, list[float]] = {name: [] for name in ways}
    rewards: dict[str, np.ndarray] = {}
    for _ in range(args.rounds):
        for name, limits in ways.items():
            with limits():
                start = time.perf_counter()
                rewards[name] = _fit(batch, demos, config)
                seconds[name].append(time.perf_counter() - start)
    print(f"dataset: {args.dataset} ({demos.n_demos} demonstrations)")
    for name, times in seconds.items():
        print(f"{name}: {np.round(times, 2).tolist()} s, median {np.median(times):.2f}")
    ratio = np.median(seconds["default pools"]) / np.median(seconds["one thread"])
    print(f"default / one thread (medians): {ratio:.2f}")
    same = np.array_equal(rewards["default pools"], rewards["one thread"])
    print(f"same rewards, bit for bit: {same}")


if __name__ == "__main__":
    main()
