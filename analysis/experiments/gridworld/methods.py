"""The methods the gridworld experiment compares, and what one fit leaves behind.

Each method is a function ``(problem, rng, config) -> Trace`` registered in
:data:`METHODS`; a :class:`Trace` holds its per-iteration figures (iteration
axis first, 1-based in the tables) and its final labels (one per
demonstration). The estimators are constructed and fitted here and nowhere
else in the experiment.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from analysis.experiments.gridworld.config import GridworldConfig
from bcirl.estimators import DPMBIRL, IterationStats, NonparametricBCIRL
from bcirl.gridworld import GridworldProblem, expert_feature_error


@dataclass(frozen=True)
class Trace:
    """What one method did on one trial.

    Attributes:
        main_clusters: clusters holding >= 10% of the demos, per iteration.
        n_clusters: all clusters, per iteration.
        feature_error: ``||E_learned[phi] - E_expert[phi]||^2`` per iteration.
        seconds: wall seconds per iteration.
        labels: ``[n_demos]`` final cluster of each demonstration.
    """

    main_clusters: tuple[int, ...]
    n_clusters: tuple[int, ...]
    feature_error: tuple[float, ...]
    seconds: tuple[float, ...]
    labels: np.ndarray


def trace_of(
    problem: GridworldProblem, history: list[IterationStats], labels: np.ndarray
) -> Trace:
    """A fit's :class:`Trace` from its per-iteration history.

    Args:
        problem: the trial's problem (for the expert feature expectations).
        history: the fit's ``history_``, one entry per iteration.
        labels: the fit's ``labels_``.

    Returns:
        The trace, one value per iteration of ``history``.
    """
    n = problem.demos.n_demos
    mains, counts, errors, secs = [], [], [], []
    for h in history:
        sizes = np.asarray(h.cluster_sizes)
        mains.append(int(np.sum(sizes >= 0.1 * n)))
        counts.append(h.n_clusters)
        errors.append(
            expert_feature_error(problem, h.reward_weights, np.asarray(h.assignments))
        )
        secs.append(h.seconds)
    return Trace(tuple(mains), tuple(counts), tuple(errors), tuple(secs), labels)


def run_bcirl(
    problem: GridworldProblem, rng: np.random.Generator, cfg: GridworldConfig
) -> Trace:
    """Nonparametric BCIRL on one trial, for exactly ``cfg.max_iter`` iterations."""
    est = NonparametricBCIRL(
        alpha=cfg.alpha,
        learning_rate=cfg.learning_rate,
        prior_scale=cfg.prior_scale,
        n_steps=cfg.n_steps,
        map_prior=cfg.map_prior,
        reseat=cfg.reseat,
        n_fresh=cfg.n_fresh,
        split_merge=cfg.split_merge,
        split_criterion=cfg.split_criterion,
        converged_moves=cfg.converged_moves and cfg.split_merge,
        search=cfg.search,
        max_iter=cfg.max_iter,
        min_iter=cfg.max_iter,
        random_state=rng,
    ).fit(problem.batch, problem.demos)
    return trace_of(problem, est.history_, est.labels_)


def run_dpm_birl(
    problem: GridworldProblem, rng: np.random.Generator, cfg: GridworldConfig
) -> Trace:
    """DPM-BIRL (Choi & Kim 2012) on one trial; one iteration is one sweep."""
    prior = cfg.prior_scale if cfg.dpm_prior_scale is None else cfg.dpm_prior_scale
    est = DPMBIRL(
        alpha=cfg.alpha,
        n_iter=cfg.max_iter if cfg.dpm_iterations is None else cfg.dpm_iterations,
        n_mh_steps=cfg.dpm_mh_steps,
        proposal_scale=cfg.dpm_proposal_scale,
        prior_scale=prior,
        random_state=rng,
    ).fit(problem.batch, problem.demos)
    return trace_of(problem, est.history_, est.labels_)


def run_bcirl_paper_reseat(
    problem: GridworldProblem, rng: np.random.Generator, cfg: GridworldConfig
) -> Trace:
    """Nonparametric BCIRL as Algorithm 1 has it: its literal CRP prior, no moves.

    No split-merge moves and no final partition search (its rewards are
    still fitted to convergence at the end).

    With leave-one-out counts (``sequential``) a cluster that holds a single
    demonstration cannot persist, which is the right answer when every reward
    has one demonstration (the paper's setting); the literal prior
    (``reseat="paper"``) keeps it.
    """
    return run_bcirl(
        problem, rng, replace(cfg, reseat="paper", split_merge=False, search=False)
    )


#: method name -> trial runner (its index here seeds its generator)
METHODS: dict[
    str, Callable[[GridworldProblem, np.random.Generator, GridworldConfig], Trace]
] = {
    "bcirl": run_bcirl,
    "bcirl-paper": run_bcirl_paper_reseat,
    "dpm-birl": run_dpm_birl,
}
