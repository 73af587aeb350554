"""highway-env backend: runs one episode of the highway scenario with a scripted ego.

The same :class:`~sumo_scenarios.ScenarioParams` and the same controllers as the
libsumo backend (:mod:`demo_gen.backends.sumo`), in highway-env (Farama,
gymnasium API) instead of SUMO. One episode is one
:class:`~demo_gen.backends.highway_course.CourseEnv`, created, reset with a seed
and stepped headless; nothing is rendered unless a frame is asked for.

Frames. highway-env's world frame has ``y`` growing to the right of the driving
direction (down on screen) and lane indices counting from the left (top) lane;
its headings are angles in that frame. The road frame of
:mod:`bcirl.driving.road` has ``y`` to the LEFT from the right road edge, lane
0 = rightmost and counter-clockwise headings. Lane ``i`` of highway-env (from
the left) has its centre at ``y_hw = (i + 0.5) * lane_width_m``, so
(:func:`to_road_frame`)::

    x = x_hw,   y = n_lanes * lane_width_m - y_hw,
    lane = n_lanes - 1 - i,   heading = -heading_hw.

Positions are vehicle centres in both (highway-env's ``position`` is the centre).

Traffic: the other vehicles start where :func:`sumo_scenarios.place_traffic`
puts them for the episode seed, exactly as in SUMO (the same generator, drawn
in the same order), so an episode meets the same traffic in both simulators.
In traffic mode ``constant`` (the default) they keep their speed and lane and
do not react to the ego; in mode ``native`` (the simulator's own drivers)
they are highway-env's IDM/MOBIL vehicles (see
:mod:`demo_gen.backends.highway_course`).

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
step. As with SUMO's ``--collision.action warn`` the vehicles go on (they are
not ``solid``: no impact push, no crash braking), and ``n_collisions`` counts
contact events, one per pair of vehicles and contact.

Episode end: the ego's front reaches ``course_length_m`` (it arrives, as SUMO's
``arrivalPos="max"``, and that state is not recorded), or the time limit passes
(see :mod:`demo_gen.backends.base`). Other vehicles whose front passed the end
leave the road, as in SUMO.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from bcirl.driving.atomic import write_atomic
from bcirl.driving.road import N_LANES
from demo_gen.backends.base import (
    EpisodeResult,
    Snapshot,
    TrajectoryRecorder,
    controller_command,
    limits_for,
    road_of,
)
from demo_gen.controllers import Controller, VehicleLimits
from sumo_scenarios import ScenarioParams, place_traffic

SIMULATOR = "highway-env"
#: Largest front-wheel steering angle of the ego [rad] (highway-env's default).
MAX_STEERING_RAD = math.pi / 4
#: Largest velocity angle the lateral controller asks for [rad].
MAX_COURSE_ANGLE_RAD = 0.5
#: Speed below which the lateral controller holds the heading [m/s].
MIN_STEER_SPEED_MPS = 0.5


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
        max_steering_rad: steering limit [rad].

    Returns:
        Steering angle in highway-env's frame [rad] (positive turns right in the
        toolkit frame).
    """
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


def make_env(params: ScenarioParams, seed: int, render_mode: str | None = None) -> Any:
    """The reset :class:`~demo_gen.backends.highway_course.CourseEnv` of one episode.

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
    # imported on first use: importing highway_env (pygame, gymnasium) is slow
    # and a SUMO worker never needs it
    from demo_gen.backends.highway_course import CourseEnv

    if int(seed) < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    rng = np.random.default_rng(int(seed))
    traffic = place_traffic(params, rng)
    env_seed = int(rng.integers(0, 2**31 - 1))
    if render_mode is not None:
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
        os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
    env = CourseEnv(params, traffic, render_mode=render_mode)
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
        The recorded episode (its ``frame`` is ``None`` when none was asked
        for or the episode ended before ``frame_at_s``).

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
    road = road_of(params)
    hw_road = env.road
    ego = env.vehicle
    accel_range = (-limits.max_decel_mps2, limits.max_accel_mps2)
    recorder = TrajectoryRecorder()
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
            params.n_lanes,
        )
        snapshot = Snapshot(
            vehicle_ids=[v.vehicle_id for v in vehicles],
            is_ego=np.fromiter((v is ego for v in vehicles), bool, n),
            x_m=x,
            y_m=y,
            lane=lane,
            speed_mps=np.fromiter((v.speed for v in vehicles), float, n),
            heading_rad=heading,
            length_m=np.fromiter((v.LENGTH for v in vehicles), float, n),
            width_m=np.fromiter((v.WIDTH for v in vehicles), float, n),
        )
        recorder.add(t, snapshot)
        last_x = float(x[snapshot.ego_index])
        if frame_at_s is not None and frame is None and t >= frame_at_s - 1e-9:
            frame = _render(env)
        if steps >= params.max_steps:
            break
        obs = snapshot.observation(t, dt, road)
        command = controller_command(controller, obs, limits)
        steer = steering_for(
            command.lateral_speed_mps, obs.ego.speed_mps, obs.ego.heading_rad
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
    columns = recorder.columns()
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
    """Write an RGB frame as a PNG file, atomically.

    Args:
        frame: ``[H, W, 3]`` uint8 RGB image.
        path: the PNG file (its folder is created).
    """
    # imported on first use: matplotlib is slow to import and only a figure's
    # frame needs it, never a worker
    from matplotlib import image as mpl_image

    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(out, lambda tmp: mpl_image.imsave(tmp, frame, format="png"))
