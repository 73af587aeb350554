"""The driving grid MDP: a multi-lane road cut into car-length cells.

Geometry (road frame of :mod:`bcirl.driving.road`; ``docs/ARCHITECTURE.md``).
Cells are ``l x b`` (``l`` the ego car's length along the road, ``b`` the lane
width; by default :data:`~bcirl.driving.road.VEHICLE_LENGTH_M` and
:data:`~bcirl.driving.road.LANE_WIDTH_M` on :data:`~bcirl.driving.road.N_LANES`
lanes). A cell is ``(lane, x_cell)`` with ``lane = 0`` the rightmost lane
(SUMO's convention, ``y`` grows to the left) and ``x_cell = 0..n_cells - 1``
along the driving direction; the state index is ``s = lane * n_cells +
x_cell``. The last column ``x_cell = n_cells - 1`` is the goal (the end of the
course): it is absorbing and has zero features.

Actions: the six of :data:`bcirl.driving.road.ACTIONS` (their displacements
``ACTION_DX`` [cells] and ``ACTION_DLANE`` are tabled there). An action
succeeds with probability :data:`SUCCESS_PROB`; otherwise the agent stays put.
A move off the road (``lane + dlane`` outside ``0..n_lanes - 1``) stays put
with probability 1, and so does every action in the goal column.

Time. The MDP of a demonstration is finite-horizon and time-indexed: the
decision ``t`` happens at time ``t0 + t * dt_s`` and its features use where
the other vehicles really were at that time, given as an occupancy grid
``occupancy[b, t, lane, x_cell]`` (a vehicle occupies the cell of its
reference point). Each demonstration therefore has its own features; states,
actions, transitions and feature definitions are shared.

Relative positions. For a cell ``(lane, x)`` and another vehicle in cell
``(lane_v, x_v)`` at the same time, ``dlane = lane_v - lane`` and ``dx = x_v -
x`` (positive: the vehicle is ahead).

Features: :mod:`bcirl.driving.features`.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass

import numpy as np

from bcirl.driving.road import (
    ACTION_DLANE,
    ACTION_DX,
    LANE_WIDTH_M,
    N_LANES,
    VEHICLE_LENGTH_M,
)
from bcirl.mdp import Transitions
from bcirl.softvi import policy, sample_trajectory

log = logging.getLogger(__name__)

#: probability that an action reaches its target cell (else the agent stays)
SUCCESS_PROB = 0.95


@dataclass(frozen=True)
class DrivingGrid:
    """Geometry and decision interval of the driving grid.

    Attributes:
        n_cells: columns along the road, the goal column included.
        cell_length_m: ``l``, the ego car's length [m].
        lane_width_m: ``b`` [m] (for drawing; lanes are indexed).
        dt_s: decision interval [s] (one MDP step).
        x0_m: road ``x`` of the start of column 0 [m].
        n_lanes: number of lanes.
    """

    n_cells: int
    cell_length_m: float = VEHICLE_LENGTH_M
    lane_width_m: float = LANE_WIDTH_M
    dt_s: float = 0.2
    x0_m: float = 0.0
    n_lanes: int = N_LANES

    def __post_init__(self) -> None:
        if self.n_cells < 2:
            raise ValueError(f"the grid needs at least 2 columns, got {self.n_cells}")
        if self.n_lanes < 1:
            raise ValueError("the grid needs at least one lane")
        for name in ("cell_length_m", "lane_width_m", "dt_s"):
            value = float(getattr(self, name))
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value}")
        if not np.isfinite(self.x0_m):
            raise ValueError("x0_m must be finite")

    @property
    def n_states(self) -> int:
        return self.n_lanes * self.n_cells

    @property
    def goal_column(self) -> int:
        return self.n_cells - 1

    def state(self, lane: np.ndarray, x_cell: np.ndarray) -> np.ndarray:
        """State index of cells ``(lane, x_cell)``."""
        return np.asarray(lane, dtype=np.int64) * self.n_cells + np.asarray(
            x_cell, dtype=np.int64
        )

    def column_of(self, x_m: np.ndarray) -> np.ndarray:
        """Column (unclipped) containing road positions ``x_m``."""
        return np.floor(
            (np.asarray(x_m, dtype=np.float64) - self.x0_m) / self.cell_length_m
        ).astype(np.int64)

    def centre_x(self, x_cell: np.ndarray) -> np.ndarray:
        """Road ``x`` [m] of the centres of columns ``x_cell``."""
        return self.x0_m + (np.asarray(x_cell, dtype=np.float64) + 0.5) * (
            self.cell_length_m
        )

    def to_dict(self) -> dict:
        """Plain-JSON form (see :meth:`from_dict`)."""
        return {
            k: (int(v) if isinstance(v, int | np.integer) else float(v))
            for k, v in asdict(self).items()
        }

    @classmethod
    def from_dict(cls, data: dict) -> DrivingGrid:
        """Inverse of :meth:`to_dict`."""
        return cls(
            n_cells=int(data["n_cells"]),
            cell_length_m=float(data["cell_length_m"]),
            lane_width_m=float(data["lane_width_m"]),
            dt_s=float(data["dt_s"]),
            x0_m=float(data["x0_m"]),
            n_lanes=int(data["n_lanes"]),
        )


def cell_to_lane_x(
    grid: DrivingGrid, state: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``(lane, x_cell)`` of state indices (arrays of the same shape)."""
    state = np.asarray(state, dtype=np.int64)
    return state // grid.n_cells, state % grid.n_cells


