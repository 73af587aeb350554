"""highway-env backend, real highway-env: data, conventions, batch guarantees."""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from analysis.cli import main
from bcirl.driving.dataset import read_dataset
from bcirl.driving.road import N_LANES
from bcirl.driving.schema import TRAJECTORY_COLUMNS
from demo_gen import batch
from demo_gen.backends import highway as hb
from demo_gen.controllers import Command, Observation, make_controller
from sumo_scenarios import ScenarioParams, place_traffic

pytestmark = pytest.mark.highway

#: A short course keeps the episodes short (about 10 simulated seconds).
SMALL = ScenarioParams(course_length_m=300.0, n_vehicles=4, time_limit_s=30.0)
SMALL_ARGS = ["--course-length", "300", "--vehicles", "4", "--time-limit", "30"]


def _config(**changes) -> batch.GenerateConfig:
    values = dict(
        sim="highway-env",
        styles=("aggressive", "evasive"),
        controller="rule",
        episodes=2,
        seed=5,
        scenario=SMALL,
        workers=2,
    )
    values.update(changes)
    return batch.GenerateConfig(**values)


@pytest.fixture(scope="module")
def two_workers(tmp_path_factory):
    out = tmp_path_factory.mktemp("hw") / "w2"
    return batch.generate(_config(workers=2), out).dataset


def test_rule_dataset_is_valid_and_records_every_vehicle(two_workers):
    ds = read_dataset(two_workers.path)
    eps, traj = ds.episodes, ds.trajectories
    assert (eps["simulator"] == "highway-env").all()
    assert (eps["status"] == "ok").all() and (eps["controller"] == "rule").all()
    assert ds.manifest["generator"]["sim"] == "highway-env"
    assert set(traj.columns) >= set(TRAJECTORY_COLUMNS)
    for _, row in eps.iterrows():
        rows = traj[traj["episode_id"] == row["episode_id"]]
        ego = rows[rows["is_ego"]]
        assert len(ego) == row["n_steps"]
        # one sample per policy step, at SUMO's step length
        np.testing.assert_allclose(
            np.diff(ego["t"].to_numpy()), SMALL.step_length_s, atol=1e-9
        )
        # the ego arrives: its last recorded front is within one step of the end
        last = ego.iloc[-1]
        front = last["x"] + last["length"] / 2
        assert SMALL.course_length_m - 0.1 * 31 < front < SMALL.course_length_m
        # all vehicles at t = 0, with the scenario's sizes
        first = rows[rows["t"] == 0.0]
        assert len(first) == SMALL.n_vehicles + 1
        np.testing.assert_allclose(first["length"], SMALL.vehicle_length_m)
        np.testing.assert_allclose(first["width"], SMALL.vehicle_width_m)
    y = traj["y"].to_numpy()
    assert (y > 0).all() and (y < N_LANES * SMALL.lane_width_m).all()
    assert traj["lane"].between(0, N_LANES - 1).all()


def test_traffic_is_placed_as_in_sumo_and_keeps_speed_and_lane(two_workers):
    ds = read_dataset(two_workers.path)
    seed = int(ds.episodes["seed"].iloc[0])
    traffic = place_traffic(SMALL, np.random.default_rng(seed))
    traj = ds.trajectories
    rows = traj[
        (traj["episode_id"] == ds.episodes["episode_id"].iloc[0]) & ~traj["is_ego"]
    ]
    start = (
        rows[rows["t"] == 0.0].set_index("vehicle_id").loc[list(traffic.vehicle_ids)]
    )
    np.testing.assert_allclose(start["x"], traffic.x_m, atol=1e-9)
    np.testing.assert_array_equal(start["lane"], traffic.lane)
    np.testing.assert_allclose(start["y"], (traffic.lane + 0.5) * SMALL.lane_width_m)
    # constant speed, no lane change, no steering (ConstantSpeedVehicle)
    assert np.allclose(rows["speed"], SMALL.vehicle_speed_mps)
    assert rows.groupby("vehicle_id")["lane"].nunique().max() == 1
    assert np.allclose(rows["heading"], 0.0)


def test_same_seed_same_data_whatever_the_workers(two_workers, tmp_path, same_data):
    one = batch.generate(_config(workers=1), tmp_path / "w1").dataset
    same_data(one, read_dataset(two_workers.path))


@pytest.mark.ray
def test_ray_executor_gives_the_same_data(
    two_workers, ray_cluster, tmp_path, same_data
):
    pytest.importorskip("ray")
    config = _config(executor="ray", ray_address=ray_cluster.address)
    ray_ds = batch.generate(config, tmp_path / "ray").dataset
    same_data(ray_ds, read_dataset(two_workers.path))


