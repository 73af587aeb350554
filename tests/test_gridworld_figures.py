"""The gridworld figures (:mod:`analysis.experiments.gridworld.figures`)."""

from __future__ import annotations

import pandas as pd

from analysis.experiments.gridworld.figures import FIGURES, plot_iterations


def test_plot_iterations_writes_one_png_per_figure(tmp_path):
    iters = pd.DataFrame(
        dict(
            setting=["paper"] * 2 + ["ten"] * 2,
            method="bcirl",
            trial=0,
            iteration=[1, 2, 1, 2],
            main_clusters=[1, 3, 2, 3],
            feature_error=[1.0, 0.5, 2.0, 0.1],
        )
    )
    names = plot_iterations(iters, tmp_path, true_k=3)
    assert names == [f"{stem}.png" for _, _, stem in FIGURES]
    for name in names:
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(names)
