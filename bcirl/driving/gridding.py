"""Gridding of continuous driving trajectories into a batch of driving MDPs.

Input: a dataset (:class:`bcirl.driving.dataset.Dataset`, or anything with the
DataFrames ``trajectories`` and ``episodes`` of :mod:`bcirl.driving.schema`;
``docs/ARCHITECTURE.md``). Only episodes with ``status == "ok"`` are used, one
demonstration per episode (its ``is_ego`` vehicle). Axes: the batch axis ``b``
is the demonstration, ``t`` the decision; cells are ``(lane, column)`` of
:mod:`bcirl.driving.grid`.

Procedure (:func:`grid_dataset`):

1. **Decision interval.** Every episode is resampled at ``t0 + k * dt_s``
   (``t0`` its first ego sample). By default ``dt_s = l / v_max`` (rounded to
   a microsecond), ``v_max`` the largest ego speed between two samples, so
   that the ego advances at most one cell per step. Positions are linearly
   interpolated; lanes are those of the nearest sample in time. The
   other vehicles are resampled at the same times, only within the span in
   which they were recorded.
2. **Geometry.** Cells are ``l x b`` with ``l`` the median ego length
   (:data:`~bcirl.driving.road.VEHICLE_LENGTH_M` if unknown) and ``b`` the lane
   width (default :data:`~bcirl.driving.road.LANE_WIDTH_M`). Column 0 starts
   half a cell behind the rearmost ego position; the goal column is the one
   holding the foremost ego position. A given ``grid`` (e.g. the one a model
   was fitted on) is used as is; positions outside it are clipped to its
   first / goal column.
3. **Cells and actions.** Each resampled ego position maps to a cell ``(lane,
   column)``; each step to the action of :mod:`bcirl.driving.road` whose
   target cell is the next cell. A step is *exact* when its displacement is
   one of the six actions' (``dx`` in {0, 1}, ``|dlane| <= 1``). **Rule for
   the others:** the gridded path takes the action whose displacement is the
   real one clipped to ``dx`` in [0, 1] and ``dlane`` in [-1, 1], and
   continues from the cell that action reaches; later steps are measured from
   that cell, so the path catches up with the real one. Every step whose
   start or end cell differs from the real one is counted as inexact. A
   demonstration ends when its path first enters the goal column (or at its
   last sample).
4. **Traffic.** The features of step ``t`` use the cells of the other
   vehicles at that step's time
   (:func:`bcirl.driving.features.driving_features`).

Bad input raises ``ValueError`` with a one-line message: no demonstrations,
demonstrations shorter than 2 steps, NaN positions, lanes outside the road,
missing columns.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from bcirl.driving.features import driving_batch, feature_names
from bcirl.driving.grid import DrivingGrid
from bcirl.driving.road import (
    ACTION_DLANE,
    ACTION_DX,
    LANE_WIDTH_M,
    N_LANES,
    VEHICLE_LENGTH_M,
    action_of_displacement,
)
from bcirl.mdp import Demonstrations, MDPBatch

log = logging.getLogger(__name__)

__all__ = ["GriddedDataset", "grid_dataset", "grid_path"]

REQUIRED_TRAJECTORY_COLUMNS = ("episode_id", "t", "vehicle_id", "is_ego", "x", "lane")
REQUIRED_EPISODE_COLUMNS = ("episode_id", "status")
_TIME_TOL = 1e-9  # [s] tolerance of the resampling times


@dataclass(frozen=True)
class GriddedDataset:
    """Demonstrations gridded into a batch of per-demonstration MDPs.

    Attributes:
        batch: one driving MDP per demonstration.
        demos: the state-action sequences.
        episode_ids: ``[n_demos]`` the dataset's episode of each demonstration.
        styles: ``[n_demos]`` ground-truth style, ``None`` where unknown.
        grid: geometry and decision interval (reuse it to grid new data the
            same way).
        feature_set: ``"paper"`` or ``"rich"``.
        feature_names: one name per feature.
        exact_step_share: share of steps that map exactly to an action.
        n_inexact_steps: steps that followed the rule for the others.
        n_steps: all steps.
        occupancy: bool ``[n_demos, T, n_lanes, n_cells]``, the other vehicles
            at each step (for drawing).
    """

    batch: MDPBatch
    demos: Demonstrations
    episode_ids: tuple[str, ...]
    styles: tuple[str | None, ...]
    grid: DrivingGrid
    feature_set: str
    feature_names: tuple[str, ...]
    exact_step_share: float
    n_inexact_steps: int
    n_steps: int = 0
    occupancy: np.ndarray | None = None

    @property
    def n_demos(self) -> int:
        return self.demos.n_demos


def grid_path(
    lane: np.ndarray, column: np.ndarray, goal_column: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Grid one real cell sequence into a feasible path (module docstring, 3.).

    Args:
        lane: ``[n]`` real lanes.
        column: ``[n]`` real columns (already inside ``0..goal_column``).
        goal_column: the absorbing last column.

    Returns:
        ``(path_lane[T + 1], path_column[T + 1], actions[T], exact[T])``; the
        path stops at its first entry into the goal column.
    """
    lane = np.asarray(lane, dtype=np.int64)
    column = np.asarray(column, dtype=np.int64)
    d_col, d_lane = np.diff(column), np.diff(lane)
    actions = action_of_displacement(d_col, d_lane)
    if np.all(actions >= 0):
        p_lane, p_col, exact = lane, column, np.ones(actions.shape, dtype=bool)
    else:
        n = lane.shape[0]
        p_lane = np.empty(n, dtype=np.int64)
        p_col = np.empty(n, dtype=np.int64)
        p_lane[0], p_col[0] = lane[0], column[0]
        actions = np.empty(n - 1, dtype=np.int64)
        for k in range(n - 1):
            dx = min(max(column[k + 1] - p_col[k], 0), 1)
            dl = min(max(lane[k + 1] - p_lane[k], -1), 1)
            a = int(action_of_displacement(np.array(dx), np.array(dl)))
            actions[k] = a
            p_col[k + 1] = p_col[k] + ACTION_DX[a]
            p_lane[k + 1] = p_lane[k] + ACTION_DLANE[a]
        on_track = (p_col == column) & (p_lane == lane)
        exact = on_track[:-1] & on_track[1:]
    at_goal = np.flatnonzero(p_col >= goal_column)
    if at_goal.size:
        end = int(at_goal[0])
        p_lane, p_col = p_lane[: end + 1], p_col[: end + 1]
        actions, exact = actions[:end], exact[:end]
    return p_lane, p_col, actions, exact