def test_potential_controllers_of_every_style_give_valid_episodes(tmp_path):
    ds = batch.generate(
        _config(
            controller="potential",
            styles=("aggressive", "evasive", "passive"),
            episodes=1,
        ),
        tmp_path / "pot",
    ).dataset
    assert list(ds.episodes["style"]) == ["aggressive", "evasive", "passive"]
    assert (ds.episodes["status"] == "ok").all()
    assert (ds.episodes["controller"] == "potential").all()
    ego = ds.trajectories[ds.trajectories["is_ego"]]
    mean_speed = ego.groupby("episode_id")["speed"].mean()
    # the styles drive differently in highway-env too
    assert mean_speed["aggressive-0000"] > mean_speed["evasive-0000"] + 1.0


class _Drift:
    """Test controller: constant speed, a fixed lateral speed for a while."""

    def __init__(self, lateral_speed_mps: float, until_s: float) -> None:
        self.lateral_speed_mps = lateral_speed_mps
        self.until_s = until_s

    def act(self, obs: Observation) -> Command:
        lat = self.lateral_speed_mps if obs.t_s < self.until_s else 0.0
        return Command(0.0, lat)


@pytest.mark.parametrize("direction", [+1.0, -1.0])
def test_lateral_command_moves_the_ego_to_the_left_with_positive_y(direction):
    params = ScenarioParams(course_length_m=300.0, n_vehicles=0, time_limit_s=30.0)
    drift = _Drift(direction * 1.0, until_s=params.lane_width_m / 1.0)
    result = hb.run_episode(params, drift, seed=1)
    c = result.columns
    t, y = c["t"][c["is_ego"]], c["y"][c["is_ego"]]
    lane, heading = c["lane"][c["is_ego"]], c["heading"][c["is_ego"]]
    start = params.ego_start_lane
    assert lane[0] == start
    np.testing.assert_allclose(y[0], (start + 0.5) * params.lane_width_m)
    # 1 m/s for lane_width_m seconds: one lane width toward the commanded side
    end = np.flatnonzero(t >= 6.0)[0]
    np.testing.assert_allclose(
        y[end] - y[0], direction * params.lane_width_m, atol=0.15
    )
    assert lane[end] == start + int(direction)
    # counter-clockwise heading: turning left is a positive heading
    assert np.sign(heading[np.flatnonzero(t >= 1.0)[0]]) == direction
    # lateral speed tracked within the step after the first
    vy = np.diff(y) / params.step_length_s
    np.testing.assert_allclose(vy[2:30], direction * 1.0, atol=0.05)


def test_coordinate_conversion_flips_y_lane_and_heading():
    width = 3.5  # any lane width
    x, y, heading, lane = hb.to_road_frame(
        np.array([10.0, 20.0]),
        np.array([0.5 * width, (N_LANES - 0.5) * width]),
        np.array([0.1, -0.2]),
        np.array([0, N_LANES - 1]),
        width,
    )
    np.testing.assert_allclose(x, [10.0, 20.0])
    # leftmost lane: top y
    np.testing.assert_allclose(y, [(N_LANES - 0.5) * width, 0.5 * width])
    np.testing.assert_array_equal(lane, [N_LANES - 1, 0])
    np.testing.assert_allclose(heading, [-0.1, 0.2])


def test_collisions_come_from_highway_env_crash_detection():
    # the ego drives straight, at 25 m/s, into the slower car ahead in its lane
    params = ScenarioParams(
        course_length_m=300.0,
        n_vehicles=1,
        time_limit_s=30.0,
        traffic_start_m=60.0,
        traffic_end_m=60.0,
    )
    traffic = place_traffic(params, np.random.default_rng(2))
    params = dataclasses.replace(params, ego_start_lane=int(traffic.lane[0]))
    result = hb.run_episode(params, _Drift(0.0, 0.0), seed=2)
    assert result.n_collisions == 1  # one contact event, they pass through
    assert result.reached_goal


def test_idm_traffic_option_reacts(tmp_path):
    params = ScenarioParams(
        course_length_m=300.0, n_vehicles=8, time_limit_s=30.0, traffic="native"
    )
    ctrl = make_controller(
        "rule", "aggressive", np.random.default_rng(0), hb.limits_for(params)
    )
    result = hb.run_episode(params, ctrl, seed=3)
    c = result.columns
    others = ~c["is_ego"]
    # IDM vehicles start at the scenario speed and do not all keep it
    assert np.ptp(c["speed"][others]) > 0.5


