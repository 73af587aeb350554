"""The SUMO highway scenario: files, rebuilds, traffic placement, validation."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest
import sumolib

import sumo_scenarios as sc
from bcirl.driving.road import DEFAULT_EDGE_ID, N_LANES
from sumo_scenarios import ScenarioParams


def test_committed_sources_are_what_the_api_writes():
    files = sc.default_files()
    params = ScenarioParams()
    assert files["nodes"].read_text() == sc.nodes_xml(params.course_length_m)
    assert files["edges"].read_text() == sc.edges_xml(params.lane_width_m)
    assert files["vtypes"].read_text() == sc.vtypes_xml(params)
    assert files["sumocfg"].read_text() == sc.sumocfg_xml(
        "highway.net.xml", "highway.vtypes.xml", "highway.rou.xml", params, seed=0
    )


@pytest.mark.sumo
def test_committed_network_matches_its_sources_when_rebuilt(tmp_path):
    files = sc.default_files()
    rebuilt = tmp_path / "highway.net.xml"
    sc.run_netconvert(files["nodes"], files["edges"], rebuilt)
    assert sc.strip_comments(rebuilt.read_text()) == sc.strip_comments(
        files["net"].read_text()
    )


@pytest.mark.sumo
def test_default_files_are_rewritten_as_committed(tmp_path):
    written = sc.write_default_files(tmp_path)
    committed = sc.default_files()
    assert set(written) == set(committed)
    for key, path in written.items():
        assert path.parent == tmp_path
        text, expected = path.read_text(), committed[key].read_text()
        if key == "net":  # netconvert's header comment holds a timestamp
            text, expected = sc.strip_comments(text), sc.strip_comments(expected)
        assert text == expected, key


@pytest.mark.sumo
def test_network_geometry_follows_the_conventions(tmp_path):
    params = ScenarioParams(course_length_m=400.0, lane_width_m=3.5, n_vehicles=3)
    path = sc.network_file(
        params.course_length_m, params.lane_width_m, cache_dir=tmp_path
    )
    assert path.parent == tmp_path
    net = sumolib.net.readNet(str(path))
    edge = net.getEdge(DEFAULT_EDGE_ID)
    assert len(edge.getLanes()) == N_LANES
    for lane in edge.getLanes():
        assert lane.getWidth() == pytest.approx(3.5)
        assert lane.getLength() == pytest.approx(400.0)
        (x0, y0), (x1, _) = lane.getShape()[0], lane.getShape()[-1]
        assert x1 - x0 == pytest.approx(400.0)
        # road-frame y of the lane centre = y_net + n_lanes * lane_width
        assert y0 + N_LANES * 3.5 == pytest.approx((lane.getIndex() + 0.5) * 3.5)
    # built once, then reused
    assert sc.network_file(400.0, 3.5, cache_dir=tmp_path) == path
    assert sc.network_file() == sc.DATA_DIR / "highway.net.xml"


@pytest.mark.sumo
def test_other_roads_have_their_lanes_and_speed_limit(tmp_path):
    path = sc.network_file(300.0, cache_dir=tmp_path, n_lanes=3, speed_limit_mps=27.5)
    edge = sumolib.net.readNet(str(path)).getEdge(DEFAULT_EDGE_ID)
    assert len(edge.getLanes()) == 3
    assert all(lane.getSpeed() == pytest.approx(27.5) for lane in edge.getLanes())
    assert sc.network_file(300.0, cache_dir=tmp_path) != path
    for lanes, limit in ((0, 30.0), (2.5, 30.0), (3, 0.0), (3, float("nan"))):
        with pytest.raises(ValueError):
            sc.network_file(
                300.0, cache_dir=tmp_path, n_lanes=lanes, speed_limit_mps=limit
            )


@pytest.mark.sumo
def test_sumo_opens_the_committed_configuration_as_it_is():
    cfg = sc.default_files()["sumocfg"]
    proc = subprocess.run(
        [sc.sumo_binary(), "-c", str(cfg), "--end", "5"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr


@pytest.mark.sumo
def test_episode_files_run_in_bare_sumo(tmp_path):
    params = ScenarioParams(n_vehicles=8)
    files = sc.write_episode_files(tmp_path, params, seed=3)
    fcd = tmp_path / "fcd.xml"
    proc = subprocess.run(
        [
            sc.sumo_binary(),
            "-c",
            str(files.sumocfg),
            "--end",
            "1",
            "--fcd-output",
            str(fcd),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    ids = {
        v.id
        for step in sumolib.xml.parse(str(fcd), "timestep")
        for v in (step.vehicle or [])
    }
    assert ids == {sc.EGO_ID, *files.traffic.vehicle_ids}


def _check_traffic(params: ScenarioParams, traffic: sc.Traffic) -> None:
    first, last = params.traffic_zone_m
    assert len(traffic.vehicle_ids) == params.n_vehicles
    assert np.all((traffic.x_m >= first - 1e-9) & (traffic.x_m <= last + 1e-9))
    assert set(traffic.lane.tolist()) <= set(range(N_LANES))
    for lane in range(N_LANES):
        xs = np.sort(traffic.x_m[traffic.lane == lane])
        gaps = np.diff(xs) - params.vehicle_length_m
        assert np.all(gaps >= params.min_gap_m - 1e-9)


@pytest.mark.parametrize("n_vehicles", [0, 1, 15, 40])
def test_traffic_placement_keeps_gaps_inside_the_zone(n_vehicles, rng):
    params = ScenarioParams(n_vehicles=n_vehicles)
    _check_traffic(params, sc.place_traffic(params, rng))


def test_traffic_placement_fills_the_capacity_exactly(rng):
    probe = ScenarioParams(n_vehicles=0, course_length_m=300.0)
    params = ScenarioParams(n_vehicles=probe.capacity, course_length_m=300.0)
    _check_traffic(params, sc.place_traffic(params, rng))
    with pytest.raises(ValueError, match="do not fit"):
        ScenarioParams(n_vehicles=probe.capacity + 1, course_length_m=300.0)


def test_traffic_placement_depends_only_on_the_seed():
    params = ScenarioParams()
    a = sc.place_traffic(params, np.random.default_rng(5))
    b = sc.place_traffic(params, np.random.default_rng(5))
    c = sc.place_traffic(params, np.random.default_rng(6))
    np.testing.assert_array_equal(a.x_m, b.x_m)
    np.testing.assert_array_equal(a.lane, b.lane)
    assert not np.array_equal(a.x_m, c.x_m)


def test_defaults_are_the_documented_ones():
    p = ScenarioParams()
    assert (
        p.course_length_m,
        p.lane_width_m,
        p.n_vehicles,
        p.vehicle_speed_mps,
        p.step_length_s,
        p.vehicle_length_m,
    ) == (1000.0, 3.2, 15, 20.0, 0.1, 5.0)
    assert p.traffic_zone_m == pytest.approx((40.0, 1000.0 / 3))
    assert ScenarioParams.from_dict(p.to_dict()) == p


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"course_length_m": -5.0}, "course_length_m must be positive"),
        ({"lane_width_m": 0.0}, "lane_width_m must be positive"),
        ({"lane_width_m": 1.5}, "must exceed vehicle_width_m"),
        ({"n_vehicles": -1}, "n_vehicles must be >= 0"),
        ({"n_vehicles": 1000}, "do not fit"),
        ({"vehicle_speed_mps": 35.0}, "must be below ego_max_speed_mps"),
        ({"vehicle_speed_mps": float("nan")}, "must be positive"),
        ({"traffic": "chaos"}, "unknown traffic mode"),
        ({"ego_start_lane": 5}, "ego_start_lane"),
        ({"time_limit_s": 10.05}, "whole number of steps"),
        ({"traffic_end_m": 2000.0}, "inside the course"),
    ],
)
def test_impossible_parameters_are_rejected(changes, message):
    with pytest.raises(ValueError, match=message):
        ScenarioParams(**changes)
    with pytest.raises(ValueError, match="unknown scenario parameter"):
        ScenarioParams.from_dict({"speed": 3})
