"""The scenario's course as a highway-env environment (:class:`CourseEnv`).

highway-env (Farama, gymnasium API) classes of the highway-env backend
(:mod:`demo_gen.backends.highway`), which imports this module on its first
episode only, because importing highway_env (pygame, gymnasium) is slow.

Road: the scenario's ``n_lanes`` straight highway-env lanes (what highway-env's
own highway envs call ``lanes_count``; :class:`highway_env.road.lane.StraightLane`)
of the scenario's
``lane_width_m``, from ``x = -ROAD_MARGIN_M`` to ``course_length_m +
ROAD_MARGIN_M``, so that every vehicle is always on a lane.

Frame: highway-env's world frame, ``y`` growing to the right of the driving
direction, lane indices from the left (top) lane; lane ``i`` has its centre at
``y_hw = (i + 0.5) * lane_width_m``. :func:`demo_gen.backends.highway.to_road_frame`
converts to the road frame of :mod:`bcirl.driving.road`.

Traffic: in mode ``constant`` :class:`ConstantSpeedVehicle` (constant speed, no
steering, no lane change, no reaction to the ego); in mode ``native`` highway-env's
:class:`~highway_env.vehicle.behavior.IDMVehicle` (IDM and MOBIL, reacting to the
ego) with the scenario's vehicle speed as target speed. Vehicles are not
``solid``; :class:`ContactRoad` records contacts instead of crashing.
"""

from __future__ import annotations

import math
from typing import Any

import highway_env  # noqa: F401  (registers the package's envs)
import numpy as np
from highway_env.envs.common.abstract import AbstractEnv
from highway_env.road.lane import LineType, StraightLane
from highway_env.road.road import Road as HwRoad
from highway_env.road.road import RoadNetwork
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.kinematics import Vehicle

from bcirl.driving.road import lane_centre_y
from demo_gen.backends.base import limits_for
from demo_gen.backends.highway import MAX_STEERING_RAD
from sumo_scenarios import EGO_ID, ROAD_SPEED_LIMIT_MPS, ScenarioParams, Traffic

#: Lanes reach this far beyond both ends of the course [m].
ROAD_MARGIN_M = 60.0
#: Rendered frame size [px] and scale [px/m].
FRAME_WIDTH_PX = 1200
FRAME_HEIGHT_PX = 200
FRAME_SCALING = 6.0


class ConstantSpeedVehicle(Vehicle):
    """A vehicle that keeps its speed and lane: no steering, no braking.

    highway-env has no such class (its ``Vehicle`` brakes after a crash and
    its behaviour classes follow and change lanes); this is the paper's
    traffic, which does not react to the ego.
    """

    def act(self, action: dict | str | None = None) -> None:
        """Always the null action (zero acceleration, zero steering)."""
        self.action = {"steering": 0.0, "acceleration": 0.0}

    def clip_actions(self) -> None:
        """Keep the null action even after a contact."""
        self.action = {"steering": 0.0, "acceleration": 0.0}


