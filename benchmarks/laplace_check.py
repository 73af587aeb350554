"""Is the Laplace evidence accurate? The search's score checked by importance sampling.

The partition search (:mod:`bcirl.estimators.search`) scores a partition by
each cluster's Laplace-approximated log marginal likelihood plus its CRP
factor. Where the fit misses the true styles, its partition scores above
the true one (README, "Why the search ranks partitions by the Laplace
evidence"). Whether that is the approximation's doing or the model's, this
script measures: for each partition it gives the search's score and the
same score with every cluster's evidence estimated by importance sampling
instead (:func:`bcirl.estimators.evidence.importance_evidence`: a
multivariate-t proposal at the Laplace approximation, ``--samples`` draws
per cluster, each one backward pass over the cluster), with the smallest
effective sample size of the clusters' weights. Rewards are the MAP rewards
of the search (converged, at the prior scale the fit chooses by evidence).

* a dataset folder: the true styles, each merge of two styles (three or
  more styles) and one reward for all, gridded with the fit's defaults;
* ``--gridworld-trials 2,6``: the trials of ``reproduce gridworld`` (ten
  demonstrations per reward, its seeds): the true partition and the one
  that bcirl's default method found.

    python benchmarks/laplace_check.py results/driving-sumo/dataset
    python benchmarks/laplace_check.py --gridworld-trials 2,6,13 --samples 2000

Prints one row per partition: ``laplace`` and ``importance`` (the
partition's score both ways [nats]), their ``difference`` and ``min ESS``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterator

import numpy as np
import pandas as pd
from tqdm import tqdm

from analysis.config import FitConfig
from analysis.parallel import one_library_thread
from analysis.pipeline import resolve_prior_scale
from bcirl.estimators.evidence import crp_term, importance_evidence
from bcirl.estimators.search import SearchContext
from bcirl.softvi import demo_feature_counts


def partition_scores(
    ctx: SearchContext, labels: np.ndarray, samples: int, rng: np.random.Generator
) -> dict:
    """The search's score of ``labels`` and its importance-sampled counterpart."""
    laplace = importance = 0.0
    ess = []
    for k in np.unique(labels):
        members = np.flatnonzero(labels == k)
        start = np.zeros(ctx.phi_demo.shape[1])
        laplace += ctx.score(members, ctx.fit(members, start).theta)
        fit = ctx.fit(members, start)  # cached, with the score's Fisher information
        est = importance_evidence(
            ctx.batch,
            ctx.demos,
            members,
            fit.theta,
            fit.fisher,
            ctx.prior_scale,
            samples,
            rng,
        )
        importance += est.log_evidence + crp_term(members.size, ctx.alpha)
        ess.append(est.ess)
    return {
        "clusters": int(np.unique(labels).size),
        "laplace": laplace,
        "importance": importance,
        "difference": importance - laplace,
        "min ESS": min(ess),
    }


def _dataset_partitions(path: str) -> Iterator[tuple[str, np.ndarray, SearchContext]]:
    from bcirl.driving.dataset import read_dataset
    from bcirl.driving.mdps import grid_any

    config = FitConfig(heldout_folds=0)
    gridded = grid_any(read_dataset(path), **config.gridding())
    batch, demos = gridded.batch, gridded.demos
    if any(s is None for s in gridded.styles):
        raise SystemExit(f"{path}: every demonstration needs its style")
    names, styles = np.unique(np.asarray(gridded.styles), return_inverse=True)
    params = resolve_prior_scale(dict(config.estimator_params()), batch, demos)
    ctx = SearchContext(
        batch,
        demos,
        demo_feature_counts(batch, demos),
        params["prior_scale"],
        config.alpha,
    )
    yield "true styles", styles, ctx
    if names.size > 2:
        for i in range(names.size):
            for j in range(i + 1, names.size):
                merged = np.where(styles == j, i, styles)
                yield f"merge {names[i]} + {names[j]}", merged, ctx
    if names.size > 1:
        yield "one reward", np.zeros_like(styles), ctx


def _gridworld_partitions(
    trials: list[int],
) -> Iterator[tuple[str, np.ndarray, SearchContext]]:
    from analysis.experiments.gridworld.config import GridworldConfig
    from analysis.experiments.gridworld.methods import run_bcirl, with_prior_scale
    from analysis.experiments.gridworld.trials import method_rng, trial_problem

    cfg = GridworldConfig(settings=("ten",), methods=("bcirl",))
    for trial in trials:
        problem = trial_problem(cfg, "ten", trial)
        fit_cfg = with_prior_scale(problem, cfg)
        found = run_bcirl(problem, method_rng(cfg, "ten", trial, "bcirl"), fit_cfg)
        ctx = SearchContext(
            problem.batch,
            problem.demos,
            demo_feature_counts(problem.batch, problem.demos),
            fit_cfg.prior_scale,
            fit_cfg.alpha,
        )
        yield f"trial {trial}: true", problem.true_labels, ctx
        yield f"trial {trial}: bcirl's", found.labels, ctx


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("datasets", nargs="*", help="dataset folders")
    parser.add_argument(
        "--gridworld-trials", default="", help="comma-separated gridworld trials"
    )
    parser.add_argument("--samples", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("-q", "--quiet", action="store_true")
    args = parser.parse_args(argv)
    trials = [int(t) for t in args.gridworld_trials.split(",") if t.strip()]
    if not args.datasets and not trials:
        parser.error("give dataset folders or --gridworld-trials")
    if args.samples < 1:
        parser.error("--samples must be >= 1")
    rng = np.random.default_rng(args.seed)
    rows = []
    with one_library_thread():
        sources = [(p, _dataset_partitions(p)) for p in args.datasets]
        if trials:
            sources.append(("gridworld", _gridworld_partitions(trials)))
        for source, partitions in sources:
            for name, labels, ctx in tqdm(
                partitions, disable=args.quiet, file=sys.stderr, desc=source
            ):
                row = {"data": source, "partition": name}
                row.update(partition_scores(ctx, labels, args.samples, rng))
                rows.append(row)
    with pd.option_context("display.width", 200, "display.max_columns", 20):
        print(pd.DataFrame(rows).round(2).to_string(index=False))


if __name__ == "__main__":
    main()
