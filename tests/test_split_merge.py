"""NonparametricBCIRL's split and merge moves (``split_merge=True``)."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.metrics import adjusted_rand_score

from bcirl.estimators.core import NonparametricBCIRL, _bisect
from bcirl.gridworld import make_problem


def _fit(problem, seed, **kw):
    params = dict(
        learning_rate=1.0,
        prior_scale=0.3,
        n_steps=3,
        map_prior=True,
        max_iter=12,
        min_iter=12,
    )
    params.update(kw)
    return NonparametricBCIRL(**params).fit(
        problem.batch, problem.demos, np.random.default_rng(seed)
    )


def _main_clusters(est, n):
    return int(np.sum(np.bincount(est.labels_) >= 0.1 * n))


def test_bisect_separates_two_groups_and_refuses_identical_rows():
    rng = np.random.default_rng(0)
    a = rng.normal(0.0, 0.1, size=(6, 5)) + np.array([1, 0, 0, 0, 0])
    b = rng.normal(0.0, 0.1, size=(4, 5)) - np.array([1, 0, 0, 0, 0])
    side = _bisect(np.vstack([a, b]))
    assert side is not None
    assert len(set(side[:6])) == 1 and len(set(side[6:])) == 1
    assert side[0] != side[6]
    assert _bisect(np.ones((5, 3))) is None


def test_split_merge_finds_ten_per_reward_styles_the_plain_algorithm_lumps():
    # a gridworld trial (ten demonstrations per reward) on which Algorithm 1's
    # fresh draws leave two styles in one cluster for the whole budget
    problem = make_problem(
        np.random.default_rng([0, 1, 9]), n_rewards=3, n_per_reward=10, horizon=200
    )
    n = problem.demos.n_demos
    plain = _fit(problem, 5, n_fresh=4)
    moved = _fit(problem, 5, n_fresh=4, split_merge=True)
    assert _main_clusters(plain, n) < 3
    assert _main_clusters(moved, n) == 3
    assert adjusted_rand_score(problem.true_labels, moved.labels_) > 0.9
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


def test_converged_moves_keep_the_styles_that_few_step_fits_misjudge():
    # gridworld trial 39 (ten per reward): moves judged on rewards three
    # gradient steps from their start split one style 8 + 2 (gains of about
    # 70 nats) and merge two distinct ones; checked at converged fits, those
    # moves are refused and the planted partition stays
    problem = make_problem(
        np.random.default_rng([0, 1, 39]), n_rewards=3, n_per_reward=10, horizon=200
    )
    n = problem.demos.n_demos
    seeds = [0, 1, 39, 1000]
    cheap = _fit(problem, seeds, n_fresh=4, split_merge=True, max_iter=30, min_iter=30)
    checked = _fit(
        problem,
        seeds,
        n_fresh=4,
        split_merge=True,
        converged_moves=True,
        max_iter=30,
        min_iter=30,
    )
    assert adjusted_rand_score(problem.true_labels, cheap.labels_) < 0.9
    assert adjusted_rand_score(problem.true_labels, checked.labels_) > 0.95
    assert _main_clusters(checked, n) == 3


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


def test_precondition_scales_indicator_steps_by_occupancy():
    from bcirl.estimators.core import _PRECOND_FLOOR, _precondition

    grad = np.ones((2, 4))
    occ = np.array([[0.5, 0.3, 0.2, 7.0], [0.25, 0.25, 0.5, -1.0]])
    out = _precondition(grad, occ, n_ind=3)
    mean0 = occ[0, :3].mean()
    np.testing.assert_allclose(out[0, :3], mean0 / occ[0, :3])  # above the floor
    floor = _PRECOND_FLOOR * occ[1, :3].mean()
    assert floor < 0.25
    np.testing.assert_allclose(out[1, :3], occ[1, :3].mean() / occ[1, :3])
    np.testing.assert_array_equal(out[:, 3], grad[:, 3])  # dense: plain step
    rare = _precondition(np.ones((1, 2)), np.array([[1.0, 0.0]]), n_ind=2)
    np.testing.assert_allclose(rare, [[0.5, 0.5 / (_PRECOND_FLOOR * 0.5)]])


def test_precondition_fits_a_rarely_visited_feature_faster():
    # style 1 of this trial goes to one of two rewarding macro-cells depending
    # on its start; the plain gradient is slow to raise the rarer one
    from bcirl.estimators.core import _refine
    from bcirl.softvi import demo_feature_counts, evaluate_pairs

    problem = make_problem(
        np.random.default_rng([0, 0, 11]), n_rewards=3, n_per_reward=10, horizon=200
    )
    batch, demos = problem.batch, problem.demos
    group = np.flatnonzero(problem.true_labels == 1)
    phi = demo_feature_counts(batch, demos)

    def loglik(precondition, lr):
        theta = _refine(
            batch,
            demos,
            phi,
            np.zeros((1, 16)),
            [group],
            30,
            lr,
            0.3,
            200.0,
            precondition,
        )
        zero = np.zeros(group.size, dtype=np.int64)
        return evaluate_pairs(
            batch, theta, group, zero, demos=demos, want_features=False
        ).loglik.sum()

    plain, fast = loglik(False, 1.0), loglik(True, 0.5)
    truth = evaluate_pairs(
        batch,
        problem.true_rewards[1:2],
        group,
        np.zeros(group.size, dtype=np.int64),
        demos=demos,
        want_features=False,
    ).loglik.sum()
    assert fast > plain + 50.0
    assert fast > truth - 40.0
