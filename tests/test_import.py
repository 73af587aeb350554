"""``bcirl import table`` (CSV and Parquet) and bad input of the importers."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from test_fcd import MANIFEST, road_dataset

from analysis.cli import main
from bcirl.driving.dataset import read_dataset, write_dataset
from bcirl.driving.schema import TRAJECTORY_COLUMNS
from demo_gen.fcd import export_fcd
from demo_gen.importers import import_table


def long_table(rng: np.random.Generator) -> pd.DataFrame:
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


def test_import_table_csv(tmp_path: Path, rng, capsys) -> None:
    table = long_table(rng)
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


def test_import_table_parquet(tmp_path: Path, rng) -> None:
    table = long_table(rng).sample(frac=1.0, random_state=3)  # any row order
    table.to_parquet(tmp_path / "demos.parquet", index=False)
    ds = import_table(tmp_path / "demos.parquet", tmp_path / "ds")
    assert ds.path == tmp_path / "ds"
    _check_imported(tmp_path / "ds", table)


def _bad_csv(tmp_path: Path, rng, change: str) -> Path:
    table = long_table(rng)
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
    tmp_path: Path, rng, capsys, change: str, message: str
) -> None:
    path = _bad_csv(tmp_path, rng, change)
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
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demos.txt"]


def test_import_refuses_folder_holding_a_dataset(tmp_path: Path, rng, capsys) -> None:
    traj, eps = road_dataset(rng)
    write_dataset(tmp_path / "ds", traj, eps, MANIFEST)
    before = {p.name: p.read_bytes() for p in (tmp_path / "ds").iterdir()}
    long_table(rng).to_csv(tmp_path / "demos.csv", index=False)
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
    assert ds.trajectories.loc[0, "x"] == pytest.approx(1 - 2.5)  # centre of a 5 m car
