"""What the planted rewards themselves allow: oracle labels and the planted margin.

Both use the planted rewards, which a fit must estimate: they describe a
trial (can its data tell its planted rewards apart?), not a method.
Demonstration axis first (``[n_demos]``), as in :mod:`bcirl.gridworld`.
"""

from __future__ import annotations

import numpy as np

from analysis.experiments.gridworld.config import GridworldConfig
from analysis.experiments.gridworld.methods import with_prior_scale
from bcirl.estimators import cluster_evidence, fit_reward
from bcirl.gridworld import GridworldProblem
from bcirl.softvi import evaluate_pairs


def oracle_labels(problem: GridworldProblem) -> np.ndarray:
    """Each demonstration's most likely planted reward: what knowing them gives.

    Two planted rewards that are nearly alike keep the ARI of these labels
    below 1. It is not a bound a method can be expected to reach: it uses the
    planted rewards, which a fit must estimate (see :func:`planted_margin`).

    Args:
        problem: the trial's problem.

    Returns:
        ``[n_demos]`` index of the planted reward under which each
        demonstration is most likely.
    """
    n, k = problem.demos.n_demos, problem.true_rewards.shape[0]
    loglik = evaluate_pairs(
        problem.batch, problem.true_rewards, demos=problem.demos, want_features=False
    ).loglik.reshape(n, k)
    return np.argmax(loglik, axis=1)


def planted_margin(problem: GridworldProblem, cfg: GridworldConfig) -> float:
    """How far the data prefer the planted partition to its best merge [nats].

    Each planted group's reward, and that of each union of two groups, is
    fitted to convergence (:func:`bcirl.estimators.fit_reward`, MAP when
    ``cfg.map_prior``). The margin is the split-merge score
    (:func:`bcirl.estimators.cluster_evidence`: log-likelihood, less the
    ``cfg.split_criterion`` penalty, plus the CRP prior) of the planted
    partition less that of the best partition with two groups merged.
    Negative: by the score that BCIRL's moves raise, the demonstrations are
    better explained by fewer clusters than were planted, so no fit that
    follows that score can be expected to find them.

    Args:
        problem: the trial's problem.
        cfg: ``prior_scale``, ``map_prior``, ``alpha`` and
            ``split_criterion`` of the score.

    Returns:
        The margin [nats]; NaN with one planted reward.
    """
    labels = problem.true_labels
    groups = [np.flatnonzero(labels == k) for k in np.unique(labels)]
    if len(groups) < 2:
        return float("nan")
    prior = with_prior_scale(problem, cfg).prior_scale if cfg.map_prior else None
    lengths = problem.demos.lengths
    n_feat = problem.batch.n_features

    def score(fit, members) -> float:
        return cluster_evidence(
            fit.loglik,
            members.size,
            float(lengths[members].sum()),
            n_feat,
            cfg.alpha,
            cfg.split_criterion,
        )

    fits = [fit_reward(problem.batch, problem.demos, g, prior) for g in groups]
    own = [score(f, g) for f, g in zip(fits, groups, strict=True)]
    best_merge = -np.inf
    for j in range(len(groups)):
        for k in range(j + 1, len(groups)):
            union = np.concatenate([groups[j], groups[k]])
            start = (
                groups[j].size * fits[j].theta + groups[k].size * fits[k].theta
            ) / union.size
            merged = fit_reward(problem.batch, problem.demos, union, prior, start)
            rest = sum(own) - own[j] - own[k]
            best_merge = max(best_merge, rest + score(merged, union))
    return float(sum(own) - best_merge)
