"""Roads of other widths and the user's own: ``--lanes``, ``--net``/``--edge``,
and ``export fcd --replay`` (real SUMO, real highway-env, real netconvert)."""

from __future__ import annotations

import os
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import sumolib

from analysis.cli import main
from bcirl.driving.dataset import read_dataset
from bcirl.driving.mdps import grid_any
from bcirl.driving.road import RoadFrame
from demo_gen.backends import highway, sumo
from demo_gen.controllers import make_controller
from demo_gen.fcd import frame_for_manifest
from sumo_scenarios import ScenarioParams, place_traffic
from sumo_scenarios.network import run_netconvert, sumo_binary

#: A tiny scenario: short course, few vehicles.
TINY = {"course_length_m": 400.0, "n_vehicles": 10, "time_limit_s": 40.0}


def _episode(backend, params: ScenarioParams):
    controller = make_controller(
        "rule", "aggressive", np.random.default_rng(0), backend.limits_for(params)
    )
    return backend.run_episode(params, controller, seed=3)


def test_traffic_and_ego_start_fill_the_lanes_of_the_road() -> None:
    for n_lanes in (1, 3, 7):
        params = ScenarioParams(n_lanes=n_lanes, n_vehicles=6, course_length_m=400.0)
        assert params.ego_start_lane == n_lanes // 2
        assert params.road_width_m == pytest.approx(n_lanes * params.lane_width_m)
        lanes = np.concatenate(
            [place_traffic(params, np.random.default_rng(s)).lane for s in range(30)]
        )
        assert set(lanes.tolist()) == set(range(n_lanes))
    assert ScenarioParams().ego_start_lane == 2  # the five-lane default as before
    with pytest.raises(ValueError, match="ego_start_lane"):
        ScenarioParams(n_lanes=2, ego_start_lane=2)


@pytest.mark.sumo
@pytest.mark.highway
@pytest.mark.parametrize("n_lanes", [3, 7])
@pytest.mark.parametrize("backend", [sumo, highway], ids=["sumo", "highway-env"])
def test_both_simulators_drive_on_n_lanes(backend, n_lanes: int) -> None:
    params = ScenarioParams(n_lanes=n_lanes, lane_width_m=3.5, **TINY)
    result = _episode(backend, params)
    assert result.reached_goal
    lane, y = result.columns["lane"], result.columns["y"]
    assert lane.min() >= 0 and lane.max() <= n_lanes - 1
    # every vehicle centre lies on the road, nearly always in its lane's band
    assert np.all((y > 0) & (y < n_lanes * 3.5))
    assert np.mean(np.floor(y / 3.5).astype(int) == lane) > 0.95
    assert len(np.unique(lane)) >= min(n_lanes, 5)  # lanes beyond five are used
    ego = result.columns["is_ego"]
    assert lane[ego][0] == n_lanes // 2


@pytest.mark.sumo
def test_generate_lanes_records_the_road_and_the_fit_grids_on_it(
    tmp_path: Path,
) -> None:
    out = tmp_path / "three"
    rc = main(
        [
            "generate",
            "--episodes",
            "1",
            "--lanes",
            "3",
            "--lane-width",
            "3.6",
            "--course-length",
            "250",
            "--vehicles",
            "4",
            "--out",
            str(out),
            "-q",
        ]
    )
    assert rc == 0
    data = read_dataset(out)
    scenario = data.manifest["scenario"]
    assert (scenario["n_lanes"], scenario["lane_width_m"]) == (3, 3.6)
    assert set(data.trajectories["lane"]) <= {0, 1, 2}
    for mdp in ("paper", "kinematic"):
        gridded = grid_any(data, mdp)
        assert gridded.grid.n_lanes == 3
        assert gridded.grid.lane_width_m == pytest.approx(3.6)


def _user_net(folder: Path) -> Path:
    """A network of the user's own: a straight 3-lane edge ``main`` west -> east
    that does not start at (0, 0) (netconvert would move it there unless told
    not to), a straight 2-lane edge ``diag`` going north-east, and a bent
    edge ``bend``."""
    nodes = folder / "user.nod.xml"
    nodes.write_text(
        "<nodes>\n"
        '  <node id="a" x="100" y="50"/>\n'
        '  <node id="b" x="450" y="50"/>\n'
        '  <node id="c" x="750" y="350"/>\n'
        '  <node id="d" x="750" y="700"/>\n'
        "</nodes>\n"
    )
    edges = folder / "user.edg.xml"
    edges.write_text(
        "<edges>\n"
        '  <edge id="main" from="a" to="b" numLanes="3" speed="33" width="3.5"/>\n'
        '  <edge id="diag" from="b" to="c" numLanes="2" speed="33" width="3.4"/>\n'
        '  <edge id="bend" from="c" to="d" numLanes="1" speed="13.9" '
        'shape="750,350 800,525 750,700"/>\n'
        "</edges>\n"
    )
    net = folder / "user.net.xml"
    run_netconvert(nodes, edges, net, ("--offset.disable-normalization", "true"))
    return net


