"""What every simulator backend is and shares: the protocol, the result, the loop parts.

A backend runs one episode of the highway scenario
(:class:`sumo_scenarios.ScenarioParams`) with a scripted ego: each step it
samples every vehicle on the road (a :class:`Snapshot`), records it, builds the
controller's :class:`~demo_gen.controllers.Observation` and applies the
controller's command, clipped by :func:`~demo_gen.controllers.apply_limits`.
:class:`SimulatorBackend` is the protocol :mod:`demo_gen.batch` dispatches to;
the backend modules (:mod:`demo_gen.backends.sumo`,
:mod:`demo_gen.backends.highway`) implement it at module level.

Frame: the road frame of :mod:`bcirl.driving.road` (``x`` [m] along the road,
``y`` [m] to the left from the right road edge, lane 0 = rightmost, heading
[rad] counter-clockwise from +x, vehicle centres). A recorded episode is the
trajectory columns of :data:`bcirl.driving.schema.TRAJECTORY_COLUMNS` without
``episode_id``: one entry per vehicle per sampled step, ``t = 0`` (after
insertion) and after every step.

Episode end: the ego arrives at the far end (``reached_goal``), or the time
limit passes first; the batch then records the episode as ``failed`` with a
``failure_reason`` starting with :data:`TIME_LIMIT_REASON` and keeps its
trajectory. A controller exception or a simulator error propagates to the
caller (the batch records it as a failed episode). See ``docs/ARCHITECTURE.md``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from bcirl.driving.schema import TRAJECTORY_COLUMNS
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
from sumo_scenarios.params import (
    EGO_MAX_ACCEL_MPS2,
    EGO_MAX_DECEL_MPS2,
    EGO_MAX_LATERAL_SPEED_MPS,
    ScenarioParams,
)

#: How the ``failure_reason`` of an episode that ran out of time starts.
TIME_LIMIT_REASON = "time limit"

#: Recorded columns, in the dataset's order (``episode_id`` is the batch's).
RECORDED_COLUMNS = tuple(name for name in TRAJECTORY_COLUMNS if name != "episode_id")


@dataclass(frozen=True)
class EpisodeResult:
    """What one episode produced.

    Attributes:
        columns: the recorded columns (:data:`RECORDED_COLUMNS`; arrays of
            equal length, one entry per vehicle per sampled step).
        n_steps: number of recorded ego samples (steps + 1 for ``t = 0``).
        n_collisions: collision events (one per pair of vehicles and contact)
            found by the simulator's own detection.
        reached_goal: whether the ego arrived at the far end.
        final_x_m: last recorded ego x [m].
        duration_s: simulated time of the episode [s].
        frame: ``[H, W, 3]`` uint8 RGB frame, or ``None`` (only highway-env
            renders one, and only when asked for).
    """

    columns: dict[str, np.ndarray]
    n_steps: int
    n_collisions: int
    reached_goal: bool
    final_x_m: float
    duration_s: float
    frame: np.ndarray | None = None


class SimulatorBackend(Protocol):
    """A simulator that runs one episode with a scripted ego (a backend module)."""

    #: The backend's name (the ``simulator`` column, ``--sim``).
    SIMULATOR: str

    def limits_for(self, params: ScenarioParams) -> VehicleLimits:
        """The ego's kinematic limits in a scenario."""
        ...

    def run_episode(
        self, params: ScenarioParams, controller: Controller, seed: int
    ) -> EpisodeResult:
        """Simulate one episode with ``controller`` driving the ego."""
        ...


def limits_for(params: ScenarioParams) -> VehicleLimits:
    """The ego's kinematic limits in a scenario (its SUMO vType's values).

    Both backends use them, so a controller meets the same limits in either.
    """
    return VehicleLimits(
        max_speed_mps=params.ego_max_speed_mps,
        max_accel_mps2=EGO_MAX_ACCEL_MPS2,
        max_decel_mps2=EGO_MAX_DECEL_MPS2,
        max_lateral_speed_mps=EGO_MAX_LATERAL_SPEED_MPS,
    )


