"""The gridworld problem (:mod:`bcirl.gridworld`)."""

from __future__ import annotations

import numpy as np
import pytest

from bcirl.gridworld import (
    gridworld_transitions,
    macro_cell_features,
    make_problem,
    sample_rewards,
)


def test_gridworld_transitions_follow_the_paper():
    tr = gridworld_transitions(8, 0.2)
    p = tr.to_dense()
    # from the centre cell (3, 3) = 27, "E" succeeds w.p. 0.8 + 0.2 / 4
    assert p[27, 2, 28] == pytest.approx(0.85)
    for s2 in (19, 35, 26):  # N, S, W neighbours
        assert p[27, 2, s2] == pytest.approx(0.05)
    # into the north wall from the corner: N, and failures N or W, stay put
    assert p[0, 0, 0] == pytest.approx(0.8 + 0.05 + 0.05)
    np.testing.assert_allclose(p.sum(axis=2), 1.0)


def test_macro_cells_and_planted_rewards(rng):
    feats = macro_cell_features(8, 2)
    dense = feats.to_dense_array()[0]
    assert dense.shape == (64, 4, 16)
    np.testing.assert_array_equal(dense.sum(axis=2), 1.0)
    assert dense[0, 0, 0] == 1 and dense[9, 3, 0] == 1 and dense[63, 1, 15] == 1
    rewards = sample_rewards(rng, 3, 16)
    assert np.all(np.any(rewards != 0, axis=1))
    assert len({tuple(r) for r in rewards}) == 3
    assert np.all(np.abs(rewards) <= 1)


def test_problem_demonstrations_are_valid(rng):
    prob = make_problem(rng, n_per_reward=2, horizon=12)
    assert prob.demos.n_demos == 6
    np.testing.assert_array_equal(prob.true_labels, [0, 0, 1, 1, 2, 2])
    np.testing.assert_array_equal(prob.demos.lengths, 12)
    np.testing.assert_array_equal(prob.demos.states[:, 0], prob.batch.start_state)


def test_planted_rewards_must_match_the_problem():
    with pytest.raises(ValueError, match="rewards must be"):
        make_problem(np.random.default_rng(0), 3, 1, rewards=np.zeros((2, 16)))
