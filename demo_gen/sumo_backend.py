"""libsumo backend: runs one episode of the highway scenario with a scripted ego.

One libsumo simulation per process (libsumo is a singleton); :func:`run_episode`
starts SUMO, drives the episode and closes SUMO again, so a worker process can
run many episodes one after another.

Control of the ego: ``setSpeedMode(ego, 0)`` and ``setLaneChangeMode(ego, 0)``
hand speed and lane choice to the script; each step the controller's
acceleration becomes ``setSpeed(v + a * dt)`` and its lateral speed a
``changeSublane(v_lat * dt)`` request of the sublane model
(``--lateral-resolution``), which SUMO carries out within the step (the ego's
vType has a high ``lcAccelLat``), so the lateral motion is continuous.

Traffic: in mode ``constant`` every other vehicle gets speedMode 0, laneChangeMode
0 and its constant speed, so it neither brakes nor changes lanes (it does not
react to the ego, as in the paper); in mode ``sumo`` they are ordinary SUMO
drivers. Teleports are disabled (``--time-to-teleport -1``); collisions come from
SUMO's own detection (``--collision.action warn``, the vehicles go on), and
``n_collisions`` counts the collision events SUMO reports, one per pair of
vehicles and contact (a pair still touching in the next step is the same event).

Recording: the state after insertion (``t = 0``) and after every step, for the
ego and every other vehicle on the road, with the columns of DESIGN.md in the
road frame of :mod:`sumo_scenarios` (centre positions). Vehicles that reached
the end of the road are gone from later steps.

Episode end: the ego arrives at the far end (status ``ok``), or the time limit
passes first: status ``failed``, ``failure_reason`` starting with
``"time limit"``, and the trajectory is kept. A controller exception or a SUMO
error propagates to the caller (the batch records it as a failed episode).
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import sumo_scenarios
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
from sumo_scenarios import EGO_ID, ScenarioParams

logger = logging.getLogger(__name__)

SIMULATOR = "sumo"
TIME_LIMIT_REASON = "time limit"

_libsumo = None


def _sumo():
    """Import libsumo once, without its pyarrow-version banner on stdout."""
    global _libsumo
    if _libsumo is None:
        with contextlib.redirect_stdout(io.StringIO()):
            import libsumo
        _libsumo = libsumo
    return _libsumo


@dataclass(frozen=True)
class EpisodeResult:
    """What one episode produced.

    Attributes:
        columns: trajectory columns of DESIGN.md without ``episode_id``
            (arrays of equal length, one entry per vehicle per sampled step).
        n_steps: number of recorded ego samples (steps + 1 for ``t = 0``).
        n_collisions: collision events reported by SUMO.
        reached_goal: whether the ego arrived at the far end.
        final_x_m: last recorded ego x [m].
        duration_s: simulated time of the episode [s].
    """

    columns: dict[str, np.ndarray]
    n_steps: int
    n_collisions: int
    reached_goal: bool
    final_x_m: float
    duration_s: float


def limits_for(params: ScenarioParams) -> VehicleLimits:
    """The ego's kinematic limits in a scenario (its vType's values)."""
    return VehicleLimits(
        max_speed_mps=params.ego_max_speed_mps,
        max_accel_mps2=3.0,
        max_decel_mps2=6.0,
        max_lateral_speed_mps=3.0,
    )


class _Recorder:
    """Per-step columns, concatenated at the end."""

    def __init__(self) -> None:
        self.parts: dict[str, list[np.ndarray]] = {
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

    def add(
        self,
        t: float,
        ids: list[str],
        is_ego: np.ndarray,
        state: np.ndarray,
        lane: np.ndarray,
        length: np.ndarray,
        width: np.ndarray,
    ) -> None:
        n = len(ids)
        p = self.parts
        p["t"].append(np.full(n, t))
        p["vehicle_id"].append(np.asarray(ids, dtype=object))
        p["is_ego"].append(is_ego)
        p["x"].append(state[:, 0])
        p["y"].append(state[:, 1])
        p["speed"].append(state[:, 2])
        p["heading"].append(state[:, 3])
        p["lane"].append(lane)
        p["length"].append(length)
        p["width"].append(width)

    def columns(self) -> dict[str, np.ndarray]:
        out = {}
        for key, chunks in self.parts.items():
            if chunks:
                out[key] = np.concatenate(chunks)
            else:
                out[key] = np.zeros(0, dtype=object if key == "vehicle_id" else float)
        out["lane"] = out["lane"].astype(np.int64)
        out["is_ego"] = out["is_ego"].astype(bool)
        return out


def run_episode(
    params: ScenarioParams,
    controller: Controller,
    seed: int,
    workdir: str | os.PathLike | None = None,
    limits: VehicleLimits | None = None,
) -> EpisodeResult:
    """Simulate one episode in SUMO with ``controller`` driving the ego.

    Args:
        params: scenario parameters.
        controller: the ego's controller (one instance for this episode).
        seed: episode seed; it places the traffic and seeds SUMO
            (:func:`sumo_scenarios.write_episode_files`).
        workdir: folder for the episode's SUMO files (default: a temporary one,
            removed afterwards).
        limits: the ego's limits (default :func:`limits_for`).

    Returns:
        The recorded episode.

    Raises:
        Exception: whatever the controller raises; RuntimeError or libsumo's
            TraCIException on a SUMO error.
    """
    limits = limits or limits_for(params)
    if workdir is None:
        with tempfile.TemporaryDirectory(prefix="bcirl-episode-") as tmp:
            return _run(params, controller, seed, Path(tmp), limits)
    return _run(params, controller, seed, Path(workdir), limits)


def _run(
    params: ScenarioParams,
    controller: Controller,
    seed: int,
    workdir: Path,
    limits: VehicleLimits,
) -> EpisodeResult:
    ls = _sumo()
    tc = ls.constants
    files = sumo_scenarios.write_episode_files(workdir, params, seed)
    ls.start([sumo_scenarios.sumo_binary(), "-c", str(files.sumocfg)])
    try:
        return _drive(ls, tc, params, controller, files, limits)
    finally:
        ls.close()


def _drive(
    ls,
    tc,
    params: ScenarioParams,
    controller: Controller,
    files: sumo_scenarios.EpisodeFiles,
    limits: VehicleLimits,
) -> EpisodeResult:
    dt = params.step_length_s
    road = Road(N_LANES, params.lane_width_m, params.course_length_m)
    y_shift = N_LANES * params.lane_width_m
    variables = (tc.VAR_POSITION, tc.VAR_ANGLE, tc.VAR_SPEED, tc.VAR_LANE_INDEX)
    pos, ang, spd, lan = variables
    ls.simulationStep()  # inserts every vehicle at its place (t = 0)
    ids = ls.vehicle.getIDList()
    expected = len(files.traffic.vehicle_ids) + 1
    if len(ids) != expected or EGO_ID not in ids:
        raise RuntimeError(f"SUMO inserted {len(ids)} of {expected} vehicles")
    t0 = ls.simulation.getTime()
    sizes = {}
    for vid in ids:
        ls.vehicle.subscribe(vid, variables)
        sizes[vid] = (ls.vehicle.getLength(vid), ls.vehicle.getWidth(vid))
        if vid != EGO_ID and params.traffic == "constant":
            ls.vehicle.setSpeedMode(vid, 0)
            ls.vehicle.setLaneChangeMode(vid, 0)
            ls.vehicle.setSpeed(vid, params.vehicle_speed_mps)
    ls.vehicle.setSpeedMode(EGO_ID, 0)
    ls.vehicle.setLaneChangeMode(EGO_ID, 0)
    recorder = _Recorder()
    active_pairs: set[tuple[str, str]] = set()
    n_collisions = 0
    reached = False
    last_x = 0.0
    steps = 0
    t = 0.0
    results = ls.vehicle.getAllSubscriptionResults()
    while True:
        t = round(steps * dt, 9)
        if EGO_ID not in results:
            reached = True
            break
        vids = list(results)
        n = len(vids)
        raw = np.array(
            [(*r[pos], r[ang], r[spd], r[lan]) for r in results.values()], dtype=float
        ).reshape(n, 5)
        dims = np.array([sizes[v] for v in vids], dtype=float).reshape(n, 2)
        length, width = dims[:, 0], dims[:, 1]
        heading = np.radians(90.0 - raw[:, 2])
        state = np.empty((n, 4))
        state[:, 0] = raw[:, 0] - length / 2 * np.cos(heading)
        state[:, 1] = raw[:, 1] - length / 2 * np.sin(heading) + y_shift
        state[:, 2] = raw[:, 3]
        state[:, 3] = heading
        lane = raw[:, 4].astype(np.int64)
        is_ego = np.array([v == EGO_ID for v in vids], dtype=bool)
        recorder.add(t, vids, is_ego, state, lane, length, width)
        e = int(np.flatnonzero(is_ego)[0])
        last_x = float(state[e, 0])
        if steps >= params.max_steps:
            break
        other = ~is_ego
        other_ids = tuple(v for v in vids if v != EGO_ID)
        obs = Observation(
            t_s=t,
            dt_s=dt,
            ego=VehicleState(
                float(state[e, 0]),
                float(state[e, 1]),
                int(lane[e]),
                float(state[e, 2]),
                float(state[e, 3]),
                float(length[e]),
                float(width[e]),
            ),
            others=Others(
                other_ids,
                state[other, 0],
                state[other, 1],
                lane[other],
                state[other, 2],
                state[other, 3],
                length[other],
                width[other],
            ),
            road=road,
        )
        command = controller.act(obs)
        if not isinstance(command, Command):
            raise TypeError(
                f"controller returned {type(command).__name__}, not a Command"
            )
        command = apply_limits(command, obs, limits)
        ls.vehicle.setSpeed(EGO_ID, obs.ego.speed_mps + command.acceleration_mps2 * dt)
        lat = command.lateral_speed_mps * dt
        if lat != 0.0:
            ls.vehicle.changeSublane(EGO_ID, lat)
        ls.simulationStep()
        steps += 1
        pairs = {(c.collider, c.victim) for c in ls.simulation.getCollisions()}
        n_collisions += len(pairs - active_pairs)
        active_pairs = pairs
        results = ls.vehicle.getAllSubscriptionResults()
    duration = ls.simulation.getTime() - t0
    n_ego = int(sum(int(chunk.sum()) for chunk in recorder.parts["is_ego"]))
    return EpisodeResult(
        recorder.columns(), n_ego, n_collisions, reached, last_x, float(duration)
    )
