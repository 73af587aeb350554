"""DPM-BIRL: stationary behaviour against enumeration, MH exactness, recovery."""

from __future__ import annotations

import itertools
import math

import numba
import numpy as np
import pytest
from scipy.special import logsumexp
from sklearn.metrics import adjusted_rand_score

from bcirl import (
    Demonstrations,
    Features,
    MDPBatch,
    NonparametricBCIRL,
    Transitions,
    evaluate_pairs,
)
from bcirl.estimators import dpm_birl
from bcirl.estimators.dpm_birl import (
    DPMBIRL,
    evaluate_rewards,
    langevin_log_q,
    reward_mh_step,
)
from bcirl.softvi import demo_feature_counts


@pytest.fixture(autouse=True)
def one_numba_thread():
    """Run these many tiny evaluations on one thread (restored afterwards).

    Each MH step here evaluates a handful of pairs; on the shared, loaded
    2-core machine a parallel kernel launch then costs ~10x a serial one.
    Results do not depend on the thread count.
    """
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(before)


def coin_problem(ones: list[int], horizon: int) -> tuple[MDPBatch, Demonstrations]:
    """A 1-D reward: two actions, action ``a`` leads to state ``a``.

    The one dense feature is 1 for action 1, so demo ``i`` takes action 1
    ``ones[i]`` times out of ``horizon``; its likelihood depends on ``theta``
    through the MaxEnt policy only (computed by the library, not by hand).
    """
    p = np.zeros((2, 2, 2))
    p[:, 0, 0] = p[:, 1, 1] = 1.0
    phi = np.zeros((1, 1, 2, 2, 1))
    phi[..., 1, 0] = 1.0
    n = len(ones)
    batch = MDPBatch(
        Transitions.from_dense(p),
        Features.from_dense_array(phi),
        np.zeros(n, dtype=np.int64),
        np.full(n, horizon),
    )
    actions = [np.array([1] * k + [0] * (horizon - k)) for k in ones]
    states = [np.concatenate([[0], a]) for a in actions]
    return batch, Demonstrations.from_lists(states, actions)


def grid_loglik(batch, demos, grid):
    """``[n_demos, n_grid]`` log-likelihoods on a grid of 1-D rewards."""
    ev = evaluate_pairs(batch, grid[:, None], demos=demos, want_features=False)
    return ev.loglik.reshape(demos.n_demos, grid.size)


def set_partitions(items):
    """Every partition of ``items`` as a list of blocks."""
    if not items:
        yield []
        return
    first, rest = items[0], items[1:]
    for part in set_partitions(rest):
        for k in range(len(part)):
            yield part[:k] + [[first, *part[k]]] + part[k + 1 :]
        yield [[first], *part]


def canonical(assign) -> tuple[int, ...]:
    """Relabel clusters in order of first appearance."""
    seen: dict[int, int] = {}
    return tuple(seen.setdefault(int(c), len(seen)) for c in assign)


def exact_partition_posterior(batch, demos, alpha, prior_scale):
    """``{canonical partition: probability}`` of a 1-D reward mixture.

    Each cluster's marginal likelihood is integrated on a fine grid of the
    reward, times the CRP prior, over every partition (Bell(n) of them).
    """
    n = demos.n_demos
    grid = np.linspace(-12, 12, 6001)
    ll = grid_loglik(batch, demos, grid)
    log_prior = -0.5 * (grid / prior_scale) ** 2 - np.log(
        prior_scale * np.sqrt(2 * np.pi)
    )
    log_dx = np.log(grid[1] - grid[0])
    exact: dict[tuple[int, ...], float] = {}
    for part in set_partitions(list(range(n))):
        log_crp = len(part) * np.log(alpha) + sum(math.lgamma(len(b)) for b in part)
        log_marg = sum(logsumexp(ll[b].sum(axis=0) + log_prior) + log_dx for b in part)
        assign = np.empty(n, dtype=np.int64)
        for j, b in enumerate(part):
            assign[b] = j
        exact[canonical(assign)] = log_crp + log_marg
    logw = np.array(list(exact.values()))
    return dict(zip(exact, np.exp(logw - logsumexp(logw)), strict=True))


