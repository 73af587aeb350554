"""Laplace evidence where the causal log-likelihood is not concave.

The MDP: from state 0, action 0 goes to state 1 or 3 (one half each), action
1 to state 2. At state 1 the two actions have feature 0 equal to +1 and -1;
at state 3 action 0 has feature 1. Every demonstration takes action 0 and is
seen at state 3, then takes action 0 there. Its likelihood rises with
``|theta_0|`` (a larger ``|theta_0|`` makes state 1, and so action 0, worth
more), so under a wide enough prior the log posterior has two maxima,
``theta_0 = +-t``, and ``theta_0 = 0`` between them is a saddle point at which
a fit from zero stops.
"""

from __future__ import annotations

import numpy as np
import pytest

from bcirl.estimators import evidence
from bcirl.estimators.evidence import (
    NoMaximum,
    at_maximum,
    evidence_prior_scale,
    fisher_information,
    laplace_evidence,
)
from bcirl.estimators.mstep import fit_reward
from bcirl.estimators.search import SearchContext
from bcirl.mdp import Demonstrations, Features, MDPBatch, Transitions
from bcirl.softvi import demo_feature_counts, evaluate_pairs

N_DEMOS = 3
MEMBERS = np.arange(N_DEMOS)


@pytest.fixture(scope="module")
def two_modes():
    p = np.zeros((5, 2, 5))
    p[0, 0, 1] = p[0, 0, 3] = 0.5
    p[0, 1, 2] = 1.0
    p[1:, :, 4] = 1.0
    phi = np.zeros((1, 2, 5, 2, 2))
    phi[0, 1, 1, 0, 0], phi[0, 1, 1, 1, 0] = 1.0, -1.0
    phi[0, 1, 3, 0, 1] = 1.0
    batch = MDPBatch(
        Transitions.from_dense(p), Features.from_dense_array(phi), [0], [2]
    )
    demos = Demonstrations.from_lists([np.array([0, 3, 4])], [np.array([0, 0])])
    copies = np.zeros(N_DEMOS, dtype=np.int64)
    return batch.subset(copies), demos.subset(copies)


def _log_posterior(batch, demos, thetas, sigma):
    ll = evaluate_pairs(batch, thetas, demos=demos, want_features=False).loglik
    return ll.reshape(N_DEMOS, -1).sum(axis=0) - (thetas**2).sum(axis=1) / (
        2 * sigma**2
    )


def _brute_maximum(batch, demos, sigma):
    """The log posterior's largest value on a 0.02-spaced grid, and where."""
    axis = np.linspace(-12.0, 12.0, 1201)
    t0, t1 = np.meshgrid(axis, axis, indexing="ij")
    thetas = np.stack([t0.ravel(), t1.ravel()], axis=1)
    values = _log_posterior(batch, demos, thetas, sigma)
    best = int(np.argmax(values))
    return float(values[best]), thetas[best]


def _curvature(batch, demos, theta, sigma):
    f = fisher_information(batch, demos, MEMBERS, theta)
    return np.linalg.eigvalsh(f + np.eye(2) / sigma**2)


def test_a_fit_stopped_at_a_saddle_point_moves_to_a_maximum(two_modes):
    batch, demos = two_modes
    sigma = 4.0
    fit = fit_reward(batch, demos, MEMBERS, sigma, gtol=1e-8)
    # the fit from zero stops at the saddle point: the test's premise
    assert fit.theta[0] == 0.0
    assert _curvature(batch, demos, fit.theta, sigma)[0] < -0.1
    moved, fisher = at_maximum(batch, demos, MEMBERS, fit, sigma, gtol=1e-8)
    lam = np.linalg.eigvalsh(fisher + np.eye(2) / sigma**2)
    assert lam[0] > 0
    best, where = _brute_maximum(batch, demos, sigma)
    value = _log_posterior(batch, demos, moved.theta[None], sigma)[0]
    # at least the grid's best (the grid is 0.02 apart: near the maximum)
    assert best - 1e-9 <= value <= best + 1e-3
    np.testing.assert_allclose(np.abs(moved.theta), np.abs(where), atol=0.03)
    assert moved.loglik == pytest.approx(float(moved.demo_loglik.sum()))
    assert moved.converged


def test_a_maximum_is_left_as_it_is(two_modes):
    batch, demos = two_modes
    sigma = 1.0  # narrow: one maximum, at theta_0 = 0
    fit = fit_reward(batch, demos, MEMBERS, sigma, gtol=1e-8)
    moved, fisher = at_maximum(batch, demos, MEMBERS, fit, sigma)
    assert moved is fit
    np.testing.assert_array_equal(
        fisher, fisher_information(batch, demos, MEMBERS, fit.theta)
    )
    best, _ = _brute_maximum(batch, demos, sigma)
    value = _log_posterior(batch, demos, fit.theta[None], sigma)[0]
    assert best - 1e-9 <= value <= best + 1e-3


def test_the_prior_scale_walk_scores_each_scale_at_a_maximum(two_modes):
    """Before, the walk stopped with "the Fisher information is not positive
    semi-definite" at the first scale wide enough to make zero a saddle.
    Each evidence it reports is the Laplace evidence at the brute force's
    maximum, refined by a fit started there (the walk's fits stop at the
    looser PRIOR_SCALE_GTOL: within a hundredth of a nat)."""
    batch, demos = two_modes
    choice = evidence_prior_scale(batch, demos)
    wide = [s for s in choice.evidence if 1.0 / s**2 < 0.1]
    assert wide  # it reached scales at which zero is a saddle point
    for sigma, value in choice.evidence.items():
        _, where = _brute_maximum(batch, demos, sigma)
        fit = fit_reward(batch, demos, MEMBERS, sigma, where, gtol=1e-9)
        f = fisher_information(batch, demos, MEMBERS, fit.theta)
        assert np.linalg.eigvalsh(f + np.eye(2) / sigma**2)[0] > 0
        oracle = laplace_evidence(fit.loglik, fit.theta, f, sigma)
        assert value == pytest.approx(oracle, abs=0.01)


def test_the_search_scores_a_group_at_its_maximum(two_modes):
    batch, demos = two_modes
    sigma = 4.0
    ctx = SearchContext(batch, demos, demo_feature_counts(batch, demos), sigma, 1.0)
    score = ctx.score(MEMBERS, np.zeros(2))
    hit = ctx.fit(MEMBERS, np.zeros(2))
    best, _ = _brute_maximum(batch, demos, sigma)
    value = _log_posterior(batch, demos, hit.theta[None], sigma)[0]
    assert best - 1e-9 <= value <= best + 1e-3
    # the cached fit, its score and its parts describe the maximum
    assert hit.loglik.sum() - hit.theta @ hit.theta / (2 * sigma**2) == pytest.approx(
        value
    )
    assert hit.score == score
    assert np.isfinite(score) and hit.occam > 0


def test_a_curvature_that_no_step_confirms_is_an_error(two_modes, monkeypatch):
    """A wrong Fisher information (negative everywhere) points at a saddle
    that is not there: no step off it rises, and it says so."""
    batch, demos = two_modes
    sigma = 1.0
    fit = fit_reward(batch, demos, MEMBERS, sigma, gtol=1e-8)
    monkeypatch.setattr(evidence, "fisher_information", lambda *args: -10.0 * np.eye(2))
    with pytest.raises(NoMaximum, match="no step off the saddle point"):
        at_maximum(batch, demos, MEMBERS, fit, sigma)
