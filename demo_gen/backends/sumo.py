"""libsumo backend: runs one episode of the highway scenario with a scripted ego.

One libsumo simulation per process (libsumo is a singleton); :func:`run_episode`
starts SUMO, drives the episode and closes SUMO again (also when the controller
or SUMO raises, or on Ctrl-C), so a process -- a worker, or the caller itself
with ``workers=1`` -- can run many episodes one after another; an episode that
finds a simulation already running in its process fails rather than touch it.

Control of the ego: ``setSpeedMode(ego, 0)`` and ``setLaneChangeMode(ego, 0)``
hand speed and lane choice to the script; each step the controller's
acceleration becomes ``setSpeed(v + a * dt)`` and its lateral speed a
``changeSublane(v_lat * dt)`` request of the sublane model
(``--lateral-resolution``), which SUMO carries out within the step (the ego's
vType has a high ``lcAccelLat``), so the lateral motion is continuous.

Traffic: in mode ``constant`` every other vehicle gets speedMode 0, laneChangeMode
0 and its constant speed, so it neither brakes nor changes lanes (it does not
react to the ego, as in the paper); in mode ``native`` they are ordinary SUMO
drivers. Teleports are disabled (``--time-to-teleport -1``); collisions come from
SUMO's own detection (``--collision.action warn``, the vehicles go on), and
``n_collisions`` counts the collision events SUMO reports, one per pair of
vehicles and contact (a pair still touching in the next step is the same event).

Frame: SUMO reports front bumpers in network coordinates and navigational
angles; each sample is converted to the road frame of :mod:`bcirl.driving.road`
(centre ``x = x_net - length / 2 * cos(heading) - x_origin``, ``y = y_net -
length / 2 * sin(heading) - y_origin``, ``heading = radians(90 - angle)``, the
origin that of :func:`sumo_scenarios.network.scenario_frame`: ``(0, -road
width)`` on the generated road, the edge's right road edge at its start on a
network of the user's own; an edge of it in another direction than +x is
turned back by :meth:`bcirl.driving.road.RoadFrame.from_network`). Vehicles
that reached the end of the course are gone from later steps.

Episode end: see :mod:`demo_gen.backends.base`; the ego arrives when SUMO
removes it at the far end.
"""

from __future__ import annotations

import contextlib
import io
import os
import tempfile
from pathlib import Path
from types import ModuleType

import numpy as np

from bcirl.driving.atomic import temp_name_prefix
from demo_gen.backends.base import (
    EpisodeResult,
    Snapshot,
    TrajectoryRecorder,
    controller_command,
    limits_for,
    road_of,
)
from demo_gen.controllers import Controller, VehicleLimits
from sumo_scenarios import (
    EGO_ID,
    EpisodeFiles,
    ScenarioParams,
    sumo_binary,
    write_episode_files,
)
from sumo_scenarios.network import scenario_frame

SIMULATOR = "sumo"

_libsumo: ModuleType | None = None


def load_libsumo() -> ModuleType:
    """Import libsumo once, without its pyarrow-version banner on stdout."""
    global _libsumo
    if _libsumo is None:
        # imported on first use: it prints a banner and a highway-env worker
        # never needs it
        with contextlib.redirect_stdout(io.StringIO()):
            import libsumo
        _libsumo = libsumo
    return _libsumo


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
        # named by host and pid, so that a killed run's folder is recognised
        # and removed later (demo_gen.batch.run_temp_folder)
        prefix = temp_name_prefix("bcirl-episode")
        with tempfile.TemporaryDirectory(prefix=prefix, suffix=".tmp") as tmp:
            return _run(params, controller, seed, Path(tmp), limits)
    return _run(params, controller, seed, Path(workdir), limits)


def _run(
    params: ScenarioParams,
    controller: Controller,
    seed: int,
    workdir: Path,
    limits: VehicleLimits,
) -> EpisodeResult:
    ls = load_libsumo()
    if ls.simulation.isLoaded():  # one libsumo simulation per process
        raise RuntimeError(
            "a libsumo simulation is already running in this process: close it "
            "first, or run the batch in worker processes (workers > 1)"
        )
    files = write_episode_files(workdir, params, seed)
    ls.start([sumo_binary(), "-c", str(files.sumocfg)])
    try:
        return _drive(ls, params, controller, files, limits)
    finally:
        ls.close()


def _drive(
    ls: ModuleType,
    params: ScenarioParams,
    controller: Controller,
    files: EpisodeFiles,
    limits: VehicleLimits,
) -> EpisodeResult:
    tc = ls.constants
    dt = params.step_length_s
    road = road_of(params)
    frame = scenario_frame(params)
    x_origin, y_origin = frame.x_origin_m, frame.y_origin_m
    turned = frame.direction_rad != 0.0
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
    recorder = TrajectoryRecorder()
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
        state = np.empty((n, 4))
        if turned:  # an edge of the user's network in another direction
            state[:, 0], state[:, 1], state[:, 3] = frame.from_network(
                raw[:, 0], raw[:, 1], raw[:, 2], length
            )
        else:
            heading = np.radians(90.0 - raw[:, 2])
            # on the generated road x_origin is 0 and y_origin minus the road width
            state[:, 0] = raw[:, 0] - length / 2 * np.cos(heading) - x_origin
            state[:, 1] = raw[:, 1] - length / 2 * np.sin(heading) - y_origin
            state[:, 3] = heading
        state[:, 2] = raw[:, 3]
        snapshot = Snapshot(
            vehicle_ids=vids,
            is_ego=np.array([v == EGO_ID for v in vids], dtype=bool),
            x_m=state[:, 0],
            y_m=state[:, 1],
            lane=raw[:, 4].astype(np.int64),
            speed_mps=state[:, 2],
            heading_rad=state[:, 3],
            length_m=length,
            width_m=width,
        )
        recorder.add(t, snapshot)
        last_x = float(snapshot.x_m[snapshot.ego_index])
        if steps >= params.max_steps:
            break
        obs = snapshot.observation(t, dt, road)
        command = controller_command(controller, obs, limits)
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
    columns = recorder.columns()
    n_ego = int(columns["is_ego"].sum())
    return EpisodeResult(columns, n_ego, n_collisions, reached, last_x, float(duration))
