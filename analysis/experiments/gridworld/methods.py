"""The methods the gridworld experiment compares, and what one fit leaves behind.

Each method is a function ``(problem, rng, config) -> Trace`` registered in
:data:`METHODS`; a :class:`Trace` holds its per-iteration figures (iteration
axis first, 1-based in the tables) and its final labels (one per
demonstration). The estimators are constructed and fitted here and nowhere
else in the experiment.

How a method is scored for "found the true K" (issue 12): BCIRL's current
clusters are its estimate, and it has found K at the first iteration from
which they hold K main clusters to the end. DPM-BIRL's sampled state is a
draw from a chain, not an estimate; its estimate after sweep ``s`` is the
Dahl (2006) least-squares partition of the sweeps ``s // 2 + 1 .. s`` (the
first half burnt in, as :class:`~bcirl.estimators.DPMBIRL` does at the end:
the last sweep's estimate is its ``labels_``), and it has found K at the
first sweep from which that estimate has K main clusters for
:data:`DAHL_RUN` sweeps running. Both also report the share of the second
half of their iterations in which the current state has K main clusters
(for DPM-BIRL the posterior ``P(K)`` over the sweeps after burn-in).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from analysis.experiments.gridworld.config import GridworldConfig
from analysis.metrics import MAIN_CLUSTER_SHARE, main_cluster_count
from analysis.pipeline import resolve_prior_scale
from bcirl.estimators import DPMBIRL, IterationStats, NonparametricBCIRL
from bcirl.estimators.dpm_birl import least_squares_sample
from bcirl.gridworld import GridworldProblem, expert_feature_error
from bcirl.softvi import soft_vi_passes

#: DPM-BIRL has found K once its Dahl estimate has it this many sweeps running
DAHL_RUN = 5


@dataclass(frozen=True)
class Trace:
    """What one method did on one trial.

    Attributes:
        main_clusters: main clusters (holding >= 10% of the demos) of the
            method's estimate after each iteration: what it is scored on.
        n_clusters: all clusters of the current state, per iteration.
        feature_error: ``||E_learned[phi] - E_expert[phi]||^2`` per iteration.
        seconds: wall seconds per iteration.
        labels: ``[n_demos]`` final cluster of each demonstration.
        state_main_clusters: main clusters of the current state (the chain's
            sample for DPM-BIRL) per iteration; ``None``: ``main_clusters``.
        true_k_run: the estimate must have K for this many iterations running
            (:func:`analysis.metrics.iterations_to_true_k`); ``None``: to the
            end.
        passes: soft value iteration passes per iteration
            (:func:`bcirl.softvi.soft_vi_passes`); empty if not counted.
    """

    main_clusters: tuple[int, ...]
    n_clusters: tuple[int, ...]
    feature_error: tuple[float, ...]
    seconds: tuple[float, ...]
    labels: np.ndarray
    state_main_clusters: tuple[int, ...] | None = None
    true_k_run: int | None = None
    passes: tuple[int, ...] = ()

    @property
    def state_clusters(self) -> tuple[int, ...]:
        """Main clusters of the current state per iteration."""
        if self.state_main_clusters is None:
            return self.main_clusters
        return self.state_main_clusters


class PassCounter:
    """A fit's ``callback``: the soft-VI passes of each of its iterations."""

    def __init__(self) -> None:
        self.last = soft_vi_passes()
        self.passes: list[int] = []

    def __call__(self, stats: IterationStats) -> None:
        now = soft_vi_passes()
        self.passes.append(now - self.last)
        self.last = now


def dahl_estimates(history: list[IterationStats]) -> list[np.ndarray]:
    """A sampler's point estimate after each sweep (module docstring).

    After sweep ``s`` (1-based): of the sweeps ``s // 2 + 1 .. s``, the
    sample whose co-assignment matrix is closest in squared error to their
    mean one (:func:`bcirl.estimators.dpm_birl.least_squares_sample`).

    Returns:
        One ``[n_demos]`` assignment per sweep.
    """
    same = [
        np.equal.outer(np.asarray(h.assignments), np.asarray(h.assignments))
        for h in history
    ]
    out = []
    for s in range(1, len(history) + 1):
        lo = s // 2
        coassign = np.mean(same[lo:s], axis=0)
        best = lo + least_squares_sample(history[lo:s], coassign)
        out.append(np.asarray(history[best].assignments))
    return out


