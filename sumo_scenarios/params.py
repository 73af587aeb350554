"""The highway scenario's parameters (:class:`ScenarioParams`) and their validation.

The road's default geometry (five lanes, lane width, vehicle size, edge id) comes
from :mod:`bcirl.driving.road`; a scenario may change the lanes and their width
(``bcirl generate --lanes``, ``--lane-width``) or drive on a straight edge of a
network of the user's own (``net_file``, ``edge_id``; SUMO only, read with
:func:`sumo_scenarios.network.read_edge`). This module adds what makes it a
scenario: the course length, the traffic, the ego's start and limits, the time
step and the limit.

Frame: the road frame of :mod:`bcirl.driving.road` (``x`` [m] along the road
from the start of the course, ``y`` [m] to the left from the right road edge,
lane 0 = rightmost, vehicle centres); the course is ``0 <= x <= course_length_m``.
The ego vehicle has the id :data:`EGO_ID`, the other vehicles
``OTHER_ID_FORMAT.format(i)`` (``veh000``, ...).

Traffic zone: the other vehicles start inside
``traffic_start_m <= x_centre <= traffic_end_m``. By default the zone ends at
``course_length_m * (1 - vehicle_speed_mps / ego_max_speed_mps)``, the farthest
start the ego can still catch before the end of the course at its top speed, so
that every car is met. More vehicles than fit the zone is an impossible
scenario (``ValueError``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from bcirl.driving.road import (
    DEFAULT_EDGE_ID,
    LANE_WIDTH_M,
    N_LANES,
    VEHICLE_LENGTH_M,
    VEHICLE_WIDTH_M,
)

EGO_ID = "ego"
OTHER_ID_FORMAT = "veh{:03d}"
#: how the other vehicles drive: ``constant`` (the paper's) or ``native`` (the
#: simulator's own drivers: SUMO's Krauss/SL2015, highway-env's IDM/MOBIL)
TRAFFIC_MODES = ("constant", "native")
#: older names of a traffic mode -> the mode (``ScenarioParams`` maps them)
TRAFFIC_ALIASES = {"sumo": "native"}

#: Course length of the committed network (``data/highway.net.xml``) [m].
DEFAULT_COURSE_LENGTH_M = 1000.0
#: Edge speed limit [m/s]; above every vehicle's own maximum speed, so it never binds.
ROAD_SPEED_LIMIT_MPS = 40.0
#: The ego's largest acceleration [m/s^2] (its vType's ``accel``).
EGO_MAX_ACCEL_MPS2 = 3.0
#: The ego's largest braking deceleration [m/s^2] (its vType's ``decel``).
EGO_MAX_DECEL_MPS2 = 6.0
#: The ego's largest lateral speed [m/s] (its vType's ``maxSpeedLat``).
EGO_MAX_LATERAL_SPEED_MPS = 3.0


@dataclass(frozen=True)
class ScenarioParams:
    """Parameters of the highway scenario, each with its default.

    Attributes:
        course_length_m: length of the course [m]; the goal is its far end.
        lane_width_m: lane width [m] (of each of the ``n_lanes`` lanes).
        n_lanes: lanes of the road (default :data:`~bcirl.driving.road.N_LANES`).
        n_vehicles: number of other vehicles (0 allowed).
        vehicle_speed_mps: speed of the other vehicles [m/s] (constant in the
            default traffic mode; their desired speed in traffic mode ``native``).
        traffic: ``"constant"`` (the paper: constant speed, no lane changes, they
            do not react to the ego) or ``"native"`` (the simulator's own
            drivers, so they react: in SUMO Krauss car following and SL2015
            sublane lane changes, in highway-env IDM and MOBIL); its older name
            ``"sumo"`` (:data:`TRAFFIC_ALIASES`) is taken as ``"native"``.
        ego_max_speed_mps: top speed of the ego [m/s].
        ego_start_speed_mps: speed of the ego at departure [m/s].
        ego_start_lane: lane of the ego at departure (0 = rightmost);
            ``None`` = the middle lane ``n_lanes // 2`` (lane 2 of five), resolved
            at construction, so the field always holds a lane.
        vehicle_length_m: length of every vehicle, ego included [m]
            (a grid cell is one car length).
        vehicle_width_m: width of every vehicle [m].
        min_gap_m: smallest bumper-to-bumper gap between two other vehicles of
            one lane at the start [m].
        traffic_start_m: smallest start x (centre) of another vehicle [m].
        traffic_end_m: largest start x (centre) of another vehicle [m];
            ``None`` = ``course_length_m * (1 - vehicle_speed_mps /
            ego_max_speed_mps)``.
        step_length_s: simulation step [s]; every step is recorded.
        time_limit_s: longest episode [s].
        lateral_resolution_m: SUMO sublane width [m] (``--lateral-resolution``).
        net_file: a SUMO network of the user's own (absolute path), or ``None``
            for the scenario's generated straight road; its edge ``edge_id``
            gives ``n_lanes``, ``lane_width_m`` and the course (SUMO only).
        edge_id: the road's SUMO edge.
    """

    course_length_m: float = DEFAULT_COURSE_LENGTH_M
    lane_width_m: float = LANE_WIDTH_M
    n_lanes: int = N_LANES
    n_vehicles: int = 15
    vehicle_speed_mps: float = 20.0
    traffic: str = "constant"
    ego_max_speed_mps: float = 30.0
    ego_start_speed_mps: float = 25.0
    ego_start_lane: int | None = None
    vehicle_length_m: float = VEHICLE_LENGTH_M
    vehicle_width_m: float = VEHICLE_WIDTH_M
    min_gap_m: float = 10.0
    traffic_start_m: float = 40.0
    traffic_end_m: float | None = None
    step_length_s: float = 0.1
    time_limit_s: float = 90.0
    lateral_resolution_m: float = 0.8
    net_file: str | None = None
    edge_id: str = DEFAULT_EDGE_ID

    def __post_init__(self) -> None:
        if self.ego_start_lane is None and _is_int(self.n_lanes):
            # a derived default, resolved once so that the manifest holds a lane
            object.__setattr__(self, "ego_start_lane", int(self.n_lanes) // 2)
        if isinstance(self.traffic, str) and self.traffic in TRAFFIC_ALIASES:
            object.__setattr__(self, "traffic", TRAFFIC_ALIASES[self.traffic])
        validate_params(self)

    @property
    def road_width_m(self) -> float:
        """Width of the carriageway [m]."""
        return self.n_lanes * self.lane_width_m

    @property
    def traffic_zone_m(self) -> tuple[float, float]:
        """``(first, last)`` admissible start x of another vehicle's centre [m]."""
        end = self.traffic_end_m
        if end is None:
            end = self.course_length_m * (
                1.0 - self.vehicle_speed_mps / self.ego_max_speed_mps
            )
        return float(self.traffic_start_m), float(end)

    @property
    def capacity(self) -> int:
        """Most other vehicles that fit the traffic zone with ``min_gap_m``."""
        first, last = self.traffic_zone_m
        spacing = self.vehicle_length_m + self.min_gap_m
        if last < first:
            return 0
        return self.n_lanes * (int(np.floor((last - first) / spacing + 1e-9)) + 1)

    @property
    def max_steps(self) -> int:
        """Number of simulation steps within the time limit."""
        return int(round(self.time_limit_s / self.step_length_s))

    def to_dict(self) -> dict[str, Any]:
        """The parameters as a JSON-ready dict (for the dataset manifest)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> ScenarioParams:
        """Build from :meth:`to_dict` output; ``ValueError`` on unknown keys."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - names)
        if unknown:
            raise ValueError(f"unknown scenario parameter(s): {', '.join(unknown)}")
        return cls(**values)


