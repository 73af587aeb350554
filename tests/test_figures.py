"""analysis.figures: PNG files written atomically, the sweep plot's checks."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from analysis.figures import plot_road_figure, plot_sweep
from analysis.road_figure import RoadFigure, RoadPanel
from bcirl.driving.road import N_LANES


def test_plot_sweep(tmp_path) -> None:
    sweep = pd.DataFrame({"alpha": [3, 3, 10, 10], "main_clusters": [2, 2, 2, 3]})
    png = plot_sweep(sweep, "alpha", ["main_clusters"], tmp_path / "sweep.png")
    assert png.read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(ValueError, match="purity"):
        plot_sweep(sweep, "alpha", ["purity"], tmp_path / "bad.png")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sweep.png"]


def test_plot_road_figure_is_deterministic(tmp_path) -> None:
    cells = np.array([[2, 0], [2, 1], [3, 2], [3, 3]])
    traffic = np.zeros((4, N_LANES, 10), dtype=bool)
    traffic[np.arange(4), 1, np.arange(4) + 3] = True
    road = RoadFigure(
        N_LANES,
        10,
        (RoadPanel("with traffic", cells, traffic), RoadPanel("alone", cells, None)),
    )
    a = plot_road_figure(road, tmp_path / "a" / "road.png")
    b = plot_road_figure(road, tmp_path / "b.png")
    assert a.read_bytes()[:4] == b"\x89PNG"
    assert a.read_bytes() == b.read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "b.png"]
