"""Matplotlib figures of a fit (Agg backend, PNG files), reusable by experiments.

Every ``plot_*`` function draws into a new figure, saves it atomically to
``path`` (:func:`save_figure`, :func:`bcirl.driving.atomic.write_atomic`) and
closes it; it returns the path. Where a figure's content is worth checking,
a ``*_figure`` function builds it and returns the open
:class:`~matplotlib.figure.Figure` (its ``plot_*`` saves that). Histories are
:class:`analysis.outcome.History` objects (columns per iteration); the road
figure is an :class:`analysis.road_figure.RoadFigure`, the trajectories
:class:`analysis.trajectory_figure.EgoTracks` (docs/ARCHITECTURE.md,
"Report").

A *grouping* (:data:`Groupings`) colours demonstrations: by title (``"by
cluster"``, ``"by style"``) the group name of each of the ``N``
demonstrations; each grouping is one row of panels, each group one colour
and one legend entry.

Axis conventions on the road grid: lanes are rows (lane 0, the rightmost, at
the bottom), cells along the road are columns, the car drives left to right.
In road coordinates (trajectories, frames): ``x`` [m] along the road to the
right, ``y`` [m] from the right road edge upwards.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch, Rectangle  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from analysis.metrics import MAIN_CLUSTER_SHARE  # noqa: E402
from analysis.outcome import History  # noqa: E402
from analysis.road_figure import RoadFigure  # noqa: E402
from analysis.trajectory_figure import EgoTracks  # noqa: E402
from bcirl.driving.atomic import write_atomic  # noqa: E402

#: colour of demonstrated paths and of learned behaviours (the paper's maroon)
PATH_COLOUR = "#800000"
#: colour of a path's final cell
FINAL_COLOUR = "#f4a6c0"
#: colour of the other vehicles' cells at the start of an episode
START_COLOUR = "white"
#: colour map of the other vehicles' occupancy share on the road grid
TRAFFIC_CMAP = "gray"
#: colour of the other vehicles in a frame
VEHICLE_COLOUR = "#4477aa"
#: the groups' colours, in group order (cycled)
GROUP_COLOURS = plt.get_cmap("tab10").colors

#: per title, the group name of each demonstration (module docstring)
Groupings = Mapping[str, Sequence[str]]


def save_figure(fig: Figure, path: str | os.PathLike, dpi: int = 110) -> Path:
    """Save ``fig`` as PNG atomically and close it.

    Args:
        fig: the figure.
        path: the PNG file (its folder is created if needed).
        dpi: resolution [dots per inch].

    Returns:
        ``path`` as a :class:`~pathlib.Path`.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        return write_atomic(
            path,
            lambda tmp: fig.savefig(tmp, dpi=dpi, format="png", bbox_inches="tight"),
        )
    finally:
        plt.close(fig)


def plot_loglik(
    model: History,
    baseline: History,
    path: str | os.PathLike,
    model_label: str = "BCIRL",
    baseline_label: str = "MaxEnt IRL",
) -> Path:
    """Mean per-demo log-likelihood against iteration, BCIRL next to MaxEnt."""
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    ax.plot(model.iteration, model.loglik, "-o", ms=3, label=model_label)
    ax.plot(baseline.iteration, baseline.loglik, "-s", ms=3, label=baseline_label)
    ax.set_xlabel("iteration")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_ylabel("mean log-likelihood per demonstration [nats]")
    ax.set_title("Objective against iteration")
    ax.grid(alpha=0.3)
    ax.legend()
    return save_figure(fig, path)


def plot_n_clusters(history: History, n_demos: int, path: str | os.PathLike) -> Path:
    """Clusters and main clusters (``MAIN_CLUSTER_SHARE`` of the demos) by iteration."""
    fig, ax = plt.subplots(figsize=(6.4, 3.4))
    ax.step(history.iteration, history.n_clusters, where="mid", label="clusters")
    ax.step(
        history.iteration,
        history.main_clusters(n_demos),
        where="mid",
        label=f"main clusters (>= {MAIN_CLUSTER_SHARE:.0%} of demos)",
    )
    ax.set_xlabel("iteration")
    ax.set_ylabel("number of clusters")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.grid(alpha=0.3)
    ax.legend()
    return save_figure(fig, path)