def _is_int(value: Any) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


def check_positive(name: str, value: float) -> None:
    """Raise ``ValueError`` unless ``value`` is finite and positive.

    Args:
        name: the parameter's name (for the message).
        value: its value.

    Raises:
        ValueError: ``value`` is not finite or not positive.
    """
    if not np.isfinite(value) or value <= 0:
        raise ValueError(f"scenario parameter {name} must be positive, got {value!r}")


def validate_params(params: ScenarioParams) -> None:
    """Raise a one-line ``ValueError`` naming the first impossible parameter.

    Args:
        params: the scenario parameters.

    Raises:
        ValueError: a non-positive length, width, speed or step; a traffic mode
            other than :data:`TRAFFIC_MODES`; an ego start lane outside the
            road's lanes; a lane narrower than a vehicle; other vehicles not
            slower than the ego's top speed; more vehicles than fit the traffic
            zone; a traffic zone outside the course.
    """
    for name in (
        "course_length_m",
        "lane_width_m",
        "vehicle_speed_mps",
        "ego_max_speed_mps",
        "vehicle_length_m",
        "vehicle_width_m",
        "step_length_s",
        "time_limit_s",
        "lateral_resolution_m",
    ):
        check_positive(name, float(getattr(params, name)))
    if not _is_int(params.n_vehicles):
        raise ValueError(
            f"scenario parameter n_vehicles must be an integer, "
            f"got {params.n_vehicles!r}"
        )
    if params.n_vehicles < 0:
        raise ValueError(
            f"scenario parameter n_vehicles must be >= 0, got {params.n_vehicles}"
        )
    if params.traffic not in TRAFFIC_MODES:
        raise ValueError(
            f"unknown traffic mode {params.traffic!r} "
            f"(choose from {', '.join(TRAFFIC_MODES)})"
        )
    if not _is_int(params.n_lanes) or params.n_lanes < 1:
        raise ValueError(
            f"the road needs an integer number of lanes >= 1, got {params.n_lanes!r}"
        )
    if params.ego_start_lane not in range(params.n_lanes):
        raise ValueError(
            f"ego_start_lane must be in 0..{params.n_lanes - 1}, "
            f"got {params.ego_start_lane!r}"
        )
    if not isinstance(params.edge_id, str) or not params.edge_id:
        raise ValueError(f"edge_id must be a non-empty string, got {params.edge_id!r}")
    if not 0 <= params.ego_start_speed_mps <= params.ego_max_speed_mps:
        raise ValueError(
            "ego_start_speed_mps must be in [0, ego_max_speed_mps], "
            f"got {params.ego_start_speed_mps!r}"
        )
    if params.min_gap_m < 0:
        raise ValueError(f"min_gap_m must be >= 0, got {params.min_gap_m!r}")
    if params.vehicle_width_m >= params.lane_width_m:
        raise ValueError(
            f"lane_width_m {params.lane_width_m} must exceed "
            f"vehicle_width_m {params.vehicle_width_m}"
        )
    if params.vehicle_speed_mps >= params.ego_max_speed_mps:
        raise ValueError(
            f"vehicle_speed_mps {params.vehicle_speed_mps} must be below "
            f"ego_max_speed_mps {params.ego_max_speed_mps} "
            "(the ego is the faster vehicle)"
        )
    if params.course_length_m < 10 * params.vehicle_length_m:
        raise ValueError(
            f"course_length_m {params.course_length_m} is shorter than "
            f"ten vehicle lengths"
        )
    if params.lateral_resolution_m > params.lane_width_m:
        raise ValueError("lateral_resolution_m must not exceed lane_width_m")
    steps = params.time_limit_s / params.step_length_s
    if abs(steps - round(steps)) > 1e-6:
        raise ValueError(
            f"time_limit_s {params.time_limit_s} is not a whole number "
            f"of steps of {params.step_length_s} s"
        )
    if params.n_vehicles > 0:
        first, last = params.traffic_zone_m
        half = params.vehicle_length_m / 2
        if (
            first < params.vehicle_length_m + half
            or last > params.course_length_m - half
        ):
            raise ValueError(
                f"traffic zone [{first:g}, {last:g}] m must lie inside the course, "
                "ahead of the ego's start"
            )
        if params.n_vehicles > params.capacity:
            raise ValueError(
                f"{params.n_vehicles} vehicles do not fit the traffic zone "
                f"[{first:g}, {last:g}] m with min_gap_m {params.min_gap_m:g} "
                f"(at most {params.capacity})"
            )
