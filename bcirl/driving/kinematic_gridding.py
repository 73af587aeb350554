"""Gridding of continuous trajectories into windows of the kinematic driving MDP.

Input: a dataset as for :func:`bcirl.driving.gridding.grid_dataset` (its
``trajectories`` and ``episodes``, and, where present, its ``manifest``).
Output: a :class:`KinematicDataset`, one chain of window MDPs per ok episode
(:mod:`bcirl.driving.kinematic`, :mod:`bcirl.mdp` "Windowed demonstrations").

Procedure (:func:`grid_kinematic`):

1. **Road.** The lanes and the lane width come from the data: the manifest's
   ``scenario`` (``n_lanes``, ``lane_width_m``) or its import ``frame``
   (``lane_width_m``) where recorded, else ``max(lane) + 1`` lanes over every
   vehicle and :data:`~bcirl.driving.road.LANE_WIDTH_M`. A given ``grid`` (a
   fitted run's) is used as is; a dataset whose lanes do not fit it is
   refused.
2. **Resampling.** Every episode is resampled at ``t0 + k * dt_s`` (``t0`` its
   first ego sample): positions and speeds linearly interpolated, lanes from
   the nearest sample; the other vehicles at the same times, only within the
   span in which they were recorded.
3. **Path.** The speed level ``v_k`` is the recorded speed at ``t_k``
   rounded to a level; the ego's absolute column ``c_k`` counts cells of
   ``cell_length_m`` from half a cell behind the rearmost ego position. The
   action of decision ``k`` is ``(v_{k+1} - v_k, lane_{k+1} - lane_k)`` and
   the position noise is ``e_k = c_{k+1} - c_k - v_{k+1}``. A step is
   *exact* when that action exists and ``|e_k| <= 1``; otherwise the speed
   change, the lane change and ``e`` are clipped to what the MDP allows and
   the path continues from where they lead (later steps catch up). Every
   step whose start or end state differs from the real one is counted as
   inexact. The shares of ``e = -1, 0, +1`` over the steps (plus one each,
   so that none is impossible) are the grid's ``position_noise``.
4. **Windows.** The path is cut into windows of ``window_steps`` decisions;
   each window starts at the path's state, in the frame of its column.
5. **Features** (:mod:`bcirl.driving.kinematic_features`), from the other
   vehicles of each window.

``n_speeds`` is the largest speed level of the paths plus two (room to
accelerate beyond the fastest demonstration).

Bad input raises ``ValueError`` with a one-line message.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from bcirl.driving.gridding import (
    _resample_times,
    _sample,
    _styles,
    check_lanes,
    check_same_road,
    ego_parts,
    ok_demonstrations,
    road_from_data,
)
from bcirl.driving.kinematic import (
    DEFAULT_CELL_LENGTH_M,
    DEFAULT_DT_S,
    DEFAULT_WINDOW_STEPS,
    SPEED_CHANGES,
    KinematicGrid,
    action_index,
)
from bcirl.driving.kinematic_features import (
    KINEMATIC_FEATURE_SETS,
    WindowTraffic,
    kinematic_batch,
)
from bcirl.driving.road import VEHICLE_LENGTH_M
from bcirl.mdp import Demonstrations, MDPBatch
from bcirl.softvi import policy, sample_trajectory

log = logging.getLogger(__name__)

__all__ = ["KinematicDataset", "grid_kinematic", "kinematic_path"]

_TIME_TOL = 1e-9  # [s]
#: most decisions the demonstrations are resampled into: a decision interval
#: far below the recording's would otherwise exhaust the memory
MAX_DECISIONS = 10_000_000
#: most states of a window's frame (:attr:`KinematicGrid.n_states`): cells
#: far shorter than a car, or a long interval, give that many speed levels
MAX_WINDOW_STATES = 1_000_000


@dataclass(frozen=True)
class KinematicDataset:
    """Demonstrations gridded into chains of kinematic window MDPs.

    Attributes:
        batch: the windowed batch (one chain of windows per demonstration).
        demos: the state-action sequences, per window.
        episode_ids: ``[n_demos]`` the dataset's episode of each demonstration.
        styles: ``[n_demos]`` ground-truth style, ``None`` where unknown.
        grid: resolution, road and windows (reuse it to grid new data).
        feature_set: ``"kinematic"``.
        feature_names: one name per feature.
        exact_step_share: share of steps that map exactly to an action.
        n_inexact_steps: steps that followed the clipping rule.
        n_steps: all steps.
        window_origin: int64 ``[n_windows]`` absolute column of each window's
            column 0.
        paths: per demonstration, int64 ``[T + 1, 3]`` (lane, absolute
            column, speed level) of the gridded path.
        occupancy: bool ``[n_demos, T_max + 1, n_lanes, course_columns]``,
            the cells of the other vehicles at each decision (for drawing).
    """

    batch: MDPBatch
    demos: Demonstrations
    episode_ids: tuple[str, ...]
    styles: tuple[str | None, ...]
    grid: KinematicGrid
    feature_set: str
    feature_names: tuple[str, ...]
    exact_step_share: float
    n_inexact_steps: int
    n_steps: int
    window_origin: np.ndarray
    paths: tuple[np.ndarray, ...]
    occupancy: np.ndarray

    @property
    def n_demos(self) -> int:
        return self.demos.n_demos

    def demo_cells(self, b: int) -> np.ndarray:
        """int64 ``[T + 1, 2]`` (lane, absolute column) of demonstration ``b``."""
        return self.paths[b][:, :2]

    def traffic(self, b: int) -> np.ndarray:
        """bool ``[T + 1, n_lanes, course_columns]`` traffic of demonstration ``b``."""
        return self.occupancy[b, : self.paths[b].shape[0]]

    def rollout_cells(
        self, b: int, theta: np.ndarray, rng: np.random.Generator
    ) -> np.ndarray:
        """A cluster's behaviour in demonstration ``b``'s windows.

        Each window's soft-optimal policy of ``theta`` is sampled from the
        window's observed start for its horizon (so the path restarts at the
        observed state at every window).

        Returns:
            int64 ``[T + 1, 2]`` (lane, absolute column).
        """
        flat = self.batch.flat()
        lo, hi = self.batch.segments[b], self.batch.segments[b + 1]
        out = []
        for w in range(lo, hi):
            pi = policy(flat, w, np.asarray(theta, dtype=np.float64))
            states, _ = sample_trajectory(
                rng, flat.transitions, pi, int(flat.start_state[w])
            )
            lane, x, _ = self.grid.decode(states)
            cells = np.stack([lane, x + self.window_origin[w]], axis=1)
            out.append(cells if w == lo else cells[1:])
        return np.concatenate(out).astype(np.int64)


def kinematic_path(
    column: np.ndarray,
    lane: np.ndarray,
    speed_level: np.ndarray,
    n_speeds: int | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Grid one real (column, lane, speed level) sequence into a feasible path.

    Module docstring, 3.

    Args:
        column: ``[n]`` real absolute columns.
        lane: ``[n]`` real lanes.
        speed_level: ``[n]`` real speed levels (recorded speeds, rounded).
        n_speeds: speed levels (``None``: unbounded above).

    Returns:
        ``(p_column[n], p_lane[n], p_speed[n], actions[n - 1], noise[n - 1],
        exact[n - 1])``; ``noise`` is ``e`` of each step.
    """
    column = np.asarray(column, dtype=np.int64)
    lane = np.asarray(lane, dtype=np.int64)
    level = np.asarray(speed_level, dtype=np.int64)
    n = column.shape[0]
    v_top = np.iinfo(np.int64).max if n_speeds is None else n_speeds - 1
    dv_lo, dv_hi = SPEED_CHANGES[0], SPEED_CHANGES[-1]
    p_col = np.empty(n, dtype=np.int64)
    p_lane = np.empty(n, dtype=np.int64)
    p_v = np.empty(n, dtype=np.int64)
    actions = np.empty(n - 1, dtype=np.int64)
    noise = np.empty(n - 1, dtype=np.int64)
    p_col[0], p_lane[0], p_v[0] = column[0], lane[0], min(max(level[0], 0), v_top)
    for k in range(n - 1):
        dv = min(max(level[k + 1] - p_v[k], dv_lo), dv_hi)
        v_next = min(max(p_v[k] + dv, 0), v_top)
        e = min(max(column[k + 1] - p_col[k] - v_next, -1), 1)
        dl = min(max(lane[k + 1] - p_lane[k], -1), 1)
        actions[k] = action_index(np.array(dv), np.array(dl))
        noise[k] = e
        p_v[k + 1] = v_next
        p_col[k + 1] = p_col[k] + max(v_next + e, 0)
        p_lane[k + 1] = p_lane[k] + dl
    on_track = (p_col == column) & (p_lane == lane) & (p_v == level)
    exact = on_track[:-1] & on_track[1:]
    return p_col, p_lane, p_v, actions, noise, exact