def plot_reward_weights(
    weights: np.ndarray,
    feature_names: Sequence[str],
    path: str | os.PathLike,
    labels: Sequence[str] | None = None,
) -> Path:
    """Each cluster's reward weights by feature name (horizontal grouped bars).

    Args:
        weights: ``[n_rows, n_features]``, one row per cluster (and baseline).
        feature_names: ``n_features`` names.
        path: the PNG file.
        labels: one legend label per row (default ``cluster j``).
    """
    weights = np.atleast_2d(np.asarray(weights, dtype=float))
    n_rows, n_feat = weights.shape
    labels = (
        list(labels) if labels is not None else [f"cluster {j}" for j in range(n_rows)]
    )
    height = 0.8 / max(n_rows, 1)
    fig, ax = plt.subplots(figsize=(7.0, 1.2 + 0.28 * n_feat * max(1, n_rows / 2)))
    y = np.arange(n_feat)
    for j in range(n_rows):
        ax.barh(
            y + (j - (n_rows - 1) / 2) * height, weights[j], height, label=labels[j]
        )
    ax.set_yticks(y, list(feature_names))
    ax.invert_yaxis()
    ax.axvline(0.0, color="k", lw=0.6)
    ax.set_xlabel("reward weight")
    ax.grid(axis="x", alpha=0.3)
    ax.legend(fontsize="small")
    return save_figure(fig, path)


def _cell_ticks(n_cells: int) -> np.ndarray:
    """int: the cells the x axis of the road grid labels (integer steps)."""
    ticks = MaxNLocator(nbins=12, integer=True).tick_values(0, max(n_cells - 1, 1))
    return np.asarray([int(t) for t in ticks if 0 <= t < n_cells], dtype=np.int64)


def draw_road_grid(
    ax: plt.Axes,
    n_lanes: int,
    n_cells: int,
    path_cells: np.ndarray,
    traffic: np.ndarray | None = None,
    title: str = "",
    vmax: float | None = None,
) -> Any:
    """Draw one path on the road grid, as in the paper's figure 2.

    Lanes are rows (lane 0, the rightmost, at the bottom), cells along the road
    are columns; the car drives from left to right. The agent's path is maroon,
    its final cell light pink. Other vehicles: each cell is shaded grey by the
    share of the episode a vehicle occupied it (their trails), and their cells
    at the start are white. Both axes are labelled by their integer indices
    (the x axis every few cells).

    Args:
        ax: the axes.
        n_lanes: lanes of the road.
        n_cells: cells along the road.
        path_cells: int ``[T + 1, 2]`` (lane, x cell) of the agent per step.
        traffic: bool ``[T, n_lanes, n_cells]`` occupancy by other vehicles
            per step, or ``None``.
        title: the axes title.
        vmax: the occupancy share drawn lightest grey (default: 1.6 times this
            panel's largest share); give one value to compare panels.

    Returns:
        The occupancy image (for a colour bar), or ``None`` without traffic.
    """
    ax.set_xlim(0, n_cells)
    ax.set_ylim(0, n_lanes)
    ax.set_facecolor("#202020")
    image = None
    if traffic is not None and np.asarray(traffic).size:
        occ = np.asarray(traffic, dtype=bool)
        share = occ.mean(axis=0)
        if vmax is None:
            vmax = max(float(share.max()), 1e-9) * 1.6
        image = ax.imshow(
            share,
            origin="lower",
            extent=(0, n_cells, 0, n_lanes),
            cmap=TRAFFIC_CMAP,
            vmin=0.0,
            vmax=vmax,
            aspect="auto",
            interpolation="nearest",
        )
        for lane, x in zip(*np.nonzero(occ[0]), strict=True):
            ax.add_patch(Rectangle((x, lane), 1, 1, color=START_COLOUR, lw=0))
    for lane in range(n_lanes + 1):
        ax.axhline(lane, color="0.6", lw=0.4)
    cells = np.asarray(path_cells)
    for lane, x in cells[:-1]:
        ax.add_patch(Rectangle((x, lane), 1, 1, color=PATH_COLOUR, lw=0, alpha=0.9))
    if len(cells):
        lane, x = cells[-1]
        ax.add_patch(Rectangle((x, lane), 1, 1, color=FINAL_COLOUR, lw=0))
    ax.set_yticks(np.arange(n_lanes) + 0.5, [str(k) for k in range(n_lanes)])
    ax.set_ylabel("lane")
    ticks = _cell_ticks(n_cells)
    ax.set_xticks(ticks + 0.5, [str(k) for k in ticks])
    ax.tick_params(axis="x", labelsize="small")
    ax.set_title(title, fontsize="small", loc="left")
    return image


