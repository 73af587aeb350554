"""Oracle labels and the planted margin (gridworld experiment, `planted`)."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.experiments.gridworld.config import GridworldConfig
from analysis.experiments.gridworld.planted import oracle_labels, planted_margin
from bcirl.gridworld import GridworldProblem, make_problem


@pytest.fixture(scope="module")
def planted() -> dict[str, GridworldProblem]:
    """Eight demonstrations each of three distinct rewards, and of three where
    the first two are one reward (two planted "styles" alike)."""
    distinct = np.zeros((3, 16))
    distinct[0, 0], distinct[1, 15], distinct[2, 5] = 2.0, 2.0, 2.0
    alike = distinct.copy()
    alike[1] = alike[0]
    return {
        name: make_problem(np.random.default_rng(3), 3, 8, horizon=100, rewards=r)
        for name, r in (("distinct", distinct), ("alike", alike))
    }


def test_planted_margin_tells_alike_rewards_from_distinct_ones(planted):
    cfg = GridworldConfig()
    margins = {name: planted_margin(p, cfg) for name, p in planted.items()}
    # distinct rewards: the planted partition beats every merge by far; two
    # groups of one reward: merging them scores better than keeping them
    assert margins["distinct"] > 15.0
    assert margins["alike"] < 0.0


def test_planted_margin_needs_two_rewards():
    problem = make_problem(np.random.default_rng(0), 1, 3, horizon=20)
    assert np.isnan(planted_margin(problem, GridworldConfig()))


def test_oracle_labels_pick_the_most_likely_planted_reward(planted):
    # rewards 2.0 apart on separate macro cells: 100 steps tell them apart
    distinct = planted["distinct"]
    np.testing.assert_array_equal(oracle_labels(distinct), distinct.true_labels)
    # two equal rewards are equally likely; the first one is taken
    alike = planted["alike"]
    expected = np.where(alike.true_labels == 1, 0, alike.true_labels)
    np.testing.assert_array_equal(oracle_labels(alike), expected)
