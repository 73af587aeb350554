"""Traffic placement: the start lanes and positions of the other vehicles.

Each other vehicle gets a lane drawn uniformly among the lanes with room left
and a start position drawn uniformly among the configurations with at least
``min_gap_m`` bumper to bumper in its lane, inside the scenario's traffic zone
(:attr:`~sumo_scenarios.params.ScenarioParams.traffic_zone_m`). Both simulator
backends place their traffic with :func:`place_traffic`, so an episode seed
meets the same traffic in SUMO and in highway-env.

Frame: the road frame of :mod:`bcirl.driving.road` (``x`` [m] of vehicle
centres along the road, lane 0 = rightmost).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sumo_scenarios.params import OTHER_ID_FORMAT, ScenarioParams


@dataclass(frozen=True)
class Traffic:
    """Start state of the other vehicles of one episode.

    Attributes:
        vehicle_ids: ids, ``veh000`` ... in order of x.
        lane: ``[n]`` int start lanes (0 = rightmost).
        x_m: ``[n]`` start x of each centre [m], increasing within a lane.
        speed_mps: ``[n]`` start speeds [m/s].
    """

    vehicle_ids: tuple[str, ...]
    lane: np.ndarray
    x_m: np.ndarray
    speed_mps: np.ndarray


def place_traffic(params: ScenarioParams, rng: np.random.Generator) -> Traffic:
    """Draw the start lanes and positions of the other vehicles.

    Each vehicle in turn takes a lane uniformly among the lanes with room left;
    within a lane with ``k`` vehicles the positions are uniform over all
    configurations that keep ``min_gap_m`` (``k`` sorted uniforms on a shortened
    zone, shifted by one spacing each).

    Args:
        params: scenario parameters (validated).
        rng: the generator that places them.

    Returns:
        The traffic, sorted by x then lane.
    """
    n = int(params.n_vehicles)
    if n == 0:
        empty = np.zeros(0)
        return Traffic((), empty.astype(np.int64), empty, empty)
    first, last = params.traffic_zone_m
    spacing = params.vehicle_length_m + params.min_gap_m
    per_lane_capacity = params.capacity // params.n_lanes
    counts = np.zeros(params.n_lanes, dtype=np.int64)
    for _ in range(n):
        room = np.flatnonzero(counts < per_lane_capacity)
        counts[rng.choice(room)] += 1
    lanes, xs = [], []
    for lane, k in enumerate(counts):
        if k == 0:
            continue
        span = (last - first) - (k - 1) * spacing
        u = np.sort(rng.uniform(0.0, max(span, 0.0), size=k))
        xs.append(first + u + spacing * np.arange(k))
        lanes.append(np.full(k, lane, dtype=np.int64))
    lane_arr = np.concatenate(lanes)
    x_arr = np.concatenate(xs)
    order = np.lexsort((lane_arr, x_arr))
    ids = tuple(OTHER_ID_FORMAT.format(i) for i in range(n))
    return Traffic(
        ids, lane_arr[order], x_arr[order], np.full(n, float(params.vehicle_speed_mps))
    )