#: the road figure's legend: (label, colour) of its patches
ROAD_LEGEND: tuple[tuple[str, str], ...] = (
    ("path (demonstrated or rolled out)", PATH_COLOUR),
    ("final cell", FINAL_COLOUR),
    ("other vehicles at the start", START_COLOUR),
)


def road_grid_figure(road: RoadFigure) -> Figure:
    """The road figure's panels stacked, with a legend and one colour bar.

    The grey of the other vehicles' trails has one scale over all panels
    (1.6 times the largest occupancy share of any panel is lightest), shown
    by the colour bar.

    Args:
        road: the panels and the grid's shape (see :func:`draw_road_grid`).
    """
    n_lanes, n_cells = road.n_lanes, road.n_cells
    n = max(len(road.panels), 1)
    width = min(14.0, 3.5 + 0.15 * n_cells)
    fig, axes = plt.subplots(
        n,
        1,
        figsize=(width, 1.2 + n * (0.22 * n_lanes + 0.55)),
        squeeze=False,
        layout="constrained",
    )
    shares = [
        float(np.asarray(p.traffic, dtype=bool).mean(axis=0).max())
        for p in road.panels
        if p.traffic is not None and np.asarray(p.traffic).size
    ]
    vmax = max(max(shares), 1e-9) * 1.6 if shares else None
    image = None
    for ax, panel in zip(axes[:, 0], road.panels, strict=False):
        drawn = draw_road_grid(
            ax, n_lanes, n_cells, panel.cells, panel.traffic, panel.title, vmax
        )
        image = drawn if drawn is not None else image
    axes[-1, 0].set_xlabel("cell along the road (driving direction →)")
    if image is not None:
        fig.colorbar(
            image,
            ax=axes[:, 0].tolist(),
            label="share of the episode a cell holds another vehicle",
            shrink=min(1.0, 3.0 / n + 0.3),
        )
    handles = [
        Patch(facecolor=colour, edgecolor="0.3", label=label)
        for label, colour in ROAD_LEGEND
    ]
    fig.legend(handles=handles, loc="outside upper center", ncol=3, fontsize="small")
    return fig


def plot_road_figure(road: RoadFigure, path: str | os.PathLike) -> Path:
    """Save :func:`road_grid_figure` as PNG.

    Args:
        road: the panels and the grid's shape (see :func:`draw_road_grid`).
        path: the PNG file.
    """
    return save_figure(road_grid_figure(road), path)


# ---------------------------------------------------------------------------
# Demonstrations by group: trajectories, distributions, confusion


def _natural(name: str) -> list[Any]:
    """Sort key that orders ``cluster 2`` before ``cluster 10``."""
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", name)]


def group_colours(groups: Sequence[str]) -> dict[str, Any]:
    """The colour of each group, in group order (natural sort of the names)."""
    order = sorted(set(map(str, groups)), key=_natural)
    return {g: GROUP_COLOURS[i % len(GROUP_COLOURS)] for i, g in enumerate(order)}


def _check_groupings(groupings: Groupings, n_demos: int) -> None:
    if not groupings:
        raise ValueError("no grouping of the demonstrations given")
    for title, groups in groupings.items():
        if len(groups) != n_demos:
            raise ValueError(
                f"grouping {title!r} has {len(groups)} entries for {n_demos} "
                "demonstrations"
            )


