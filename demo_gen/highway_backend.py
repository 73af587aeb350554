"""highway-env backend: runs one episode of the highway scenario with a scripted ego.

The same :class:`~sumo_scenarios.ScenarioParams` and the same controllers as the
libsumo backend (:mod:`demo_gen.sumo_backend`), in highway-env (Farama, gymnasium
API) instead of SUMO. One episode is one :class:`CourseEnv`, created, reset with
a seed and stepped headless; nothing is rendered unless a frame is asked for.

Road: five straight highway-env lanes (:class:`highway_env.road.lane.StraightLane`)
of the scenario's ``lane_width_m``; the course runs from ``x = 0`` to
``course_length_m`` (the lanes reach :data:`ROAD_MARGIN_M` beyond both ends, so
that every vehicle is always on a lane).

Frames. highway-env's world frame has ``y`` growing to the right of the driving
direction (down on screen) and lane indices counting from the left (top) lane;
its headings are angles in that frame. The toolkit's road frame
(:mod:`demo_gen.controllers.base`) has ``y`` to the LEFT from the right road
edge, lane 0 = rightmost and counter-clockwise headings. Lane ``i`` of
highway-env (from the left) has its centre at ``y_hw = (i + 0.5) * lane_width_m``,
so (:func:`to_road_frame`)::

    x = x_hw,   y = n_lanes * lane_width_m - y_hw,
    lane = n_lanes - 1 - i,   heading = -heading_hw.

Positions are vehicle centres in both (highway-env's ``position`` is the centre).

Traffic: the other vehicles start where :func:`sumo_scenarios.place_traffic`
puts them for the episode seed, exactly as in SUMO (the same generator, drawn
in the same order), so an episode meets the same traffic in both simulators.
In traffic mode ``constant`` (the default) they are
:class:`ConstantSpeedVehicle`: constant speed, no steering, no lane change, no
reaction to the ego. In mode ``sumo`` -- "the simulator's own drivers" -- they
are highway-env's :class:`~highway_env.vehicle.behavior.IDMVehicle` (IDM car
following and MOBIL lane changes, reacting to the ego), with the scenario's
vehicle speed as their target speed.

Ego: continuous control through highway-env's ``ContinuousAction``
(acceleration and front-wheel steering of its kinematic bicycle model). A
low-level controller (:func:`steering_for`) turns the controllers' lateral-speed
command into a steering angle: it points the velocity (heading plus slip angle
``beta``) at ``asin(v_lat / v)``, so that the ego moves ``v_lat * dt`` sideways
in the step, as SUMO's ``changeSublane`` does; the acceleration command is
applied as it is. The ego's limits are SUMO's (:func:`limits_for`).

Timing: ``simulation_frequency = policy_frequency = 1 / step_length_s``: one
simulation step per policy step, at SUMO's step length, and one recorded
sample per step (plus ``t = 0``), as in SUMO.

Collisions: highway-env's own crash detection (``RoadObject._is_colliding``,
its rectangle intersection test) run on every pair of vehicles after each
step by :class:`ContactRoad`. As with SUMO's ``--collision.action warn`` the
vehicles go on (they are not ``solid``: no impact push, no crash braking), and
``n_collisions`` counts contact events, one per pair of vehicles and contact.

Episode end: the ego's front reaches ``course_length_m`` (it arrives, as SUMO's
``arrivalPos="max"``, and that state is not recorded), or the time limit passes
(``reached_goal = False``; the batch records it as failed with the trajectory
kept). Other vehicles whose front passed the end leave the road, as in SUMO. A
controller exception or a highway-env error propagates to the caller.
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from bcirl.driving.road import N_LANES
from demo_gen.controllers import (
    Command,
    Controller,
    Observation,
    Others,
    Road,
    VehicleLimits,
    VehicleState,
    apply_limits,
)
from sumo_scenarios import EGO_ID, ScenarioParams, Traffic, place_traffic

logger = logging.getLogger(__name__)

SIMULATOR = "highway-env"
TIME_LIMIT_REASON = "time limit"
#: Lanes reach this far beyond both ends of the course [m].
ROAD_MARGIN_M = 60.0
#: Largest front-wheel steering angle of the ego [rad] (highway-env's default).
MAX_STEERING_RAD = math.pi / 4
#: Largest velocity angle the lateral controller asks for [rad].
MAX_COURSE_ANGLE_RAD = 0.5
#: Speed below which the lateral controller holds the heading [m/s].
MIN_STEER_SPEED_MPS = 0.5
#: Rendered frame size [px] and scale [px/m].
FRAME_WIDTH_PX = 1200
FRAME_HEIGHT_PX = 200
FRAME_SCALING = 6.0


@dataclass(frozen=True)
class EpisodeResult:
    """What one episode produced (the fields of the SUMO backend's result).

    Attributes:
        columns: trajectory columns of DESIGN.md without ``episode_id``
            (arrays of equal length, one entry per vehicle per sampled step).
        n_steps: number of recorded ego samples (steps + 1 for ``t = 0``).
        n_collisions: contact events found by highway-env's crash detection.
        reached_goal: whether the ego arrived at the far end.
        final_x_m: last recorded ego x [m].
        duration_s: simulated time of the episode [s].
        frame: ``[H, W, 3]`` uint8 RGB frame rendered at ``frame_at_s``, or
            ``None`` (no frame asked for, or the episode ended before).
    """

    columns: dict[str, np.ndarray]
    n_steps: int
    n_collisions: int
    reached_goal: bool
    final_x_m: float
    duration_s: float
    frame: np.ndarray | None = None


def limits_for(params: ScenarioParams) -> VehicleLimits:
    """The ego's kinematic limits: the same as in SUMO (its vType's values)."""
    return VehicleLimits(
        max_speed_mps=params.ego_max_speed_mps,
        max_accel_mps2=3.0,
        max_decel_mps2=6.0,
        max_lateral_speed_mps=3.0,
    )


def to_road_frame(
    x_hw: np.ndarray,
    y_hw: np.ndarray,
    heading_hw: np.ndarray,
    lane_hw: np.ndarray,
    lane_width_m: float,
    n_lanes: int = N_LANES,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Convert highway-env world coordinates to the toolkit's road frame.

    Args:
        x_hw: ``[n]`` highway-env x [m].
        y_hw: ``[n]`` highway-env y [m] (to the right of the driving direction).
        heading_hw: ``[n]`` highway-env heading [rad].
        lane_hw: ``[n]`` highway-env lane index (0 = leftmost).
        lane_width_m: lane width [m].
        n_lanes: number of lanes.

    Returns:
        ``(x, y, heading, lane)``: y to the left from the right road edge,
        counter-clockwise heading, lane 0 = rightmost.
    """
    x = np.asarray(x_hw, dtype=float)
    y = n_lanes * lane_width_m - np.asarray(y_hw, dtype=float)
    heading = -np.asarray(heading_hw, dtype=float)
    lane = (n_lanes - 1) - np.asarray(lane_hw, dtype=np.int64)
    return x, y, heading, lane


