"""benchmarks/model_selection.py: its candidate partitions and its verdicts."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.model_selection import SCORES, candidates, score_problem


def test_candidates_are_the_true_partition_its_merges_and_splits(rng):
    labels = np.repeat(np.arange(3), 4)
    phi = rng.normal(size=(labels.size, 5))
    out = candidates(labels, phi)
    assert set(out) == {
        "true",
        "merge 0+1",
        "merge 0+2",
        "merge 1+2",
        "one",
        "split 0",
        "split 1",
        "split 2",
    }
    for name, groups in out.items():
        # every candidate partitions all demonstrations into non-empty groups
        assert all(g.size for g in groups), name
        np.testing.assert_array_equal(np.sort(np.concatenate(groups)), np.arange(12))
    true = [[0, 1, 2, 3], [4, 5, 6, 7], [8, 9, 10, 11]]
    assert [g.tolist() for g in out["true"]] == true
    assert len(out["one"]) == 1 and len(out["merge 0+2"]) == 2
    # a split halves one true cluster and keeps the others
    halves = out["split 1"][:2]
    assert sorted(np.concatenate(halves).tolist()) == [4, 5, 6, 7]
    assert [g.tolist() for g in out["split 1"][2:]] == [[0, 1, 2, 3], [8, 9, 10, 11]]


def test_candidates_without_splits_for_clusters_of_one():
    out = candidates(np.array([0, 1]), np.eye(2))
    assert set(out) == {"true", "merge 0+1"}


def test_three_strong_planted_styles_beat_their_merges(rng, three_styles):
    """The rows agree with themselves, and the Laplace score ranks three
    clearly different styles above every merge of them (a split of one of
    them can come close: it is not asserted)."""
    batch, demos, labels = three_styles(rng, n_per=6, horizon=25)
    rows = score_problem(batch, demos, labels, 1.0, 3.0)
    assert [r["score"] for r in rows] == list(SCORES)
    for row in rows:
        # the verdict and the margin agree
        assert row["true_best"] == (row["margin"] > 0)
        assert row["true_best"] == (row["choice"] == "true")
    assert rows[0]["beats_merges"]


@pytest.mark.parametrize("n_styles", [2, 3])
def test_one_style_is_not_split_by_the_laplace_score(rng, sample_demos, n_styles):
    """Demonstrations of one reward, labelled as if they were several styles:
    the Laplace score prefers merging the made-up styles."""
    from bcirl.gridworld import gridworld_transitions, macro_cell_features

    tr = gridworld_transitions(6, 0.1)
    reward = np.zeros((1, 9))
    reward[0, 4] = 1.5
    batch, demos = sample_demos(
        rng, tr, macro_cell_features(6, 2), reward, np.zeros(12, dtype=int), 25
    )
    labels = np.arange(12) % n_styles
    laplace = score_problem(batch, demos, labels, 1.0, 3.0)[0]
    assert not laplace["true_best"] and not laplace["beats_merges"]