@pytest.mark.sumo
def test_generate_on_an_edge_of_the_users_network(tmp_path: Path) -> None:
    net = _user_net(tmp_path)
    lane = sumolib.net.readNet(str(net)).getEdge("main").getLane(0)
    out = tmp_path / "mine"
    rc = main(
        ["generate", "--net", str(net), "--edge", "main", "--episodes", "1"]
        + ["--vehicles", "4", "--out", str(out), "-q"]
    )
    assert rc == 0
    data = read_dataset(out)
    scenario = data.manifest["scenario"]
    assert scenario["n_lanes"] == 3
    assert scenario["lane_width_m"] == pytest.approx(3.5)
    assert scenario["course_length_m"] == pytest.approx(lane.getLength())
    assert scenario["edge_id"] == "main"
    assert (data.episodes["status"] == "ok").all()
    traj = data.trajectories
    # the road frame of the edge: x from its start, y from its right road edge
    assert set(traj["lane"]) <= {0, 1, 2}
    assert traj["y"].between(0.0, 3 * 3.5).all()
    ego = traj[traj["is_ego"]]
    assert ego["x"].iloc[0] == pytest.approx(2.5, abs=0.01)
    assert ego["x"].max() < lane.getLength()
    # export fcd puts the data back in the user's network coordinates
    frame = frame_for_manifest(data.manifest)
    start = lane.getShape()[0]
    assert frame.x_origin_m == pytest.approx(start[0]) and start[0] > 90.0
    assert frame.y_origin_m == pytest.approx(start[1] - 3.5 / 2)


@pytest.mark.sumo
@pytest.mark.parametrize(
    "extra, message",
    [
        (["--edge", "nowhere"], "has no edge 'nowhere'"),
        (["--edge", "bend"], "is not a straight road"),
        (["--edge", "main", "--course-length", "900"], "shorter than the course"),
        (["--edge", "main", "--lanes", "3"], "--lanes conflict"),
        (["--edge", "main", "--lane-width", "3.5"], "--lane-width conflict"),
        (["--edge", "main", "--ego-max-speed", "35"], "speed limit 33"),
        (["--edge", "main", "--sim", "highway-env"], "needs --sim sumo"),
        ([], "--net needs --edge"),
    ],
)
def test_generate_net_refuses_in_one_line(
    tmp_path: Path, capsys, extra: list[str], message: str
) -> None:
    net = _user_net(tmp_path)
    out = tmp_path / "never"
    rc = main(["generate", "--net", str(net), "--out", str(out), "-q", *extra])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and message in err, err
    assert not out.exists()