class CourseNetwork(RoadNetwork):
    """Parallel straight lanes; the closest lane found by arithmetic.

    highway-env's ``get_closest_lane_index`` scores every lane by distance
    and heading (half of an episode's time); for parallel straight lanes of
    one heading its answer is the lane whose band holds ``y``, computed
    here directly.
    """

    lane_width_m: float = 1.0
    n_lanes: int = 1

    def get_closest_lane_index(
        self, position: np.ndarray, heading: float | None = None
    ) -> tuple:
        """``("start", "end", i)``: the lane whose band holds ``position[1]``."""
        i = int(position[1] // self.lane_width_m)
        return ("start", "end", min(max(i, 0), self.n_lanes - 1))


class ContactRoad(HwRoad):
    """A highway-env road that records contacts instead of crashing.

    After each step it runs highway-env's crash detection
    (``_is_colliding``) on every pair of vehicles and keeps the pairs in
    contact in :attr:`contacts` (ids in sorted order). Vehicles are not
    ``solid``, so a contact neither pushes them apart nor makes them brake.
    """

    contacts: set[tuple[str, str]]

    def step(self, dt: float) -> None:
        """Move every vehicle, then find the pairs in contact."""
        for vehicle in self.vehicles:
            vehicle.step(dt)
        self.contacts = set()
        vehicles = self.vehicles
        n = len(vehicles)
        if n < 2:
            return
        pos = np.array([v.position for v in vehicles])
        reach = np.array([v.diagonal / 2 + abs(v.speed) * dt for v in vehicles])
        dist = np.sqrt(((pos[:, None, :] - pos[None, :, :]) ** 2).sum(-1))
        close = np.triu(dist <= reach[:, None] + reach[None, :], k=1)
        for i, j in zip(*np.nonzero(close), strict=True):
            a, b = vehicles[i], vehicles[j]
            intersecting, _, _ = a._is_colliding(b, dt)
            if intersecting:
                a.hit = b.hit = True
                self.contacts.add(tuple(sorted((a.vehicle_id, b.vehicle_id))))


class CourseEnv(AbstractEnv):
    """The scenario's course as a highway-env environment (headless).

    Args:
        params: scenario parameters.
        traffic: the placed other vehicles.
        render_mode: ``None`` (generation) or ``"rgb_array"`` (frames).
    """

    def __init__(
        self,
        params: ScenarioParams,
        traffic: Traffic,
        render_mode: str | None = None,
    ) -> None:
        self.params = params
        self.traffic = traffic
        self.limits = limits_for(params)
        freq = 1.0 / params.step_length_s
        config = {
            "observation": {
                "type": "AttributesObservation",
                "attributes": ["time"],
            },
            "action": {
                "type": "ContinuousAction",
                "acceleration_range": (
                    -self.limits.max_decel_mps2,
                    self.limits.max_accel_mps2,
                ),
                "steering_range": (-MAX_STEERING_RAD, MAX_STEERING_RAD),
                "clip": True,
            },
            "simulation_frequency": freq,
            "policy_frequency": freq,
            "offscreen_rendering": True,
            "screen_width": FRAME_WIDTH_PX,
            "screen_height": FRAME_HEIGHT_PX,
            "scaling": FRAME_SCALING,
            "centering_position": [0.3, 0.5],
        }
        super().__init__(config=config, render_mode=render_mode)

    def _reset(self) -> None:
        params = self.params
        width = params.lane_width_m
        network = CourseNetwork()
        network.lane_width_m = width
        network.n_lanes = n_lanes = params.n_lanes
        start, end = -ROAD_MARGIN_M, params.course_length_m + ROAD_MARGIN_M
        for i in range(n_lanes):
            y_c = float(lane_centre_y(i, width))
            line_left = LineType.CONTINUOUS_LINE if i == 0 else LineType.STRIPED
            line_right = LineType.CONTINUOUS_LINE if i == n_lanes - 1 else LineType.NONE
            network.add_lane(
                "start",
                "end",
                StraightLane(
                    [start, y_c],
                    [end, y_c],
                    width=width,
                    line_types=(line_left, line_right),
                    speed_limit=ROAD_SPEED_LIMIT_MPS,
                ),
            )
        self.road = ContactRoad(
            network=network, np_random=self.np_random, record_history=False
        )
        self.road.contacts = set()
        ego = self.action_type.vehicle_class(
            self.road,
            [params.vehicle_length_m / 2, _hw_y(params.ego_start_lane, width, n_lanes)],
            0.0,
            params.ego_start_speed_mps,
        )
        _shape(ego, params, EGO_ID)
        ego.color = (50, 200, 0)
        self.controlled_vehicles = [ego]
        self.road.vehicles.append(ego)
        for vid, lane, x, v in zip(
            self.traffic.vehicle_ids,
            self.traffic.lane,
            self.traffic.x_m,
            self.traffic.speed_mps,
            strict=True,
        ):
            position = [float(x), _hw_y(int(lane), width, n_lanes)]
            if params.traffic == "constant":
                other = ConstantSpeedVehicle(self.road, position, 0.0, float(v))
            else:
                other = IDMVehicle(
                    self.road,
                    position,
                    0.0,
                    float(v),
                    target_speed=float(params.vehicle_speed_mps),
                )
                other.randomize_behavior()
            _shape(other, params, vid)
            self.road.vehicles.append(other)

    def _reward(self, action: Any) -> float:
        return 0.0

    def _rewards(self, action: Any) -> dict[str, float]:
        return {}

    def _is_terminated(self) -> bool:
        return False

    def _is_truncated(self) -> bool:
        return False


def _hw_y(lane: int, lane_width_m: float, n_lanes: int) -> float:
    """highway-env y of the centre of road-frame lane ``lane`` (0 = rightmost)."""
    return float(lane_centre_y(n_lanes - 1 - lane, lane_width_m))


def _shape(vehicle: Any, params: ScenarioParams, vehicle_id: str) -> None:
    """Give a highway-env vehicle the scenario's size, an id, no solid body."""
    vehicle.LENGTH = float(params.vehicle_length_m)
    vehicle.WIDTH = float(params.vehicle_width_m)
    vehicle.diagonal = math.hypot(vehicle.LENGTH, vehicle.WIDTH)
    vehicle.solid = False
    vehicle.vehicle_id = vehicle_id