def test_rendered_frame_is_an_rgb_image(tmp_path):
    ctrl = make_controller(
        "rule", "evasive", np.random.default_rng(0), hb.limits_for(SMALL)
    )
    frame = hb.render_frame(SMALL, ctrl, seed=1, at_s=2.0)
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    assert frame.std() > 5  # road, markings and cars, not a blank surface
    hb.save_frame_png(frame, tmp_path / "f.png")
    assert (tmp_path / "f.png").stat().st_size > 1000
    with pytest.raises(ValueError, match="before the frame time"):
        hb.render_frame(SMALL, ctrl, seed=1, at_s=1000.0)


def test_failed_episodes_are_recorded_and_the_batch_goes_on(tmp_path):
    ds = batch.generate(
        _config(controller="demo_gen.controllers.testing:flaky"), tmp_path / "flaky"
    ).dataset
    eps = ds.episodes.set_index("episode_id")
    assert (eps.loc[["evasive-0000", "evasive-0001"], "status"] == "failed").all()
    assert eps.loc["evasive-0000", "failure_reason"].startswith("InjectedFault")
    assert (eps.loc[["aggressive-0000", "aggressive-0001"], "status"] == "ok").all()
    ids = set(ds.trajectories["episode_id"])
    assert ids == {"aggressive-0000", "aggressive-0001"}


def test_time_limit_ends_an_episode_as_failed_with_its_trajectory(tmp_path):
    short = ScenarioParams(course_length_m=300.0, n_vehicles=4, time_limit_s=3.0)
    ds = batch.generate(
        _config(scenario=short, episodes=1, styles=("passive",)), tmp_path / "short"
    ).dataset
    row = ds.episodes.iloc[0]
    assert row["status"] == "failed" and row["failure_reason"].startswith("time limit")
    assert row["n_steps"] == 31


def test_resume_after_kill_keeps_finished_episodes_without_duplicates(
    tmp_path, same_data, finished_parts
):
    out = tmp_path / "killed"
    args = [
        sys.executable,
        "-m",
        "analysis.cli",
        "generate",
        "--sim",
        "highway-env",
        "--styles",
        "aggressive,evasive",
        "--episodes",
        "6",
        "--seed",
        "5",
        "--workers",
        "1",
        "--no-progress",
        "--out",
        str(out),
        *SMALL_ARGS,
    ]
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    proc = subprocess.Popen(
        args,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    deadline = time.monotonic() + 60
    try:
        while len(finished_parts(out)) < 2 and time.monotonic() < deadline:
            assert proc.poll() is None, "the batch ended before it could be killed"
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the batch and its worker processes
        proc.wait()
    assert not (out / "manifest.json").exists(), "killed before it finished"
    finished_before = len(finished_parts(out))
    assert finished_before >= 2
    summary = batch.generate(_config(episodes=6, workers=2), out)
    assert summary.n_resumed >= finished_before
    eps = summary.dataset.episodes
    assert len(eps) == 12 and eps["episode_id"].is_unique
    fresh = batch.generate(_config(episodes=6, workers=2), tmp_path / "fresh").dataset
    same_data(summary.dataset, fresh)


@pytest.mark.parametrize(
    "changes, message",
    [
        (["--styles", "aggressive,reckless"], "unknown style"),
        (["--controller", "neural"], "unknown controller"),
        (["--episodes", "0"], "episodes"),
        (["--lane-width", "1.0"], "lane_width_m"),
        (["--sim", "carla"], "invalid choice: 'carla'"),
    ],
)
def test_bad_input_exits_2_and_writes_nothing(changes, message, tmp_path, capsys):
    out = tmp_path / "bad"
    args = [
        "generate",
        "--sim",
        "highway-env",
        "--episodes",
        "1",
        "--no-progress",
        "--out",
        str(out),
        *SMALL_ARGS,
    ]
    # later options win in argparse
    assert main([*args, *changes]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_cli_generates_highway_env_dataset(tmp_path, capsys):
    out = tmp_path / "cli"
    assert (
        main(
            [
                "generate",
                "--sim",
                "highway-env",
                "--styles",
                "passive",
                "--episodes",
                "1",
                "--seed",
                "2",
                "--no-progress",
                "--out",
                str(out),
                *SMALL_ARGS,
            ]
        )
        == 0
    )
    ds = read_dataset(out)
    assert ds.episodes["simulator"].tolist() == ["highway-env"]
    assert "1 episodes" in capsys.readouterr().out