def road_from_data(dataset: Any, lanes_seen: int) -> tuple[int, float]:
    """``(n_lanes, lane_width_m)`` of a dataset's road.

    The manifest's ``scenario`` (``n_lanes``, ``lane_width_m``) or its import
    ``frame`` (``lane_width_m``) where recorded. Otherwise, for imported data
    (a ``scenario`` with a ``source``) ``lanes_seen``, the highest lane index
    in the data plus one, and for data of the toolkit's own scenario its
    :data:`~bcirl.driving.road.N_LANES` lanes (or the lanes seen, if more);
    the width :data:`~bcirl.driving.road.LANE_WIDTH_M`. A recorded number of
    lanes is kept, so that the gridding refuses data on lanes beyond it.
    """
    manifest = getattr(dataset, "manifest", None) or {}
    scenario = manifest.get("scenario") or {}
    frame = scenario.get("frame") or {}
    n_lanes = scenario.get("n_lanes")
    width = scenario.get("lane_width_m", frame.get("lane_width_m"))
    width = float(width) if width is not None else LANE_WIDTH_M
    if n_lanes is not None:
        return int(n_lanes), width
    if scenario.get("source"):
        return lanes_seen, width
    return max(N_LANES, lanes_seen), width


def check_same_road(
    dataset: Any, rows: pd.DataFrame, n_lanes: int, width_m: float
) -> None:
    """Refuse a dataset whose road is not a fitted run's.

    A run's grid fixes the road its rewards were learned on: the lanes and
    the lane width. The dataset's (:func:`road_from_data`) must be the same.

    Args:
        dataset: the dataset to grid with the run's grid.
        rows: its trajectory rows (:func:`ok_demonstrations`), for the
            lanes seen where the dataset records none.
        n_lanes, width_m: the run's road.

    Raises:
        ValueError: another number of lanes or lane width (one line).
    """
    lanes = rows["lane"].to_numpy()
    lanes_seen = int(lanes.max()) + 1 if lanes.size else 1
    own_lanes, own_width = road_from_data(dataset, lanes_seen)
    if own_lanes != n_lanes or not np.isclose(own_width, width_m, rtol=0, atol=1e-6):
        raise ValueError(
            f"the dataset's road ({own_lanes} lanes of {own_width:g} m) is not "
            f"the fitted run's ({n_lanes} lanes of {width_m:g} m)"
        )


