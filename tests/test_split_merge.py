"""NonparametricBCIRL's split and merge moves (``split_merge=True``)."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.metrics import adjusted_rand_score

from bcirl.estimators import NonparametricBCIRL, _bisect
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


def test_split_merge_is_reproducible():
    problem = make_problem(
        np.random.default_rng(4), n_rewards=2, n_per_reward=5, horizon=60
    )
    a = _fit(problem, 9, split_merge=True, max_iter=6, min_iter=6)
    b = _fit(problem, 9, split_merge=True, max_iter=6, min_iter=6)
    np.testing.assert_array_equal(a.labels_, b.labels_)
    np.testing.assert_array_equal(a.reward_weights_, b.reward_weights_)
    assert [h.moves for h in a.history_] == [h.moves for h in b.history_]


def test_split_criterion_is_checked():
    problem = make_problem(np.random.default_rng(1), n_rewards=1, n_per_reward=2)
    with pytest.raises(ValueError, match="split_criterion"):
        _fit(problem, 0, split_merge=True, split_criterion="aicc")