def trajectory_figure(tracks: EgoTracks, groupings: Groupings) -> Figure:
    """Each demonstration's ego: ``x`` against ``y``, and speed against ``x``.

    One row of two panels per grouping, one line per demonstration (``gid``
    ``"track"``) in its group's colour, one legend entry per group; the lane
    boundaries (``gid`` ``"lane"``) on the position panels.

    Args:
        tracks: the subsampled trajectories (:mod:`analysis.trajectory_figure`).
        groupings: per title, the group of each demonstration.

    Raises:
        ValueError: no grouping, or one of another length than the
            demonstrations (``max(tracks.demo) + 1`` at most).
    """
    n_demos = len(next(iter(groupings.values()))) if groupings else 0
    _check_groupings(groupings, n_demos)
    if tracks.demo.size and int(tracks.demo.max()) >= n_demos:
        raise ValueError("the trajectories have more demonstrations than the groupings")
    rows = len(groupings)
    fig, axes = plt.subplots(
        rows, 2, figsize=(13.0, 0.6 + 3.0 * rows), squeeze=False, layout="constrained"
    )
    road_m = tracks.n_lanes * tracks.lane_width_m
    per_demo = [tracks.rows(b) for b in range(n_demos)]
    for (title, groups), (ax_xy, ax_v) in zip(groupings.items(), axes, strict=True):
        colours = group_colours(groups)
        for k in range(tracks.n_lanes + 1):
            edge = k in (0, tracks.n_lanes)
            ax_xy.axhline(
                k * tracks.lane_width_m,
                color="0.55" if edge else "0.75",
                lw=0.8 if edge else 0.6,
                ls="-" if edge else "--",
                gid="lane",
            )
        for rows_b, group in zip(per_demo, groups, strict=True):
            if not rows_b.size:
                continue
            style = dict(color=colours[str(group)], lw=0.8, alpha=0.75, gid="track")
            ax_xy.plot(tracks.x[rows_b], tracks.y[rows_b], **style)
            ax_v.plot(tracks.x[rows_b], tracks.speed[rows_b], **style)
        ax_xy.set_ylim(-0.05 * road_m, 1.05 * road_m)
        ax_xy.set_xlabel("x along the road [m]")
        ax_xy.set_ylabel("y from the right road edge [m]")
        ax_xy.set_title(f"position, {title}", fontsize="medium", loc="left")
        ax_v.set_xlabel("x along the road [m]")
        ax_v.set_ylabel("speed [m/s]")
        ax_v.set_title(f"speed, {title}", fontsize="medium", loc="left")
        ax_v.grid(alpha=0.3)
        handles = [Line2D([], [], color=c, label=g) for g, c in colours.items()]
        ax_v.legend(
            handles=handles,
            loc="upper left",
            bbox_to_anchor=(1.01, 1.0),
            fontsize="small",
            title=title,
        )
    return fig


def plot_trajectories(
    tracks: EgoTracks, groupings: Groupings, path: str | os.PathLike
) -> Path:
    """Save :func:`trajectory_figure` as PNG."""
    return save_figure(trajectory_figure(tracks, groupings), path)


def distribution_figure(
    stats: pd.DataFrame, groupings: Groupings, labels: Mapping[str, str]
) -> Figure:
    """Per-group distributions of per-demonstration statistics (box plots).

    One row per grouping, one panel per statistic: a horizontal box per group
    (quartiles, whiskers to 1.5 IQR) in the group's colour, and each
    demonstration's value as a dot on it.

    Args:
        stats: ``[N, D]`` statistics, one row per demonstration.
        groupings: per title, the group of each demonstration.
        labels: the columns of ``stats`` to draw, each with its axis label.

    Raises:
        ValueError: a column missing, no grouping, or one of another length.
    """
    _check_groupings(groupings, len(stats))
    missing = [c for c in labels if c not in stats.columns]
    if missing:
        raise ValueError(f"statistics lack the column(s) {', '.join(missing)}")
    n_rows, n_cols = len(groupings), len(labels)
    n_groups = max(len(set(g)) for g in groupings.values())
    fig, axes = plt.subplots(
        n_rows,
        n_cols,
        figsize=(2.2 + 2.6 * n_cols, n_rows * (0.9 + 0.45 * n_groups)),
        squeeze=False,
        layout="constrained",
    )
    for (title, groups), row in zip(groupings.items(), axes, strict=True):
        colours = group_colours(groups)
        names = np.asarray([str(g) for g in groups], dtype=object)
        for c, (column, label) in enumerate(labels.items()):
            ax = row[c]
            values = stats[column].to_numpy(dtype=np.float64)
            data = [values[names == g] for g in colours]
            boxes = ax.boxplot(
                data,
                orientation="horizontal",
                patch_artist=True,
                widths=0.6,
                showfliers=False,
                medianprops={"color": "black"},
            )
            for k, (patch, colour) in enumerate(
                zip(boxes["boxes"], colours.values(), strict=True)
            ):
                patch.set_facecolor(colour)
                patch.set_alpha(0.45)
                offsets = (
                    np.linspace(-0.18, 0.18, data[k].size) if data[k].size > 1 else 0
                )
                ax.scatter(data[k], k + 1 + offsets, s=9, color=colour, zorder=3)
            ax.set_yticks(
                np.arange(1, len(colours) + 1), list(colours) if c == 0 else []
            )
            ax.invert_yaxis()
            ax.set_xlabel(label)
            ax.grid(axis="x", alpha=0.3)
        row[0].set_title(title, fontsize="medium", loc="left")
    return fig