def ok_demonstrations(dataset: Any) -> tuple[pd.DataFrame, list[str], pd.DataFrame]:
    """The dataset's ok episodes with an ego, checked (both MDPs grid these).

    Returns:
        ``(ok episodes, their ids in order, their trajectory rows)``.

    Raises:
        ValueError: no rows or no ok episode with an ego, missing columns,
            NaN times, positions or lanes, non-finite positions.
    """
    trajectories, episodes = dataset.trajectories, dataset.episodes
    if isinstance(trajectories, pd.DataFrame) and trajectories.empty:
        raise ValueError("no demonstrations: the dataset has no trajectory rows")
    _check_tables(trajectories, episodes)
    ok = episodes[episodes["status"].astype(str) == "ok"]
    ok_ids = [str(e) for e in ok["episode_id"]]
    rows = trajectories[trajectories["episode_id"].astype(str).isin(set(ok_ids))]
    ego_ids = set(rows.loc[rows["is_ego"].astype(bool), "episode_id"].astype(str))
    ok_ids = [e for e in ok_ids if e in ego_ids]
    if not ok_ids:
        raise ValueError("no demonstrations: the dataset has no ok episode with an ego")
    for col in ("t", "x", "lane"):
        bad = rows[col].isna().to_numpy()
        if bad.any():
            eid = rows["episode_id"].to_numpy()[np.flatnonzero(bad)[0]]
            what = "positions" if col != "t" else "times"
            raise ValueError(f"NaN {what} ({col}) in episode {eid}")
    if not np.all(np.isfinite(rows["x"].to_numpy(dtype=np.float64))):
        raise ValueError("non-finite positions (x) in the trajectories")
    return ok, ok_ids, rows


def check_lanes(rows: pd.DataFrame, n_lanes: int) -> None:
    """Raise ``ValueError`` unless every lane is an index ``0 .. n_lanes - 1``."""
    lanes = rows["lane"].to_numpy()
    off = (lanes < 0) | (lanes >= n_lanes) | (lanes != np.round(lanes))
    if off.any():
        j = int(np.flatnonzero(off)[0])
        raise ValueError(
            f"lane {lanes[j]} outside the road (lanes 0..{n_lanes - 1}) in episode "
            f"{rows['episode_id'].to_numpy()[j]}"
        )


def ego_parts(rows: pd.DataFrame) -> dict[str, pd.DataFrame]:
    """Each episode's ego samples in time order, checked.

    Raises:
        ValueError: more than one ego in an episode, fewer than 2 samples,
            times that do not increase.
    """
    ego = rows[rows["is_ego"].astype(bool)].sort_values(
        ["episode_id", "t"], kind="stable"
    )
    out = {}
    for eid, part in ego.groupby(ego["episode_id"].astype(str), sort=False):
        if part["vehicle_id"].nunique() != 1:
            raise ValueError(f"episode {eid} has more than one ego vehicle")
        t = part["t"].to_numpy(dtype=np.float64)
        if t.shape[0] < 2 or t[-1] - t[0] <= 0:
            raise ValueError(f"episode {eid}: demonstration shorter than 2 steps")
        if np.any(np.diff(t) <= 0):
            raise ValueError(f"episode {eid}: ego times are not increasing")
        out[eid] = part
    return out


def _check_tables(trajectories: pd.DataFrame, episodes: pd.DataFrame) -> None:
    for name, table, cols in (
        ("trajectories", trajectories, REQUIRED_TRAJECTORY_COLUMNS),
        ("episodes", episodes, REQUIRED_EPISODE_COLUMNS),
    ):
        if not isinstance(table, pd.DataFrame):
            raise ValueError(f"{name} must be a pandas DataFrame")
        missing = [c for c in cols if c not in table.columns]
        if missing:
            raise ValueError(f"{name} lacks the column(s) {', '.join(missing)}")


