"""FCD export and import: conventions, round trips, bad input."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import demo_gen.fcd as fcd_module
from analysis.cli import main
from bcirl.driving import atomic
from bcirl.driving.dataset import read_dataset, write_dataset
from bcirl.driving.road import RoadFrame, angle_to_heading, heading_to_angle
from demo_gen.fcd import export_fcd, frame_for_manifest
from demo_gen.importers import frame_from_net, import_fcd, read_fcd

LANE_WIDTH_M = 3.2
N_LANES = 5
COLUMNS = [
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
]


def road_dataset(
    rng: np.random.Generator, n_episodes: int = 2, n_steps: int = 5, n_traffic: int = 3
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Tables in the bundled highway's frame (y from the right road edge)."""
    rows, episodes = [], []
    for e in range(n_episodes):
        episode_id = f"run{e}"
        lanes = rng.integers(0, N_LANES, size=n_traffic + 1)
        x0 = rng.uniform(10.0, 400.0, size=n_traffic + 1)
        for k in range(n_steps):
            t = round(0.1 * k, 10)
            for v in range(n_traffic + 1):
                is_ego = v == 0
                rows.append(
                    {
                        "episode_id": episode_id,
                        "t": t,
                        "vehicle_id": "ego" if is_ego else f"veh{v:03d}",
                        "is_ego": is_ego,
                        "x": x0[v] + 20.0 * t + rng.uniform(0, 1),
                        "y": (lanes[v] + 0.5) * LANE_WIDTH_M + rng.uniform(-0.5, 0.5),
                        "lane": int(lanes[v]),
                        "speed": rng.uniform(15.0, 30.0),
                        "heading": rng.uniform(-0.3, 0.3),
                        "length": 5.0 if (is_ego or v % 2) else 12.0,
                        "width": 1.8,
                    }
                )
        episodes.append(
            {
                "episode_id": episode_id,
                "style": ["aggressive", "evasive"][e % 2],
                "controller": "rule",
                "simulator": "sumo",
                "seed": e,
                "status": "ok",
                "failure_reason": None,
                "n_steps": n_steps,
                "n_collisions": 0,
            }
        )
    return pd.DataFrame(rows), pd.DataFrame(episodes)


MANIFEST = {"scenario": {"lane_width_m": LANE_WIDTH_M}, "generator": {"test": 1}}


def build_net(
    folder: Path,
    n_lanes: int = N_LANES,
    length_m: float = 600.0,
    lane_width_m: float = LANE_WIDTH_M,
) -> Path:
    """A straight west -> east edge ``road`` from (0, 0), built by netconvert."""
    import sumo

    (folder / "road.nod.xml").write_text(
        '<nodes>\n  <node id="start" x="0" y="0"/>\n'
        f'  <node id="end" x="{length_m}" y="0"/>\n</nodes>\n'
    )
    (folder / "road.edg.xml").write_text(
        f'<edges>\n  <edge id="road" from="start" to="end" numLanes="{n_lanes}" '
        f'speed="40" width="{lane_width_m}"/>\n</edges>\n'
    )
    net = folder / "road.net.xml"
    subprocess.run(
        [
            str(Path(sumo.SUMO_HOME) / "bin" / "netconvert"),
            "--node-files",
            str(folder / "road.nod.xml"),
            "--edge-files",
            str(folder / "road.edg.xml"),
            "--output-file",
            str(net),
            "--no-turnarounds",
            "true",
        ],
        check=True,
        capture_output=True,
        timeout=60,
    )
    return net


def _same_trajectories(got: pd.DataFrame, want: pd.DataFrame) -> None:
    got = got.sort_values(["t", "vehicle_id"]).reset_index(drop=True)
    want = want.sort_values(["t", "vehicle_id"]).reset_index(drop=True)
    assert list(got["vehicle_id"]) == list(want["vehicle_id"])
    assert list(got["is_ego"]) == list(want["is_ego"])
    assert list(got["lane"]) == list(want["lane"])
    for name in ("t", "x", "y", "speed", "heading", "length", "width"):
        np.testing.assert_allclose(
            got[name], want[name], atol=2e-5, rtol=0, err_msg=name
        )


def test_angle_conventions() -> None:
    # east (along the road) = 90 deg, north (to the left) = 0, south = 180
    np.testing.assert_allclose(
        heading_to_angle([0.0, np.pi / 2, -np.pi / 2, np.pi]), [90.0, 0.0, 180.0, 270.0]
    )
    headings = np.linspace(-np.pi + 1e-9, np.pi, 37)
    np.testing.assert_allclose(
        angle_to_heading(heading_to_angle(headings)), headings, atol=1e-12
    )


def test_frame_maps_centre_to_front_bumper() -> None:
    frame = RoadFrame(x_origin_m=100.0, y_origin_m=-16.0)
    x_net, y_net, angle = frame.to_network(
        np.array([10.0]), np.array([4.8]), np.array([np.pi / 2]), np.array([5.0])
    )
    # heading north: the front bumper is 2.5 m to the left of the centre
    np.testing.assert_allclose(
        [x_net[0], y_net[0], angle[0]], [110.0, -8.7, 0.0], atol=1e-12
    )
    back = frame.from_network(x_net, y_net, angle, np.array([5.0]))
    np.testing.assert_allclose([b[0] for b in back], [10.0, 4.8, np.pi / 2])