def plot_distributions(
    stats: pd.DataFrame,
    groupings: Groupings,
    labels: Mapping[str, str],
    path: str | os.PathLike,
) -> Path:
    """Save :func:`distribution_figure` as PNG."""
    return save_figure(distribution_figure(stats, groupings, labels), path)


def confusion_figure(
    table: pd.DataFrame,
    title: str = "",
    xlabel: str = "cluster",
    ylabel: str = "true style",
) -> Figure:
    """A heatmap of a count table (e.g. true style x cluster), counts written in.

    Args:
        table: non-negative counts; rows and columns labelled.
        title: the figure title.
        xlabel: what the columns are.
        ylabel: what the rows are.
    """
    counts = table.to_numpy(dtype=np.float64)
    n_rows, n_cols = counts.shape
    fig, ax = plt.subplots(
        figsize=(2.4 + 1.2 * n_cols, 1.4 + 0.55 * n_rows), layout="constrained"
    )
    top = max(float(counts.max()) if counts.size else 0.0, 1.0)
    image = ax.imshow(counts, cmap="Blues", vmin=0.0, vmax=top, aspect="auto")
    for i in range(n_rows):
        for j in range(n_cols):
            value = counts[i, j]
            ax.text(
                j,
                i,
                f"{value:g}",
                ha="center",
                va="center",
                color="white" if value > top / 2 else "black",
            )
    ax.set_xticks(
        np.arange(n_cols), [str(c) for c in table.columns], rotation=25, ha="right"
    )
    ax.set_yticks(np.arange(n_rows), [str(r) for r in table.index])
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title, fontsize="medium")
    bar = fig.colorbar(image, ax=ax, label="demonstrations")
    bar.ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    return fig


def plot_confusion(
    table: pd.DataFrame,
    path: str | os.PathLike,
    title: str = "",
    xlabel: str = "cluster",
    ylabel: str = "true style",
) -> Path:
    """Save :func:`confusion_figure` as PNG."""
    return save_figure(confusion_figure(table, title, xlabel, ylabel), path)


# ---------------------------------------------------------------------------
# A frame of an episode, from its recorded positions


def frame_rows(
    trajectories: pd.DataFrame, episode_id: str, at_s: float
) -> pd.DataFrame:
    """The recorded vehicles of one episode at the ego's sample nearest ``at_s``.

    Args:
        trajectories: long-format trajectories (docs/ARCHITECTURE.md).
        episode_id: the episode.
        at_s: the time wanted [s].

    Returns:
        One row per vehicle sampled at that time (the ego's sample time).

    Raises:
        ValueError: no ego rows for ``episode_id``.
    """
    rows = trajectories[trajectories["episode_id"].astype(str) == str(episode_id)]
    ego_t = rows.loc[rows["is_ego"].astype(bool), "t"].to_numpy(dtype=np.float64)
    if not ego_t.size:
        raise ValueError(f"episode {episode_id}: no ego rows to draw a frame from")
    t = ego_t[int(np.argmin(np.abs(ego_t - at_s)))]
    return rows[np.isclose(rows["t"].to_numpy(dtype=np.float64), t)]


