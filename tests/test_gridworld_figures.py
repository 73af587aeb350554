"""The gridworld figures (:mod:`analysis.experiments.gridworld.figures`)."""

from __future__ import annotations

import matplotlib.pyplot as plt
import pandas as pd
import pytest

from analysis.experiments.gridworld.figures import (
    FIGURES,
    iteration_figure,
    plot_iterations,
    true_k_share,
)

ITERS = pd.DataFrame(
    dict(
        setting=["paper"] * 3 + ["ten"] * 3,
        method="bcirl",
        trial=0,
        iteration=[1, 2, 3, 1, 2, 3],
        main_clusters=[1, 3, 3, 2, 3, 3],
        feature_error=[1.0, 0.5, 0.4, 2.0, 0.1, 0.05],
        seconds=[0.5, 0.5, 0.5, 1.0, 1.0, 1.0],
    )
)


def test_plot_iterations_writes_one_png_per_figure(tmp_path):
    names = plot_iterations(ITERS, tmp_path, true_k=3)
    assert names == [f"{stem}.png" for _, _, stem in FIGURES] + ["true_k_share.png"]
    for name in names:
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(names)


def test_iteration_and_cluster_axes_have_integer_ticks():
    for value, ylabel, _ in FIGURES:
        fig = iteration_figure(ITERS, value, ylabel, true_k=3)
        try:
            assert len(fig.axes) == 2  # one panel per setting
            for ax in fig.axes:
                ticks = list(ax.get_xticks())
                assert len(ticks) >= 2 and all(float(t).is_integer() for t in ticks)
                if value == "main_clusters":
                    assert all(float(t).is_integer() for t in ax.get_yticks())
                (line, *_) = ax.get_lines()
                assert list(line.get_xdata()) == [1, 2, 3]
        finally:
            plt.close(fig)


def _three_trials() -> pd.DataFrame:
    """Three trials of one method: K per iteration and seconds per iteration."""
    rows = []
    runs = {
        0: ([1, 3, 3], [1.0, 1.0, 1.0]),  # at K from t = 2
        1: ([3, 2], [0.5, 0.5]),  # at K at t = 0.5 only, stops at t = 1
        2: ([2, 2, 3], [2.0, 2.0, 2.0]),  # at K from t = 6
    }
    for trial, (ks, secs) in runs.items():
        for it, (k, sec) in enumerate(zip(ks, secs, strict=True), start=1):
            rows.append(dict(trial=trial, iteration=it, main_clusters=k, seconds=sec))
    return pd.DataFrame(rows)


def _brute_force_share(group: pd.DataFrame, t: float, true_k: int) -> float:
    """The share at time ``t``, trial by trial."""
    hits = []
    for _, trial in group.groupby("trial"):
        trial = trial.sort_values("iteration")
        done = trial[trial["seconds"].cumsum() <= t]
        hits.append(bool(len(done)) and done["main_clusters"].iloc[-1] == true_k)
    return sum(hits) / len(hits)


def test_true_k_share_against_iteration_keeps_a_stopped_trials_last_estimate():
    x, share = true_k_share(_three_trials(), 3, "iteration")
    assert x.tolist() == [1.0, 2.0, 3.0]
    # trial 1 stopped after iteration 2, at K = 2
    assert share.tolist() == [1 / 3, 1 / 3, 2 / 3]


def test_true_k_share_against_seconds_matches_trial_by_trial_counting():
    group = _three_trials()
    x, share = true_k_share(group, 3, "seconds")
    assert x.tolist() == [0.5, 1.0, 2.0, 3.0, 4.0, 6.0]
    for t, got in zip(x, share, strict=True):
        assert got == _brute_force_share(group, t, 3)
    assert share.tolist() == [1 / 3, 0.0, 1 / 3, 1 / 3, 1 / 3, 2 / 3]


def test_true_k_share_knows_its_axes():
    with pytest.raises(ValueError, match="axis"):
        true_k_share(_three_trials(), 3, "sweeps")
