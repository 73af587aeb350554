"""What the trajectory figure draws: each demonstration's ego in road coordinates.

The report draws every demonstration's ego vehicle as recorded, ``x``
against ``y`` and speed against ``x``, coloured by cluster and by style
(:func:`analysis.figures.plot_trajectories`). A report reads only the run
folder (docs/ARCHITECTURE.md, "Data flow"), so :func:`ego_tracks` takes what
it draws from the dataset at fit time, like :mod:`analysis.road_figure`, and
the run folder saves it (``fit.npz``, ``tracks_*``). To keep the run folder
small each demonstration is subsampled to at most
:data:`MAX_SAMPLES_PER_DEMO` samples, evenly spaced in sample index, its first
and last sample always kept.

Axis conventions: ``M`` samples over all demonstrations, sorted by
demonstration (in the fit's order) and then by time; ``demo[M]`` indexes the
fit's ``N`` episode ids. Road frame of docs/ARCHITECTURE.md ("File formats"):
``x`` [m] along the road, ``y`` [m] from the right road edge.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

#: most samples kept of one demonstration's ego (evenly spaced in index)
MAX_SAMPLES_PER_DEMO = 200


@dataclass(frozen=True)
class EgoTracks:
    """The subsampled ego trajectories of a fit's ``N`` demonstrations.

    Attributes:
        demo: int ``[M]`` the demonstration (index into the fit's episode
            ids) of each sample.
        x: float32 ``[M]`` position along the road [m].
        y: float32 ``[M]`` lateral position, 0 at the right road edge [m].
        speed: float32 ``[M]`` speed [m/s].
        n_lanes: lanes of the road.
        lane_width_m: lane width [m].
    """

    demo: np.ndarray
    x: np.ndarray
    y: np.ndarray
    speed: np.ndarray
    n_lanes: int
    lane_width_m: float

    def rows(self, b: int) -> np.ndarray:
        """int: the sample indices of demonstration ``b``, in time order."""
        return np.flatnonzero(self.demo == b)


def ego_tracks(
    trajectories: pd.DataFrame,
    episode_ids: Sequence[str],
    n_lanes: int,
    lane_width_m: float,
    max_samples: int = MAX_SAMPLES_PER_DEMO,
) -> EgoTracks:
    """The ego of each demonstration, subsampled (module docstring).

    Args:
        trajectories: the dataset's long-format trajectories (``episode_id,
            t, is_ego, x, y, speed``).
        episode_ids: the fit's ``N`` episode ids, in demonstration order.
        n_lanes: lanes of the road.
        lane_width_m: lane width [m].
        max_samples: most samples per demonstration (at least 2).

    Returns:
        The :class:`EgoTracks`; an episode without ego rows has no samples.

    Raises:
        ValueError: ``max_samples < 2``.
    """
    if max_samples < 2:
        raise ValueError("max_samples must be >= 2")
    ids = [str(e) for e in episode_ids]
    codes = pd.Index(ids).get_indexer(trajectories["episode_id"].astype(str))
    ego = trajectories["is_ego"].astype(bool).to_numpy() & (codes >= 0)
    if "y" in trajectories:
        y = trajectories["y"].to_numpy(dtype=np.float64)
    else:  # a table without lateral positions: the centre of the recorded lane
        y = (trajectories["lane"].to_numpy(dtype=np.float64) + 0.5) * lane_width_m
    rows = pd.DataFrame(
        {
            "demo": codes[ego].astype(np.int64),
            "t": trajectories["t"].to_numpy(dtype=np.float64)[ego],
            "x": trajectories["x"].to_numpy(dtype=np.float64)[ego],
            "y": y[ego],
            "speed": trajectories["speed"].to_numpy(dtype=np.float64)[ego],
        }
    ).sort_values(["demo", "t"], kind="stable")
    demo = rows["demo"].to_numpy()
    counts = np.bincount(demo, minlength=len(ids))
    rank = rows.groupby("demo").cumcount().to_numpy()
    n = counts[demo]
    # sample k of n is kept when it is the nearest to one of max_samples evenly
    # spaced positions; with n <= max_samples every sample is kept
    step = np.maximum(n - 1, 1) / (max_samples - 1)
    slot = np.round(rank / step)
    keep = (n <= max_samples) | (np.round(slot * step) == rank)
    kept = rows[keep]
    return EgoTracks(
        demo=kept["demo"].to_numpy(dtype=np.int64),
        x=kept["x"].to_numpy(dtype=np.float32),
        y=kept["y"].to_numpy(dtype=np.float32),
        speed=kept["speed"].to_numpy(dtype=np.float32),
        n_lanes=int(n_lanes),
        lane_width_m=float(lane_width_m),
    )
