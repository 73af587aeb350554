"""What the road figure draws: demonstrations and learned behaviours on the grid.

As in the paper's figure 2: one demonstration per style (per cluster without
styles), then for each cluster (and the MaxEnt baseline) a rollout of its
soft-optimal policy in the traffic of the first demonstration seated in it.
:func:`road_figure` computes it at fit time, from the gridded dataset (the
rollouts need its MDPs); the run folder saves it (``fit.npz``) and
:func:`analysis.figures.plot_road_figure` draws it, so that a report never
re-grids (docs/ARCHITECTURE.md, "Run folder").

Axis conventions: a path is int ``[T + 1, 2]`` of ``(lane, x cell)`` per
step; traffic is bool ``[T', n_lanes, n_cells]``, the cells the other
vehicles occupy per step (lane 0 the rightmost).

Both driving MDPs draw on the road's cells: the kinematic MDP's gridded data
(:class:`bcirl.driving.kinematic_gridding.KinematicDataset`) give their paths
in absolute columns and roll a cluster out window by window
(``rollout_cells``), each window restarting at the observed state.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from analysis.outcome import FitOutcome
from bcirl.driving.grid import cell_to_lane_x, rollout


@dataclass(frozen=True)
class RoadPanel:
    """One path on the road grid.

    Attributes:
        title: the panel's title.
        cells: int ``[T + 1, 2]`` (lane, x cell) of the agent per step.
        traffic: bool ``[T', n_lanes, n_cells]`` other vehicles per step, or
            ``None``.
    """

    title: str
    cells: np.ndarray
    traffic: np.ndarray | None


@dataclass(frozen=True)
class RoadFigure:
    """The panels of the road figure and the grid they sit on.

    Attributes:
        n_lanes: lanes of the road.
        n_cells: cells along the road.
        panels: the panels, top to bottom.
    """

    n_lanes: int
    n_cells: int
    panels: tuple[RoadPanel, ...]


def road_figure(outcome: FitOutcome, gridded: Any, seed: int) -> RoadFigure | None:
    """The road figure of a fit, from the gridded dataset it was fitted to.

    Args:
        outcome: the fit.
        gridded: its gridded dataset (``grid``, ``batch``, ``demos`` and,
            where known, ``occupancy`` ``[N, T, n_lanes, n_cells]``).
        seed: seed of the generator that draws the rollouts (one generator,
            clusters in order, then the baseline).

    Returns:
        The figure, or ``None`` when ``gridded`` has no driving grid.
    """
    grid = getattr(gridded, "grid", None)
    if grid is None:
        return None
    occupancy = getattr(gridded, "occupancy", None)
    windowed = hasattr(gridded, "rollout_cells")

    def cells(states: np.ndarray) -> np.ndarray:
        lane, x = cell_to_lane_x(grid, np.asarray(states, dtype=np.int64))
        return np.stack([np.asarray(lane), np.asarray(x)], axis=1).astype(np.int64)

    def traffic(b: int) -> np.ndarray | None:
        if windowed:
            return np.asarray(gridded.traffic(b))
        if occupancy is None:
            return None
        return np.asarray(occupancy[b, : int(gridded.batch.horizon[b]) + 1])

    def demo(b: int, what: str) -> RoadPanel:
        title = f"demonstration {outcome.episode_ids[b]} ({what})"
        if windowed:
            return RoadPanel(title, np.asarray(gridded.demo_cells(b)), traffic(b))
        states = demos.states[b, : demos.lengths[b] + 1]
        return RoadPanel(title, cells(states), traffic(b))

    def behaviour(b: int, theta: np.ndarray) -> np.ndarray:
        if windowed:
            return np.asarray(gridded.rollout_cells(b, theta, rng))
        return cells(np.asarray(rollout(gridded, b, theta, rng)))

    demos = gridded.demos
    labels = outcome.model.labels
    panels: list[RoadPanel] = []
    groups = sorted({s for s in outcome.styles if s is not None})
    for style in groups:
        panels.append(demo(outcome.styles.index(style), style))
    rng = np.random.default_rng(seed)
    for j in range(outcome.model.n_clusters):
        members = np.flatnonzero(labels == j)
        if members.size == 0:
            continue
        b = int(members[0])
        if not groups:
            panels.append(demo(b, f"cluster {j}"))
        panels.append(
            RoadPanel(
                f"learned behaviour of cluster {j} ({members.size} demos), "
                f"in the traffic of {outcome.episode_ids[b]}",
                behaviour(b, outcome.model.reward_weights[j]),
                traffic(b),
            )
        )
    if outcome.method != "maxent":
        panels.append(
            RoadPanel(
                f"single learned behaviour (MaxEnt IRL), in the traffic of "
                f"{outcome.episode_ids[0]}",
                behaviour(0, outcome.baseline.reward_weights[0]),
                traffic(0),
            )
        )
    n_cells = grid.course_columns if windowed else grid.n_cells
    return RoadFigure(int(grid.n_lanes), int(n_cells), tuple(panels))
