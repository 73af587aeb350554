"""The gridworld experiment's figures: per-iteration means, one panel per setting.

``feature_error.png`` is the paper's Fig. 1 (mean squared feature-expectation
error against iteration, log scale); ``n_clusters.png`` the mean number of
clusters holding at least 10% of the demonstrations against iteration, with
the number of planted rewards marked. Both average the per-iteration table of
:func:`analysis.experiments.gridworld.trials.run_trials` over trials (x axis:
the 1-based iteration). ``true_k_share.png`` shows the spread the mean hides:
the share of trials whose estimate (``main_clusters``) has the true K,
against iteration and against wall seconds (:func:`true_k_share`). PNG
files (Agg backend), each written atomically
(:func:`analysis.figures.save_figure`). Iterations and cluster counts are
whole numbers, and so are their axes' ticks.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from analysis.figures import save_figure  # noqa: E402

#: (column of the per-iteration table, y label, file stem) of each figure
FIGURES: tuple[tuple[str, str, str], ...] = (
    ("feature_error", "mean squared feature-expectation error", "feature_error"),
    ("main_clusters", "clusters holding >= 10% of demos", "n_clusters"),
)


def iteration_figure(
    iters: pd.DataFrame, value: str, ylabel: str, true_k: int
) -> Figure:
    """One of :data:`FIGURES`: the trial mean of ``value`` per iteration.

    Args:
        iters: the per-iteration table (``setting``, ``method``,
            ``iteration`` and ``value``).
        value: the plotted column.
        ylabel: its axis label.
        true_k: the number of planted rewards (a dashed line on the cluster
            counts).

    Returns:
        The open figure: one panel per setting, one line per method, integer
        ticks on the iteration axis (and on the cluster-count axis).
    """
    settings = list(dict.fromkeys(iters["setting"]))
    fig, axes = plt.subplots(
        1, len(settings), figsize=(5 * len(settings), 3.6), squeeze=False
    )
    for ax, setting in zip(axes[0], settings, strict=True):
        sub = iters[iters["setting"] == setting]
        for method, grp in sub.groupby("method", sort=False):
            mean = grp.groupby("iteration")[value].mean()
            ax.plot(mean.index, mean.to_numpy(), label=method)
        if value == "main_clusters":
            ax.axhline(true_k, color="grey", lw=0.8, ls="--", label="true")
            ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        else:
            ax.set_yscale("log")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_title(f"setting: {setting}")
        ax.set_xlabel("iteration")
        ax.set_ylabel(ylabel)
        ax.legend()
    fig.tight_layout()
    return fig


def true_k_share(
    group: pd.DataFrame, true_k: int, axis: str
) -> tuple[np.ndarray, np.ndarray]:
    """The share of trials whose estimate has ``true_k`` main clusters.

    Args:
        group: the per-iteration rows of one (setting, method): ``trial``,
            ``iteration``, ``main_clusters`` and ``seconds``.
        true_k: the number of planted rewards.
        axis: ``"iteration"``: the share after each iteration (a trial that
            stopped earlier keeps its last estimate); ``"seconds"``: after
            each moment at which some trial finished an iteration (before
            its first iteration a trial has no estimate, which is not K).

    Returns:
        ``(x, share)``, both ``[n_points]``, ``x`` increasing.
    """
    wide = group.pivot(index="trial", columns="iteration", values="main_clusters")
    if axis == "iteration":
        hit = wide.ffill(axis=1).to_numpy() == true_k
        return wide.columns.to_numpy(dtype=float), hit.mean(axis=0)
    if axis != "seconds":
        raise ValueError(f"axis must be 'iteration' or 'seconds', got {axis!r}")
    ends = group.pivot(index="trial", columns="iteration", values="seconds")
    ends = ends.cumsum(axis=1).to_numpy()
    hits = wide.to_numpy() == true_k
    x = np.unique(ends[np.isfinite(ends)])
    share = np.empty(x.shape[0])
    for j, t in enumerate(x):
        done = np.where(np.isfinite(ends), ends <= t, False)
        last = done.shape[1] - 1 - np.argmax(done[:, ::-1], axis=1)
        started = done.any(axis=1)
        share[j] = np.mean(started & hits[np.arange(hits.shape[0]), last])
    return x, share


def share_figure(iters: pd.DataFrame, true_k: int) -> Figure:
    """:func:`true_k_share` against iteration (top) and seconds (bottom).

    One column per setting, one line per method.
    """
    settings = list(dict.fromkeys(iters["setting"]))
    fig, axes = plt.subplots(
        2, len(settings), figsize=(5 * len(settings), 6.4), squeeze=False
    )
    for col, setting in enumerate(settings):
        sub = iters[iters["setting"] == setting]
        for row, axis in enumerate(("iteration", "seconds")):
            ax = axes[row][col]
            for method, grp in sub.groupby("method", sort=False):
                x, share = true_k_share(grp, true_k, axis)
                ax.step(x, share, where="post", label=method)
            ax.set_ylim(-0.02, 1.02)
            ax.set_title(f"setting: {setting}")
            ax.set_xlabel("iteration" if axis == "iteration" else "wall seconds")
            ax.set_ylabel(f"share of trials at K = {true_k}")
            if axis == "iteration":
                ax.xaxis.set_major_locator(MaxNLocator(integer=True))
            ax.legend()
    fig.tight_layout()
    return fig


def plot_iterations(iters: pd.DataFrame, folder: Path, true_k: int) -> list[str]:
    """Draw :data:`FIGURES` into ``folder`` (:func:`iteration_figure`).

    Args:
        iters: the per-iteration table (``setting``, ``method``,
            ``iteration`` and the plotted columns).
        folder: an existing folder for the PNG files.
        true_k: the number of planted rewards.

    Returns:
        The file names written, in :data:`FIGURES` order, then
        ``true_k_share.png`` (:func:`share_figure`).
    """
    names = []
    for value, ylabel, fname in FIGURES:
        fig = iteration_figure(iters, value, ylabel, true_k)
        save_figure(fig, folder / f"{fname}.png")
        names.append(f"{fname}.png")
    save_figure(share_figure(iters, true_k), folder / "true_k_share.png")
    names.append("true_k_share.png")
    return names
