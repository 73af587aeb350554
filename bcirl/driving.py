"""The driving grid MDP: a five-lane road cut into car-length cells.

Geometry (road frame). Cells are ``l x b`` (``l`` the ego car's length along
the road, ``b`` the lane width). A cell is ``(lane, x_cell)`` with ``lane = 0``
the rightmost lane (SUMO's convention, ``y`` grows to the left) and
``x_cell = 0..n_cells - 1`` along the driving direction; the state index is
``s = lane * n_cells + x_cell``. The last column ``x_cell = n_cells - 1`` is
the goal (the end of the course): it is absorbing and has zero features.

Actions (fixed once, used by the discrete task and by gridded trajectories)::

    index  name         dx [cells]  dlane
    0      forward      +1           0
    1      brake         0           0
    2      left         +1          +1
    3      right        +1          -1
    4      hard_left     0          +1
    5      hard_right    0          -1

An action succeeds with probability :data:`SUCCESS_PROB`; otherwise the agent
stays put. A move off the road (``lane + dlane`` outside ``0..n_lanes - 1``)
stays put with probability 1, and so does every action in the goal column.

Time. The MDP of a demonstration is finite-horizon and time-indexed: the
decision ``t`` happens at time ``t0 + t * dt_s`` and its features use where
the other vehicles really were at that time, given as an occupancy grid
``occupancy[b, t, lane, x_cell]`` (a vehicle occupies the cell of its
reference point). Each demonstration therefore has its own features; states,
actions, transitions and feature definitions are shared.

Relative positions. For a cell ``(lane, x)`` and another vehicle in cell
``(lane_v, x_v)`` at the same time, ``dlane = lane_v - lane`` and ``dx = x_v -
x`` (positive: the vehicle is ahead).

Feature sets (see :func:`driving_features`):

* ``paper`` (19 features): one indicator per (context, action) for the three
  contexts of the paper, plus the horizontal distance to the goal. The
  context of a cell, by precedence:

  - ``overtaking``: a vehicle in an adjacent lane (``|dlane| = 1``) with
    ``-2 <= dx <= 1``: the ego is beside it, one cell behind it, or at most two
    cells past it;
  - ``vicinity``: otherwise, a vehicle with ``|dlane| <= 1`` and
    ``1 <= dx <= 4`` (up to four cells ahead in its own or an adjacent lane),
    or in its own lane with ``-2 <= dx <= 0`` (in the cell or just behind);
  - ``far``: otherwise.

* ``rich`` (29 features): the 18 ``paper`` indicators, plus

  - ``lat:*`` (lateral actions that really change lane only): ``cut_in`` when
    the cell moved into has a vehicle one to three cells behind it in that lane
    (``dlane = 0``, ``-3 <= dx <= -1``) and is free; otherwise ``closer`` /
    ``farther`` when the move lowers / raises the proximity level below;
  - ``next:*``, the proximity level of the cell the action aims at:
    ``occupied`` (a vehicle in it), ``touching`` (a vehicle with
    ``|dlane| <= 1`` and ``|dx| <= 1``), ``near`` (``|dlane| <= 1`` and
    ``|dx| <= 3``); no feature when it is clear;
  - ``gap:*``, the headway the action aims at: the distance in cells from
    the aimed cell to the nearest vehicle ahead of it in its lane, in the
    bins ``1-2``, ``3-5``, ``6-11``, ``12-24`` (no feature beyond or without
    a vehicle ahead);
  - the distance to the goal.

The distance to the goal is ``(n_cells - 1 - x_cell) / (n_cells - 1)`` (1 at
the start of the course, 0 in the goal column); it is time-invariant and
stored once (a dense feature with batch and time axes of size 1).
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass

import numpy as np

from bcirl.mdp import Features, MDPBatch, Transitions
from bcirl.softvi import policy

log = logging.getLogger(__name__)

ACTIONS: tuple[str, ...] = (
    "forward",
    "brake",
    "left",
    "right",
    "hard_left",
    "hard_right",
)
#: cell displacement along the road of each action [cells]
ACTION_DX = np.array([1, 0, 1, 1, 0, 0], dtype=np.int64)
#: lane displacement of each action (+1 = one lane to the left)
ACTION_DLANE = np.array([0, 0, 1, -1, 1, -1], dtype=np.int64)
N_ACTIONS = len(ACTIONS)
#: probability that an action reaches its target cell (else the agent stays)
SUCCESS_PROB = 0.95
FEATURE_SETS: tuple[str, ...] = ("paper", "rich")
CONTEXTS: tuple[str, ...] = ("far", "vicinity", "overtaking")
#: headway bins of the ``rich`` ``gap:*`` features [cells, inclusive]
GAP_BINS: tuple[tuple[int, int], ...] = ((1, 2), (3, 5), (6, 11), (12, 24))
#: headway of a cell with no vehicle ahead of it on the grid [cells]
NO_VEHICLE_AHEAD = 2**30

_PAD_LANE = 2  # lane padding of the occupancy grid for window queries
_PAD_X = 8  # x padding [cells]


def action_of_displacement(dx: np.ndarray, dlane: np.ndarray) -> np.ndarray:
    """Index of the action with displacement ``(dx, dlane)``; -1 if none.

    Args:
        dx: cell displacements along the road.
        dlane: lane displacements.

    Returns:
        int64 action indices of the same shape.
    """
    dx = np.asarray(dx, dtype=np.int64)
    dlane = np.asarray(dlane, dtype=np.int64)
    table = np.full((2, 3), -1, dtype=np.int64)  # [dx, dlane + 1]
    table[ACTION_DX, ACTION_DLANE + 1] = np.arange(N_ACTIONS)
    ok = (dx >= 0) & (dx <= 1) & (np.abs(dlane) <= 1)
    out = np.full(dx.shape, -1, dtype=np.int64)
    out[ok] = table[dx[ok], dlane[ok] + 1]
    return out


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
    cell_length_m: float = 5.0
    lane_width_m: float = 3.2
    dt_s: float = 0.2
    x0_m: float = 0.0
    n_lanes: int = 5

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


def feature_names(feature_set: str) -> tuple[str, ...]:
    """Names of the features of ``feature_set`` (indicators first, then dense)."""
    _check_feature_set(feature_set)
    names = [f"{c}:{a}" for c in CONTEXTS for a in ACTIONS]
    if feature_set == "rich":
        names += ["lat:cut_in", "lat:closer", "lat:farther"]
        names += ["next:occupied", "next:touching", "next:near"]
        names += [f"gap:{lo}-{hi}" for lo, hi in GAP_BINS]
    return tuple(names + ["dist_to_goal"])


def _check_feature_set(feature_set: str) -> None:
    if feature_set not in FEATURE_SETS:
        choices = ", ".join(FEATURE_SETS)
        raise ValueError(f"unknown feature set {feature_set!r}; choose {choices}")


def _padded(occupancy: np.ndarray) -> np.ndarray:
    """Occupancy padded with empty lanes / columns for window queries."""
    n_b, n_t, n_l, n_x = occupancy.shape
    out = np.zeros((n_b, n_t, n_l + 2 * _PAD_LANE, n_x + 2 * _PAD_X), dtype=bool)
    out[:, :, _PAD_LANE : _PAD_LANE + n_l, _PAD_X : _PAD_X + n_x] = occupancy
    return out


def _any_vehicle(
    padded: np.ndarray,
    dlanes: tuple[int, ...],
    dx_lo: int,
    dx_hi: int,
    shape: tuple[int, int],
) -> np.ndarray:
    """``[B, T, L, X]``: is a vehicle at some ``(dlane, dx)`` of the window?"""
    n_l, n_x = shape
    out = np.zeros(padded.shape[:2] + shape, dtype=bool)
    for dl in dlanes:
        rows = padded[:, :, _PAD_LANE + dl : _PAD_LANE + dl + n_l]
        for dx in range(dx_lo, dx_hi + 1):
            out |= rows[:, :, :, _PAD_X + dx : _PAD_X + dx + n_x]
    return out


def _at_target(arr: np.ndarray, a: int) -> np.ndarray:
    """Value of ``arr[..., lane, x]`` at the cell action ``a`` aims at.

    Where the action cannot move (off the road, goal column) the cell's own
    value is used.
    """
    n_l, n_x = arr.shape[-2:]
    dl, dx = int(ACTION_DLANE[a]), int(ACTION_DX[a])
    lo, hi, goal = max(0, -dl), n_l - max(0, dl), n_x - 1
    out = arr.copy()
    out[..., lo:hi, :goal] = arr[..., lo + dl : hi + dl, dx : goal + dx]
    return out


def _moves(n_lanes: int, n_cells: int, a: int) -> np.ndarray:
    """bool ``[n_lanes, n_cells]``: does action ``a`` aim at another cell?"""
    dl, dx = int(ACTION_DLANE[a]), int(ACTION_DX[a])
    out = np.zeros((n_lanes, n_cells), dtype=bool)
    if dl or dx:
        out[max(0, -dl) : n_lanes - max(0, dl), : n_cells - 1] = True
    return out


def headway_cells(occupancy: np.ndarray) -> np.ndarray:
    """Distance [cells] from each cell to the nearest vehicle ahead in its lane.

    Args:
        occupancy: bool ``[B, T, n_lanes, n_cells]``.

    Returns:
        int32 ``[B, T, n_lanes, n_cells]``; :data:`NO_VEHICLE_AHEAD` where no
        vehicle is ahead on the grid.
    """
    n_x = occupancy.shape[-1]
    x = np.arange(n_x, dtype=np.int64)
    far = np.int64(NO_VEHICLE_AHEAD) + n_x
    pos = np.where(occupancy, x, far)
    # nearest occupied column strictly ahead: reverse running minimum, shifted
    nearest = np.minimum.accumulate(pos[..., ::-1], axis=-1)[..., ::-1]
    ahead = np.full(occupancy.shape, far, dtype=np.int64)
    ahead[..., :-1] = nearest[..., 1:]
    return np.minimum(ahead - x, NO_VEHICLE_AHEAD).astype(np.int32)


def _gap_bins(occupancy: np.ndarray, first_index: int) -> np.ndarray:
    """int8 ``gap:*`` feature index of every cell (``-1`` beyond the bins)."""
    gap = headway_cells(occupancy)
    out = np.full(gap.shape, -1, dtype=np.int8)
    for k, (lo, hi) in enumerate(GAP_BINS):
        out[(gap >= lo) & (gap <= hi)] = first_index + k
    return out


def cell_contexts(occupancy: np.ndarray) -> np.ndarray:
    """Paper context of every cell: 0 far, 1 vicinity, 2 overtaking.

    Args:
        occupancy: bool ``[B, T, n_lanes, n_cells]``.

    Returns:
        int8 ``[B, T, n_lanes, n_cells]`` (definitions in the module docstring).
    """
    shape = occupancy.shape[2:]
    padded = _padded(occupancy)
    overtaking = _any_vehicle(padded, (-1, 1), -2, 1, shape)
    vicinity = _any_vehicle(padded, (-1, 0, 1), 1, 4, shape)
    vicinity |= _any_vehicle(padded, (0,), -2, 0, shape)
    ctx = vicinity.astype(np.int8)
    ctx[overtaking] = 2
    return ctx


def proximity_levels(occupancy: np.ndarray) -> np.ndarray:
    """Proximity level of every cell: 0 occupied, 1 touching, 2 near, 3 clear.

    Args:
        occupancy: bool ``[B, T, n_lanes, n_cells]``.

    Returns:
        int8 ``[B, T, n_lanes, n_cells]`` (definitions in the module docstring).
    """
    shape = occupancy.shape[2:]
    padded = _padded(occupancy)
    level = np.full(occupancy.shape, 3, dtype=np.int8)
    level[_any_vehicle(padded, (-1, 0, 1), -3, 3, shape)] = 2
    level[_any_vehicle(padded, (-1, 0, 1), -1, 1, shape)] = 1
    level[occupancy] = 0
    return level


def driving_features(
    grid: DrivingGrid, occupancy: np.ndarray, feature_set: str = "paper"
) -> Features:
    """Time-indexed features of every MDP of a batch from its traffic.

    Args:
        grid: the geometry.
        occupancy: bool ``[B, T, n_lanes, n_cells]``, the other vehicles at
            decision ``t`` of MDP ``b``; ``T`` must cover the longest horizon.
        feature_set: ``"paper"`` or ``"rich"`` (module docstring).

    Returns:
        :class:`bcirl.mdp.Features` with int8 indicators ``[B, T, S, A, G]``
        (``G`` = 1 for ``paper``, 4 for ``rich``) and one dense feature
        ``[1, 1, S, A, 1]``.

    Raises:
        ValueError: unknown feature set or an occupancy grid of the wrong shape.
    """
    _check_feature_set(feature_set)
    occupancy = np.asarray(occupancy, dtype=bool)
    if occupancy.ndim != 4 or occupancy.shape[2:] != (grid.n_lanes, grid.n_cells):
        raise ValueError(
            f"occupancy must be [B, T, {grid.n_lanes}, {grid.n_cells}], "
            f"got {occupancy.shape}"
        )
    n_b, n_t = occupancy.shape[:2]
    n_l, n_x, n_a = grid.n_lanes, grid.n_cells, N_ACTIONS
    n_groups = 1 if feature_set == "paper" else 4
    # built as [G, A, B, T, L, X] (contiguous writes), transposed once at the end
    by_group = np.empty((n_groups, n_a, n_b, n_t, n_l, n_x), dtype=np.int8)
    ctx = cell_contexts(occupancy) * np.int8(n_a)
    for a in range(n_a):
        np.add(ctx, np.int8(a), out=by_group[0, a])
    if feature_set == "rich":
        base = len(CONTEXTS) * n_a
        level = proximity_levels(occupancy)
        behind = _any_vehicle(_padded(occupancy), (0,), -3, -1, (n_l, n_x))
        gap_bin = _gap_bins(occupancy, base + 6)
        for a in range(n_a):
            by_group[3, a] = _at_target(gap_bin, a)
            level_next = _at_target(level, a)
            by_group[2, a] = np.where(level_next < 3, base + 3 + level_next, -1)
            lat = by_group[1, a]
            lat[...] = -1
            if ACTION_DLANE[a] != 0:
                moved = _moves(n_l, n_x, a)
                lat[(level_next > level) & moved] = base + 2
                lat[(level_next < level) & moved] = base + 1
                lat[_at_target(behind, a) & (level_next > 0) & moved] = base
    by_group[..., grid.goal_column] = -1
    ind = np.ascontiguousarray(by_group.transpose(2, 3, 4, 5, 1, 0))
    del by_group
    indicator = ind.reshape(n_b, n_t, grid.n_states, n_a, n_groups)
    n_s = grid.n_states
    x = np.arange(n_s) % grid.n_cells
    dist = (grid.goal_column - x) / grid.goal_column
    dense = np.broadcast_to(dist[:, None], (n_s, n_a))[None, None, :, :, None]
    names = feature_names(feature_set)
    return Features(indicator, dense, len(names) - 1, names)


def driving_batch(
    grid: DrivingGrid,
    occupancy: np.ndarray,
    start_state: np.ndarray,
    horizon: np.ndarray,
    feature_set: str = "paper",
) -> MDPBatch:
    """The batch of per-demonstration driving MDPs.

    Args:
        grid: the geometry.
        occupancy: bool ``[B, T, n_lanes, n_cells]`` traffic, ``T >= max(horizon)``.
        start_state: ``[B]`` start cell of each demonstration.
        horizon: ``[B]`` number of decisions of each demonstration.
        feature_set: ``"paper"`` or ``"rich"``.

    Returns:
        The :class:`bcirl.mdp.MDPBatch` (undiscounted).
    """
    features = driving_features(grid, occupancy, feature_set)
    return MDPBatch(driving_transitions(grid), features, start_state, horizon)


def sample_path(
    batch: MDPBatch, b: int, pi: np.ndarray, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Sample a state-action path of policy ``pi[t, s, a]`` in MDP ``b``.

    Returns:
        ``(states[H + 1], actions[H])``.
    """
    horizon = int(batch.horizon[b])
    succ, prob = batch.transitions.successors, batch.transitions.prob
    states = np.empty(horizon + 1, dtype=np.int64)
    actions = np.empty(horizon, dtype=np.int64)
    s = int(batch.start_state[b])
    states[0] = s
    u = rng.random((horizon, 2))
    for t in range(horizon):
        cdf = np.cumsum(pi[t, s])
        a = min(
            int(np.searchsorted(cdf, u[t, 0] * cdf[-1], side="right")),
            batch.n_actions - 1,
        )
        k = int(np.searchsorted(np.cumsum(prob[s, a]), u[t, 1], side="right"))
        k = min(k, succ.shape[2] - 1)
        while not prob[s, a, k] > 0:  # padding entries: fall back to a real one
            k -= 1
        s = int(succ[s, a, k])
        actions[t] = a
        states[t + 1] = s
    return states, actions


def rollout(gridded, b: int, theta: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """State sequence of a cluster's policy in demonstration ``b``'s traffic.

    The soft-optimal (MaxEnt) policy of ``theta`` in MDP ``b`` is sampled from
    ``b``'s start state for ``b``'s horizon.

    Args:
        gridded: a :class:`bcirl.gridding.GriddedDataset` (anything with a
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
    pi = policy(batch, b, np.asarray(theta, dtype=np.float64))
    states, _ = sample_path(batch, b, pi, rng)
    return states
