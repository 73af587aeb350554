"""The importers: ``bcirl import table`` (CSV, Parquet), real SUMO FCD, bad input."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import sumo

from analysis.cli import main
from bcirl.driving.dataset import read_dataset, write_dataset
from bcirl.driving.road import (
    VEHICLE_LENGTH_M,
    VEHICLE_WIDTH_M,
    lane_centre_y,
)
from bcirl.driving.schema import TRAJECTORY_COLUMNS
from demo_gen.fcd import export_fcd
from demo_gen.importers import import_table, read_fcd


def long_table(road_dataset, rng: np.random.Generator) -> pd.DataFrame:
    """A long-format table: trajectory columns plus per-episode style/seed."""
    traj, _ = road_dataset(rng, n_episodes=3, n_steps=4)
    styles = {"run0": "aggressive", "run1": "evasive", "run2": None}
    return traj.assign(
        style=traj["episode_id"].map(styles),
        seed=traj["episode_id"].str[-1].astype(int) + 10,
        notes="ignored",
    )


def _check_imported(out: Path, table: pd.DataFrame) -> None:
    ds = read_dataset(out)
    assert ds.episode_ids == ("run0", "run1", "run2")
    eps = ds.episodes.set_index("episode_id")
    assert eps.loc["run0", "style"] == "aggressive"
    assert pd.isna(eps.loc["run2", "style"])
    assert list(eps["seed"]) == [10, 11, 12]
    assert list(eps["n_steps"]) == [4, 4, 4]
    assert (eps["simulator"] == "imported").all() and (eps["status"] == "ok").all()
    want = (
        table[list(TRAJECTORY_COLUMNS)]
        .sort_values(["episode_id", "t", "vehicle_id"])
        .reset_index(drop=True)
    )
    pd.testing.assert_frame_equal(
        ds.trajectories, want, check_dtype=False, check_exact=False, atol=1e-12, rtol=0
    )


def test_import_table_csv(tmp_path: Path, rng, capsys, road_dataset) -> None:
    table = long_table(road_dataset, rng)
    table.to_csv(tmp_path / "demos.csv", index=False, float_format="%.17g")
    assert (
        main(
            [
                "import",
                "table",
                str(tmp_path / "demos.csv"),
                "--out",
                str(tmp_path / "ds"),
            ]
        )
        == 0
    )
    assert "3 episodes" in capsys.readouterr().out
    _check_imported(tmp_path / "ds", table)


def test_import_table_parquet(tmp_path: Path, rng, road_dataset) -> None:
    table = long_table(road_dataset, rng)
    table = table.sample(frac=1.0, random_state=3)  # any row order
    table.to_parquet(tmp_path / "demos.parquet", index=False)
    ds = import_table(tmp_path / "demos.parquet", tmp_path / "ds")
    assert ds.path == tmp_path / "ds"
    _check_imported(tmp_path / "ds", table)


def _bad_csv(tmp_path: Path, road_dataset, rng, change: str) -> Path:
    table = long_table(road_dataset, rng)
    if change == "missing":
        table = table.drop(columns=["heading", "width"])
        table["speed"] = table["speed"].astype(object)
        table.loc[2, "speed"] = "fast"
    elif change == "malformed":
        table["lane"] = table["lane"].astype(object)
        table.loc[5, "lane"] = "left"
    elif change == "nan":
        table.loc[7, "x"] = np.nan
    elif change == "two_egos":
        table.loc[1, "is_ego"] = True
    elif change == "style_varies":
        table.loc[0, "style"] = "evasive"
    elif change == "bad_bool":
        table["is_ego"] = table["is_ego"].map({True: "yes", False: "no"})
    path = tmp_path / "bad.csv"
    table.to_csv(path, index=False)
    return path


@pytest.mark.parametrize(
    "change,message",
    [
        (
            "missing",
            r"missing column\(s\) 'heading', 'width'; column 'speed' must be "
            r"numeric \(row 2: str 'fast'\)",
        ),
        ("malformed", r"column 'lane' must be numeric \(row 5: str 'left'\)"),
        ("nan", r"column 'x' has 1 missing value"),
        ("two_egos", r"episode 'run0' at t=0.0 has 2 ego rows"),
        ("style_varies", r"column 'style' varies within episode 'run0'"),
        ("bad_bool", r"column 'is_ego' must hold booleans \(row 0: str 'yes'\)"),
    ],
)
def test_import_table_bad_input(
    tmp_path: Path, rng, capsys, change: str, message: str, road_dataset
) -> None:
    path = _bad_csv(tmp_path, road_dataset, rng, change)
    assert main(["import", "table", str(path), "--out", str(tmp_path / "ds")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("bcirl: error:") and err.count("\n") == 1
    assert re.search(message, err), err
    assert not (tmp_path / "ds").exists()


def test_import_unknown_file_type_and_missing_file(tmp_path: Path, capsys) -> None:
    (tmp_path / "demos.txt").write_text("episode_id,t\n")
    assert (
        main(
            [
                "import",
                "table",
                str(tmp_path / "demos.txt"),
                "--out",
                str(tmp_path / "ds"),
            ]
        )
        == 2
    )
    assert "unknown table type '.txt'" in capsys.readouterr().err
    assert (
        main(
            [
                "import",
                "table",
                str(tmp_path / "none.csv"),
                "--out",
                str(tmp_path / "ds"),
            ]
        )
        == 2
    )
    assert "does not exist" in capsys.readouterr().err
    (tmp_path / "folder.csv").mkdir()
    out = str(tmp_path / "ds")
    assert main(["import", "table", str(tmp_path / "folder.csv"), "--out", out]) == 2
    assert "folder.csv' is not a file" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demos.txt", "folder.csv"]


def test_import_refuses_folder_holding_a_dataset(
    tmp_path: Path, rng, capsys, road_dataset, road_manifest
) -> None:
    traj, eps = road_dataset(rng)
    write_dataset(tmp_path / "ds", traj, eps, road_manifest)
    before = {p.name: p.read_bytes() for p in (tmp_path / "ds").iterdir()}
    long_table(road_dataset, rng).to_csv(tmp_path / "demos.csv", index=False)
    export_fcd(tmp_path / "ds", tmp_path / "run.xml", episode_id="run0")
    for argv in (
        ["import", "table", str(tmp_path / "demos.csv")],
        ["import", "fcd", str(tmp_path / "run.xml"), "--demonstrators", "ego"],
    ):
        assert main([*argv, "--out", str(tmp_path / "ds")]) == 2
        assert "already holds a dataset" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in (tmp_path / "ds").iterdir()} == before


@pytest.mark.parametrize(
    "content,demonstrators,message",
    [
        ("<fcd-export><timestep time='0'><vehicle id='a'", "a", "not well-formed XML"),
        ("<routes><vType id='x'/></routes>", "a", r"no <timestep> elements"),
        (
            "<fcd-export><timestep time='0'><vehicle id='a' x='1' y='2' angle='90' "
            "speed='3' lane='road_0'/></timestep></fcd-export>",
            "^b",
            "no vehicle id matches --demonstrators '\\^b' \\(ids in the file: a\\)",
        ),
        (
            "<fcd-export><timestep time='0'><vehicle id='a' x='1' y='2' angle='90' "
            "speed='fast' lane='road_0'/></timestep></fcd-export>",
            "a",
            "vehicle 'a' at t=0.0 has malformed speed='fast'",
        ),
        (
            "<fcd-export><timestep time='0'><vehicle id='a' x='1' y='2' angle='90' "
            "speed='3'/></timestep></fcd-export>",
            "a",
            "has no 'lane' attribute",
        ),
        (
            "<fcd-export><timestep time='0'><vehicle id='a' x='1' y='2' angle='90' "
            "speed='3' lane='road_0'/></timestep></fcd-export>",
            "(",
            "bad --demonstrators",
        ),
    ],
)
def test_import_fcd_bad_input(
    tmp_path: Path, capsys, content: str, demonstrators: str, message: str
) -> None:
    path = tmp_path / "in.xml"
    path.write_text(content)
    assert (
        main(
            [
                "import",
                "fcd",
                str(path),
                "--demonstrators",
                demonstrators,
                "--out",
                str(tmp_path / "ds"),
            ]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert re.search(message, err), err
    assert err.count("\n") == 1
    assert not (tmp_path / "ds").exists()


def test_label_from_vtype_needs_types(tmp_path: Path, capsys) -> None:
    path = tmp_path / "in.xml"
    path.write_text(
        "<fcd-export><timestep time='0'><vehicle id='a' x='1' y='2' "
        "angle='90' speed='3' lane='road_0'/></timestep></fcd-export>"
    )
    assert (
        main(
            [
                "import",
                "fcd",
                str(path),
                "--demonstrators",
                "a",
                "--label-from",
                "vtype",
                "--out",
                str(tmp_path / "ds"),
            ]
        )
        == 2
    )
    assert "has no 'type' attribute" in capsys.readouterr().err
    assert (
        main(
            [
                "import",
                "fcd",
                str(path),
                "--demonstrators",
                "a",
                "--out",
                str(tmp_path / "ds"),
            ]
        )
        == 0
    )
    ds = read_dataset(tmp_path / "ds")
    assert ds.episodes.loc[0, "style"] is None or pd.isna(ds.episodes.loc[0, "style"])
    # the centre of a car of SUMO's default size, half a car behind its bumper
    assert ds.trajectories.loc[0, "x"] == pytest.approx(1 - VEHICLE_LENGTH_M / 2)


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


def run_sumo(build_net, folder: Path) -> tuple[Path, Path, Path]:
    """Run the real sumo binary on a 3-lane road; returns (fcd, routes, net)."""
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


@pytest.mark.sumo
def test_import_real_sumo_fcd_with_vtype_labels(
    tmp_path: Path, capsys, build_net
) -> None:
    fcd_path, routes, net = run_sumo(build_net, tmp_path)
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
    # SUMO's default type, not in the routes file: the importer's default size
    assert tuple(sizes.loc["car1"]) == (VEHICLE_LENGTH_M, VEHICLE_WIDTH_M)

    # road frame: lane k centred at (k + 0.5) * lane width, x = front - length / 2
    np.testing.assert_allclose(traj["y"], lane_centre_y(traj["lane"]), atol=1e-2)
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
