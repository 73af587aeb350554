"""Jain–Neal split-merge of DPM-BIRL: the restricted scan, the proposals.

The move's exactness (its stationary distribution) is checked against the
enumerated partition posterior in ``test_dpm_birl.py``
(``test_partition_posterior_matches_enumeration[split-merge-only]``).
"""

from __future__ import annotations

import itertools
import math

import numba
import numpy as np
import pytest
from scipy.stats import multivariate_normal

from bcirl.estimators.jain_neal import (
    LaplaceCache,
    LaplaceProposal,
    laplace_proposal,
    restricted_scan,
    split_merge_step,
    split_over_merge,
)
from bcirl.estimators.mstep import fit_reward


@pytest.fixture(autouse=True)
def one_numba_thread():
    """Tiny evaluations: one thread (restored afterwards)."""
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(before)


def test_restricted_scan_probabilities_sum_to_one_and_match_its_draws(rng):
    """Every end state's probability, enumerated, sums to 1; a drawn scan's
    probability is the one the evaluation mode gives it; the draws follow it."""
    ll = rng.normal(scale=1.5, size=(4, 2))
    start = np.array([True, False, False, True])
    total = 0.0
    probs = {}
    for target in itertools.product([False, True], repeat=4):
        side, lp = restricted_scan(ll, start, None, target=np.array(target))
        np.testing.assert_array_equal(side, target)
        probs[target] = np.exp(lp)
        total += probs[target]
    assert total == pytest.approx(1.0, abs=1e-12)
    counts = dict.fromkeys(probs, 0)
    n_draws = 20000
    for _ in range(n_draws):
        side, lp = restricted_scan(ll, start, rng)
        key = tuple(bool(x) for x in side)
        assert lp == pytest.approx(np.log(probs[key]), abs=1e-12)
        counts[key] += 1
    for key, p in probs.items():
        assert (
            abs(counts[key] / n_draws - p) < 4 * np.sqrt(p * (1 - p) / n_draws) + 1e-3
        )


def test_restricted_scan_weighs_by_the_sides_other_members():
    """Equal likelihoods: a member joins A with n_A / (n_A + n_B), counting i
    on A and j on B. All three on A: each leaves (n_A = i + 2 others, n_B =
    j) and comes back with probability 3/4."""
    ll = np.zeros((3, 2))
    start = np.array([True, True, True])
    _, lp = restricted_scan(ll, start, None, target=start)
    assert lp == pytest.approx(3 * np.log(3 / 4))
    _, lp = restricted_scan(ll, start, None, target=np.array([False, True, True]))
    # the first goes to B (1/4); each other then leaves A (n_A = 2, n_B = 2): 1/2
    assert lp == pytest.approx(np.log(1 / 4) + 2 * np.log(2 / 4))


def test_laplace_proposal_density_and_draws(rng):
    mean = np.array([0.5, -1.0])
    a = rng.normal(size=(2, 2))
    precision = a @ a.T + np.eye(2)
    prop = LaplaceProposal(mean, np.linalg.cholesky(precision))
    ref = multivariate_normal(mean, np.linalg.inv(precision))
    for theta in rng.normal(size=(5, 2)):
        assert prop.log_density(theta) == pytest.approx(ref.logpdf(theta), abs=1e-10)
    draws = np.array([prop.sample(rng) for _ in range(20000)])
    np.testing.assert_allclose(draws.mean(axis=0), mean, atol=0.03)
    np.testing.assert_allclose(np.cov(draws.T), ref.cov, atol=0.05)


def test_laplace_proposal_is_centred_on_the_map_reward(three_styles):
    batch, demos, _ = three_styles(np.random.default_rng(2), n_per=3, horizon=12)
    members = np.array([0, 1, 2])
    prop = laplace_proposal(batch, demos, members, prior_scale=1.0)
    fit = fit_reward(batch, demos, members, prior_scale=1.0, gtol=1e-8)
    np.testing.assert_allclose(prop.mean, fit.theta, atol=1e-3)
    precision = prop.chol @ prop.chol.T
    assert np.all(np.linalg.eigvalsh(precision) >= 1.0 - 1e-9)  # prior floor


def test_split_merge_step_keeps_a_consistent_state(three_styles):
    """Accepted or not, the state is valid: clusters 0..m-1 all occupied,
    one more cluster after an accepted split, one fewer after a merge."""
    batch, demos, _ = three_styles(np.random.default_rng(4), n_per=3, horizon=12)
    cache = LaplaceCache(batch, demos, prior_scale=1.0)
    rng = np.random.default_rng(0)
    thetas = rng.normal(size=(2, batch.n_features))
    assign = np.array([0, 0, 0, 0, 1, 1, 1, 1, 1])
    taken = {"split": 0, "merge": 0}
    for _ in range(40):
        move = split_merge_step(cache, thetas, assign, alpha=1.0, rng=rng)
        m = move.thetas.shape[0]
        assert set(move.assign.tolist()) == set(range(m))
        if move.accepted:
            taken[move.kind] += 1
            assert m == thetas.shape[0] + (1 if move.kind == "split" else -1)
        else:
            assert move.thetas is thetas and move.assign is assign
        thetas, assign = move.thetas, move.assign
    assert taken["split"] + taken["merge"] > 0
    again = LaplaceCache(batch, demos, prior_scale=1.0)
    first = split_merge_step(
        again, thetas, assign, alpha=1.0, rng=np.random.default_rng(9)
    )
    second = split_merge_step(
        cache, thetas, assign, alpha=1.0, rng=np.random.default_rng(9)
    )
    # a filled cache changes no draw
    assert first.log_ratio == second.log_ratio
    np.testing.assert_array_equal(first.assign, second.assign)


def _log_joint(assign, thetas, loglik, alpha, prior_scale):
    """log CRP(partition) + sum_j log N(theta_j) + sum_i loglik_i, from scratch."""
    labels = sorted(set(assign))
    sizes = [assign.count(c) for c in labels]
    crp = len(labels) * math.log(alpha) + sum(math.lgamma(n) for n in sizes)
    prior = sum(
        multivariate_normal(np.zeros(2), prior_scale**2 * np.eye(2)).logpdf(thetas[c])
        for c in labels
    )
    return crp + prior + sum(loglik)


def test_split_over_merge_is_the_ratio_of_the_full_posteriors(rng):
    """Against the joint posterior of whole partitions (other clusters too):
    a 3 + 2 split of a cluster of 5, beside an untouched cluster of 2."""
    alpha, sigma = 0.7, 1.3
    th = {c: rng.normal(size=2) for c in ("a", "b", "m", "other")}
    ll = {c: float(rng.normal(-20, 3)) for c in ("a", "b", "m", "other")}
    split = ["a"] * 3 + ["b"] * 2 + ["other"] * 2
    merged = ["m"] * 5 + ["other"] * 2
    # each demo's log-likelihood, shared out so that the clusters' sums are ll
    per_demo = {c: ll[c] / split.count(c) for c in ("a", "b", "other")}
    per_demo["m"] = ll["m"] / 5
    expected = _log_joint(
        split, th, [per_demo[c] for c in split], alpha, sigma
    ) - _log_joint(merged, th, [per_demo[c] for c in merged], alpha, sigma)
    got = split_over_merge(
        alpha, 3, 2, th["a"], th["b"], th["m"], ll["a"], ll["b"], ll["m"], sigma
    )
    assert got == pytest.approx(expected, abs=1e-9)
