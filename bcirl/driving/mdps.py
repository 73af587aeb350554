"""The two driving MDPs, by name: which feature sets each has, and gridding by name.

* ``paper`` (:mod:`bcirl.driving.grid`): the paper's six-action grid of
  car-length cells with its 0.95 success model; ``reproduce driving-grid``
  is defined on it.
* ``kinematic`` (:mod:`bcirl.driving.kinematic`): lane x cell x speed level at
  a fixed decision interval, in windows, for drivers that differ in speed,
  time gaps, acceleration and lane changes; the default of ``bcirl fit``
  and of the simulator reproductions (docs/ARCHITECTURE.md).

See docs/ARCHITECTURE.md, "The two driving MDPs".
"""

from __future__ import annotations

from typing import Any

import numpy as np

from bcirl.driving.features import FEATURE_SETS
from bcirl.driving.grid import DrivingGrid
from bcirl.driving.gridding import grid_dataset, road_from_data
from bcirl.driving.kinematic import KinematicGrid
from bcirl.driving.kinematic_features import KINEMATIC_FEATURE_SETS
from bcirl.driving.kinematic_gridding import grid_kinematic

#: the driving MDPs (the fit defaults to ``kinematic``: docs/ARCHITECTURE.md)
MDPS: tuple[str, ...] = ("paper", "kinematic")
#: the feature sets of each MDP, its default first
MDP_FEATURE_SETS: dict[str, tuple[str, ...]] = {
    "kinematic": KINEMATIC_FEATURE_SETS,
    "paper": FEATURE_SETS,
}
#: every feature set of any MDP, each once
ALL_FEATURE_SETS: tuple[str, ...] = tuple(
    dict.fromkeys(s for sets in MDP_FEATURE_SETS.values() for s in sets)
)


def check_mdp(mdp: str, feature_set: str | None = None) -> str:
    """The feature set of ``mdp`` (its default when ``None``), validated.

    Raises:
        ValueError: an unknown MDP, or a feature set it does not have.
    """
    if mdp not in MDPS:
        raise ValueError(f"unknown MDP {mdp!r}; choose {' or '.join(MDPS)}")
    sets = MDP_FEATURE_SETS[mdp]
    if feature_set is None:
        return sets[0]
    if feature_set not in sets:
        raise ValueError(
            f"unknown feature set {feature_set!r} for the {mdp} MDP; choose "
            f"{' or '.join(sets)}"
        )
    return feature_set


def grid_from_dict(data: dict) -> DrivingGrid | KinematicGrid:
    """The grid a run recorded (``grid.to_dict()``): kinematic or the paper's."""
    if data.get("mdp") == "kinematic":
        return KinematicGrid.from_dict(data)
    return DrivingGrid.from_dict(data)


def grid_any(
    dataset: Any,
    mdp: str = "paper",
    feature_set: str | None = None,
    *,
    grid: DrivingGrid | KinematicGrid | None = None,
    cell_length_m: float | None = None,
    dt_s: float | None = None,
) -> Any:
    """Grid ``dataset`` into the MDP ``mdp`` (a run's ``grid`` if given).

    ``cell_length_m`` [m] and ``dt_s`` [s] set the kinematic MDP's resolution
    (:func:`~bcirl.driving.kinematic_gridding.grid_kinematic`; ``None``: its
    defaults); a run's ``grid`` fixes them instead.

    ``mdp`` defaults to ``paper`` for the configs of runs that predate the
    kinematic MDP, which recorded no MDP.

    Returns:
        A :class:`~bcirl.driving.kinematic_gridding.KinematicDataset` or a
        :class:`~bcirl.driving.gridding.GriddedDataset`.

    Raises:
        ValueError: bad options or data, or a grid of the other MDP.
    """
    feature_set = check_mdp(mdp, feature_set)
    if grid is not None and isinstance(grid, KinematicGrid) != (mdp == "kinematic"):
        raise ValueError(f"the run's grid is not one of the {mdp} MDP")
    resolution = {
        k: float(v)
        for k, v in (("cell_length_m", cell_length_m), ("dt_s", dt_s))
        if v is not None
    }
    if mdp == "kinematic":
        return grid_kinematic(dataset, feature_set, grid=grid, **resolution)  # type: ignore[arg-type]
    if resolution:
        raise ValueError(
            "the cell length and the decision interval need --mdp kinematic"
        )
    if grid is not None:
        return grid_dataset(dataset, feature_set, grid=grid)  # type: ignore[arg-type]
    n_lanes, width = road_from_data(dataset, _lanes_seen(dataset))
    return grid_dataset(dataset, feature_set, n_lanes=n_lanes, lane_width_m=width)


def _lanes_seen(dataset: Any) -> int:
    """The highest lane index of the dataset's trajectories plus one (1 if none)."""
    lanes = getattr(dataset, "trajectories", None)
    if lanes is None or "lane" not in getattr(lanes, "columns", ()):
        return 1
    values = lanes["lane"].to_numpy()
    finite = values[np.isfinite(values.astype(float))] if values.size else values
    return int(finite.max()) + 1 if finite.size and finite.max() >= 0 else 1
