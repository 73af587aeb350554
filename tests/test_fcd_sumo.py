"""Import the FCD output of a real ``sumo`` run (two vTypes) and export it back."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest
from test_fcd import LANE_WIDTH_M, build_net

from analysis.cli import main
from bcirl.driving.dataset import read_dataset
from demo_gen.importers import read_fcd

pytestmark = pytest.mark.sumo

ROUTES = """<routes>
    <vType id="aggressive" length="4.5" width="1.7" maxSpeed="33" sigma="0"/>
    <vType id="evasive" length="5.5" width="2.0" maxSpeed="25" sigma="0"/>
    <vType id="truck" vClass="truck" length="12" width="2.5" maxSpeed="20" sigma="0"/>
    <route id="r" edges="road"/>
    <vehicle id="demo_a0" type="aggressive" route="r" depart="0" departLane="2"
             departPos="5" departSpeed="20"/>
    <vehicle id="car0" type="truck" route="r" depart="0" departLane="1"
             departPos="60" departSpeed="15"/>
    <vehicle id="car1" route="r" depart="0" departLane="2" departPos="120"
             departSpeed="18"/>
    <vehicle id="demo_e0" type="evasive" route="r" depart="1" departLane="0"
             departPos="5" departSpeed="15"/>
</routes>
"""


def run_sumo(folder: Path) -> tuple[Path, Path, Path]:
    """Run the real sumo binary on a 3-lane road; returns (fcd, routes, net)."""
    import sumo

    net = build_net(folder, n_lanes=3, length_m=400.0)
    routes = folder / "demo.rou.xml"
    routes.write_text(ROUTES)
    fcd = folder / "demo.fcd.xml"
    subprocess.run(
        [
            str(Path(sumo.SUMO_HOME) / "bin" / "sumo"),
            "-n",
            str(net),
            "-r",
            str(routes),
            "--fcd-output",
            str(fcd),
            "--step-length",
            "0.5",
            "--end",
            "12",
            "--no-step-log",
            "true",
            "--seed",
            "1",
        ],
        check=True,
        capture_output=True,
        timeout=60,
    )
    return fcd, routes, net


def test_import_real_sumo_fcd_with_vtype_labels(tmp_path: Path, capsys) -> None:
    fcd_path, routes, net = run_sumo(tmp_path)
    raw = read_fcd(fcd_path)
    assert {"demo_a0", "demo_e0", "car0", "car1"} <= set(raw["vehicle_id"])

    out = tmp_path / "ds"
    assert (
        main(
            [
                "import",
                "fcd",
                str(fcd_path),
                "--demonstrators",
                "^demo_",
                "--label-from",
                "vtype",
                "--vtypes",
                str(routes),
                "--net",
                str(net),
                "--out",
                str(out),
            ]
        )
        == 0
    )
    assert "2 episodes" in capsys.readouterr().out
    ds = read_dataset(out)
    assert ds.episode_ids == ("demo_a0", "demo_e0")
    assert list(ds.episodes["style"]) == ["aggressive", "evasive"]

    traj = ds.trajectories
    for episode_id in ds.episode_ids:
        part = traj[traj["episode_id"] == episode_id]
        own = raw[raw["vehicle_id"] == episode_id]
        # the episode covers exactly the demonstrator's time steps ...
        assert sorted(part["t"].unique()) == sorted(own["t"])
        ego = part[part["is_ego"]]
        assert (ego["vehicle_id"] == episode_id).all() and len(ego) == len(own)
        # ... with every other vehicle present at those times as traffic
        present = raw[raw["t"].isin(set(own["t"]))]
        assert len(part) == len(present)
    sizes = traj.groupby("vehicle_id")[["length", "width"]].first()
    assert tuple(sizes.loc["demo_a0"]) == (4.5, 1.7)
    assert tuple(sizes.loc["demo_e0"]) == (5.5, 2.0)
    assert tuple(sizes.loc["car0"]) == (12.0, 2.5)
    assert tuple(sizes.loc["car1"]) == (5.0, 1.8)  # SUMO's default type

    # road frame: lane k centred at (k + 0.5) * lane width, x = front - length / 2
    np.testing.assert_allclose(
        traj["y"], (traj["lane"] + 0.5) * LANE_WIDTH_M, atol=1e-2
    )
    merged = traj[traj["episode_id"] == "demo_a0"].merge(raw, on=["t", "vehicle_id"])
    pos = merged["x_net"]  # the road starts at x = 0
    np.testing.assert_allclose(merged["x"], pos - merged["length"] / 2, atol=1e-2)
    np.testing.assert_allclose(merged["speed_x"], merged["speed_y"])
    assert np.abs(traj["heading"]).max() < 1e-6  # no lane changes on a free road

    # exporting the imported episode reproduces SUMO's own FCD numbers
    assert (
        main(
            [
                "export",
                "fcd",
                str(out),
                "--out",
                str(tmp_path / "again.xml"),
                "--episode",
                "demo_a0",
                "--net",
                str(net),
            ]
        )
        == 0
    )
    again = read_fcd(tmp_path / "again.xml")
    sumo_rows = raw[raw["t"].isin(set(again["t"]))]
    left = again.sort_values(["t", "vehicle_id"]).reset_index(drop=True)
    right = sumo_rows.sort_values(["t", "vehicle_id"]).reset_index(drop=True)
    assert list(left["vehicle_id"]) == list(right["vehicle_id"])
    assert list(left["lane_id"]) == list(right["lane_id"])
    for name in ("x_net", "y_net", "angle", "speed"):
        np.testing.assert_allclose(left[name], right[name], atol=1e-5, err_msg=name)