def frame_figure(
    rows: pd.DataFrame,
    n_lanes: int,
    lane_width_m: float,
    title: str = "",
    behind_m: float = 40.0,
    ahead_m: float = 80.0,
) -> Figure:
    """One time step drawn from recorded positions, around the ego.

    Each vehicle within ``[x_ego - behind_m, x_ego + ahead_m]`` is a
    rectangle of its length and width at its centre, turned by its heading
    (``gid`` ``"ego"`` or ``"vehicle"``); lane boundaries are lines. Equal
    scales on both axes.

    Args:
        rows: the vehicles at one time (:func:`frame_rows`): ``x, y,
            heading, length, width, is_ego``.
        n_lanes: lanes of the road.
        lane_width_m: lane width [m].
        title: the axes title.
        behind_m: road shown behind the ego's centre [m].
        ahead_m: road shown ahead of it [m].

    Raises:
        ValueError: not exactly one ego row.
    """
    ego = rows[rows["is_ego"].astype(bool)]
    if len(ego) != 1:
        raise ValueError(f"a frame needs one ego row, got {len(ego)}")
    x0 = float(ego["x"].iloc[0])
    lo, hi = x0 - behind_m, x0 + ahead_m
    road_m = n_lanes * lane_width_m
    fig, ax = plt.subplots(
        figsize=(10.0, 1.2 + 10.0 * road_m / (hi - lo)), layout="constrained"
    )
    ax.add_patch(Rectangle((lo, 0.0), hi - lo, road_m, color="0.35", lw=0, zorder=0))
    for k in range(n_lanes + 1):
        edge = k in (0, n_lanes)
        ax.axhline(
            k * lane_width_m,
            color="white",
            lw=1.2 if edge else 0.6,
            ls="-" if edge else (0, (6, 6)),
            zorder=1,
        )
    for r in rows.itertuples(index=False):
        if not lo - r.length <= r.x <= hi + r.length:
            continue
        is_ego = bool(r.is_ego)
        ax.add_patch(
            Rectangle(
                (r.x - r.length / 2, r.y - r.width / 2),
                r.length,
                r.width,
                angle=math.degrees(r.heading),
                rotation_point="center",
                color=PATH_COLOUR if is_ego else VEHICLE_COLOUR,
                gid="ego" if is_ego else "vehicle",
                zorder=3 if is_ego else 2,
            )
        )
    ax.set_xlim(lo, hi)
    ax.set_ylim(-0.5, road_m + 0.5)
    ax.set_aspect("equal")
    ax.set_xlabel("x along the road [m]")
    ax.set_ylabel("y [m]")
    t = float(ego["t"].iloc[0])
    ax.set_title(f"{title} (t = {t:.1f} s)" if title else f"t = {t:.1f} s", loc="left")
    handles = [
        Patch(color=PATH_COLOUR, label="ego"),
        Patch(color=VEHICLE_COLOUR, label="other vehicles"),
    ]
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return fig


def plot_frame(
    trajectories: pd.DataFrame,
    episode_id: str,
    at_s: float,
    n_lanes: int,
    lane_width_m: float,
    path: str | os.PathLike,
    title: str = "",
) -> Path:
    """Save :func:`frame_figure` of ``episode_id`` at ``at_s`` (:func:`frame_rows`)."""
    rows = frame_rows(trajectories, episode_id, at_s)
    return save_figure(frame_figure(rows, n_lanes, lane_width_m, title), path)


def plot_sweep(
    table: pd.DataFrame,
    x: str,
    ys: Sequence[str],
    path: str | os.PathLike,
    title: str = "",
) -> Path:
    """Columns ``ys`` of a sweep table against column ``x`` (e.g. an alpha sweep).

    Args:
        table: one row per setting (several rows per ``x`` are averaged, with
            their min-max range shaded).
        x: the swept parameter's column.
        ys: the result columns to draw, one line each.
        path: the PNG file.
        title: the figure title.

    Raises:
        ValueError: a column is missing.
    """
    missing = [c for c in (x, *ys) if c not in table.columns]
    if missing:
        raise ValueError(f"sweep table lacks the column(s) {', '.join(missing)}")
    grouped = table.groupby(x)[list(ys)]
    mean, lo, hi = grouped.mean(), grouped.min(), grouped.max()
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    for col in ys:
        ax.plot(mean.index, mean[col], "-o", ms=4, label=col)
        ax.fill_between(mean.index, lo[col], hi[col], alpha=0.2)
    ax.set_xlabel(x)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    return save_figure(fig, path)