def _ego_tracks(rows: pd.DataFrame, ok_ids: list[str]) -> dict[str, tuple]:
    """``(t, x, lane, speed, length)`` of each ok episode's ego, checked."""
    out = {}
    for eid, part in ego_parts(rows).items():
        t = part["t"].to_numpy(dtype=np.float64)
        x = part["x"].to_numpy(dtype=np.float64)
        lane = part["lane"].to_numpy().astype(np.int64)
        out[eid] = (t, x, lane, _speeds(part, t, x), _lengths(part))
    return {e: out[e] for e in ok_ids if e in out}


def _speeds(part: pd.DataFrame, t: np.ndarray, x: np.ndarray) -> np.ndarray:
    if "speed" in part.columns:
        s = part["speed"].to_numpy(dtype=np.float64)
        if np.all(np.isfinite(s)):
            return s
    if t.shape[0] < 2:
        return np.zeros_like(x)
    return np.gradient(x, t)


def _lengths(part: pd.DataFrame) -> float:
    if "length" in part.columns:
        vals = part["length"].to_numpy(dtype=np.float64)
        vals = vals[np.isfinite(vals) & (vals > 0)]
        if vals.size:
            return float(np.median(vals))
    return VEHICLE_LENGTH_M


def grid_kinematic(
    dataset: Any,
    feature_set: str = "kinematic",
    *,
    grid: KinematicGrid | None = None,
    dt_s: float = DEFAULT_DT_S,
    cell_length_m: float = DEFAULT_CELL_LENGTH_M,
    window_steps: int = DEFAULT_WINDOW_STEPS,
) -> KinematicDataset:
    """Grid a dataset's ok episodes into kinematic window MDPs (module docstring).

    Args:
        dataset: a :class:`bcirl.driving.dataset.Dataset` (or an object with
            the DataFrames ``trajectories`` and ``episodes``).
        feature_set: ``"kinematic"``.
        grid: reuse this resolution and road (ignores the next three).
        dt_s: decision interval [s].
        cell_length_m: cell length [m].
        window_steps: decisions per window.

    Returns:
        The :class:`KinematicDataset`.

    Raises:
        ValueError: bad input (one line naming the problem).
    """
    if feature_set not in KINEMATIC_FEATURE_SETS:
        raise ValueError(
            f"unknown feature set {feature_set!r} for the kinematic MDP; "
            f"choose {', '.join(KINEMATIC_FEATURE_SETS)}"
        )
    ok, ok_ids, rows = ok_demonstrations(dataset)
    lanes = rows["lane"].to_numpy()
    check_lanes(rows, int(lanes.max()) + 1 if lanes.size else 1)  # indices
    tracks = _ego_tracks(rows, ok_ids)
    ok_ids = [e for e in ok_ids if e in tracks]
    if not ok_ids:
        raise ValueError("no demonstrations: the dataset has no ok episode with an ego")
    lanes_seen = int(lanes.max()) + 1 if lanes.size else 1
    if grid is not None:
        if lanes_seen > grid.n_lanes:
            raise ValueError(
                f"the dataset's road has {lanes_seen} lanes, the fitted run's "
                f"{grid.n_lanes}"
            )
        check_same_road(dataset, rows, grid.n_lanes, grid.lane_width_m)
        dt_s, cell_length_m = grid.dt_s, grid.cell_length_m
    for name, value in (("dt_s", dt_s), ("cell_length_m", cell_length_m)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive number, got {value}")
    spans = [float(tracks[e][0][-1] - tracks[e][0][0]) for e in ok_ids]
    decisions = sum(span / dt_s for span in spans) + len(spans)
    if decisions > MAX_DECISIONS:
        raise ValueError(
            f"dt_s={dt_s:g} s cuts the {len(spans)} demonstrations "
            f"({sum(spans):.0f} s) into {decisions:.3g} decisions, more than "
            f"{MAX_DECISIONS:,}: choose a longer decision interval"
        )
    # resample and quantise every ego track
    x0 = (
        grid.x0_m
        if grid is not None
        else min(float(tr[1].min()) for tr in tracks.values()) - 0.5 * cell_length_m
    )
    times, real = [], []
    for eid in ok_ids:
        t, x, lane, speed, _ = tracks[eid]
        tau = _resample_times(t, dt_s)
        if tau.shape[0] < 2:
            raise ValueError(f"episode {eid}: demonstration shorter than 2 steps")
        x_tau, lane_tau = _sample(t, x, lane, tau)
        col = np.floor((x_tau - x0) / cell_length_m).astype(np.int64)
        v_tau = np.interp(tau, t, speed)
        level = np.round(np.maximum(v_tau, 0.0) * dt_s / cell_length_m)
        times.append(tau)
        real.append((col, lane_tau, level.astype(np.int64)))
    if grid is None:
        top = max(int(level.max()) for _, _, level in real)
        step = cell_length_m / dt_s
        if top == 0:
            raise ValueError(
                f"every recorded speed rounds to level 0 at {step:g} m/s per "
                f"speed level (cell_length_m={cell_length_m:g} m / dt_s="
                f"{dt_s:g} s): choose shorter cells or a longer decision interval"
            )
        n_lanes, width = road_from_data(dataset, lanes_seen)
        check_lanes(rows, n_lanes)
        x_max = max(float(tr[1].max()) for tr in tracks.values())
        grid = KinematicGrid(
            n_speeds=max(top + 2, 2),
            cell_length_m=float(cell_length_m),
            dt_s=float(dt_s),
            window_steps=int(window_steps),
            n_lanes=n_lanes,
            lane_width_m=width,
            x0_m=x0,
            course_columns=int(np.floor((x_max - x0) / cell_length_m)) + 1,
            position_noise=_noise_shares(real),
        )
        if grid.n_states > MAX_WINDOW_STATES:
            raise ValueError(
                f"{grid.n_speeds} speed levels of {step:g} m/s (cell_length_m="
                f"{cell_length_m:g} m / dt_s={dt_s:g} s) give windows of "
                f"{grid.n_states:,} states, more than {MAX_WINDOW_STATES:,}: "
                "choose longer cells or a shorter decision interval"
            )
    paths, exact_all = [], []
    w_demo, w_start, w_h, w_state, w_origin, w_states, w_actions = (
        [],
        [],
        [],
        [],
        [],
        [],
        [],
    )
    big_w = grid.window_steps
    for b, (col, lane_tau, level) in enumerate(real):
        p_col, p_lane, p_v, actions, _, exact = kinematic_path(
            col, lane_tau, level, grid.n_speeds
        )
        paths.append(np.stack([p_lane, p_col, p_v], axis=1))
        exact_all.append(exact)
        n_dec = actions.shape[0]
        for k0 in range(0, n_dec, big_w):
            h = min(big_w, n_dec - k0)
            origin = int(p_col[k0])
            sl = slice(k0, k0 + h + 1)
            states = grid.state(p_lane[sl], p_col[sl] - origin, p_v[sl])
            w_demo.append(b)
            w_start.append(k0)
            w_h.append(h)
            w_state.append(int(states[0]))
            w_origin.append(origin)
            w_states.append(states)
            w_actions.append(actions[k0 : k0 + h])
    n_w = len(w_demo)
    w_demo_arr = np.asarray(w_demo, dtype=np.int64)
    segments = np.searchsorted(w_demo_arr, np.arange(len(ok_ids) + 1))
    demos = Demonstrations.from_lists(w_states, w_actions)
    demos = Demonstrations(demos.states, demos.actions, demos.lengths, segments)
    origin = np.asarray(w_origin, dtype=np.int64)
    traffic, occupancy = _traffic(rows, ok_ids, times, grid, w_demo_arr, paths)
    ego_length = float(np.median([tracks[e][4] for e in ok_ids]))
    if grid.cell_length_m > ego_length:
        log.warning(
            "cells of %g m are longer than the ego vehicle (%g m): gaps and "
            "positions are resolved more coarsely than one car",
            grid.cell_length_m,
            ego_length,
        )
    batch = kinematic_batch(
        grid,
        traffic,
        origin,
        np.asarray(w_state, dtype=np.int64),
        np.asarray(w_h, dtype=np.int64),
        segments,
        ego_length,
    )
    exact = np.concatenate(exact_all)
    share = float(exact.mean())
    log.info(
        "gridded %d demonstrations into %d windows, %d steps, %.1f%% exact",
        len(ok_ids),
        n_w,
        exact.size,
        100 * share,
    )
    return KinematicDataset(
        batch=batch,
        demos=demos,
        episode_ids=tuple(ok_ids),
        styles=_styles(ok, ok_ids),
        grid=grid,
        feature_set=feature_set,
        feature_names=batch.features.names,
        exact_step_share=share,
        n_inexact_steps=int(exact.size - exact.sum()),
        n_steps=int(exact.size),
        window_origin=origin,
        paths=tuple(paths),
        occupancy=occupancy,
    )


def _noise_shares(real: list[tuple]) -> tuple[float, float, float]:
    """Shares of ``e = -1, 0, +1`` on the paths, each count plus one (module doc)."""
    counts = np.ones(3)
    for col, lane_tau, level in real:
        _, _, _, _, noise, _ = kinematic_path(col, lane_tau, level)
        counts += np.bincount(noise + 1, minlength=3)[:3]
    shares = counts / counts.sum()
    return (float(shares[0]), float(shares[1]), float(1.0 - shares[0] - shares[1]))


def _traffic(
    rows: pd.DataFrame,
    ok_ids: list[str],
    times: list[np.ndarray],
    grid: KinematicGrid,
    w_demo: np.ndarray,
    paths: list[np.ndarray],
) -> tuple[WindowTraffic, np.ndarray]:
    """The other vehicles per window, and the drawing occupancy per demonstration."""
    n_t = max(p.shape[0] for p in paths)
    occ = np.zeros((len(ok_ids), n_t, grid.n_lanes, grid.course_columns), dtype=bool)
    big_w = grid.window_steps
    # first window of each demonstration
    first_w = np.searchsorted(w_demo, np.arange(len(ok_ids) + 1))
    others = rows[~rows["is_ego"].astype(bool)]
    cols: dict[str, list[np.ndarray]] = {k: [] for k in WindowTraffic.__annotations__}
    if not others.empty:
        others = others.sort_values(["episode_id", "vehicle_id", "t"], kind="stable")
        index = {eid: b for b, eid in enumerate(ok_ids)}
        ep = others["episode_id"].astype(str).to_numpy()
        veh = others["vehicle_id"].astype(str).to_numpy()
        t_all = others["t"].to_numpy(dtype=np.float64)
        x_all = others["x"].to_numpy(dtype=np.float64)
        lane_all = others["lane"].to_numpy().astype(np.int64)
        if "speed" in others.columns:
            v_all = others["speed"].to_numpy(dtype=np.float64)
        else:
            v_all = np.full(x_all.shape, np.nan)
        if "length" in others.columns:
            len_all = others["length"].to_numpy(dtype=np.float64)
        else:
            len_all = np.full(x_all.shape, VEHICLE_LENGTH_M)
        len_all = np.where(
            np.isfinite(len_all) & (len_all > 0), len_all, VEHICLE_LENGTH_M
        )
        change = np.flatnonzero((ep[1:] != ep[:-1]) | (veh[1:] != veh[:-1])) + 1
        starts = np.concatenate([[0], change])
        ends = np.concatenate([change, [len(ep)]])
        for lo, hi in zip(starts, ends, strict=True):
            b = index.get(ep[lo])
            if b is None:
                continue
            n_dec = paths[b].shape[0]
            tau = times[b][:n_dec]
            t = t_all[lo:hi]
            inside = (tau >= t[0] - _TIME_TOL) & (tau <= t[-1] + _TIME_TOL)
            if not inside.any():
                continue
            k = np.flatnonzero(inside)
            x_k, lane_k = _sample(t, x_all[lo:hi], lane_all[lo:hi], tau[k])
            v_seg = v_all[lo:hi]
            if np.all(np.isfinite(v_seg)):
                v_k = np.interp(tau[k], t, v_seg)
            elif t.shape[0] > 1:
                v_k = np.interp(tau[k], t, np.gradient(x_all[lo:hi], t))
            else:
                v_k = np.zeros(k.shape)
            length = float(np.median(len_all[lo:hi]))
            col = grid.column_of(x_k)
            on = (col >= 0) & (col < grid.course_columns) & (lane_k < grid.n_lanes)
            occ[b, k[on], lane_k[on], col[on]] = True
            # window j holds times k in [j W, j W + h_j]; boundary times twice
            j = k // big_w
            n_w_b = first_w[b + 1] - first_w[b]
            own = (j, k - j * big_w, j < n_w_b)
            prev = (j - 1, np.full(k.shape, big_w), (k % big_w == 0) & (j >= 1))
            for jj, tt, keep in (own, prev):
                keep = keep & (jj < n_w_b)
                if not keep.any():
                    continue
                cols["window"].append(first_w[b] + jj[keep])
                cols["tau"].append(tt[keep])
                cols["lane"].append(lane_k[keep])
                cols["x_m"].append(x_k[keep])
                cols["speed_mps"].append(v_k[keep])
                cols["length_m"].append(np.full(int(keep.sum()), length))
    arrays = {k: (np.concatenate(v) if v else np.zeros(0)) for k, v in cols.items()}
    traffic = WindowTraffic(
        window=arrays["window"].astype(np.int64),
        tau=arrays["tau"].astype(np.int64),
        lane=np.minimum(arrays["lane"].astype(np.int64), grid.n_lanes - 1),
        x_m=arrays["x_m"].astype(np.float64),
        speed_mps=arrays["speed_mps"].astype(np.float64),
        length_m=arrays["length_m"].astype(np.float64),
    )
    return traffic, occ