def intended_successors(grid: DrivingGrid) -> np.ndarray:
    """``[n_states, n_actions]`` the cell each action aims at (itself if blocked)."""
    lane, x = cell_to_lane_x(grid, np.arange(grid.n_states))
    lane2 = lane[:, None] + ACTION_DLANE[None, :]
    x2 = x[:, None] + ACTION_DX[None, :]
    ok = (lane2 >= 0) & (lane2 < grid.n_lanes) & (x[:, None] < grid.goal_column)
    stay = np.arange(grid.n_states)[:, None]
    return np.where(ok, lane2 * grid.n_cells + np.minimum(x2, grid.goal_column), stay)


def driving_transitions(grid: DrivingGrid) -> Transitions:
    """The shared transition model: success :data:`SUCCESS_PROB`, else stay put."""
    target = intended_successors(grid)
    stay = np.broadcast_to(np.arange(grid.n_states)[:, None], target.shape)
    moves = target != stay
    successors = np.stack([target, stay], axis=2).astype(np.int32)
    log_prob = np.empty(successors.shape)
    log_prob[..., 0] = np.where(moves, np.log(SUCCESS_PROB), 0.0)
    log_prob[..., 1] = np.where(moves, np.log1p(-SUCCESS_PROB), -np.inf)
    return Transitions(successors, log_prob)


def rollout(gridded, b: int, theta: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """State sequence of a cluster's policy in demonstration ``b``'s traffic.

    The soft-optimal (MaxEnt) policy of ``theta`` in MDP ``b`` is sampled from
    ``b``'s start state for ``b``'s horizon.

    Args:
        gridded: a :class:`bcirl.driving.gridding.GriddedDataset` (anything with a
            ``batch``).
        b: the demonstration whose MDP (traffic, start, horizon) is used.
        theta: ``[n_features]`` reward weights of the cluster.
        rng: the source of randomness.

    Returns:
        int64 ``[H_b + 1]`` states (see :func:`cell_to_lane_x`).
    """
    batch = gridded.batch
    if not 0 <= b < batch.n_mdps:
        raise ValueError(f"demonstration index {b} outside 0..{batch.n_mdps - 1}")
    pi = policy(batch, b, np.asarray(theta, dtype=np.float64))  # [H_b, S, A]
    states, _ = sample_trajectory(rng, batch.transitions, pi, int(batch.start_state[b]))
    return states