def trace_of(
    problem: GridworldProblem,
    history: list[IterationStats],
    labels: np.ndarray,
    passes: tuple[int, ...] = (),
) -> Trace:
    """A fit's :class:`Trace` from its per-iteration history.

    Args:
        problem: the trial's problem (for the expert feature expectations).
        history: the fit's ``history_``, one entry per iteration.
        labels: the fit's ``labels_``.
        passes: the soft-VI passes of each iteration (:class:`PassCounter`).

    Returns:
        The trace, one value per iteration of ``history``.
    """
    n = problem.demos.n_demos
    mains, counts, errors, secs = [], [], [], []
    for h in history:
        sizes = np.asarray(h.cluster_sizes)
        mains.append(int(np.sum(sizes >= MAIN_CLUSTER_SHARE * n)))
        counts.append(h.n_clusters)
        errors.append(
            expert_feature_error(problem, h.reward_weights, np.asarray(h.assignments))
        )
        secs.append(h.seconds)
    return Trace(
        tuple(mains),
        tuple(counts),
        tuple(errors),
        tuple(secs),
        labels,
        passes=tuple(passes),
    )


def with_prior_scale(
    problem: GridworldProblem, cfg: GridworldConfig
) -> GridworldConfig:
    """``cfg`` with its prior scale resolved on ``problem``'s demonstrations.

    ``"evidence"`` becomes the scale of
    :func:`~bcirl.estimators.evidence.evidence_prior_scale` (no labels
    used); a number is kept.
    """
    params = {"prior_scale": cfg.prior_scale}
    resolved = resolve_prior_scale(params, problem.batch, problem.demos)
    return replace(cfg, prior_scale=resolved["prior_scale"])


def run_bcirl(
    problem: GridworldProblem, rng: np.random.Generator, cfg: GridworldConfig
) -> Trace:
    """Nonparametric BCIRL on one trial, for exactly ``cfg.max_iter`` iterations."""
    cfg = with_prior_scale(problem, cfg)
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
    )
    counter = PassCounter()
    est.fit(problem.batch, problem.demos, callback=counter)
    return trace_of(problem, est.history_, est.labels_, tuple(counter.passes))


def run_dpm_birl(
    problem: GridworldProblem, rng: np.random.Generator, cfg: GridworldConfig
) -> Trace:
    """DPM-BIRL (Choi & Kim 2012) on one trial; one iteration is one sweep."""
    cfg = with_prior_scale(problem, cfg)
    prior = cfg.prior_scale if cfg.dpm_prior_scale is None else cfg.dpm_prior_scale
    est = DPMBIRL(
        alpha=cfg.alpha,
        n_iter=cfg.max_iter if cfg.dpm_iterations is None else cfg.dpm_iterations,
        n_mh_steps=cfg.dpm_mh_steps,
        split_merge=cfg.dpm_split_merge,
        proposal_scale=cfg.dpm_proposal_scale,
        prior_scale=prior,
        random_state=rng,
    )
    counter = PassCounter()
    est.fit(problem.batch, problem.demos, callback=counter)
    trace = trace_of(problem, est.history_, est.labels_, tuple(counter.passes))
    dahl = tuple(main_cluster_count(c) for c in dahl_estimates(est.history_))
    return replace(
        trace,
        main_clusters=dahl,
        state_main_clusters=trace.main_clusters,
        true_k_run=DAHL_RUN,
    )


def run_bcirl_paper_reseat(
    problem: GridworldProblem, rng: np.random.Generator, cfg: GridworldConfig
) -> Trace:
    """Nonparametric BCIRL with Algorithm 1's literal CRP prior and no moves.

    No split-merge moves and no final partition search (its rewards are
    still fitted to convergence at the end). It keeps the experiment's other
    settings (``n_fresh``, ``n_steps``, ``map_prior``), so it is not
    Algorithm 1 itself: that is :func:`run_algorithm1`.

    With leave-one-out counts (``sequential``) a cluster that holds a single
    demonstration cannot persist, which is the right answer when every reward
    has one demonstration (the paper's setting); the literal prior
    (``reseat="paper"``) keeps it.
    """
    return run_bcirl(
        problem, rng, replace(cfg, reseat="paper", split_merge=False, search=False)
    )


def run_algorithm1(
    problem: GridworldProblem, rng: np.random.Generator, cfg: GridworldConfig
) -> Trace:
    """Nonparametric BCIRL as the paper's Algorithm 1 has it, literally.

    One fresh draw from the prior per iteration, one gradient step per
    cluster, the maximum-likelihood M-step (no reward prior), the literal CRP
    prior when reseating (``reseat="paper"``), no split-merge moves and no
    partition search. Only the end differs: the rewards are fitted to
    convergence after the last iteration (``search=False``), as every
    reported reward is.
    """
    return run_bcirl(
        problem,
        rng,
        replace(
            cfg,
            n_fresh=1,
            n_steps=1,
            map_prior=False,
            reseat="paper",
            split_merge=False,
            search=False,
        ),
    )


#: method name -> trial runner (its index here seeds its generator)
METHODS: dict[
    str, Callable[[GridworldProblem, np.random.Generator, GridworldConfig], Trace]
] = {
    "bcirl": run_bcirl,
    "bcirl-paper": run_bcirl_paper_reseat,
    "dpm-birl": run_dpm_birl,
    "algorithm-1": run_algorithm1,
}
