"""Features of the driving grid MDP: which cells and actions a reward can weigh.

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

import numpy as np

from bcirl.driving.grid import DrivingGrid, driving_transitions
from bcirl.driving.road import ACTION_DLANE, ACTION_DX, ACTIONS, N_ACTIONS
from bcirl.mdp import Features, MDPBatch

FEATURE_SETS: tuple[str, ...] = ("paper", "rich")
CONTEXTS: tuple[str, ...] = ("far", "vicinity", "overtaking")
#: headway bins of the ``rich`` ``gap:*`` features [cells, inclusive]
GAP_BINS: tuple[tuple[int, int], ...] = ((1, 2), (3, 5), (6, 11), (12, 24))
#: headway of a cell with no vehicle ahead of it on the grid [cells]
NO_VEHICLE_AHEAD = 2**30
_PAD_LANE = 2  # lane padding of the occupancy grid for window queries
_PAD_X = 8  # x padding [cells]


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