def steering_for(
    lateral_speed_mps: float,
    speed_mps: float,
    heading_rad: float,
    length_m: float,
    max_steering_rad: float = MAX_STEERING_RAD,
) -> float:
    """Front-wheel steering angle (highway-env frame) that tracks a lateral speed.

    highway-env's kinematic bicycle moves along ``heading + beta`` with
    ``beta = atan(tan(delta) / 2)``. This picks ``beta`` so that the velocity
    points at ``psi* = asin(v_lat / v)`` (toolkit frame), then
    ``delta = atan(2 tan(beta))``, clipped to ``max_steering_rad``. The heading
    then follows ``psi*`` within about one step at highway speeds (its gain per
    step is ``v dt / (length / 2)``).

    Args:
        lateral_speed_mps: wanted lateral speed [m/s], positive to the LEFT.
        speed_mps: current speed [m/s].
        heading_rad: current heading in the toolkit frame [rad] (ccw).
        length_m: vehicle length [m] (unused but for documentation of the model).
        max_steering_rad: steering limit [rad].

    Returns:
        Steering angle in highway-env's frame [rad] (positive turns right in the
        toolkit frame).
    """
    del length_m
    if speed_mps < MIN_STEER_SPEED_MPS:
        course = heading_rad
    else:
        ratio = min(max(lateral_speed_mps / speed_mps, -1.0), 1.0)
        course = min(max(math.asin(ratio), -MAX_COURSE_ANGLE_RAD), MAX_COURSE_ANGLE_RAD)
    beta_road = course - heading_rad
    beta_max = math.atan(0.5 * math.tan(max_steering_rad))
    beta_road = min(max(beta_road, -beta_max), beta_max)
    delta_hw = -math.atan(2.0 * math.tan(beta_road))
    return float(min(max(delta_hw, -max_steering_rad), max_steering_rad))


