"""Held-out evidence: folds, mixture scores, refits that never see their fold."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.special import logsumexp

from analysis.heldout import fold_of, heldout_evidence, mixture_scores
from analysis.pipeline import fit_gridded
from bcirl.gridworld import make_problem
from bcirl.softvi import evaluate_pairs


@pytest.fixture(scope="module")
def gridded():
    problem = make_problem(np.random.default_rng(5), n_rewards=2, n_per_reward=6)
    n = problem.demos.n_demos
    return SimpleNamespace(
        batch=problem.batch,
        demos=problem.demos,
        episode_ids=tuple(f"e{i}" for i in range(n)),
        styles=tuple(f"r{k}" for k in problem.true_labels),
        feature_names=tuple(f"f{k}" for k in range(problem.batch.n_features)),
        feature_set="gridworld",
        problem=problem,
    )


def test_folds_are_balanced_seeded_and_checked():
    fold = fold_of(11, 3, seed=4)
    assert sorted(np.bincount(fold).tolist()) == [3, 4, 4]
    np.testing.assert_array_equal(fold, fold_of(11, 3, seed=4))
    assert not np.array_equal(fold, fold_of(11, 3, seed=5))
    with pytest.raises(ValueError, match="at least 2 folds"):
        fold_of(10, 1, 0)
    with pytest.raises(ValueError, match="need at least 5 demonstrations"):
        fold_of(4, 5, 0)


def test_mixture_scores_are_log_sum_of_weighted_likelihoods(gridded, rng):
    thetas = rng.normal(size=(3, gridded.batch.n_features))
    weights = np.array([0.5, 0.3, 0.2])
    idx = np.array([4, 0, 7])
    ll = evaluate_pairs(gridded.batch, thetas, demos=gridded.demos).loglik
    ll = ll.reshape(-1, 3)[idx]
    want = logsumexp(ll + np.log(weights), axis=1)
    np.testing.assert_allclose(mixture_scores(gridded, idx, thetas, weights), want)


def test_each_fold_is_scored_by_a_fit_that_never_saw_it(gridded):
    seen = []

    def fit_fold(train, seed):
        seen.append((set(train.episode_ids), seed))
        return fit_gridded(train, "nonparametric", seed=seed, max_iter=3)

    held = heldout_evidence(gridded, fit_fold, n_folds=3, seed=2)
    assert held.n_folds == 3 and [s for _, s in seen] == [3, 4, 5]
    for f, (train_ids, _) in enumerate(seen):
        test_ids = {gridded.episode_ids[i] for i in np.flatnonzero(held.fold == f)}
        assert test_ids and not test_ids & train_ids
        assert len(test_ids | train_ids) == gridded.demos.n_demos
    # the planted rewards as the "fit" score every demonstration above MaxEnt
    problem = gridded.problem

    def planted(train, seed):
        out = fit_gridded(train, "maxent", seed=seed, max_iter=3)
        model = SimpleNamespace(
            reward_weights=problem.true_rewards, cluster_weights=np.array([0.5, 0.5])
        )
        return SimpleNamespace(model=model, baseline=out.baseline)

    held = heldout_evidence(gridded, planted, n_folds=2, seed=0)
    direct = mixture_scores(
        gridded,
        np.arange(gridded.demos.n_demos),
        problem.true_rewards,
        np.array([0.5, 0.5]),
    )
    np.testing.assert_allclose(held.model, direct)
    assert held.gain.shape == (2,)
    np.testing.assert_allclose(
        held.gain.mean(), held.model.mean() - held.maxent.mean(), rtol=1e-12
    )