def test_roundtrip_one_episode(tmp_path: Path, rng) -> None:
    traj, eps = road_dataset(rng)
    dataset = write_dataset(tmp_path / "ds", traj, eps, MANIFEST)
    frame = frame_for_manifest(dataset.manifest)
    assert frame.y_origin_m == pytest.approx(-N_LANES * LANE_WIDTH_M)
    export_fcd(
        dataset,
        tmp_path / "run1.xml",
        episode_id="run1",
        vtypes_path=tmp_path / "run1.vtypes.xml",
    )
    fcd = read_fcd(tmp_path / "run1.xml")
    assert set(fcd["type"]) == {"evasive", "other@5x1.8", "other@12x1.8"}
    assert fcd["lane_id"].str.startswith("road_").all()
    back = import_fcd(
        tmp_path / "run1.xml",
        "^ego$",
        "vtype",
        tmp_path / "back",
        vtypes=[tmp_path / "run1.vtypes.xml"],
        frame=frame,
    )
    assert back.episode_ids == ("ego",)
    assert back.episodes.loc[0, "style"] == "evasive"
    assert back.episodes.loc[0, "n_steps"] == 5
    want = dataset.trajectories[dataset.trajectories["episode_id"] == "run1"]
    _same_trajectories(back.trajectories, want)
    assert read_dataset(tmp_path / "back").manifest["generator"]["importer"] == "fcd"


def test_roundtrip_cli_with_netconvert_network(tmp_path: Path, rng, capsys) -> None:
    traj, eps = road_dataset(rng)
    write_dataset(tmp_path / "ds", traj, eps, MANIFEST)
    net = build_net(tmp_path)
    frame = frame_from_net(net, "road")
    # lanes lie to the right of the edge line: right road edge at y = -5 * 3.2
    assert (frame.x_origin_m, frame.y_origin_m) == pytest.approx((0.0, -16.0))
    assert (
        main(
            [
                "export",
                "fcd",
                str(tmp_path / "ds"),
                "--out",
                str(tmp_path / "run0.xml"),
                "--episode",
                "run0",
                "--vtypes-out",
                str(tmp_path / "types.xml"),
                "--net",
                str(net),
            ]
        )
        == 0
    )
    assert (
        main(
            [
                "import",
                "fcd",
                str(tmp_path / "run0.xml"),
                "--demonstrators",
                "^ego$",
                "--label-from",
                "vtype",
                "--vtypes",
                str(tmp_path / "types.xml"),
                "--net",
                str(net),
                "--out",
                str(tmp_path / "back"),
            ]
        )
        == 0
    )
    assert "1 episodes (aggressive: 1)" in capsys.readouterr().out
    back = read_dataset(tmp_path / "back")
    want = traj[traj["episode_id"] == "run0"]
    _same_trajectories(back.trajectories, want)


def test_export_all_episodes_one_after_another(tmp_path: Path, rng) -> None:
    traj, eps = road_dataset(rng, n_episodes=3, n_steps=4)
    dataset = write_dataset(tmp_path / "ds", traj, eps, MANIFEST)
    export_fcd(dataset, tmp_path / "all.xml", vtypes_path=tmp_path / "types.xml")
    fcd = read_fcd(tmp_path / "all.xml")
    assert fcd["t"].nunique() == 12  # 3 episodes x 4 steps, no overlap
    back = import_fcd(
        tmp_path / "all.xml",
        "/ego$",
        "vtype",
        vtypes=[tmp_path / "types.xml"],
        frame=frame_for_manifest(dataset.manifest),
    )
    assert back.episode_ids == ("run0/ego", "run1/ego", "run2/ego")
    assert list(back.episodes["style"]) == ["aggressive", "evasive", "aggressive"]
    for episode_id, part in back.trajectories.groupby("episode_id"):
        prefix = episode_id.split("/")[0] + "/"
        assert part["vehicle_id"].str.startswith(prefix).all()  # only its traffic
        original = traj[traj["episode_id"] == prefix[:-1]]
        assert len(part) == len(original)
        np.testing.assert_allclose(
            np.sort(part["x"]), np.sort(original["x"]), atol=2e-5
        )


def test_export_bad_input_writes_nothing(tmp_path: Path, rng, capsys) -> None:
    traj, eps = road_dataset(rng)
    write_dataset(tmp_path / "ds", traj, eps, MANIFEST)
    out = tmp_path / "out.xml"
    assert (
        main(
            [
                "export",
                "fcd",
                str(tmp_path / "ds"),
                "--out",
                str(out),
                "--episode",
                "nope",
            ]
        )
        == 2
    )
    assert "no episode 'nope'" in capsys.readouterr().err
    assert not out.exists()
    out.write_text("keep me")
    assert main(["export", "fcd", str(tmp_path / "ds"), "--out", str(out)]) == 2
    assert "already exists" in capsys.readouterr().err
    assert out.read_text() == "keep me"
    assert (
        main(
            [
                "export",
                "fcd",
                str(tmp_path / "missing"),
                "--out",
                str(tmp_path / "x.xml"),
            ]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert err.startswith("bcirl: error:") and err.count("\n") == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds", "out.xml"]


def test_export_failure_removes_the_files_already_written(
    tmp_path: Path, rng, monkeypatch
) -> None:
    traj, eps = road_dataset(rng)
    dataset = write_dataset(tmp_path / "ds", traj, eps, MANIFEST)
    calls = []

    def second_fails(path, content, **kwargs):
        calls.append(Path(path).name)
        if len(calls) == 2:
            raise OSError("disk full")
        return atomic.write_atomic(path, content, **kwargs)

    monkeypatch.setattr(fcd_module, "write_atomic", second_fails)
    with pytest.raises(OSError, match="disk full"):
        export_fcd(dataset, tmp_path / "run.xml", vtypes_path=tmp_path / "types.xml")
    assert calls == ["run.xml", "types.xml"]  # the FCD file was written first
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]