@pytest.mark.sumo
def test_export_fcd_replay_is_clean(tmp_path: Path) -> None:
    data_dir = tmp_path / "data"
    assert (
        main(
            ["generate", "--styles", "aggressive,evasive", "--episodes", "1"]
            + ["--lanes", "3", "--course-length", "250", "--vehicles", "4"]
            + ["--out", str(data_dir), "-q"]
        )
        == 0
    )
    data = read_dataset(data_dir)
    assert data.episodes["n_collisions"].sum() == 0  # a clean dataset to replay
    replay = tmp_path / "replay" / "run.sumocfg"
    replay.parent.mkdir()
    fcd = replay.parent / "run.fcd.xml"
    rc = main(
        ["export", "fcd", str(data_dir), "--out", str(fcd)]
        + ["--replay", str(replay), "-q"]
    )
    assert rc == 0
    # the network matches the course: lanes, lane width, length
    net = sumolib.net.readNet(str(replay.parent / "run.net.xml"))
    edges = net.getEdges()
    assert {e.getLaneNumber() for e in edges} == {3}
    assert {round(e.getLane(0).getWidth(), 2) for e in edges} == {3.2}
    assert sum(e.getLength() for e in edges) == pytest.approx(250.0)

    trips = tmp_path / "trips.xml"
    env = dict(os.environ, SUMO_HOME=os.path.dirname(os.path.dirname(sumo_binary())))
    proc = subprocess.run(
        [sumo_binary(), "-c", str(replay), "--tripinfo-output", str(trips)],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    output = (proc.stdout + proc.stderr).lower()
    assert proc.returncode == 0, output
    assert "emergency" not in output and "collision" not in output, output
    assert "error" not in output, output

    # every vehicle leaves within half a second of the end of its data
    last = {}
    for step in ET.parse(fcd).getroot().iter("timestep"):
        for vehicle in step.iter("vehicle"):
            last[vehicle.get("id")] = float(step.get("time"))
    arrivals = {
        trip.get("id"): float(trip.get("arrival"))
        for trip in ET.parse(trips).getroot().iter("tripinfo")
    }
    assert set(arrivals) == set(last) and len(last) == 2 * 5
    late = {v: arrivals[v] - last[v] for v in last}
    assert all(0.0 <= d <= 0.5 for d in late.values()), late


@pytest.mark.sumo
def test_generate_on_an_edge_in_another_direction_and_its_fcd_round_trip(
    tmp_path: Path,
) -> None:
    net = _user_net(tmp_path)
    lane = sumolib.net.readNet(str(net)).getEdge("diag").getLane(0)
    out = tmp_path / "diag"
    rc = main(
        ["generate", "--net", str(net), "--edge", "diag", "--episodes", "1"]
        + ["--styles", "aggressive", "--vehicles", "3", "--out", str(out), "-q"]
    )
    assert rc == 0
    data = read_dataset(out)
    assert data.manifest["scenario"]["n_lanes"] == 2
    assert (data.episodes["status"] == "ok").all()
    traj = data.trajectories
    ego = traj[traj["is_ego"]]
    # in the road frame the north-east road runs along +x, its lanes side by side
    assert set(traj["lane"]) <= {0, 1}
    assert traj["y"].between(0.0, 2 * 3.4).all()
    assert ego["x"].iloc[0] == pytest.approx(2.5, abs=0.01)
    assert ego["x"].max() == pytest.approx(lane.getLength(), abs=5.0)
    assert np.abs(ego["heading"]).max() < 0.5

    # the FCD is in the network's coordinates: on the edge, heading north-east,
    # and it imports back to the same road-frame positions
    fcd = tmp_path / "diag.fcd.xml"
    assert main(["export", "fcd", str(out), "--out", str(fcd), "-q"]) == 0
    rows = [v.attrib for v in ET.parse(fcd).getroot().iter("vehicle")]
    x_net = np.array([float(r["x"]) for r in rows])
    y_net = np.array([float(r["y"]) for r in rows])
    assert np.all((x_net > 440) & (x_net < 760) & (y_net > 30) & (y_net < 360))
    ego_angle = np.array([float(r["angle"]) for r in rows if r["id"] == "ego"])
    assert np.median(ego_angle) == pytest.approx(45.0, abs=5.0)
    back = tmp_path / "back"
    rc = main(
        ["import", "fcd", str(fcd), "--demonstrators", "^ego$", "--net", str(net)]
        + ["--edge", "diag", "--out", str(back), "-q"]
    )
    assert rc == 0
    again = read_dataset(back).trajectories
    ego_back = again[again["is_ego"]].sort_values("t")
    np.testing.assert_allclose(ego_back["x"], ego["x"], atol=1e-4)
    np.testing.assert_allclose(ego_back["y"], ego["y"], atol=1e-4)


def test_road_frame_turned_by_its_direction() -> None:
    frame = RoadFrame(x_origin_m=10.0, y_origin_m=-4.0, direction_rad=np.pi / 2)
    # a car 8 m along a road going north, 1 m left of its right edge, heading
    # along it: its front bumper (length 4) is 10 m up from the origin, 1 m west
    x_net, y_net, angle = frame.to_network(
        np.array([8.0]), np.array([1.0]), np.array([0.0]), np.array([4.0])
    )
    np.testing.assert_allclose([x_net[0], y_net[0], angle[0]], [9.0, 6.0, 0.0])
    x, y, heading = frame.from_network(x_net, y_net, angle, np.array([4.0]))
    np.testing.assert_allclose([x[0], y[0], heading[0]], [8.0, 1.0, 0.0], atol=1e-12)
