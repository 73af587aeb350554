"""Matplotlib figures of a fit (Agg backend, PNG files), reusable by experiments.

Every function draws into a new figure, saves it atomically to ``path``
(:func:`bcirl.driving.atomic.write_atomic`) and closes it; it returns the
path. Histories are :class:`analysis.outcome.History` objects (columns per
iteration); the road figure is an :class:`analysis.road_figure.RoadFigure`
(docs/ARCHITECTURE.md, "Report").

Axis conventions on the road grid: lanes are rows (lane 0, the rightmost, at
the bottom), cells along the road are columns, the car drives left to right.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from analysis.metrics import MAIN_CLUSTER_SHARE  # noqa: E402
from analysis.outcome import History  # noqa: E402
from analysis.road_figure import RoadFigure  # noqa: E402
from bcirl.driving.atomic import write_atomic  # noqa: E402

#: colour of demonstrated paths and of learned behaviours (the paper's maroon)
PATH_COLOUR = "#800000"
#: colour of a path's final cell
FINAL_COLOUR = "#f4a6c0"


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
    ax.yaxis.get_major_locator().set_params(integer=True)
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


def draw_road_grid(
    ax: plt.Axes,
    n_lanes: int,
    n_cells: int,
    path_cells: np.ndarray,
    traffic: np.ndarray | None = None,
    title: str = "",
) -> None:
    """Draw one path on the road grid, as in the paper's figure 2.

    Lanes are rows (lane 0, the rightmost, at the bottom), cells along the road
    are columns; the car drives from left to right. The agent's path is maroon,
    its final cell light pink. Other vehicles: each cell is shaded grey by the
    share of the episode a vehicle occupied it (their trails), and their cells
    at the start are white.

    Args:
        ax: the axes.
        n_lanes: lanes of the road.
        n_cells: cells along the road.
        path_cells: int ``[T + 1, 2]`` (lane, x cell) of the agent per step.
        traffic: bool ``[T, n_lanes, n_cells]`` occupancy by other vehicles
            per step, or ``None``.
        title: the axes title.
    """
    ax.set_xlim(0, n_cells)
    ax.set_ylim(0, n_lanes)
    ax.set_facecolor("#202020")
    if traffic is not None and np.asarray(traffic).size:
        occ = np.asarray(traffic, dtype=bool)
        share = occ.mean(axis=0)
        ax.imshow(
            share,
            origin="lower",
            extent=(0, n_cells, 0, n_lanes),
            cmap="gray",
            vmin=0.0,
            vmax=max(float(share.max()), 1e-9) * 1.6,
            aspect="auto",
            interpolation="nearest",
            alpha=0.8,
        )
        for lane, x in zip(*np.nonzero(occ[0]), strict=True):
            ax.add_patch(plt.Rectangle((x, lane), 1, 1, color="w", lw=0))
    for lane in range(n_lanes + 1):
        ax.axhline(lane, color="0.6", lw=0.4)
    cells = np.asarray(path_cells)
    for lane, x in cells[:-1]:
        ax.add_patch(plt.Rectangle((x, lane), 1, 1, color=PATH_COLOUR, lw=0, alpha=0.9))
    if len(cells):
        lane, x = cells[-1]
        ax.add_patch(plt.Rectangle((x, lane), 1, 1, color=FINAL_COLOUR, lw=0))
    ax.set_yticks(np.arange(n_lanes) + 0.5, [str(k) for k in range(n_lanes)])
    ax.set_ylabel("lane")
    ax.set_xticks([])
    ax.set_title(title, fontsize="small", loc="left")


def plot_road_figure(road: RoadFigure, path: str | os.PathLike) -> Path:
    """The road figure's panels stacked (demonstrations, learned behaviours).

    Args:
        road: the panels and the grid's shape (see :func:`draw_road_grid`).
        path: the PNG file.
    """
    n_lanes, n_cells = road.n_lanes, road.n_cells
    n = max(len(road.panels), 1)
    width = min(14.0, 2.0 + 0.15 * n_cells)
    fig, axes = plt.subplots(
        n, 1, figsize=(width, 0.6 + n * (0.22 * n_lanes + 0.45)), squeeze=False
    )
    for ax, panel in zip(axes[:, 0], road.panels, strict=False):
        draw_road_grid(ax, n_lanes, n_cells, panel.cells, panel.traffic, panel.title)
    axes[-1, 0].set_xlabel("cell along the road (driving direction →)")
    fig.tight_layout()
    return save_figure(fig, path)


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
