"""The Laplace evidence: Fisher information against enumeration, the
approximation against quadrature, and the partition search on planted styles."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import dblquad, quad

from bcirl import Demonstrations, MDPBatch, trajectory_loglik
from bcirl.estimators.evidence import (
    fisher_information,
    importance_evidence,
    laplace_evidence,
    shared_mean_term,
)
from bcirl.estimators.mstep import fit_reward
from bcirl.estimators.search import evidence_search
from bcirl.mdp import Features, Transitions
from bcirl.softvi import policy
from tests.test_softvi import all_trajectories, make_batch


def _deterministic(rng, n_states=5, n_actions=3):
    succ = rng.integers(0, n_states, size=(n_states, n_actions))
    p = np.zeros((n_states, n_actions, n_states))
    p[np.arange(n_states)[:, None], np.arange(n_actions)[None, :], succ] = 1.0
    return p


def test_fisher_information_is_the_enumerated_feature_covariance(rng):
    """Deterministic moves: -Hessian of log P(tau) = Cov_pi[phi(tau)], by
    enumerating every trajectory and its probability under the policy."""
    p = _deterministic(rng)
    horizon = 4
    batch, phi = make_batch(rng, p, horizon, discount=0.9)
    theta = rng.normal(size=4)
    pi = policy(batch, 0, theta)
    counts, probs = [], []
    for states, actions in all_trajectories(p, horizon, 0):
        probs.append(
            np.prod(
                [
                    pi[t, s, a]
                    for t, (s, a) in enumerate(zip(states, actions, strict=False))
                ]
            )
        )
        counts.append(
            sum(
                0.9**t * phi[t, s, a]
                for t, (s, a) in enumerate(zip(states, actions, strict=False))
            )
        )
    probs, counts = np.array(probs), np.array(counts)
    mean = probs @ counts
    cov = (probs[:, None] * (counts - mean)).T @ (counts - mean)
    states, actions = all_trajectories(p, horizon, 0)[0]
    demos = Demonstrations.from_lists([np.array(states)], [np.array(actions)])
    fisher = fisher_information(batch, demos, np.array([0]), theta)
    # forward differences with eps = 1e-5: error O(eps) times the curvature
    np.testing.assert_allclose(fisher, cov, rtol=1e-3, atol=2e-5)
    assert np.max(np.abs(cov)) > 0.05  # a covariance worth comparing


def _enumerated_demos(rng, n, n_features):
    """``n`` demonstrations drawn from every path of a small deterministic MDP."""
    p = _deterministic(rng, n_states=6, n_actions=2)
    horizon = 6
    phi = rng.normal(size=(1, horizon, 6, 2, n_features))
    batch = MDPBatch(
        Transitions.from_dense(p),
        Features.from_dense_array(phi),
        [0] * n,
        [horizon] * n,
        1.0,
    )
    paths = all_trajectories(p, horizon, 0)
    pick = rng.integers(len(paths), size=n)
    demos = Demonstrations.from_lists(
        [np.array(paths[i][0]) for i in pick], [np.array(paths[i][1]) for i in pick]
    )
    return batch, demos


@pytest.mark.parametrize("mean", [0.0, 0.8])
def test_laplace_evidence_matches_quadrature_in_one_dimension(rng, mean):
    """One feature: log int P(D | theta) N(theta; mu, s^2) dtheta by
    quadrature, against the Laplace approximation at the MAP reward (20
    demonstrations: the posterior is close to Gaussian), for a prior centred
    at zero and off it."""
    n = 20
    batch, demos = _enumerated_demos(rng, n, n_features=1)
    sigma = 0.7
    members = np.arange(n)
    mu = np.array([mean])
    fit = fit_reward(batch, demos, members, sigma, gtol=1e-9, prior_mean=mu)
    fisher = fisher_information(batch, demos, members, fit.theta)
    approx = laplace_evidence(fit.loglik, fit.theta, fisher, sigma, mu)

    def integrand(t):
        ll = trajectory_loglik(batch, demos, np.array([[t]])).sum()
        return (
            np.exp(ll - fit.loglik)
            * np.exp(-((t - mean) ** 2) / (2 * sigma**2))
            / (sigma * np.sqrt(2 * np.pi))
        )

    value, _ = quad(integrand, fit.theta[0] - 3, fit.theta[0] + 3, limit=200)
    exact = fit.loglik + np.log(value)
    assert approx == pytest.approx(exact, abs=0.05)
    # and the Occam factor is real: the evidence is below the MAP likelihood
    assert approx < fit.loglik - 0.5


@pytest.mark.parametrize("n_clusters", [1, 3])
def test_shared_mean_term_is_the_gaussian_integral(rng, n_clusters):
    """Quadratic log-likelihoods: the clusters' evidences at any anchor plus
    the shared reward's term equal the exact log marginal likelihood of the
    hierarchy (each cluster's data a Gaussian observation of its reward,
    ``theta_j ~ N(mu, s^2 I)``, ``mu ~ N(0, sigma0^2 I)``), and ``mu*`` is
    the posterior mean of ``mu``."""
    from scipy.stats import multivariate_normal

    d, s, s0 = 4, 0.7, 1.9
    centres = [2.0 * rng.normal(size=d) for _ in range(n_clusters)]
    fishers = []
    for _ in range(n_clusters):
        m = rng.normal(size=(d, d))
        fishers.append(m @ m.T + 0.1 * np.eye(d))
    consts = rng.normal(size=n_clusters)

    def loglik(j, theta):
        dev = theta - centres[j]
        return consts[j] - 0.5 * dev @ fishers[j] @ dev

    # exp(loglik_j) = c_j (2 pi)^(d/2) det(F_j)^(-1/2) N(a_j; theta_j, F_j^-1):
    # the centres are jointly Gaussian, Cov(a_j, a_k) = sigma0^2 I +
    # [j = k] (F_j^-1 + s^2 I)
    cov = np.kron(np.ones((n_clusters, n_clusters)), s0**2 * np.eye(d))
    noise = []
    for j, f in enumerate(fishers):
        noise.append(np.linalg.inv(f) + s**2 * np.eye(d))
        cov[j * d : (j + 1) * d, j * d : (j + 1) * d] += noise[-1]
    stacked = np.concatenate(centres)
    exact = multivariate_normal(np.zeros(n_clusters * d), cov).logpdf(stacked)
    exact += sum(
        c + d / 2 * np.log(2 * np.pi) - 0.5 * np.linalg.slogdet(f)[1]
        for c, f in zip(consts, fishers, strict=True)
    )
    info = np.eye(d) / s0**2 + sum(np.linalg.inv(v) for v in noise)
    mu_post = np.linalg.solve(
        info, sum(np.linalg.solve(v, a) for v, a in zip(noise, centres, strict=True))
    )
    for anchor in (np.zeros(d), 3.0 * rng.normal(size=d)):
        thetas = [
            np.linalg.solve(f + np.eye(d) / s**2, f @ a + anchor / s**2)
            for f, a in zip(fishers, centres, strict=True)
        ]
        clusters = sum(
            laplace_evidence(loglik(j, thetas[j]), thetas[j], fishers[j], s, anchor)
            for j in range(n_clusters)
        )
        shared = shared_mean_term(thetas, fishers, anchor, s, s0)
        assert clusters + shared.term == pytest.approx(exact, abs=1e-9)
        np.testing.assert_allclose(shared.mean, mu_post, atol=1e-9)


def test_evidence_search_finds_planted_styles_from_one_cluster(rng, three_styles):
    """Three planted rewards: from a single cluster, the data-driven splits
    reach the three styles exactly, and each kept move raised the score."""
    from sklearn.metrics import adjusted_rand_score

    batch, demos, labels = three_styles(rng, n_per=6, horizon=25)
    start = np.zeros((1, batch.n_features))
    thetas, found, moves = evidence_search(
        batch,
        demos,
        start,
        np.zeros(labels.size, int),
        1.0,
        3.0,
        np.random.default_rng(0),
    )
    assert adjusted_rand_score(labels, found) == 1.0
    assert thetas.shape == (3, batch.n_features)
    assert moves and all("+" in m for m in moves)
    # the final rewards are converged MAP rewards of their clusters
    for j in range(3):
        fit = fit_reward(batch, demos, np.flatnonzero(found == j), 1.0, thetas[j])
        np.testing.assert_allclose(fit.theta, thetas[j], atol=1e-3)


def test_evidence_search_keeps_one_style_together(rng, sample_demos):
    """Demonstrations of one reward: no split pays for its Occam factor."""
    from bcirl.gridworld import gridworld_transitions, macro_cell_features

    tr = gridworld_transitions(6, 0.1)
    feats = macro_cell_features(6, 2)
    reward = np.zeros((1, 9))
    reward[0, 4] = 1.5
    labels = np.zeros(16, dtype=int)
    batch, demos = sample_demos(rng, tr, feats, reward, labels, 25)
    thetas, found, moves = evidence_search(
        batch, demos, np.zeros((1, 9)), labels, 1.0, 3.0, np.random.default_rng(0)
    )
    assert thetas.shape[0] == 1 and np.all(found == 0) and moves == ()


def _true_partition_fits(three_styles, rng, n_per=6, horizon=25):
    from bcirl.estimators.search import SearchContext
    from bcirl.softvi import demo_feature_counts

    batch, demos, labels = three_styles(rng, n_per=n_per, horizon=horizon)
    ctx = SearchContext(batch, demos, demo_feature_counts(batch, demos), 1.0, 3.0)
    return batch, demos, labels, ctx


def test_left_out_loglik_is_near_the_refitted_one(rng, three_styles, left_out_refits):
    """The Newton estimate of each demonstration's log-likelihood under its
    cluster refitted without it: against the refits themselves, it is
    closer than the in-sample value for every demonstration, and its error
    is a small share of how far leaving out moves the likelihood."""
    from bcirl.estimators.search import _left_out_loglik
    from bcirl.softvi import evaluate_pairs

    batch, demos, labels, ctx = _true_partition_fits(three_styles, rng)
    groups = [np.flatnonzero(labels == k) for k in range(3)]
    fits = [ctx.fit(g, np.zeros(batch.n_features)) for g in groups]
    thetas = np.array([f.theta for f in fits])
    ll = evaluate_pairs(batch, thetas, demos=demos, want_features=False).loglik
    inside = ll.reshape(-1, 3)[np.arange(labels.size), labels]
    estimate = _left_out_loglik(ctx, groups, fits, inside)
    refitted = np.empty(labels.size)
    for j, g in enumerate(groups):
        refitted[g] = left_out_refits(batch, demos, g, 1.0, thetas[j])
    shift = inside - refitted
    assert np.all(shift > 0)  # a demonstration pulls its reward towards itself
    error = np.abs(estimate - refitted)
    assert np.all(error < shift)
    assert error.sum() <= 0.35 * shift.sum()


def test_reseat_returns_misplaced_demonstrations_the_fitted_rewards_keep(
    rng, three_styles
):
    """The true partition with one demonstration moved to another style's
    cluster, every such move in turn, on short demonstrations (3 of 10
    steps per style, where one demonstration pulls its reward far). Where
    the posterior under the fitted rewards keeps the demonstration in the
    wrong cluster (the search's first reseat proposal, all it had before),
    the leave-one-out proposal puts it back in most cases, each time with a
    positive gain."""
    from bcirl.estimators.search import SearchContext, _try_reseat
    from bcirl.softvi import demo_feature_counts, evaluate_pairs

    batch, demos, labels = three_styles(rng, n_per=3, horizon=10)
    phi = demo_feature_counts(batch, demos)
    kept = returned = 0
    for i in range(labels.size):
        for k in range(3):
            if k == labels[i]:
                continue
            ctx = SearchContext(batch, demos, phi, 1.0, 3.0)
            wrong = labels.copy()
            wrong[i] = k
            groups = [np.flatnonzero(wrong == j) for j in range(3)]
            fits = [ctx.fit(g, np.zeros(batch.n_features)) for g in groups]
            thetas = np.array([f.theta for f in fits])
            ll = evaluate_pairs(batch, thetas, demos=demos, want_features=False)
            sizes = np.array([g.size for g in groups])
            post = ll.loglik.reshape(-1, 3) + np.log(sizes / labels.size)
            if np.argmax(post[i]) == labels[i]:
                continue  # the fitted rewards' posterior already returns it
            kept += 1
            move = _try_reseat(ctx, groups, fits)
            if move is None:
                continue
            new_groups, _, text = move
            assert "(+" in text
            home = set(np.flatnonzero(labels == labels[i]).tolist())
            returned += any(set(g.tolist()) == home for g in new_groups)
    assert kept > 0
    assert returned >= 0.5 * kept


def _quadratic_members(rng, n, d, prec):
    """Members with quadratic log-likelihoods ``g_k'u - u'H_k u / 2`` (``u =
    theta - theta_hat``), their gradients summing to the prior's at the MAP
    ``theta_hat``, so that one Newton step is exact."""
    theta_hat = rng.normal(size=d)
    hess = np.array(
        [(a @ a.T) / d + 0.1 * np.eye(d) for a in rng.normal(size=(n, d, d))]
    )
    grad = rng.normal(size=(n, d))
    grad[-1] = prec * theta_hat - grad[:-1].sum(axis=0)
    return theta_hat, grad, hess


def _refitted_gain(theta_hat, grad, hess, prec, i):
    """Brute force: maximise the others' log-likelihoods plus the prior
    numerically, then evaluate member ``i``'s there."""
    from scipy.optimize import minimize

    others = [k for k in range(grad.shape[0]) if k != i]

    def loss(theta):
        u = theta - theta_hat
        ll = sum(grad[k] @ u - 0.5 * u @ hess[k] @ u for k in others)
        return -(ll - 0.5 * prec * theta @ theta)

    best = minimize(loss, theta_hat, method="BFGS", options={"gtol": 1e-10}).x
    u = best - theta_hat
    return grad[i] @ u - 0.5 * u @ hess[i] @ u


def test_left_out_gain_is_the_refit_for_quadratic_likelihoods(rng):
    from bcirl.estimators.search import left_out_gain

    prec = 0.5
    theta_hat, grad, hess = _quadratic_members(rng, 5, 3, prec)
    gain = left_out_gain(grad, hess, prec)
    exact = [_refitted_gain(theta_hat, grad, hess, prec, i) for i in range(5)]
    np.testing.assert_allclose(gain, exact, rtol=1e-6, atol=1e-8)
    assert np.all(gain < 0)  # without itself, the reward explains it less well


def test_left_out_gain_is_zero_where_the_rest_is_not_concave(rng):
    # one member's log-likelihood curves upwards in every direction: every
    # other member's rest has it, and a Newton step there finds no maximum
    from bcirl.estimators.search import left_out_gain

    prec = 0.5
    _, grad, hess = _quadratic_members(rng, 4, 3, prec)
    hess[0] = -(hess[1:].sum(axis=0) + 5.0 * np.eye(3))
    gain = left_out_gain(grad, hess, prec)
    rest = hess.sum(axis=0)[None] - hess + prec * np.eye(3)[None]
    definite = np.array([np.all(np.linalg.eigvalsh(r) > 0) for r in rest])
    assert definite.tolist() == [True, False, False, False]
    assert np.all(gain[1:] == 0.0)
    delta = -np.linalg.solve(rest[0], grad[0])
    assert gain[0] == pytest.approx(grad[0] @ delta - 0.5 * delta @ hess[0] @ delta)


def test_a_merge_given_up_would_not_have_gained(rng, three_styles):
    """The true partition of three styles: no merge gains, the union fits of
    some are given up on the way, and each of those, fitted to convergence
    after all, bounds the merge's gain at or below zero."""
    from bcirl.estimators.search import _try_merge

    batch, demos, labels, ctx = _true_partition_fits(three_styles, rng)
    groups = [np.flatnonzero(labels == k) for k in range(3)]
    fits = [ctx.fit(g, np.zeros(batch.n_features)) for g in groups]
    assert _try_merge(ctx, groups, fits) is None
    assert ctx.given_up  # the test exercises giving up
    for pair in ctx.given_up:
        j, k = (
            next(i for i, g in enumerate(groups) if tuple(g) == part) for part in pair
        )
        union = np.concatenate([groups[j], groups[k]])
        start = (groups[j].size * fits[j].theta + groups[k].size * fits[k].theta) / (
            union.size
        )
        full = ctx.fit(union, start, [(fits[j], groups[j]), (fits[k], groups[k])])
        bound = full.bare - fits[j].bare - fits[k].bare
        bound += min(fits[j].occam, fits[k].occam)
        assert bound <= 0


def test_importance_evidence_matches_quadrature_and_the_laplace_evidence(rng):
    """One feature: the importance-sampled log evidence against quadrature of
    the same integral (to Monte Carlo error), for a prior centred off zero,
    with a large effective sample size; in two features it is the Laplace
    evidence within a few tenths of a nat, as the checks in the README found
    on the driving and gridworld data."""
    n = 8
    batch, demos = _enumerated_demos(rng, n, n_features=2)
    members = np.arange(n)
    sigma, mu = 0.9, np.array([0.5, -0.3])
    fit = fit_reward(batch, demos, members, sigma, gtol=1e-9, prior_mean=mu)
    fisher = fisher_information(batch, demos, members, fit.theta)
    est = importance_evidence(
        batch, demos, members, fit.theta, fisher, sigma, 4000, rng, prior_mean=mu
    )
    assert est.n_samples == 4000 and 1000 < est.ess <= 4000

    def integrand(t1, t0):
        t = np.array([[t0, t1]])
        ll = trajectory_loglik(batch, demos, t).sum()
        dev = t[0] - mu
        prior = np.exp(-dev @ dev / (2 * sigma**2)) / (2 * np.pi * sigma**2)
        return np.exp(ll - fit.loglik) * prior

    lo, hi = fit.theta - 4, fit.theta + 4
    value, _ = dblquad(integrand, lo[0], hi[0], lo[1], hi[1], epsabs=1e-10)
    exact = fit.loglik + np.log(value)
    assert est.log_evidence == pytest.approx(exact, abs=0.03)
    laplace = laplace_evidence(fit.loglik, fit.theta, fisher, sigma, mu)
    assert abs(laplace - exact) < 0.5
    with pytest.raises(ValueError, match="n_samples"):
        importance_evidence(batch, demos, members, fit.theta, fisher, sigma, 0, rng)
