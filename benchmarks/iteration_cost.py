"""One BCIRL EM iteration against one MaxEnt gradient evaluation, on a dataset.

Issue 16's measure of what an iteration of nonparametric BCIRL costs: the
E-step (every candidate reward's backward pass for every demonstration, the
reseating) and the M-step (the gradient steps on the policies the E-step
kept), against one MaxEnt gradient evaluation (one backward and one forward
pass over every demonstration, one reward), both measured in the same run
on the dataset gridded with the fit's defaults
(:class:`analysis.config.FitConfig`; its prior scale chosen by evidence
first, as the fit does), with the numerical libraries' thread pools at one
thread, as the pipeline runs its fits
(:func:`analysis.parallel.one_library_thread`).

Every EM iteration is counted, the first included (the kernels are compiled
or loaded before). The fit's final step (the partition search on converged
rewards, :func:`bcirl.estimators.search.evidence_search`) is not an
iteration: its seconds are printed apart, as are those of the report's
"seconds per iteration", which averages it in. The gradient evaluations are
timed ``--repeats`` times (median), both the MaxEnt gradient
(:func:`bcirl.softvi.evaluate_pairs` with the feature expectations) and the
exact causal gradient the fit's M-step uses
(:func:`bcirl.causal.causal_gradient`).

    python benchmarks/iteration_cost.py results/driving-sumo/dataset
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from analysis.config import FitConfig
from analysis.parallel import one_library_thread
from analysis.pipeline import build_estimator, resolve_prior_scale
from bcirl import causal, softvi
from bcirl.driving.dataset import read_dataset
from bcirl.driving.mdps import grid_any


def _median_seconds(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def main() -> None:
    with one_library_thread():
        _main()


def _main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset")
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    config = FitConfig(heldout_folds=0)
    gridded = grid_any(read_dataset(args.dataset), **config.gridding())
    batch, demos = gridded.batch, gridded.demos
    softvi.compile_kernels(batch, demos)
    causal.compile_kernels(batch, demos)
    params = resolve_prior_scale(dict(config.estimator_params()), batch, demos)
    params.update(alpha=config.alpha, random_state=config.seed)
    est = build_estimator(config.method, params).fit(batch, demos)
    em = np.array([h.seconds for h in est.history_[:-1]])
    theta = est.reward_weights_[:1]
    maxent = _median_seconds(
        lambda: softvi.evaluate_pairs(batch, theta, demos=demos), args.repeats
    )
    exact = _median_seconds(
        lambda: causal.causal_gradient(batch, demos, theta), args.repeats
    )
    all_steps = np.array([h.seconds for h in est.history_])
    print(f"dataset: {args.dataset} ({demos.n_demos} demonstrations)")
    print(f"clusters found: {est.reward_weights_.shape[0]}")
    print(f"EM iterations: {em.size}, seconds each: {np.round(em, 3).tolist()}")
    print(f"EM iteration, mean: {em.mean():.3f} s")
    print(f"MaxEnt gradient evaluation (backward + forward), median: {maxent:.3f} s")
    print(f"causal gradient (backward + signed forward), median: {exact:.3f} s")
    print(f"EM iteration / MaxEnt gradient: {em.mean() / maxent:.2f}")
    print(f"EM iteration / causal gradient: {em.mean() / exact:.2f}")
    print(f"final step (partition search): {est.history_[-1].seconds:.2f} s")
    print(f"the report's seconds per iteration (final step in): {all_steps.mean():.3f}")


if __name__ == "__main__":
    main()