def road_of(params: ScenarioParams) -> Road:
    """The course geometry the controllers see."""
    return Road(params.n_lanes, params.lane_width_m, params.course_length_m)


@dataclass(frozen=True)
class Snapshot:
    """Every vehicle on the road at one sampled step, in the road frame.

    Attributes:
        vehicle_ids: ``n`` ids, in the order of the arrays.
        is_ego: ``[n]`` bool, true for the ego (exactly one).
        x_m: ``[n]`` centre x [m].
        y_m: ``[n]`` centre y [m].
        lane: ``[n]`` int64 lane index (0 = rightmost).
        speed_mps: ``[n]`` speed [m/s].
        heading_rad: ``[n]`` heading [rad].
        length_m: ``[n]`` length [m].
        width_m: ``[n]`` width [m].
    """

    vehicle_ids: list[str]
    is_ego: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    lane: np.ndarray
    speed_mps: np.ndarray
    heading_rad: np.ndarray
    length_m: np.ndarray
    width_m: np.ndarray

    @property
    def ego_index(self) -> int:
        """Index of the ego in the arrays."""
        return int(np.flatnonzero(self.is_ego)[0])

    def observation(self, t_s: float, dt_s: float, road: Road) -> Observation:
        """The controller's view of this step.

        Args:
            t_s: simulation time [s].
            dt_s: step length [s].
            road: the course geometry.

        Returns:
            The ego as a :class:`VehicleState`, every other vehicle in
            :class:`Others` (in the order of the arrays).
        """
        e = self.ego_index
        other = ~self.is_ego
        return Observation(
            t_s=t_s,
            dt_s=dt_s,
            ego=VehicleState(
                float(self.x_m[e]),
                float(self.y_m[e]),
                int(self.lane[e]),
                float(self.speed_mps[e]),
                float(self.heading_rad[e]),
                float(self.length_m[e]),
                float(self.width_m[e]),
            ),
            others=Others(
                tuple(i for i, o in zip(self.vehicle_ids, other, strict=True) if o),
                self.x_m[other],
                self.y_m[other],
                self.lane[other],
                self.speed_mps[other],
                self.heading_rad[other],
                self.length_m[other],
                self.width_m[other],
            ),
            road=road,
        )


class TrajectoryRecorder:
    """The sampled steps of one episode, concatenated into columns at the end."""

    def __init__(self) -> None:
        self.parts: dict[str, list[np.ndarray]] = {k: [] for k in RECORDED_COLUMNS}

    def add(self, t_s: float, snapshot: Snapshot) -> None:
        """Record every vehicle of ``snapshot`` at time ``t_s`` [s]."""
        n = len(snapshot.vehicle_ids)
        p = self.parts
        p["t"].append(np.full(n, t_s))
        p["vehicle_id"].append(np.asarray(snapshot.vehicle_ids, dtype=object))
        p["is_ego"].append(snapshot.is_ego)
        p["x"].append(snapshot.x_m)
        p["y"].append(snapshot.y_m)
        p["lane"].append(snapshot.lane)
        p["speed"].append(snapshot.speed_mps)
        p["heading"].append(snapshot.heading_rad)
        p["length"].append(snapshot.length_m)
        p["width"].append(snapshot.width_m)

    def columns(self) -> dict[str, np.ndarray]:
        """The recorded columns (:data:`RECORDED_COLUMNS`), empty if none."""
        out = {}
        for key, chunks in self.parts.items():
            if chunks:
                out[key] = np.concatenate(chunks)
            else:
                out[key] = np.zeros(0, dtype=object if key == "vehicle_id" else float)
        out["lane"] = out["lane"].astype(np.int64)
        out["is_ego"] = out["is_ego"].astype(bool)
        return out


def controller_command(
    controller: Controller, obs: Observation, limits: VehicleLimits
) -> Command:
    """The controller's command for this step, clipped to the ego's limits.

    Raises:
        TypeError: the controller returned something other than a Command.
        ValueError: the command is not finite.
    """
    command = controller.act(obs)
    if not isinstance(command, Command):
        raise TypeError(f"controller returned {type(command).__name__}, not a Command")
    return apply_limits(command, obs, limits)
