"""Nonparametric BCIRL (:mod:`bcirl.estimators.nonparametric`), plain Algorithm 1."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.metrics import adjusted_rand_score

from bcirl import NonparametricBCIRL
from bcirl.estimators import IterationStats
from bcirl.estimators.nonparametric import should_stop


def test_nonparametric_recovers_three_planted_clusters(three_styles):
    batch, demos, labels = three_styles(np.random.default_rng(7))
    est = NonparametricBCIRL(
        max_iter=40, min_iter=40, prior_scale=1.0, random_state=11
    ).fit(batch, demos)
    sizes = np.bincount(est.labels_)
    assert np.sum(sizes >= 0.1 * labels.size) == 3
    assert adjusted_rand_score(labels, est.labels_) > 0.9
    proba = est.predict_proba(batch, demos)
    np.testing.assert_allclose(proba.sum(axis=1), 1.0)
    assert np.all(np.diff([h.iteration for h in est.history_]) == 1)
    # clusters by decreasing size, the prior their share of the seats
    assert np.all(np.diff(est.cluster_weights_) <= 0)
    np.testing.assert_allclose(est.cluster_weights_.sum(), 1.0)


def test_nonparametric_is_reproducible(three_styles):
    batch, demos, _ = three_styles(np.random.default_rng(3), n_per=4, horizon=15)
    a = NonparametricBCIRL(max_iter=8, min_iter=8, random_state=5).fit(batch, demos)
    b = NonparametricBCIRL(max_iter=8, min_iter=8, random_state=5).fit(batch, demos)
    np.testing.assert_array_equal(a.labels_, b.labels_)
    np.testing.assert_array_equal(a.reward_weights_, b.reward_weights_)


@pytest.mark.parametrize(
    ("param", "value"),
    [
        ("alpha", 0),
        ("learning_rate", -1.0),
        ("n_bootstrap", 0),
        ("n_fresh", 0),
        ("reseat", "gibbs"),
        ("split_merge", 1),
        ("split_criterion", "aicc"),
    ],
)
def test_nonparametric_rejects_bad_parameters_in_fit(rng, three_styles, param, value):
    batch, demos, _ = three_styles(rng, n_per=2, horizon=5)
    est = NonparametricBCIRL(**{param: value})  # __init__ only stores
    with pytest.raises(ValueError, match=param):
        est.fit(batch, demos)


def _history(logliks, n_clusters, grad_norm=1.0):
    return [
        IterationStats(t + 1, k, ll, grad_norm, 0.0)
        for t, (ll, k) in enumerate(zip(logliks, n_clusters, strict=True))
    ]


def test_should_stop_on_small_gradients_or_a_calm_likelihood():
    calm = [-5.0, -4.0, -3.99995, -3.9999, -3.99989]
    # three changes below loglik_tol = 1e-3 in a row, same number of clusters
    assert should_stop(_history(calm, [2] * 5), 1e-3, 1e-3, patience=3)
    assert not should_stop(_history(calm, [2] * 5), 1e-3, 1e-3, patience=4)
    # a change in the number of clusters restarts the count
    assert not should_stop(_history(calm, [2, 2, 3, 2, 2]), 1e-3, 1e-3, patience=3)
    # every cluster's gradient below tol
    assert should_stop(_history([-5.0, -1.0], [2, 2], 1e-4), 1e-3, 1e-3, 5)
    assert not should_stop(_history([-5.0, -1.0], [2, 2], 1e-2), 1e-3, 1e-3, 5)


@pytest.mark.parametrize("search", [True, False])
def test_one_demonstration_scores_what_maxent_scores(three_styles, search):
    """A fit to one demonstration ends with one converged reward: the MaxEnt
    reward under the same prior, so the same log-likelihood (issue 12: not
    131.7 against 68.2 nats)."""
    from bcirl import MaxEntIRL

    batch, demos, _ = three_styles(np.random.default_rng(2), n_per=1, horizon=20)
    one_b, one_d = batch.subset(np.array([0])), demos.subset(np.array([0]))
    est = NonparametricBCIRL(
        max_iter=5, prior_scale=1.0, search=search, random_state=0
    ).fit(one_b, one_d)
    ref = MaxEntIRL(prior_scale=1.0).fit(one_b, one_d)
    assert est.reward_weights_.shape[0] == 1
    assert est.demo_loglik_[0, 0] == pytest.approx(ref.demo_loglik_[0, 0], abs=1e-4)
    # the history ends with the final step, which states what it did
    assert est.history_[-1].moves == (() if search else ("converged rewards",))
