"""Per-episode driving metrics of the ego, from long-format trajectories.

Simulator-independent (pandas over the trajectory columns of
:data:`bcirl.driving.dataset.TRAJECTORY_COLUMNS`); used to
check that the styles differ measurably.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

#: Followers farther behind than this do not count for a cut-in gap [m].
CUT_IN_RANGE_M = 60.0
#: "Close" means a same-lane gap below this [m].
CLOSE_GAP_M = 10.0


def _pairs(trajectories: pd.DataFrame) -> pd.DataFrame:
    """Ego x other rows at equal (episode_id, t) with their relative geometry."""
    ego = trajectories[trajectories["is_ego"]]
    other = trajectories[~trajectories["is_ego"]]
    cols = ["episode_id", "t", "x", "y", "lane", "length", "width"]
    m = other[cols].merge(ego[cols], on=["episode_id", "t"], suffixes=("", "_ego"))
    dx = m["x"] - m["x_ego"]
    m["gap_long_m"] = dx.abs() - (m["length"] + m["length_ego"]) / 2
    m["gap_lat_m"] = (m["y"] - m["y_ego"]).abs() - (m["width"] + m["width_ego"]) / 2
    m["dx_m"] = dx
    m["distance_m"] = np.hypot(
        m["gap_long_m"].clip(lower=0), m["gap_lat_m"].clip(lower=0)
    )
    m["same_lane"] = m["gap_lat_m"] < 0
    return m


def episode_metrics(trajectories: pd.DataFrame) -> pd.DataFrame:
    """One row per episode: how close the ego drove to the others.

    Columns: ``episode_id``; ``min_distance_m`` (smallest gap between the ego's
    and any other car's bounding boxes); ``mean_nearest_distance_m`` (that gap
    to the nearest car, averaged over the sampled steps with another car on the
    road); ``min_same_lane_gap_m`` (smallest
    bumper-to-bumper gap to a car overlapping laterally); ``close_share``
    (share of sampled steps with such a car closer than :data:`CLOSE_GAP_M`);
    ``n_lane_changes``; ``n_cut_ins`` and ``min_cut_in_gap_m`` (lane changes
    that end with a car behind in the new lane within :data:`CUT_IN_RANGE_M`, and
    the smallest gap from the ego's rear to that car's front; NaN if none);
    ``mean_speed_mps``.

    Args:
        trajectories: long-format rows (the dataset's trajectory columns).

    Returns:
        The metrics table, sorted by ``episode_id``.
    """
    ego = trajectories[trajectories["is_ego"]].sort_values(["episode_id", "t"])
    m = _pairs(trajectories)
    same = m[m["same_lane"]]
    per = pd.DataFrame({"episode_id": sorted(ego["episode_id"].unique())})
    per = per.set_index("episode_id")
    per["min_distance_m"] = m.groupby("episode_id")["distance_m"].min()
    nearest_per_step = m.groupby(["episode_id", "t"])["distance_m"].min()
    per["mean_nearest_distance_m"] = nearest_per_step.groupby("episode_id").mean()
    per["min_same_lane_gap_m"] = same.groupby("episode_id")["gap_long_m"].min()
    close = same[same["gap_long_m"] < CLOSE_GAP_M]
    close_t = close.groupby("episode_id")["t"].nunique()
    n_t = ego.groupby("episode_id")["t"].nunique()
    per["close_share"] = close_t.reindex(n_t.index).fillna(0) / n_t
    changed = ego["lane"].ne(ego.groupby("episode_id")["lane"].shift()) & ego[
        "episode_id"
    ].eq(ego["episode_id"].shift())
    per["n_lane_changes"] = changed.groupby(ego["episode_id"]).sum()
    moments = ego.loc[changed, ["episode_id", "t", "lane"]]
    behind = m.merge(moments, on=["episode_id", "t"], suffixes=("", "_new"))
    behind = behind[
        (behind["lane"] == behind["lane_new"])
        & (behind["dx_m"] < 0)
        & (behind["gap_long_m"] < CUT_IN_RANGE_M)
    ]
    nearest = behind.groupby(["episode_id", "t"])["gap_long_m"].min()
    per["n_cut_ins"] = nearest.groupby("episode_id").size()
    per["min_cut_in_gap_m"] = nearest.groupby("episode_id").min()
    per["mean_speed_mps"] = ego.groupby("episode_id")["speed"].mean()
    per["n_lane_changes"] = per["n_lane_changes"].fillna(0).astype(int)
    per["n_cut_ins"] = per["n_cut_ins"].fillna(0).astype(int)
    return per.reset_index()
