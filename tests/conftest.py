"""Shared pytest fixtures."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture
def rng() -> np.random.Generator:
    """A freshly seeded generator, the same in every test."""
    return np.random.default_rng(20261213)


def _sample_demos(rng, transitions, features, rewards, labels, horizon, starts=None):
    """Demonstrations of ``rewards[labels[i]]`` from random (or given) starts.

    Returns:
        ``(batch, demos)``: one MDP per demonstration.
    """
    # imported here: conftest is loaded by every test file, most need no numba
    from bcirl import Demonstrations, MDPBatch, policy
    from bcirl.softvi import sample_trajectory

    n = len(labels)
    if starts is None:
        starts = rng.integers(0, transitions.n_states, size=n)
    batch = MDPBatch(transitions, features, starts, np.full(n, horizon))
    states, actions = [], []
    for i, label in enumerate(labels):
        pi = policy(batch, i, rewards[label])
        s_seq, a_seq = sample_trajectory(rng, transitions, pi, int(starts[i]))
        states.append(s_seq)
        actions.append(a_seq)
    return batch, Demonstrations.from_lists(states, actions)


def _three_styles(rng, n_per=8, horizon=30):
    """A 6 x 6 gridworld with three strong, clearly different rewards.

    Returns:
        ``(batch, demos, labels)``: ``n_per`` demonstrations of each reward,
        all from the centre cell.
    """
    # imported here: conftest is loaded by every test file, most need no numba
    from bcirl.gridworld import gridworld_transitions, macro_cell_features

    tr = gridworld_transitions(6, 0.1)
    feats = macro_cell_features(6, 2)  # 9 macro-cells
    rewards = np.zeros((3, 9))
    rewards[0, 0] = rewards[1, 8] = rewards[2, 2] = 2.0
    labels = np.repeat(np.arange(3), n_per)
    starts = np.full(labels.size, 6 * 3 + 3)  # all from the centre
    batch, demos = _sample_demos(rng, tr, feats, rewards, labels, horizon, starts)
    return batch, demos, labels


@pytest.fixture
def sample_demos():
    """``sample_demos(rng, transitions, features, rewards, labels, horizon,
    starts=None) -> (batch, demos)``: demonstrations of planted rewards."""
    return _sample_demos


@pytest.fixture
def three_styles():
    """``three_styles(rng, n_per=8, horizon=30) -> (batch, demos, labels)``:
    three strong, clearly different styles on a 6 x 6 gridworld."""
    return _three_styles
