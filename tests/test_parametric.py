"""Parametric BCIRL (:mod:`bcirl.estimators.parametric`): EM with known ``m``."""

from __future__ import annotations

import numpy as np
import pytest

from bcirl import Features, ParametricBCIRL, Transitions
from bcirl.estimators.parametric import em_step
from bcirl.softvi import demo_feature_counts


def deterministic_chain(n_states=6):
    """Left / stay / right on a line: a deterministic MDP."""
    p = np.zeros((n_states, 3, n_states))
    for s in range(n_states):
        for a, step in enumerate((-1, 0, 1)):
            p[s, a, min(max(s + step, 0), n_states - 1)] = 1.0
    return Transitions.from_dense(p)


def _two_rewards(rng, sample_demos):
    tr = deterministic_chain(6)
    phi = rng.normal(size=(1, 1, 6, 3, 4))
    feats = Features.from_dense_array(phi)
    rewards = np.array([[2.0, 0, 0, -1], [-2.0, 1, 0, 0]])
    labels = np.repeat([0, 1], 8)
    return sample_demos(rng, tr, feats, rewards, labels, horizon=8)


def test_parametric_loglik_does_not_decrease_with_small_steps(rng, sample_demos):
    batch, demos = _two_rewards(rng, sample_demos)
    est = ParametricBCIRL(
        n_clusters=2, learning_rate=0.05, max_iter=60, tol=0, random_state=rng
    )
    est.fit(batch, demos)
    ll = np.array([h.loglik for h in est.history_])
    assert np.all(np.diff(ll) >= -1e-9), np.diff(ll).min()
    assert ll[-1] > ll[0] + 0.1


def test_em_step_sets_the_prior_to_the_mean_responsibility(rng, sample_demos):
    batch, demos = _two_rewards(rng, sample_demos)
    phi = demo_feature_counts(batch, demos)
    thetas = rng.normal(size=(3, 4))
    weights = np.array([0.5, 0.3, 0.2])
    step = em_step(batch, demos, phi, 8.0, thetas, weights, learning_rate=0.0)
    np.testing.assert_array_equal(step.thetas, thetas)  # no step taken
    np.testing.assert_allclose(step.beta.sum(axis=1), 1.0)
    np.testing.assert_allclose(step.weights, step.beta.mean(axis=0))  # Eq. 10
    np.testing.assert_allclose(step.weights.sum(), 1.0)


def test_parametric_rejects_bad_n_clusters(rng, three_styles):
    batch, demos, _ = three_styles(rng, n_per=2, horizon=5)
    with pytest.raises(ValueError, match="n_clusters"):
        ParametricBCIRL(n_clusters=0, random_state=rng).fit(batch, demos)
