"""What a gridworld fit leaves behind (gridworld experiment, `methods`)."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.experiments.gridworld.methods import METHODS, trace_of
from bcirl.estimators import IterationStats
from bcirl.gridworld import make_problem


def _stats(it: int, sizes, thetas, assignments) -> IterationStats:
    return IterationStats(
        iteration=it,
        n_clusters=len(sizes),
        loglik=0.0,
        grad_norm=0.0,
        seconds=0.5 * it,
        cluster_sizes=tuple(sizes),
        assignments=tuple(int(a) for a in assignments),
        reward_weights=np.asarray(thetas),
    )


def test_trace_counts_main_clusters_and_the_feature_error(rng):
    problem = make_problem(rng, n_rewards=2, n_per_reward=5, horizon=15)
    truth, labels = problem.true_rewards, problem.true_labels
    one = np.zeros(len(labels), dtype=int)
    history = [
        # a tenth of the 10 demonstrations is a main cluster, less is not
        _stats(1, (9.5, 0.5), np.vstack([truth[0], truth[0]]), one),
        _stats(2, (9.0, 1.0), truth, labels),
        _stats(3, (5.0, 5.0, 0.0), np.vstack([truth, truth[:1]]), labels),
    ]
    trace = trace_of(problem, history, labels)
    assert trace.main_clusters == (1, 2, 2)
    assert trace.n_clusters == (2, 2, 3)
    assert trace.seconds == (0.5, 1.0, 1.5)
    # the planted rewards on the planted partition behave as the experts do
    assert trace.feature_error[0] > 0.0
    assert trace.feature_error[1:] == pytest.approx((0.0, 0.0), abs=1e-12)
    assert trace.labels is labels


def test_methods_are_the_three_of_the_report():
    assert list(METHODS) == ["bcirl", "bcirl-paper", "dpm-birl"]  # order seeds them
