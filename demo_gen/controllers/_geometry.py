"""Neighbour geometry shared by the controllers (pure numpy over an Observation)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from demo_gen.controllers.base import Observation

INF = float("inf")


@dataclass(frozen=True)
class LaneGaps:
    """Per-lane gaps around the ego (arrays of shape ``[n_lanes]``).

    Attributes:
        ahead_m: bumper-to-bumper gap from the ego's front to the rear of the
            nearest vehicle ahead in the lane [m] (``inf`` if none).
        ahead_speed_mps: that vehicle's speed [m/s] (``inf`` if none).
        ahead_index: its index in ``obs.others`` (-1 if none).
        behind_m: gap from the rear of the ego to the front of the nearest
            vehicle behind in the lane [m] (``inf`` if none).
        behind_speed_mps: that vehicle's speed [m/s] (``0`` if none).
    """

    ahead_m: np.ndarray
    ahead_speed_mps: np.ndarray
    ahead_index: np.ndarray
    behind_m: np.ndarray
    behind_speed_mps: np.ndarray


def occupied_lanes(
    y_m: np.ndarray, width_m: np.ndarray, lane_width_m: float, n_lanes: int
) -> np.ndarray:
    """Boolean ``[n, n_lanes]``: which lanes each vehicle's body overlaps."""
    left = np.asarray(y_m) + np.asarray(width_m) / 2
    right = np.asarray(y_m) - np.asarray(width_m) / 2
    lane_lo = np.arange(n_lanes) * lane_width_m
    lane_hi = lane_lo + lane_width_m
    return (right[:, None] < lane_hi[None, :]) & (left[:, None] > lane_lo[None, :])


def lane_gaps(obs: Observation) -> LaneGaps:
    """Gaps ahead of and behind the ego in every lane.

    A vehicle counts in every lane its body overlaps, so a car changing lanes
    blocks both. A vehicle overlapping the ego longitudinally counts as ahead
    with a negative gap.
    """
    road, ego, others = obs.road, obs.ego, obs.others
    n_lanes = road.n_lanes
    ahead = np.full(n_lanes, INF)
    ahead_v = np.full(n_lanes, INF)
    ahead_i = np.full(n_lanes, -1, dtype=np.int64)
    behind = np.full(n_lanes, INF)
    behind_v = np.zeros(n_lanes)
    if len(others) == 0:
        return LaneGaps(ahead, ahead_v, ahead_i, behind, behind_v)
    occ = occupied_lanes(others.y_m, others.width_m, road.lane_width_m, n_lanes)
    gap_front = (others.x_m - others.length_m / 2) - (ego.x_m + ego.length_m / 2)
    gap_rear = (ego.x_m - ego.length_m / 2) - (others.x_m + others.length_m / 2)
    is_ahead = (others.x_m >= ego.x_m)[:, None]
    front = np.where(occ & is_ahead, gap_front[:, None], INF)  # [n, n_lanes]
    back = np.where(occ & ~is_ahead, gap_rear[:, None], INF)
    j_front = np.argmin(front, axis=0)
    j_back = np.argmin(back, axis=0)
    lanes = np.arange(n_lanes)
    ahead = front[j_front, lanes]
    behind = back[j_back, lanes]
    has_front = np.isfinite(ahead)
    has_back = np.isfinite(behind)
    ahead_v = np.where(has_front, others.speed_mps[j_front], INF)
    ahead_i = np.where(has_front, j_front, -1).astype(np.int64)
    behind_v = np.where(has_back, others.speed_mps[j_back], 0.0)
    return LaneGaps(ahead, ahead_v, ahead_i, behind, behind_v)


def follow_speed(
    gap_m: float,
    leader_speed_mps: float,
    desired_speed_mps: float,
    headway_s: float,
    standstill_m: float,
    closing_time_s: float = 2.0,
) -> float:
    """Target speed that settles at ``standstill + headway * v_leader`` behind a leader.

    ``v* = min(desired, v_leader + (gap - standstill - headway * v_leader) / T)``
    with ``T = closing_time_s``, never below 0.
    """
    if not np.isfinite(gap_m):
        return desired_speed_mps
    wanted = standstill_m + headway_s * leader_speed_mps
    target = leader_speed_mps + (gap_m - wanted) / closing_time_s
    return float(min(desired_speed_mps, max(target, 0.0)))
