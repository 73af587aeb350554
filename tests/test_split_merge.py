"""Nonparametric BCIRL's split and merge moves (:mod:`bcirl.estimators.split_merge`)."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.metrics import adjusted_rand_score

from bcirl.estimators import NonparametricBCIRL, cluster_evidence, fit_reward
from bcirl.estimators.mstep import StepRule, refine
from bcirl.estimators.split_merge import (
    MoveContext,
    bisect,
    evidence,
    propose_merge,
    propose_split,
)
from bcirl.gridworld import make_problem
from bcirl.softvi import demo_feature_counts, evaluate_pairs

ALPHA, PRIOR = 3.0, 0.3


def _fit(problem, seed, **kw):
    params = dict(
        learning_rate=1.0,
        prior_scale=PRIOR,
        n_steps=3,
        map_prior=True,
        max_iter=12,
        min_iter=12,
        search=False,  # the EM's moves alone
    )
    params.update(kw)
    return NonparametricBCIRL(random_state=seed, **params).fit(
        problem.batch, problem.demos
    )


def _main_clusters(est, n):
    return int(np.sum(np.bincount(est.labels_) >= 0.1 * n))


def _score(problem, labels):
    """The moves' score of a partition, every cluster's reward converged."""
    total = 0.0
    for k in np.unique(labels):
        group = np.flatnonzero(labels == k)
        fit = fit_reward(problem.batch, problem.demos, group, PRIOR)
        total += cluster_evidence(
            fit.loglik,
            group.size,
            float(problem.demos.lengths[group].sum()),
            problem.batch.n_features,
            ALPHA,
        )
    return total


def test_bisect_separates_two_groups_and_refuses_identical_rows():
    rng = np.random.default_rng(0)
    a = rng.normal(0.0, 0.1, size=(6, 5)) + np.array([1, 0, 0, 0, 0])
    b = rng.normal(0.0, 0.1, size=(4, 5)) - np.array([1, 0, 0, 0, 0])
    side = bisect(np.vstack([a, b]))
    assert side is not None
    assert len(set(side[:6])) == 1 and len(set(side[6:])) == 1
    assert side[0] != side[6]
    assert bisect(np.ones((5, 3))) is None


def _context(batch, demos):
    phi = demo_feature_counts(batch, demos)
    rule = StepRule(3, 1.0, PRIOR)
    mean_h = float(np.mean(demos.lengths))
    return MoveContext(batch, demos, phi, mean_h, rule, ALPHA, "aic", False)


def _clusters(ctx, groups):
    """Start rewards, M-step rewards and ``own`` log-likelihoods of ``groups``."""
    n = ctx.demos.n_demos
    z = np.empty(n, dtype=np.int64)
    for j, g in enumerate(groups):
        z[g] = j
    args = (ctx.batch, ctx.demos, ctx.phi_demo)
    start = np.array(
        [fit_reward(*args[:2], g, PRIOR, max_iter=5).theta for g in groups]
    )
    thetas = refine(*args, start, groups, 3, 1.0, PRIOR, ctx.mean_h)
    own = evaluate_pairs(
        ctx.batch, thetas, np.arange(n), z, demos=ctx.demos, want_features=False
    ).loglik
    return z, start, thetas, own


def _loglik(ctx, theta, members):
    return evaluate_pairs(
        ctx.batch,
        theta[None],
        members,
        np.zeros(members.size, dtype=np.int64),
        demos=ctx.demos,
        want_features=False,
    ).loglik.sum()


def test_a_split_of_two_lumped_styles_raises_the_score_it_claims(three_styles):
    batch, demos, labels = three_styles(np.random.default_rng(7), n_per=6)
    two = np.flatnonzero(labels < 2)  # two styles, lumped in one cluster
    batch, demos, labels = batch.subset(two), demos.subset(two), labels[two]
    ctx = _context(batch, demos)
    z, start, _, own = _clusters(ctx, [np.arange(labels.size)])
    fe = evaluate_pairs(batch, start, np.arange(z.size), z).feature_expectation
    resid = (ctx.phi_demo - fe) / demos.lengths[:, None]
    split = propose_split(ctx, start, z, own, resid, np.random.default_rng(0))
    assert split is not None and split.cluster == 0
    halves = np.zeros(labels.size, dtype=np.int64)
    halves[split.half_b] = 1
    assert adjusted_rand_score(labels, halves) == 1.0
    # the gain, recomputed from the halves and their rewards, is positive
    gain = (
        evidence(ctx, _loglik(ctx, split.rewards[0], split.half_a), split.half_a)
        + evidence(ctx, _loglik(ctx, split.rewards[1], split.half_b), split.half_b)
        - evidence(ctx, own.sum(), np.arange(labels.size))
    )
    assert gain > 0


def test_a_merge_joins_one_style_and_keeps_two_apart(three_styles):
    batch, demos, labels = three_styles(np.random.default_rng(7), n_per=6)
    ctx = _context(batch, demos)
    style0 = np.flatnonzero(labels == 0)
    halves = [style0[:3], style0[3:], np.flatnonzero(labels > 0)]
    z, start, thetas, own = _clusters(ctx, halves)
    loglik = evaluate_pairs(
        batch, start, demos=demos, want_features=False
    ).loglik.reshape(z.size, -1)
    merge = propose_merge(ctx, start, z, own, loglik)
    assert merge is not None and (merge.j, merge.k) == (0, 1)
    gain = (
        evidence(ctx, _loglik(ctx, merge.reward, style0), style0)
        - evidence(ctx, own[halves[0]].sum(), halves[0])
        - evidence(ctx, own[halves[1]].sum(), halves[1])
    )
    assert gain > 0
    # two distinct styles: the best pair to merge is refused
    styles = [np.flatnonzero(labels == k) for k in range(3)]
    z, start, thetas, own = _clusters(ctx, styles)
    loglik = evaluate_pairs(
        batch, start, demos=demos, want_features=False
    ).loglik.reshape(z.size, -1)
    assert propose_merge(ctx, start, z, own, loglik) is None


@pytest.mark.slow
def test_split_merge_finds_ten_per_reward_styles():
    # a gridworld trial with ten demonstrations per reward; the moves' partition
    # must score at least as well as the plain algorithm's on the same data
    problem = make_problem(
        np.random.default_rng([0, 1, 9]), n_rewards=3, n_per_reward=10, horizon=200
    )
    n = problem.demos.n_demos
    plain = _fit(problem, 5, n_fresh=4)
    moved = _fit(problem, 5, n_fresh=4, split_merge=True)
    assert _main_clusters(moved, n) == 3
    assert adjusted_rand_score(problem.true_labels, moved.labels_) > 0.9
    assert _score(problem, moved.labels_) >= _score(problem, plain.labels_)
    kept = [mv for h in moved.history_ for mv in h.moves]
    assert any(mv.startswith("split") for mv in kept)


def test_split_merge_keeps_one_style_in_one_cluster():
    # spurious splits of one style must not pass the penalised criterion
    problem = make_problem(
        np.random.default_rng(21), n_rewards=1, n_per_reward=20, horizon=200
    )
    est = _fit(problem, 2, n_fresh=4, split_merge=True)
    assert _main_clusters(est, problem.demos.n_demos) == 1
    assert est.history_[-1].n_clusters <= 2


@pytest.mark.slow
def test_converged_moves_keep_the_planted_styles():
    # gridworld trial 39 (ten per reward): moves judged on rewards three
    # gradient steps from their start can misjudge a split or merge; checked
    # at converged fits, the kept partition is the planted one and scores at
    # least as well, at converged fits, as the partition of unchecked moves
    problem = make_problem(
        np.random.default_rng([0, 1, 39]), n_rewards=3, n_per_reward=10, horizon=200
    )
    n = problem.demos.n_demos
    seeds = [0, 1, 39, 1000]
    kw = dict(n_fresh=4, split_merge=True, max_iter=30, min_iter=30)
    cheap = _fit(problem, seeds, **kw)
    checked = _fit(problem, seeds, converged_moves=True, **kw)
    assert adjusted_rand_score(problem.true_labels, checked.labels_) > 0.95
    assert _main_clusters(checked, n) == 3
    assert _score(problem, checked.labels_) >= _score(problem, cheap.labels_)


@pytest.mark.parametrize("converged_moves", [False, True])
def test_split_merge_is_reproducible(converged_moves):
    problem = make_problem(
        np.random.default_rng(4), n_rewards=2, n_per_reward=5, horizon=60
    )
    kw = dict(split_merge=True, converged_moves=converged_moves)
    a = _fit(problem, 9, max_iter=6, min_iter=6, **kw)
    b = _fit(problem, 9, max_iter=6, min_iter=6, **kw)
    np.testing.assert_array_equal(a.labels_, b.labels_)
    np.testing.assert_array_equal(a.reward_weights_, b.reward_weights_)
    assert [h.moves for h in a.history_] == [h.moves for h in b.history_]


def test_split_criterion_is_checked():
    problem = make_problem(np.random.default_rng(1), n_rewards=1, n_per_reward=2)
    with pytest.raises(ValueError, match="split_criterion"):
        _fit(problem, 0, split_merge=True, split_criterion="aicc")