def _normalised(value: float, low: float, high: float) -> float:
    """``value`` in ``[low, high]`` mapped to ``[-1, 1]`` (ContinuousAction's input)."""
    return float(np.clip(2.0 * (value - low) / (high - low) - 1.0, -1.0, 1.0))


# ---------------------------------------------------------------------------
# highway-env classes (imported lazily: highway_env is only needed here)


_classes: dict[str, Any] = {}


def _highway() -> dict[str, Any]:
    """Build the highway-env subclasses once per process."""
    if _classes:
        return _classes
    import highway_env  # noqa: F401  (registers the package's envs)
    from highway_env.envs.common.abstract import AbstractEnv
    from highway_env.road.lane import LineType, StraightLane
    from highway_env.road.road import Road as HwRoad
    from highway_env.road.road import RoadNetwork
    from highway_env.vehicle.behavior import IDMVehicle
    from highway_env.vehicle.kinematics import Vehicle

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
        """Five parallel straight lanes; the closest lane found by arithmetic.

        highway-env's ``get_closest_lane_index`` scores every lane by distance
        and heading (half of an episode's time); for parallel straight lanes of
        one heading its answer is the lane whose band holds ``y``, computed
        here directly.
        """

        lane_width_m: float = 1.0

        def get_closest_lane_index(
            self, position: np.ndarray, heading: float | None = None
        ) -> tuple:
            """``("start", "end", i)``: the lane whose band holds ``position[1]``."""
            i = int(position[1] // self.lane_width_m)
            return ("start", "end", min(max(i, 0), N_LANES - 1))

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
            start, end = -ROAD_MARGIN_M, params.course_length_m + ROAD_MARGIN_M
            for i in range(N_LANES):
                y_c = (i + 0.5) * width
                line_left = LineType.CONTINUOUS_LINE if i == 0 else LineType.STRIPED
                line_right = (
                    LineType.CONTINUOUS_LINE if i == N_LANES - 1 else LineType.NONE
                )
                network.add_lane(
                    "start",
                    "end",
                    StraightLane(
                        [start, y_c],
                        [end, y_c],
                        width=width,
                        line_types=(line_left, line_right),
                        speed_limit=40.0,
                    ),
                )
            self.road = ContactRoad(
                network=network, np_random=self.np_random, record_history=False
            )
            self.road.contacts = set()
            ego = self.action_type.vehicle_class(
                self.road,
                [params.vehicle_length_m / 2, _hw_y(params.ego_start_lane, width)],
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
                position = [float(x), _hw_y(int(lane), width)]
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

    _classes.update(
        ConstantSpeedVehicle=ConstantSpeedVehicle,
        CourseNetwork=CourseNetwork,
        ContactRoad=ContactRoad,
        CourseEnv=CourseEnv,
        IDMVehicle=IDMVehicle,
    )
    return _classes


def _hw_y(lane: int, lane_width_m: float) -> float:
    """highway-env y of the centre of toolkit lane ``lane`` (0 = rightmost)."""
    return (N_LANES - 1 - lane + 0.5) * lane_width_m


def _shape(vehicle: Any, params: ScenarioParams, vehicle_id: str) -> None:
    """Give a highway-env vehicle the scenario's size, an id, no solid body."""
    vehicle.LENGTH = float(params.vehicle_length_m)
    vehicle.WIDTH = float(params.vehicle_width_m)
    vehicle.diagonal = math.hypot(vehicle.LENGTH, vehicle.WIDTH)
    vehicle.solid = False
    vehicle.vehicle_id = vehicle_id


def constant_speed_vehicle_class() -> type:
    """highway-env's constant-speed traffic class of this backend."""
    return _highway()["ConstantSpeedVehicle"]


def make_env(params: ScenarioParams, seed: int, render_mode: str | None = None) -> Any:
    """The reset :class:`CourseEnv` of one episode.

    The episode seed places the traffic (``np.random.default_rng(seed)``, as in
    :func:`sumo_scenarios.write_episode_files`), and the next draw of that
    generator seeds highway-env (``reset(seed=...)``, as it seeds SUMO).

    Args:
        params: scenario parameters.
        seed: episode seed (>= 0).
        render_mode: ``None`` or ``"rgb_array"``.

    Returns:
        The environment, after ``reset``.

    Raises:
        ValueError: a negative seed, or a step length highway-env cannot use.
    """
    if int(seed) < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    rng = np.random.default_rng(int(seed))
    traffic = place_traffic(params, rng)
    env_seed = int(rng.integers(0, 2**31 - 1))
    if render_mode is not None:
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
        os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
    env = _highway()["CourseEnv"](params, traffic, render_mode=render_mode)
    env.reset(seed=env_seed)
    return env


def run_episode(
    params: ScenarioParams,
    controller: Controller,
    seed: int,
    limits: VehicleLimits | None = None,
    frame_at_s: float | None = None,
) -> EpisodeResult:
    """Simulate one episode in highway-env with ``controller`` driving the ego.

    Args:
        params: scenario parameters.
        controller: the ego's controller (one instance for this episode).
        seed: episode seed (see :func:`make_env`).
        limits: the ego's limits (default :func:`limits_for`).
        frame_at_s: if given, render one ``rgb_array`` frame (headless) at the
            first step at or after this time [s]; rendering happens only then.

    Returns:
        The recorded episode.

    Raises:
        Exception: whatever the controller or highway-env raises.
    """
    limits = limits or limits_for(params)
    env = make_env(
        params, seed, render_mode=None if frame_at_s is None else "rgb_array"
    )
    try:
        return _drive(env, params, controller, limits, frame_at_s)
    finally:
        env.close()


def _drive(
    env: Any,
    params: ScenarioParams,
    controller: Controller,
    limits: VehicleLimits,
    frame_at_s: float | None,
) -> EpisodeResult:
    dt = params.step_length_s
    width = params.lane_width_m
    road = Road(N_LANES, width, params.course_length_m)
    hw_road = env.road
    ego = env.vehicle
    accel_range = (-limits.max_decel_mps2, limits.max_accel_mps2)
    parts: dict[str, list[np.ndarray]] = {
        k: []
        for k in (
            "t",
            "vehicle_id",
            "is_ego",
            "x",
            "y",
            "lane",
            "speed",
            "heading",
            "length",
            "width",
        )
    }
    active: set[tuple[str, str]] = set()
    n_collisions = 0
    reached = False
    last_x = 0.0
    steps = 0
    frame = None
    while True:
        t = round(steps * dt, 9)
        if ego.position[0] + ego.LENGTH / 2 >= params.course_length_m:
            reached = True
            break
        vehicles = hw_road.vehicles
        n = len(vehicles)
        x, y, heading, lane = to_road_frame(
            np.fromiter((v.position[0] for v in vehicles), float, n),
            np.fromiter((v.position[1] for v in vehicles), float, n),
            np.fromiter((v.heading for v in vehicles), float, n),
            np.fromiter((v.lane_index[2] for v in vehicles), np.int64, n),
            width,
        )
        speed = np.fromiter((v.speed for v in vehicles), float, n)
        length = np.fromiter((v.LENGTH for v in vehicles), float, n)
        wid = np.fromiter((v.WIDTH for v in vehicles), float, n)
        ids = [v.vehicle_id for v in vehicles]
        is_ego = np.fromiter((v is ego for v in vehicles), bool, n)
        for key, value in (
            ("t", np.full(n, t)),
            ("vehicle_id", np.asarray(ids, dtype=object)),
            ("is_ego", is_ego),
            ("x", x),
            ("y", y),
            ("lane", lane),
            ("speed", speed),
            ("heading", heading),
            ("length", length),
            ("width", wid),
        ):
            parts[key].append(value)
        e = int(np.flatnonzero(is_ego)[0])
        last_x = float(x[e])
        if frame_at_s is not None and frame is None and t >= frame_at_s - 1e-9:
            frame = _render(env)
        if steps >= params.max_steps:
            break
        other = ~is_ego
        obs = Observation(
            t_s=t,
            dt_s=dt,
            ego=VehicleState(
                float(x[e]),
                float(y[e]),
                int(lane[e]),
                float(speed[e]),
                float(heading[e]),
                float(length[e]),
                float(wid[e]),
            ),
            others=Others(
                tuple(i for i, o in zip(ids, other, strict=True) if o),
                x[other],
                y[other],
                lane[other],
                speed[other],
                heading[other],
                length[other],
                wid[other],
            ),
            road=road,
        )
        command = controller.act(obs)
        if not isinstance(command, Command):
            raise TypeError(
                f"controller returned {type(command).__name__}, not a Command"
            )
        command = apply_limits(command, obs, limits)
        steer = steering_for(
            command.lateral_speed_mps,
            obs.ego.speed_mps,
            obs.ego.heading_rad,
            obs.ego.length_m,
        )
        env.step(
            np.array(
                [
                    _normalised(command.acceleration_mps2, *accel_range),
                    _normalised(steer, -MAX_STEERING_RAD, MAX_STEERING_RAD),
                ]
            )
        )
        steps += 1
        n_collisions += len(hw_road.contacts - active)
        active = hw_road.contacts
        hw_road.vehicles = [
            v
            for v in hw_road.vehicles
            if v is ego or v.position[0] + v.LENGTH / 2 < params.course_length_m
        ]
    columns = {}
    for key, chunks in parts.items():
        columns[key] = (
            np.concatenate(chunks)
            if chunks
            else np.zeros(0, dtype=object if key == "vehicle_id" else float)
        )
    columns["lane"] = columns["lane"].astype(np.int64)
    columns["is_ego"] = columns["is_ego"].astype(bool)
    n_ego = int(columns["is_ego"].sum())
    return EpisodeResult(
        columns,
        n_ego,
        n_collisions,
        reached,
        last_x,
        float(round(steps * dt, 9)),
        frame,
    )


def _render(env: Any) -> np.ndarray:
    """Render the current state offscreen as an RGB array.

    highway-env's viewer draws nothing when ``SDL_VIDEODRIVER`` is ``dummy``;
    with offscreen rendering it needs no display, so the viewer is enabled
    again after it was created headless.
    """
    if env.viewer is None:
        env.render()
    env.viewer.enabled = True
    return np.asarray(env.render(), dtype=np.uint8).copy()


def render_frame(
    params: ScenarioParams, controller: Controller, seed: int, at_s: float
) -> np.ndarray:
    """One headless ``rgb_array`` frame of an episode at time ``at_s`` (figures).

    Args:
        params: scenario parameters.
        controller: the ego's controller.
        seed: episode seed.
        at_s: simulated time of the frame [s] (the first step at or after it).

    Returns:
        ``[H, W, 3]`` uint8 RGB image.

    Raises:
        ValueError: the episode ended before ``at_s``.
    """
    result = run_episode(params, controller, seed, frame_at_s=at_s)
    if result.frame is None:
        raise ValueError(
            f"the episode ended at {result.duration_s:g} s, "
            f"before the frame time {at_s:g} s"
        )
    return result.frame


def save_frame_png(frame: np.ndarray, path: str | os.PathLike) -> None:
    """Write an RGB frame as a PNG file, atomically."""
    import tempfile
    from pathlib import Path

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=out.parent, prefix=f".{out.name}.", suffix=".png")
    os.close(fd)
    try:
        plt.imsave(tmp, frame)
        os.replace(tmp, out)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