def no_gibbs_reassignment(batch, demos, thetas, assign, *args):
    """Stand-in for Algorithm 8 that keeps every assignment (a chain of
    split-merge moves and reward steps alone)."""
    return thetas, assign, np.zeros((demos.n_demos, thetas.shape[0]))


@pytest.mark.parametrize(
    "split_merge, gibbs",
    [(False, True), (True, True), (True, False)],
    ids=["algorithm-8", "algorithm-8+split-merge", "split-merge-only"],
)
def test_partition_posterior_matches_enumeration(split_merge, gibbs, monkeypatch):
    """Long run on 4 demos: sampled partitions follow the exact posterior.

    With split-merge moves alone (no Gibbs reassignment) the chain still
    reaches every partition, so this checks the Jain-Neal acceptance ratio
    on its own.
    """
    if not gibbs:
        monkeypatch.setattr(dpm_birl, "reassign_algorithm8", no_gibbs_reassignment)
    ones, horizon, alpha, prior_scale = [4, 4, 3, 0], 4, 1.0, 2.0
    batch, demos = coin_problem(ones, horizon)
    n = demos.n_demos
    exact = exact_partition_posterior(batch, demos, alpha, prior_scale)
    assert len(exact) == 15  # Bell(4)
    keys = list(exact)
    p_exact = np.array([exact[k] for k in keys])
    n_sweeps, burn = 4000, 200
    est = DPMBIRL(
        alpha=alpha,
        n_iter=n_sweeps,
        n_mh_steps=1,
        proposal_scale=5.0,
        prior_scale=prior_scale,
        n_auxiliary=2,
        split_merge=split_merge,
        random_state=1,
    ).fit(batch, demos)
    sampled = [canonical(h.assignments) for h in est.history_[burn:]]
    freq = np.array([sampled.count(k) for k in keys]) / len(sampled)
    assert 0.2 < est.acceptance_rate_ < 0.95
    # Cluster-count distribution (the test's headline) ...
    k_of = np.array([len(set(k)) for k in keys])
    for k in range(1, n + 1):
        assert abs(freq[k_of == k].sum() - p_exact[k_of == k].sum()) < 0.04, k
    # ... and every partition's probability.
    assert np.max(np.abs(freq - p_exact)) < 0.04
    # The exact posterior is spread over cluster counts, so this is a real test.
    assert sorted(p_exact[k_of == k].sum() for k in range(1, n + 1))[-2] > 0.1
    np.testing.assert_allclose(est.coassignment_.diagonal(), 1.0)
    proposed = {kind: p for kind, (p, _) in est.split_merge_moves_.items()}
    taken = {kind: a for kind, (_, a) in est.split_merge_moves_.items()}
    if split_merge:
        assert sum(proposed.values()) == n_sweeps
        assert min(taken.values()) > 0.05 * n_sweeps  # the moves do the work
    else:
        assert sum(proposed.values()) == 0


def _reward_chain(proposal, n_draws=12000, seed=5):
    """MH draws of a 1-D reward for one cluster; the exact posterior on a grid.

    Two demos that always take action 1: a skewed posterior (one-sided
    likelihood, Gaussian prior), on which Langevin proposals are not
    symmetric, with a step of about 1.6 posterior standard deviations.
    """
    batch, demos = coin_problem([4, 4], horizon=4)
    prior_scale = 1.5
    phi = demo_feature_counts(batch, demos)
    assign = np.zeros(demos.n_demos, dtype=np.int64)
    step = np.array([1.5])
    state = evaluate_rewards(
        batch, demos, phi, np.zeros((1, 1)), assign, prior_scale, True
    )
    rng = np.random.default_rng(seed)
    draws = np.empty(n_draws)
    for t in range(draws.size):
        state, _ = reward_mh_step(
            batch, demos, phi, state, assign, step, prior_scale, proposal, rng
        )
        draws[t] = state.thetas[0, 0]
    grid = np.linspace(-8, 12, 5001)
    logp = grid_loglik(batch, demos, grid).sum(axis=0) - 0.5 * (grid / prior_scale) ** 2
    dens = np.exp(logp - logsumexp(logp))
    return draws, grid, dens


def _distance(draws, grid, dens):
    """Kolmogorov distance, and the mean and sd errors in posterior sds."""
    cdf = np.cumsum(dens)
    emp = np.searchsorted(np.sort(draws), grid, side="right") / draws.size
    mean = float(np.sum(grid * dens))
    sd = float(np.sqrt(np.sum((grid - mean) ** 2 * dens)))
    return (
        float(np.max(np.abs(emp - cdf))),
        abs(draws.mean() - mean) / sd,
        abs(draws.std() - sd) / sd,
    )


