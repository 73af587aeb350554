"""analysis.figures: PNG files written atomically, each figure's content."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest

from analysis.figures import (
    ROAD_LEGEND,
    confusion_figure,
    distribution_figure,
    frame_figure,
    frame_rows,
    group_colours,
    plot_road_figure,
    plot_sweep,
    road_grid_figure,
    trajectory_figure,
)
from analysis.road_figure import RoadFigure, RoadPanel
from analysis.trajectory_figure import EgoTracks, ego_tracks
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


def _ticks_are_cells(ax, n_cells: int) -> None:
    """The x ticks of a road-grid panel sit mid-cell and name whole cells."""
    ticks = ax.get_xticks()
    labels = [t.get_text() for t in ax.get_xticklabels()]
    assert len(ticks) >= 2
    np.testing.assert_array_equal(ticks - 0.5, [int(s) for s in labels])
    assert all(0 <= int(s) < n_cells for s in labels)


def test_road_grid_figure_has_a_legend_a_colour_bar_and_integer_ticks() -> None:
    n_cells = 30
    cells = np.array([[2, 0], [2, 1], [3, 2], [3, 3]])
    busy = np.zeros((4, N_LANES, n_cells), dtype=bool)
    busy[:, 1, 5] = True  # one cell held all episode: share 1
    quiet = np.zeros((4, N_LANES, n_cells), dtype=bool)
    quiet[0, 0, 9] = True  # one cell held a quarter of it
    road = RoadFigure(
        N_LANES,
        n_cells,
        (RoadPanel("busy", cells, busy), RoadPanel("quiet", cells, quiet)),
    )
    fig = road_grid_figure(road)
    try:
        panels = [ax for ax in fig.axes if ax.get_title(loc="left")]
        assert [ax.get_title(loc="left") for ax in panels] == ["busy", "quiet"]
        (legend,) = fig.legends
        assert [t.get_text() for t in legend.get_texts()] == [
            label for label, _ in ROAD_LEGEND
        ]
        # one colour bar, one grey scale for every panel: 1.6 x the largest share
        bars = [ax for ax in fig.axes if ax not in panels]
        assert len(bars) == 1
        assert "share of the episode" in bars[0].get_ylabel()
        for ax in panels:
            (image,) = ax.get_images()
            assert image.norm.vmin == 0.0 and image.norm.vmax == pytest.approx(1.6)
            _ticks_are_cells(ax, n_cells)
            assert [t.get_text() for t in ax.get_yticklabels()] == [
                str(k) for k in range(N_LANES)
            ]
        # the quiet panel's trail: its occupied cell is a quarter of the way up
        share = panels[1].get_images()[0].get_array()
        assert share[0, 9] == pytest.approx(0.25) and share.sum() == pytest.approx(0.25)
    finally:
        plt.close(fig)


def test_ego_tracks_keep_the_ego_in_time_order_subsampled() -> None:
    n = 1000
    t = np.arange(n) * 0.1
    ego = pd.DataFrame(
        {
            "episode_id": "long",
            "t": t,
            "is_ego": True,
            "x": 2.0 * np.arange(n),
            "y": 1.6,
            "speed": 20.0,
        }
    )
    short = ego.iloc[:5].assign(episode_id="short", x=np.arange(5.0))
    others = ego.iloc[:50].assign(is_ego=False, x=-1.0)  # traffic: left out
    unused = short.assign(episode_id="not fitted")
    rows = pd.concat([ego, short, others, unused]).sample(frac=1.0, random_state=3)
    tracks = ego_tracks(rows, ["short", "long", "absent"], 5, 3.2, max_samples=200)
    assert (tracks.n_lanes, tracks.lane_width_m) == (5, 3.2)
    np.testing.assert_array_equal(tracks.x[tracks.rows(0)], np.arange(5.0))
    kept = tracks.x[tracks.rows(1)] / 2.0  # the sample index of each kept sample
    assert kept.size == 200 and kept[0] == 0 and kept[-1] == n - 1
    assert set(np.diff(kept)) <= {5.0, 6.0}  # evenly spaced, in time order
    assert tracks.rows(2).size == 0
    assert set(tracks.demo.tolist()) == {0, 1}
    with pytest.raises(ValueError, match="max_samples"):
        ego_tracks(rows, ["long"], 5, 3.2, max_samples=1)


def _tracks() -> EgoTracks:
    """Three demonstrations of 4, 3 and 2 samples on a 3-lane road."""
    return EgoTracks(
        demo=np.array([0, 0, 0, 0, 1, 1, 1, 2, 2]),
        x=np.array([0, 10, 20, 30, 0, 15, 30, 0, 30], dtype=np.float32),
        y=np.array([1, 1, 4, 4, 7, 7, 7, 1, 1], dtype=np.float32),
        speed=np.array([20, 22, 24, 26, 15, 15, 16, 30, 31], dtype=np.float32),
        n_lanes=3,
        lane_width_m=3.2,
    )


GROUPS = {
    "by cluster": ["cluster 10 (a)", "cluster 2 (e)", "cluster 10 (a)"],
    "by style": ["a", "e", "e"],
}


def test_trajectory_figure_draws_each_demonstration_by_group() -> None:
    tracks = _tracks()
    fig = trajectory_figure(tracks, GROUPS)
    try:
        axes = np.array(fig.axes).reshape(2, 2)
        for (title, groups), (ax_xy, ax_v) in zip(GROUPS.items(), axes, strict=True):
            colours = group_colours(groups)
            for ax, values in ((ax_xy, tracks.y), (ax_v, tracks.speed)):
                lines = [ln for ln in ax.get_lines() if ln.get_gid() == "track"]
                assert len(lines) == 3
                for b, line in enumerate(lines):
                    rows = tracks.rows(b)
                    np.testing.assert_array_equal(line.get_xdata(), tracks.x[rows])
                    np.testing.assert_array_equal(line.get_ydata(), values[rows])
                    assert line.get_color() == colours[groups[b]]
            lanes = [ln for ln in ax_xy.get_lines() if ln.get_gid() == "lane"]
            assert sorted(ln.get_ydata()[0] for ln in lanes) == pytest.approx(
                [0.0, 3.2, 6.4, 9.6]
            )
            legend = ax_v.get_legend()
            # one entry per group, in natural order (cluster 2 before cluster 10)
            assert [t.get_text() for t in legend.get_texts()] == list(colours)
            assert legend.get_title().get_text() == title
        assert list(group_colours(GROUPS["by cluster"])) == [
            "cluster 2 (e)",
            "cluster 10 (a)",
        ]
    finally:
        plt.close(fig)
    with pytest.raises(ValueError, match="'by style' has 2 entries for 3"):
        trajectory_figure(tracks, {"by cluster": ["a", "b", "c"], "by style": "ab"})
    with pytest.raises(ValueError, match="more demonstrations"):
        trajectory_figure(tracks, {"by cluster": ["a", "b"]})


def test_distribution_figure_has_one_box_per_group_and_statistic() -> None:
    stats = pd.DataFrame(
        {"speed_p50": [20.0, 25.0, 30.0], "accel_rms": [0.5, 1.0, 2.0], "other": 0.0}
    )
    labels = {"speed_p50": "median speed [m/s]", "accel_rms": "RMS acceleration"}
    fig = distribution_figure(stats, GROUPS, labels)
    try:
        axes = np.array(fig.axes).reshape(2, 2)
        for (_, groups), row in zip(GROUPS.items(), axes, strict=True):
            order = list(group_colours(groups))
            assert [t.get_text() for t in row[0].get_yticklabels()] == order
            for ax, (column, label) in zip(row, labels.items(), strict=True):
                assert ax.get_xlabel() == label
                boxes = [p for p in ax.patches if p.get_facecolor()[3] < 1]
                assert len(boxes) == len(order)
                # each group's dots are its demonstrations' values
                for name, dots in zip(order, ax.collections, strict=True):
                    mine = stats[column][np.asarray(groups) == name]
                    assert sorted(dots.get_offsets()[:, 0]) == sorted(mine)
        assert axes[0, 0].get_title(loc="left") == "by cluster"
    finally:
        plt.close(fig)
    with pytest.raises(ValueError, match="thw_p50"):
        distribution_figure(stats, GROUPS, {"thw_p50": "headway"})


def test_confusion_figure_shows_the_counts() -> None:
    table = pd.DataFrame(
        [[3, 0, 1], [0, 4, 0]],
        index=pd.Index(["aggressive", "evasive"], name="style"),
        columns=["cluster 0 (aggressive)", "cluster 1 (evasive)", "cluster 2 (x)"],
    )
    fig = confusion_figure(table, "title")
    try:
        ax, bar = fig.axes
        np.testing.assert_array_equal(ax.get_images()[0].get_array(), table)
        assert [t.get_text() for t in ax.texts] == ["3", "0", "1", "0", "4", "0"]
        assert [t.get_text() for t in ax.get_xticklabels()] == list(table.columns)
        assert [t.get_text() for t in ax.get_yticklabels()] == list(table.index)
        assert bar.get_ylabel() == "demonstrations"
        assert all(float(v).is_integer() for v in bar.get_yticks())
    finally:
        plt.close(fig)


def test_frame_figure_draws_the_recorded_vehicles_near_the_ego(road_dataset) -> None:
    traj, _ = road_dataset(np.random.default_rng(4), n_episodes=2, n_steps=5)
    rows = frame_rows(traj, "run1", at_s=0.26)
    assert set(rows["t"]) == {0.3} and set(rows["episode_id"]) == {"run1"}
    ego_x = float(rows.loc[rows["is_ego"], "x"].iloc[0])
    near = rows[(rows["x"] >= ego_x - 45.0) & (rows["x"] <= ego_x + 85.0)]
    fig = frame_figure(rows, N_LANES, 3.2, "run1")
    try:
        (ax,) = [a for a in fig.axes if a.get_title(loc="left")]
        cars = [p for p in ax.patches if p.get_gid() in ("ego", "vehicle")]
        assert sum(p.get_gid() == "ego" for p in cars) == 1
        assert len(cars) == len(near)  # every vehicle in the window, no other
        for car, r in zip(cars, near.itertuples(), strict=True):
            assert (car.get_width(), car.get_height()) == (r.length, r.width)
            assert car.angle == pytest.approx(np.degrees(r.heading))
        assert ax.get_title(loc="left") == "run1 (t = 0.3 s)"
    finally:
        plt.close(fig)
    with pytest.raises(ValueError, match="no ego rows"):
        frame_rows(traj, "missing", 0.0)
