"""The gridworld figures (:mod:`analysis.experiments.gridworld.figures`)."""

from __future__ import annotations

import matplotlib.pyplot as plt
import pandas as pd

from analysis.experiments.gridworld.figures import (
    FIGURES,
    iteration_figure,
    plot_iterations,
)

ITERS = pd.DataFrame(
    dict(
        setting=["paper"] * 3 + ["ten"] * 3,
        method="bcirl",
        trial=0,
        iteration=[1, 2, 3, 1, 2, 3],
        main_clusters=[1, 3, 3, 2, 3, 3],
        feature_error=[1.0, 0.5, 0.4, 2.0, 0.1, 0.05],
    )
)


def test_plot_iterations_writes_one_png_per_figure(tmp_path):
    names = plot_iterations(ITERS, tmp_path, true_k=3)
    assert names == [f"{stem}.png" for _, _, stem in FIGURES]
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
