"""Simulator-independent observation / command interface of the ego controllers.

A backend (:mod:`demo_gen.backends`: libsumo, highway-env) builds an
:class:`Observation` each step in the road frame and applies the
:class:`Command` a controller returns, clipped by :func:`apply_limits`.
Controllers are pure Python/numpy over these objects and never import a
simulator.

Road frame (:mod:`bcirl.driving.road`): ``x`` [m] along the road from the start
of the course, increasing in the driving direction; ``y`` [m] lateral,
increasing to the left, ``y = 0`` at the right road edge; lane 0 = rightmost
with centre :func:`~bcirl.driving.road.lane_centre_y`; heading [rad]
counter-clockwise from +x. Positions are vehicle centres. Arrays of
:class:`Others` have one entry per surrounding vehicle (shape ``[n]``).

Bringing your own controller (``bcirl generate --controller SPEC``, ``SPEC``
being ``module:attribute`` for an importable module or ``path/to/file.py:attribute``
for a file; :func:`demo_gen.controllers.resolve_factory`):

- The attribute is a *factory*: a callable ``factory(style, rng, limits)``
  that returns a fresh controller for one episode, usually the controller
  class itself. ``style`` is the episode's style name, ``rng`` the episode's
  :class:`numpy.random.Generator` (draw every random choice from it, so that
  the same seed gives the same data), ``limits`` the ego's
  :class:`VehicleLimits` in this simulator. It may raise ``ValueError`` for a
  style it does not drive.
- The controller has one method, ``act(obs: Observation) -> Command``, called
  once per simulation step (``obs.dt_s``); it may keep state between steps.
  The backend clips the command with :func:`apply_limits`; :func:`track` turns
  a target speed and lateral position into a command.
- The factory declares the style names it drives as its attribute ``styles``
  (a tuple of names of letters, digits, ``_``, ``.`` and ``-``, e.g. a class
  attribute ``styles = ("calm", "brisk")``); ``--styles`` must be among them.
  A factory without ``styles`` drives the built-in ones
  (:data:`demo_gen.controllers.STYLES`).
- The module is imported again in every worker process, so it must import
  without side effects and without a simulator (it sees only these objects).

``examples/my_controller.py`` is a minimal controller of two styles of its own.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any, Protocol, TypeVar

import numpy as np

from bcirl.driving.road import lane_centre_y

P = TypeVar("P")


@dataclass(frozen=True)
class Road:
    """Geometry of the course.

    Attributes:
        n_lanes: number of lanes.
        lane_width_m: lane width [m].
        course_length_m: x of the goal (the far end of the course) [m].
    """

    n_lanes: int
    lane_width_m: float
    course_length_m: float

    @property
    def width_m(self) -> float:
        """Carriageway width [m]."""
        return self.n_lanes * self.lane_width_m

    def lane_center(self, lane: int | np.ndarray) -> float | np.ndarray:
        """Lateral position [m] of the centre of ``lane``."""
        return lane_centre_y(lane, self.lane_width_m)

    def lane_of(self, y_m: float | np.ndarray) -> int | np.ndarray:
        """Lane index holding lateral position ``y_m`` (clipped to the road)."""
        lane = np.floor(np.asarray(y_m) / self.lane_width_m).astype(np.int64)
        return np.clip(lane, 0, self.n_lanes - 1)


@dataclass(frozen=True)
class VehicleLimits:
    """Kinematic limits of the ego, enforced by :func:`apply_limits`.

    Attributes:
        max_speed_mps: top speed [m/s].
        max_accel_mps2: largest acceleration [m/s^2].
        max_decel_mps2: largest braking deceleration, positive [m/s^2].
        max_lateral_speed_mps: largest lateral speed either way [m/s].
    """

    max_speed_mps: float = 30.0
    max_accel_mps2: float = 3.0
    max_decel_mps2: float = 6.0
    max_lateral_speed_mps: float = 2.5


@dataclass(frozen=True)
class VehicleState:
    """State of one vehicle in the road frame (scalars)."""

    x_m: float
    y_m: float
    lane: int
    speed_mps: float
    heading_rad: float
    length_m: float
    width_m: float


@dataclass(frozen=True)
class Others:
    """The surrounding vehicles, one entry per vehicle (arrays of shape ``[n]``).

    Attributes:
        vehicle_ids: ids, in the order of the arrays.
        x_m: centre x [m].
        y_m: centre y [m].
        lane: lane index (0 = rightmost).
        speed_mps: speed [m/s].
        heading_rad: heading [rad].
        length_m: length [m].
        width_m: width [m].
    """

    vehicle_ids: tuple[str, ...]
    x_m: np.ndarray
    y_m: np.ndarray
    lane: np.ndarray
    speed_mps: np.ndarray
    heading_rad: np.ndarray
    length_m: np.ndarray
    width_m: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.vehicle_ids)
        for name in (
            "x_m",
            "y_m",
            "lane",
            "speed_mps",
            "heading_rad",
            "length_m",
            "width_m",
        ):
            if np.shape(getattr(self, name)) != (n,):
                raise ValueError(f"Others.{name} must have shape ({n},)")

    @classmethod
    def empty(cls) -> Others:
        """No surrounding vehicle."""
        z = np.zeros(0)
        return cls((), z, z, z.astype(np.int64), z, z, z, z)

    def __len__(self) -> int:
        return len(self.vehicle_ids)


@dataclass(frozen=True)
class Observation:
    """What a controller sees at one step.

    Attributes:
        t_s: simulation time [s].
        dt_s: step length [s] (the command holds for one step).
        ego: the ego vehicle.
        others: the surrounding vehicles.
        road: course geometry.
    """

    t_s: float
    dt_s: float
    ego: VehicleState
    others: Others
    road: Road


@dataclass(frozen=True)
class Command:
    """A longitudinal and a lateral command for one step.

    Attributes:
        acceleration_mps2: longitudinal acceleration [m/s^2] (negative brakes).
        lateral_speed_mps: lateral speed [m/s], positive to the left.
    """

    acceleration_mps2: float
    lateral_speed_mps: float


def track(
    obs: Observation,
    target_speed_mps: float,
    target_y_m: float,
    limits: VehicleLimits,
    speed_time_constant_s: float = 0.5,
    lateral_time_constant_s: float = 0.6,
) -> Command:
    """Command that moves toward a target speed and lateral position.

    First-order tracking: ``a = (v* - v) / tau_v`` and ``v_lat = (y* - y) / tau_y``,
    both within ``limits``.

    Args:
        obs: the observation.
        target_speed_mps: speed to reach [m/s].
        target_y_m: lateral position to reach [m].
        limits: the ego's limits.
        speed_time_constant_s: ``tau_v`` [s].
        lateral_time_constant_s: ``tau_y`` [s].

    Returns:
        The command (already within ``limits``).
    """
    accel = (target_speed_mps - obs.ego.speed_mps) / speed_time_constant_s
    lat = (target_y_m - obs.ego.y_m) / lateral_time_constant_s
    return apply_limits(Command(accel, lat), obs, limits)


def apply_limits(command: Command, obs: Observation, limits: VehicleLimits) -> Command:
    """Clip a command to the acceleration, speed and lateral-rate limits.

    The acceleration is clipped so that the next speed stays in
    ``[0, max_speed_mps]``.

    Args:
        command: the raw command.
        obs: the observation it answers (for the current speed and step).
        limits: the ego's limits.

    Returns:
        The clipped command.

    Raises:
        ValueError: the command is not finite.
    """
    a, v_lat = float(command.acceleration_mps2), float(command.lateral_speed_mps)
    if not (np.isfinite(a) and np.isfinite(v_lat)):
        raise ValueError(f"controller returned a non-finite command {command}")
    v, dt = obs.ego.speed_mps, obs.dt_s
    a = min(max(a, -limits.max_decel_mps2), limits.max_accel_mps2)
    a = min(max(a, -v / dt), (limits.max_speed_mps - v) / dt)
    v_lat = min(max(v_lat, -limits.max_lateral_speed_mps), limits.max_lateral_speed_mps)
    return Command(a, v_lat)


class Controller(Protocol):
    """An ego controller: one instance per episode (it may keep state)."""

    def act(self, obs: Observation) -> Command:
        """Return the command for this step."""
        ...


def jittered(params: P, rng: np.random.Generator, fixed: frozenset[str]) -> P:
    """One episode's draw of a controller's parameters around the nominal ones.

    Each numeric field of the frozen dataclass ``params`` that is not in
    ``fixed`` (and not a bool) is multiplied by ``U(1 - jitter, 1 + jitter)``,
    ``jitter`` being the field of that name; one draw per field, in field order.

    Args:
        params: nominal parameters (a frozen dataclass with a ``jitter`` field).
        rng: the episode's controller generator.
        fixed: names of the fields never jittered.

    Returns:
        A copy of ``params`` with the drawn values.
    """
    jitter = params.jitter
    changes: dict[str, Any] = {}
    for f in fields(params):
        value = getattr(params, f.name)
        if f.name in fixed or isinstance(value, bool):
            continue
        changes[f.name] = float(value) * float(rng.uniform(1 - jitter, 1 + jitter))
    return replace(params, **changes)
