"""Simulator backends without a simulator: protocol, registry, shared loop parts."""

from __future__ import annotations

import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from bcirl.driving.road import N_LANES, VEHICLE_LENGTH_M, VEHICLE_WIDTH_M
from bcirl.driving.schema import TRAJECTORY_COLUMNS
from demo_gen import batch
from demo_gen.backends import base
from demo_gen.controllers import Command, VehicleLimits
from sumo_scenarios import ScenarioParams, vtypes_xml


def _snapshot(n_others: int = 2, ego_at: int = 1) -> base.Snapshot:
    n = n_others + 1
    ids = [f"veh{i:03d}" for i in range(n_others)]
    ids.insert(ego_at, "ego")
    is_ego = np.zeros(n, dtype=bool)
    is_ego[ego_at] = True
    return base.Snapshot(
        vehicle_ids=ids,
        is_ego=is_ego,
        x_m=np.arange(n, dtype=float) * 10.0,
        y_m=np.arange(n, dtype=float) + 0.5,
        lane=np.arange(n, dtype=np.int64) % N_LANES,
        speed_mps=np.full(n, 20.0) + np.arange(n),
        heading_rad=np.zeros(n),
        length_m=np.full(n, VEHICLE_LENGTH_M),
        width_m=np.full(n, VEHICLE_WIDTH_M),
    )


def test_every_registered_backend_follows_the_protocol():
    assert list(batch.SIMULATORS) == ["sumo", "highway-env"]
    params = ScenarioParams()
    for name, backend in batch.SIMULATORS.items():
        assert backend.SIMULATOR == name
        assert callable(backend.run_episode)
        assert backend.limits_for(params) == base.limits_for(params)


def test_limits_are_the_ego_vtype_of_the_sumo_files():
    params = ScenarioParams(ego_max_speed_mps=27.0, vehicle_speed_mps=15.0)
    ego = next(
        v for v in ET.fromstring(vtypes_xml(params)) if v.get("id") == "ego"
    ).attrib
    limits = base.limits_for(params)
    assert limits.max_speed_mps == float(ego["maxSpeed"]) == 27.0
    assert limits.max_accel_mps2 == float(ego["accel"])
    assert limits.max_decel_mps2 == float(ego["decel"])
    assert limits.max_lateral_speed_mps == float(ego["maxSpeedLat"])


def test_observation_splits_the_ego_from_the_others():
    snap = _snapshot(n_others=3, ego_at=2)
    road = base.road_of(ScenarioParams())
    obs = snap.observation(1.5, 0.1, road)
    assert (obs.t_s, obs.dt_s, obs.road) == (1.5, 0.1, road)
    assert road.n_lanes == N_LANES
    assert snap.ego_index == 2
    assert (obs.ego.x_m, obs.ego.speed_mps, obs.ego.lane) == (20.0, 22.0, 2)
    assert obs.others.vehicle_ids == ("veh000", "veh001", "veh002")
    np.testing.assert_array_equal(obs.others.x_m, [0.0, 10.0, 30.0])
    np.testing.assert_array_equal(obs.others.lane, [0, 1, 3])


def test_recorder_concatenates_the_steps_in_the_dataset_columns():
    empty = base.TrajectoryRecorder().columns()
    assert list(empty) == [c for c in TRAJECTORY_COLUMNS if c != "episode_id"]
    assert all(len(v) == 0 for v in empty.values())
    assert empty["lane"].dtype == np.int64 and empty["is_ego"].dtype == bool
    recorder = base.TrajectoryRecorder()
    recorder.add(0.0, _snapshot(n_others=2))
    recorder.add(0.1, _snapshot(n_others=1, ego_at=0))
    cols = recorder.columns()
    np.testing.assert_array_equal(cols["t"], [0.0, 0.0, 0.0, 0.1, 0.1])
    assert list(cols["vehicle_id"]) == ["veh000", "ego", "veh001", "ego", "veh000"]
    np.testing.assert_array_equal(cols["is_ego"], [False, True, False, True, False])
    np.testing.assert_array_equal(cols["x"], [0.0, 10.0, 20.0, 0.0, 10.0])
    assert cols["lane"].dtype == np.int64


class _Returns:
    def __init__(self, command: object) -> None:
        self.command = command

    def act(self, obs):
        return self.command


def test_controller_command_is_checked_and_clipped():
    obs = _snapshot().observation(0.0, 0.1, base.road_of(ScenarioParams()))
    limits = VehicleLimits(max_accel_mps2=2.0, max_lateral_speed_mps=1.0)
    cmd = base.controller_command(_Returns(Command(5.0, -4.0)), obs, limits)
    assert (cmd.acceleration_mps2, cmd.lateral_speed_mps) == (2.0, -1.0)
    with pytest.raises(TypeError, match="not a Command"):
        base.controller_command(_Returns((1.0, 0.0)), obs, limits)


def test_importing_the_batch_loads_no_simulator():
    code = (
        "import sys, demo_gen.batch; "
        "print(sorted(m for m in ('libsumo', 'highway_env', 'pygame', 'matplotlib') "
        "if m in sys.modules))"
    )
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=True,
        env=env,
    )
    assert out.stdout.strip() == "[]"
