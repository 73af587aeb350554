"""benchmarks/separability.py: supervised ceilings on held-out demonstrations."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import gammaln
from sklearn.model_selection import StratifiedKFold

from benchmarks.separability import (
    heldout_styles,
    logistic_predictions,
    partition_margin,
)


def _folds(labels: np.ndarray, n_folds: int = 3) -> list:
    cv = StratifiedKFold(n_folds, shuffle=True, random_state=0)
    return list(cv.split(np.zeros(labels.shape[0]), labels))


def test_irl_ceiling_tells_planted_styles_apart(rng, three_styles):
    """Three strong planted rewards: every held-out demonstration goes to the
    reward it was sampled from, and each is predicted only from the folds
    that did not hold it."""
    batch, demos, labels = three_styles(rng, n_per=6, horizon=25)
    folds = _folds(labels)
    held = heldout_styles(batch, demos, labels, folds, 1.0)
    assert held.predicted.min() >= 0
    assert np.mean(held.predicted == labels) >= 0.9


def test_irl_ceiling_is_near_chance_for_made_up_styles(rng, sample_demos):
    """One reward, labels dealt at random, a reward with a weight per cell:
    an in-sample ceiling fits each made-up style to its own cells (it gets
    0.9 right here); the held-out one must stay near chance."""
    from bcirl.gridworld import gridworld_transitions
    from bcirl.mdp import Features

    tr = gridworld_transitions(6, 0.1)
    one_hot = np.repeat(np.eye(36)[:, None, :], tr.n_actions, axis=1)
    features = Features.from_dense_array(one_hot)
    reward = np.zeros((1, 36))
    reward[0, 14] = 2.0
    n = 30
    batch, demos = sample_demos(rng, tr, features, reward, np.zeros(n, dtype=int), 3)
    labels = rng.permutation(np.arange(n) % 2)
    folds = _folds(labels)
    held = heldout_styles(batch, demos, labels, folds, 3.0)
    # 30 coin flips: 24 or more right has probability below 1e-3
    assert np.mean(held.predicted == labels) < 0.8


def _action_styles(rng, sample_demos, rewards, labels):
    """Demonstrations on a 6 x 6 gridworld whose features are the actions."""
    from bcirl.gridworld import gridworld_transitions
    from bcirl.mdp import Features

    tr = gridworld_transitions(6, 0.1)
    acts = np.repeat(np.eye(tr.n_actions)[None], tr.n_states, axis=0)
    return sample_demos(rng, tr, Features.from_dense_array(acts), rewards, labels, 20)


def test_true_partition_gain_is_large_for_conflicting_styles(rng, sample_demos):
    """Two styles that prefer different actions in the same cells: one reward
    cannot hold both, so the styles' mixture gains on every held-out fold
    (1.7-3.5 nats per demonstration over four seeds)."""
    rewards = np.zeros((2, 4))
    rewards[0, 0] = rewards[1, 1] = 1.5
    labels = np.repeat(np.arange(2), 8)
    batch, demos = _action_styles(rng, sample_demos, rewards, labels)
    folds = _folds(labels)
    held = heldout_styles(batch, demos, labels, folds, 2.0)
    assert np.all(np.isfinite(held.mixture)) and np.all(np.isfinite(held.one))
    assert np.all(held.gain(folds) > 1.0)


def test_true_partition_gain_is_near_zero_for_made_up_styles(rng, sample_demos):
    """One reward, labels dealt at random: the made-up styles' mixture, weighted
    by their shares, scores new demonstrations as one reward does (mean gains
    within 0.03 over four seeds; leaving out the log shares would add
    log 2 = 0.69)."""
    rewards = np.zeros((1, 4))
    rewards[0, 0] = 1.5
    n = 30
    batch, demos = _action_styles(rng, sample_demos, rewards, np.zeros(n, dtype=int))
    labels = rng.permutation(np.arange(n) % 2)
    folds = _folds(labels)
    held = heldout_styles(batch, demos, labels, folds, 2.0)
    assert abs(held.gain(folds).mean()) < 0.1


def test_logistic_ceiling_separates_shifted_statistics(rng):
    labels = np.repeat(np.arange(2), 20)
    x = rng.normal(size=(40, 3)) + 4.0 * labels[:, None]
    assert np.mean(logistic_predictions(x, labels, _folds(labels)) == labels) >= 0.95
    noise = rng.normal(size=(40, 3))
    assert np.mean(logistic_predictions(noise, labels, _folds(labels)) == labels) < 0.8


def test_partition_margin_prefers_planted_styles_and_refuses_made_up_ones(
    rng, sample_demos
):
    """The search's own score: two styles that want different actions beat
    one reward; labels dealt at random over one reward lose to it, the
    in-sample gain of their rewards being less than what the extra cluster
    costs (over eight seeds: +31 to +47 nats planted, -23 to -27 made up).
    The CRP part is the Chinese restaurant process's partition probability,
    log(alpha) + log Gamma(n) per cluster."""
    rewards = np.zeros((2, 4))
    rewards[0, 0] = rewards[1, 1] = 1.5
    labels = np.repeat(np.arange(2), 8)
    batch, demos = _action_styles(rng, sample_demos, rewards, labels)
    planted = partition_margin(batch, demos, labels, 2.0, 3.0)
    assert planted.over_one > 5.0 and planted.loglik_gain > planted.over_one
    assert planted.over_merge == planted.over_one  # two styles: the merge is one
    crp = np.log(3.0) + 2 * gammaln(8) - gammaln(16)
    assert planted.crp == pytest.approx(crp, rel=1e-12)
    assert planted.over_one == pytest.approx(
        planted.loglik_gain + planted.crp + planted.occam, abs=1e-9
    )

    one = np.zeros((1, 4))
    one[0, 0] = 1.5
    n = 30
    batch, demos = _action_styles(rng, sample_demos, one, np.zeros(n, dtype=int))
    made_up = partition_margin(
        batch, demos, rng.permutation(np.arange(n) % 2), 2.0, 3.0
    )
    assert made_up.over_one < 0.0
    # one style: nothing to compare it with
    alone = partition_margin(batch, demos, np.zeros(n, dtype=np.int64), 2.0, 3.0)
    assert alone.over_one == 0.0 and np.isnan(alone.over_merge)


def test_partition_margin_over_the_best_merge_of_three_styles(rng, three_styles):
    """Three strong planted styles: the planted partition beats every merge of
    two of them (by 3.7-9.5 nats over eight seeds), and one reward by more."""
    batch, demos, labels = three_styles(rng, n_per=6, horizon=25)
    margin = partition_margin(batch, demos, labels, 1.0, 3.0)
    assert margin.over_merge > 0.0
    assert margin.over_one > margin.over_merge


def test_shared_margin_prefers_planted_styles_and_refuses_made_up_ones(
    rng, sample_demos
):
    """The margins under a shared reward: planted styles that also share a
    strong common weight beat one reward, and by more than under the flat
    prior, which charges each style again for the weight they share; labels
    dealt at random over one reward lose to it; one style scores 0. (Over
    six seeds: +1.3 to +16.0 nats planted, 0.26 to 0.55 above the flat
    prior's margin; -22 to -26 made up.)"""
    rewards = np.zeros((2, 4))
    rewards[:, 2] = 2.5  # what both styles want
    rewards[0, 0] = rewards[1, 1] = 1.5
    labels = np.repeat(np.arange(2), 8)
    batch, demos = _action_styles(rng, sample_demos, rewards, labels)
    shared = partition_margin(batch, demos, labels, 2.0, 3.0, shared=True)
    flat = partition_margin(batch, demos, labels, 2.0, 3.0)
    assert shared.over_one > 0.0 and shared.over_merge == shared.over_one
    assert shared.loglik_gain > shared.over_one
    assert shared.over_one > flat.over_one

    one = np.zeros((1, 4))
    one[0, 0] = 1.5
    n = 30
    batch, demos = _action_styles(rng, sample_demos, one, np.zeros(n, dtype=int))
    made_up = partition_margin(
        batch, demos, rng.permutation(np.arange(n) % 2), 2.0, 3.0, shared=True
    )
    assert made_up.over_one < 0.0
    alone = partition_margin(
        batch, demos, np.zeros(n, dtype=np.int64), 2.0, 3.0, shared=True
    )
    assert alone.over_one == pytest.approx(0.0, abs=1e-9)