@pytest.mark.parametrize("proposal", ["langevin", "random-walk"])
def test_reward_chain_matches_posterior_density(proposal):
    """One cluster, 1-D reward: the MH chain's histogram is the posterior."""
    ks, mean_err, sd_err = _distance(*_reward_chain(proposal))
    assert ks < 0.03
    assert mean_err < 0.06
    assert sd_err < 0.06


def test_langevin_without_the_proposal_ratio_is_biased(monkeypatch):
    """Choi & Kim's acceptance ratio (no q-ratio) misses the same posterior.

    This shows the previous test can tell a wrong acceptance ratio apart.
    """
    monkeypatch.setattr(dpm_birl, "langevin_log_q", lambda *a: np.zeros(1))
    ks, _, sd_err = _distance(*_reward_chain("langevin"))
    assert ks > 0.035 or sd_err > 0.08


def test_langevin_log_q_is_the_gaussian_density(rng):
    theta_from = rng.normal(size=(3, 2))
    grad = rng.normal(size=(3, 2))
    theta_to = rng.normal(size=(3, 2))
    step = np.array([0.5, 1.0, 2.0])
    mean = theta_from + 0.5 * step[:, None] ** 2 * grad
    expected = np.sum(
        -0.5 * ((theta_to - mean) / step[:, None]) ** 2
        - np.log(step[:, None] * np.sqrt(2 * np.pi)),
        axis=1,
    )
    np.testing.assert_allclose(
        langevin_log_q(theta_to, theta_from, grad, step), expected
    )


@pytest.mark.parametrize("method", ["bcirl", "dpm-birl"])
def test_both_methods_recover_three_planted_clusters(method, three_styles):
    batch, demos, labels = three_styles(np.random.default_rng(7))
    if method == "bcirl":
        # The gridworld experiment's BCIRL settings (GridworldConfig).
        est = NonparametricBCIRL(
            learning_rate=1.0,
            n_steps=3,
            prior_scale=0.3,
            map_prior=True,
            max_iter=40,
            min_iter=40,
            random_state=11,
        )
    else:
        est = DPMBIRL(n_iter=40, random_state=11)
    est.fit(batch, demos)
    sizes = np.bincount(est.labels_)
    assert np.sum(sizes >= 0.1 * labels.size) == 3
    assert adjusted_rand_score(labels, est.labels_) > 0.9
    proba = est.predict_proba(batch, demos)
    np.testing.assert_allclose(proba.sum(axis=1), 1.0)
    # BCIRL's history ends with its final step (the partition search)
    assert len(est.history_) == 40 + (method == "bcirl")
    assert est.reward_weights_.shape[0] == est.cluster_weights_.size == proba.shape[1]
    np.testing.assert_allclose(est.cluster_weights_.sum(), 1.0)


def test_dpm_birl_is_reproducible_and_rejects_bad_input(rng, three_styles):
    batch, demos, _ = three_styles(np.random.default_rng(3), n_per=3, horizon=10)
    a = DPMBIRL(n_iter=5, random_state=5).fit(batch, demos)
    b = DPMBIRL(n_iter=5, random_state=5).fit(batch, demos)
    np.testing.assert_array_equal(a.labels_, b.labels_)
    np.testing.assert_array_equal(a.reward_weights_, b.reward_weights_)
    for bad, match in (
        ({"alpha": 0}, "alpha"),
        ({"proposal": "gibbs"}, "proposal"),
        ({"proposal_scale": -1}, "proposal_scale"),
        ({"n_auxiliary": 0}, "n_auxiliary"),
        ({"n_iter": 3, "burn_in": 3}, "burn_in"),
    ):
        with pytest.raises(ValueError, match=match):
            DPMBIRL(random_state=rng, **bad).fit(batch, demos)


def test_set_partitions_counts_bell_numbers():
    assert [len(list(set_partitions(list(range(k))))) for k in range(1, 6)] == [
        1,
        2,
        5,
        15,
        52,
    ]
    assert len({canonical(p) for p in itertools.product(range(3), repeat=3)}) == 5