def _resample_times(t: np.ndarray, dt_s: float) -> np.ndarray:
    n = int(np.floor((t[-1] - t[0]) / dt_s + _TIME_TOL)) + 1
    return t[0] + dt_s * np.arange(n)


def _sample(
    t: np.ndarray, x: np.ndarray, lane: np.ndarray, tau: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Positions (interpolated) and lanes (nearest sample) at times ``tau``."""
    x_tau = np.interp(tau, t, x)
    if t.shape[0] == 1:
        return x_tau, np.full(tau.shape, lane[0])
    idx = np.clip(np.searchsorted(t, tau), 1, t.shape[0] - 1)
    left = (tau - t[idx - 1]) < (t[idx] - tau)
    return x_tau, lane[np.where(left, idx - 1, idx)]


def grid_dataset(
    dataset: Any,
    feature_set: str = "paper",
    *,
    grid: DrivingGrid | None = None,
    n_lanes: int = N_LANES,
    cell_length_m: float | None = None,
    lane_width_m: float = LANE_WIDTH_M,
    dt_s: float | None = None,
) -> GriddedDataset:
    """Grid a dataset's ok episodes into driving MDPs (module docstring).

    Args:
        dataset: a :class:`bcirl.driving.dataset.Dataset` (or an object with the
            DataFrames ``trajectories`` and ``episodes``).
        feature_set: ``"paper"`` or ``"rich"`` (:mod:`bcirl.driving.features`).
        grid: reuse this geometry and decision interval (ignores the next
            four arguments).
        n_lanes: lanes of the road.
        cell_length_m: ``l`` [m]; default the median ego length.
        lane_width_m: ``b`` [m].
        dt_s: decision interval [s]; default ``l / v_max``.

    Returns:
        The :class:`GriddedDataset`.

    Raises:
        ValueError: bad input (one line naming the problem).
    """
    feature_names(feature_set)  # validates the name
    if grid is not None:
        n_lanes = grid.n_lanes
    ok, ok_ids, rows = ok_demonstrations(dataset)
    check_lanes(rows, n_lanes)
    if grid is not None:
        check_same_road(dataset, rows, grid.n_lanes, grid.lane_width_m)
    per_ep = {
        eid: (
            part["t"].to_numpy(dtype=np.float64),
            part["x"].to_numpy(dtype=np.float64),
            part["lane"].to_numpy().astype(np.int64),
        )
        for eid, part in ego_parts(rows).items()
    }
    ego = rows[rows["is_ego"].astype(bool)]
    ego_ids = set(per_ep)
    if grid is None:
        grid = _infer_grid(ego, per_ep, n_lanes, cell_length_m, lane_width_m, dt_s)
    demos_lane, demos_col, demos_act, n_exact, n_steps = [], [], [], 0, 0
    times = []
    for eid in ok_ids:
        t, x, lane = per_ep[eid]
        tau = _resample_times(t, grid.dt_s)
        if tau.shape[0] < 2:
            raise ValueError(f"episode {eid}: demonstration shorter than 2 steps")
        x_tau, lane_tau = _sample(t, x, lane, tau)
        col = np.clip(grid.column_of(x_tau), 0, grid.goal_column)
        p_lane, p_col, actions, exact = grid_path(lane_tau, col, grid.goal_column)
        if actions.shape[0] < 1:
            raise ValueError(f"episode {eid}: demonstration shorter than 2 steps")
        demos_lane.append(p_lane)
        demos_col.append(p_col)
        demos_act.append(actions)
        times.append(tau[: actions.shape[0]])
        n_exact += int(exact.sum())
        n_steps += int(exact.shape[0])
    horizon = np.array([a.shape[0] for a in demos_act], dtype=np.int64)
    occupancy = _occupancy(rows, ego_ids, ok_ids, times, grid, int(horizon.max()))
    state_seqs = [
        grid.state(la, co) for la, co in zip(demos_lane, demos_col, strict=True)
    ]
    demos = Demonstrations.from_lists(state_seqs, demos_act)
    batch = driving_batch(grid, occupancy, demos.states[:, 0], horizon, feature_set)
    styles = _styles(ok, ok_ids)
    share = n_exact / n_steps
    log.info(
        "gridded %d demonstrations, %d steps, %.1f%% exact",
        len(ok_ids),
        n_steps,
        100 * share,
    )
    return GriddedDataset(
        batch=batch,
        demos=demos,
        episode_ids=tuple(ok_ids),
        styles=styles,
        grid=grid,
        feature_set=feature_set,
        feature_names=batch.features.names,
        exact_step_share=float(share),
        n_inexact_steps=int(n_steps - n_exact),
        n_steps=int(n_steps),
        occupancy=occupancy,
    )


def _infer_grid(
    ego: pd.DataFrame,
    per_ep: dict,
    n_lanes: int,
    cell_length_m: float | None,
    lane_width_m: float,
    dt_s: float | None,
) -> DrivingGrid:
    """Geometry and decision interval from the ego trajectories (module doc, 1-2)."""
    if cell_length_m is None:
        lengths = (
            ego["length"].to_numpy(dtype=np.float64)
            if "length" in ego.columns
            else np.array([])
        )
        lengths = lengths[np.isfinite(lengths) & (lengths > 0)]
        cell_length_m = float(np.median(lengths)) if lengths.size else VEHICLE_LENGTH_M
    if dt_s is None:
        v_max = max(
            float(np.max(np.abs(np.diff(x)) / np.diff(t)))
            for t, x, _ in per_ep.values()
        )
        if not v_max > 0:
            raise ValueError("the ego vehicles never move; cannot choose a time step")
        dt_s = float(np.round(cell_length_m / v_max, 6))
        dt_s = max(dt_s, 1e-6)
    x_all = np.concatenate([x for _, x, _ in per_ep.values()])
    x0 = float(x_all.min()) - 0.5 * cell_length_m
    n_cells = int(np.floor((x_all.max() - x0) / cell_length_m)) + 1
    return DrivingGrid(
        n_cells=max(n_cells, 2),
        cell_length_m=cell_length_m,
        lane_width_m=lane_width_m,
        dt_s=dt_s,
        x0_m=x0,
        n_lanes=n_lanes,
    )


def _occupancy(
    rows: pd.DataFrame,
    ego_ids: set,
    ok_ids: list[str],
    times: list[np.ndarray],
    grid: DrivingGrid,
    n_t: int,
) -> np.ndarray:
    """bool ``[B, n_t, n_lanes, n_cells]`` cells of the other vehicles."""
    occ = np.zeros((len(ok_ids), n_t, grid.n_lanes, grid.n_cells), dtype=bool)
    others = rows[~rows["is_ego"].astype(bool)]
    if others.empty:
        return occ
    others = others.sort_values(["episode_id", "vehicle_id", "t"], kind="stable")
    index = {eid: b for b, eid in enumerate(ok_ids)}
    ep = others["episode_id"].astype(str).to_numpy()
    veh = others["vehicle_id"].astype(str).to_numpy()
    t_all = others["t"].to_numpy(dtype=np.float64)
    x_all = others["x"].to_numpy(dtype=np.float64)
    lane_all = others["lane"].to_numpy().astype(np.int64)
    key_change = np.flatnonzero((ep[1:] != ep[:-1]) | (veh[1:] != veh[:-1])) + 1
    starts = np.concatenate([[0], key_change])
    ends = np.concatenate([key_change, [len(ep)]])
    for lo, hi in zip(starts, ends, strict=True):
        b = index.get(ep[lo])
        if b is None:
            continue
        tau = times[b]
        t = t_all[lo:hi]
        inside = (tau >= t[0] - _TIME_TOL) & (tau <= t[-1] + _TIME_TOL)
        if not inside.any():
            continue
        k = np.flatnonzero(inside)
        x_tau, lane_tau = _sample(t, x_all[lo:hi], lane_all[lo:hi], tau[k])
        col = grid.column_of(x_tau)
        on_grid = (col >= 0) & (col < grid.n_cells)
        occ[b, k[on_grid], lane_tau[on_grid], col[on_grid]] = True
    return occ


def _styles(episodes: pd.DataFrame, ok_ids: list[str]) -> tuple[str | None, ...]:
    if "style" not in episodes.columns:
        return tuple(None for _ in ok_ids)
    by_id = dict(
        zip(episodes["episode_id"].astype(str), episodes["style"], strict=True)
    )
    out = []
    for eid in ok_ids:
        s = by_id.get(eid)
        out.append(None if s is None or pd.isna(s) else str(s))
    return tuple(out)
