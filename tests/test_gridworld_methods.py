"""What a gridworld fit leaves behind (gridworld experiment, `methods`)."""

from __future__ import annotations

from itertools import product

import numpy as np
import pytest

from analysis.experiments.gridworld.config import GridworldConfig
from analysis.experiments.gridworld.methods import (
    METHODS,
    dahl_estimates,
    trace_of,
    with_prior_scale,
)
from analysis.metrics import cluster_scores, iterations_to_true_k, main_cluster_count
from bcirl.estimators import DPMBIRL, IterationStats
from bcirl.estimators.dpm_birl import least_squares_sample
from bcirl.estimators.evidence import evidence_prior_scale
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


def test_methods_are_the_four_of_the_report():
    # the order seeds them: a new method goes last
    assert list(METHODS) == ["bcirl", "bcirl-paper", "dpm-birl", "algorithm-1"]


def _brute_force_dahl(history, s):
    """The estimate after sweep ``s``: every candidate's loss, written out."""
    window = [np.asarray(h.assignments) for h in history[s // 2 : s]]
    co = np.zeros((window[0].size,) * 2)
    for c in window:
        co += c[:, None] == c[None, :]
    co /= len(window)
    losses = [np.sum(((c[:, None] == c[None, :]) - co) ** 2) for c in window]
    return window[int(np.argmin(losses))]


def test_dahl_estimates_follow_the_definition():
    chains = [(0, 0, 1, 1), (0, 1, 1, 1), (0, 0, 1, 1), (0, 0, 0, 0), (0, 0, 1, 2)]
    history = [
        _stats(i + 1, np.bincount(c), np.zeros((3, 1)), c) for i, c in enumerate(chains)
    ]
    got = dahl_estimates(history)
    assert len(got) == len(history)
    for s in range(1, len(history) + 1):
        np.testing.assert_array_equal(got[s - 1], _brute_force_dahl(history, s))
    # after sweep 3 the sweeps 2..3 are candidates: a tie, the first one wins
    np.testing.assert_array_equal(got[2], chains[1])


def test_main_cluster_count_counts_clusters_of_a_tenth_or_more():
    assert main_cluster_count(np.array([0] * 18 + [1, 1])) == 2
    assert main_cluster_count(np.array([0] * 19 + [1])) == 1
    assert main_cluster_count(np.array([4, 4, 7, 7])) == 2


def test_dpm_birl_is_scored_on_its_dahl_estimate(rng):
    problem = make_problem(rng, n_rewards=2, n_per_reward=4, horizon=15)
    cfg = GridworldConfig(max_iter=8, dpm_mh_steps=1)
    trace = METHODS["dpm-birl"](problem, np.random.default_rng(3), cfg)
    # the prior scale the method chose on the demonstrations (no labels)
    cfg = with_prior_scale(problem, cfg)
    chosen = evidence_prior_scale(problem.batch, problem.demos)
    assert cfg.prior_scale == chosen.prior_scale
    again = DPMBIRL(
        alpha=cfg.alpha,
        n_iter=8,
        n_mh_steps=1,
        proposal_scale=cfg.dpm_proposal_scale,
        prior_scale=cfg.prior_scale,
        split_merge=cfg.dpm_split_merge,
        random_state=np.random.default_rng(3),
    ).fit(problem.batch, problem.demos)
    history = again.history_
    assert trace.true_k_run == 5
    assert trace.state_main_clusters == tuple(
        int(np.sum(np.asarray(h.cluster_sizes) >= 0.1 * 8)) for h in history
    )
    assert trace.main_clusters == tuple(
        main_cluster_count(_brute_force_dahl(history, s)) for s in range(1, 9)
    )
    # the last sweep's estimate is the estimator's own point estimate
    last = dahl_estimates(history)[-1]
    assert cluster_scores(last, again.labels_)["ari"] == 1.0
    best = least_squares_sample(history[4:], again.coassignment_)
    np.testing.assert_array_equal(last, history[4 + best].assignments)


def test_algorithm1_is_the_literal_algorithm(rng, monkeypatch):
    problem = make_problem(rng, n_rewards=2, n_per_reward=2, horizon=10)
    seen = {}
    real_fit = METHODS["bcirl"].__globals__["NonparametricBCIRL"].fit

    def spy(self, batch, demos, **kw):
        seen.update(self.get_params())
        return real_fit(self, batch, demos, **kw)

    monkeypatch.setattr(METHODS["bcirl"].__globals__["NonparametricBCIRL"], "fit", spy)
    METHODS["algorithm-1"](
        problem, np.random.default_rng(0), GridworldConfig(max_iter=2)
    )
    assert {k: seen[k] for k in ("n_fresh", "n_steps", "map_prior", "reseat")} == {
        "n_fresh": 1,
        "n_steps": 1,
        "map_prior": False,
        "reseat": "paper",
    }
    assert not seen["split_merge"] and not seen["search"]


def _brute_force_to_k(seq, k, run):
    """The first iteration of a stretch as :func:`iterations_to_true_k` defines it."""
    n = len(seq)
    for start in range(1, n + 1):
        tail = seq[start - 1 :] if run is None else seq[start - 1 : start - 1 + run]
        if run is not None and len(tail) < run:
            return None
        if tail and all(x == k for x in tail):
            return start
    return None


@pytest.mark.parametrize("run", [None, 1, 2, 3, 5])
def test_iterations_to_true_k_against_enumeration(run):
    for seq in product((2, 3), repeat=6):
        assert iterations_to_true_k(seq, 3, run=run) == _brute_force_to_k(
            list(seq), 3, run
        ), seq
    assert iterations_to_true_k([], 3, run=run) is None


def test_iterations_to_true_k_needs_a_positive_run():
    with pytest.raises(ValueError, match="run"):
        iterations_to_true_k([3, 3], 3, run=0)
