"""The dataset folder: the Dataset container, write/read round trips, bad folders."""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bcirl.driving.dataset import Dataset, read_dataset, write_dataset
from bcirl.driving.road import N_LANES
from bcirl.driving.schema import (
    EPISODE_COLUMNS,
    SCHEMA_VERSION,
    TRAJECTORY_COLUMNS,
    coerce_tables,
)


def test_write_read_roundtrip_dtypes_and_order(
    tmp_path: Path, rng, dataset_tables, dataset_manifest
) -> None:
    traj, eps = dataset_tables(rng)
    shuffled = traj.sample(frac=1.0, random_state=0)
    written = write_dataset(tmp_path / "ds", shuffled, eps.iloc[::-1], dataset_manifest)
    back = read_dataset(tmp_path / "ds")
    assert list(back.trajectories.columns) == list(TRAJECTORY_COLUMNS)
    assert list(back.episodes.columns) == list(EPISODE_COLUMNS)
    for name, dtype in TRAJECTORY_COLUMNS.items():
        assert back.trajectories[name].dtype == pd.api.types.pandas_dtype(dtype), name
    assert back.episodes["seed"].dtype == pd.Int64Dtype()
    key = ["episode_id", "t", "vehicle_id"]
    expected = traj.sort_values(key).reset_index(drop=True)
    pd.testing.assert_frame_equal(back.trajectories, expected, check_dtype=False)
    pd.testing.assert_frame_equal(back.trajectories, written.trajectories)
    assert back.episode_ids == ("ep000", "ep001", "ep002")
    assert back.manifest["schema_version"] == SCHEMA_VERSION
    assert (
        back.manifest["n_ok"] == 3 and back.manifest["scenario"]["n_lanes"] == N_LANES
    )
    assert "toolkit_version" in back.manifest
    assert sorted(p.name for p in (tmp_path / "ds").iterdir()) == [
        "episodes.parquet",
        "manifest.json",
        "trajectories.parquet",
    ]
    assert [p.name for p in tmp_path.iterdir()] == ["ds"]  # no temp leftovers


def test_write_refuses_existing_dataset(
    tmp_path: Path, rng, dataset_tables, dataset_manifest
) -> None:
    traj, eps = dataset_tables(rng)
    write_dataset(tmp_path / "ds", traj, eps, dataset_manifest)
    before = (tmp_path / "ds" / "trajectories.parquet").read_bytes()
    traj2, eps2 = dataset_tables(np.random.default_rng(5))
    with pytest.raises(ValueError, match="already holds a dataset"):
        write_dataset(tmp_path / "ds", traj2, eps2, dataset_manifest)
    assert (tmp_path / "ds" / "trajectories.parquet").read_bytes() == before


def test_written_files_and_folder_follow_the_umask(
    tmp_path: Path, rng, dataset_tables, dataset_manifest
) -> None:
    traj, eps = dataset_tables(rng)
    old = os.umask(0o027)
    try:
        write_dataset(tmp_path / "ds", traj, eps, dataset_manifest)
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "ds").stat().st_mode) == 0o750
    for path in (tmp_path / "ds").iterdir():
        assert stat.S_IMODE(path.stat().st_mode) == 0o640, path.name


def test_write_into_an_empty_folder_and_refuse_a_file(
    tmp_path: Path, rng, dataset_tables, dataset_manifest
) -> None:
    traj, eps = dataset_tables(rng)
    (tmp_path / "empty").mkdir()
    ds = write_dataset(tmp_path / "empty", traj, eps, dataset_manifest)
    assert read_dataset(ds.path).episode_ids == ("ep000", "ep001", "ep002")
    (tmp_path / "file").write_text("mine")
    with pytest.raises(ValueError, match="is not a folder"):
        write_dataset(tmp_path / "file", traj, eps, dataset_manifest)
    assert (tmp_path / "file").read_text() == "mine"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty", "file"]


def test_dataset_checks_its_tables(rng, dataset_tables) -> None:
    traj, eps = coerce_tables(*dataset_tables(rng))
    eps.loc[1, "status"] = "failed"  # the container does not validate values
    ds = Dataset(path=None, trajectories=traj, episodes=eps, manifest={})
    assert ds.episode_ids == ("ep000", "ep001", "ep002")
    assert list(ds.ok_episodes()["episode_id"]) == ["ep000", "ep002"]
    with pytest.raises(ValueError, match="trajectories must have the columns"):
        Dataset(None, traj[traj.columns[::-1]], eps, {})
    with pytest.raises(ValueError, match="episodes must have the columns"):
        Dataset(None, traj, eps.drop(columns="seed"), {})
    with pytest.raises(ValueError, match="must be a pandas DataFrame"):
        Dataset(None, traj, eps.to_dict(), {})
    with pytest.raises(ValueError, match="manifest must be a dict"):
        Dataset(None, traj, eps, [])


def test_failed_episode_without_rows(
    tmp_path: Path, rng, dataset_tables, dataset_manifest
) -> None:
    traj, eps = dataset_tables(rng)
    traj = traj[traj["episode_id"] != "ep002"]
    eps.loc[2, ["status", "failure_reason"]] = ["failed", "SUMO error: boom"]
    ds = write_dataset(tmp_path / "ds", traj, eps, dataset_manifest)
    back = read_dataset(ds.path)
    failed = back.episodes.set_index("episode_id").loc["ep002"]
    assert (
        failed["status"] == "failed" and failed["failure_reason"] == "SUMO error: boom"
    )
    assert list(back.ok_episodes()["episode_id"]) == ["ep000", "ep001"]
    assert back.manifest["n_failed"] == 1


def test_seeds_above_two_to_the_53_come_back_exactly(
    tmp_path: Path, rng, dataset_tables, dataset_manifest
) -> None:
    """Seeds go through no float64 (the property test below found 2**53 + 1
    coming back as 2**53)."""
    traj, eps = dataset_tables(rng)
    seeds = [2**53 + 1, None, 2**62 - 1]
    eps["seed"] = pd.Series(seeds, dtype=object)
    back = read_dataset(
        write_dataset(tmp_path / "ds", traj, eps, dataset_manifest).path
    )
    got = back.episodes["seed"].tolist()
    assert got[0] == 2**53 + 1 and pd.isna(got[1]) and got[2] == 2**62 - 1


def test_read_rejects_other_schema_version_and_missing_files(
    tmp_path: Path, rng, dataset_tables, dataset_manifest
) -> None:
    traj, eps = dataset_tables(rng)
    write_dataset(tmp_path / "ds", traj, eps, dataset_manifest)
    manifest_path = tmp_path / "ds" / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    manifest["schema_version"] = "999"
    manifest_path.write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match="schema version '999'"):
        read_dataset(tmp_path / "ds")
    with pytest.raises(ValueError, match="does not exist"):
        read_dataset(tmp_path / "nowhere")
    (tmp_path / "a-file").write_text("")
    with pytest.raises(ValueError, match="'.*a-file' is not a folder"):
        read_dataset(tmp_path / "a-file")
    (tmp_path / "half").mkdir()
    with pytest.raises(ValueError, match="no manifest.json"):
        read_dataset(tmp_path / "half")


_ids = st.text(alphabet="abcXYZ019_-./: ", min_size=1, max_size=6)
_floats = st.floats(allow_nan=False, allow_infinity=False, width=64)


@st.composite
def _tables(draw) -> tuple[pd.DataFrame, pd.DataFrame]:
    episode_ids = draw(st.lists(_ids, min_size=1, max_size=3, unique=True))
    rows, episodes = [], []
    for episode_id in episode_ids:
        failed = draw(st.booleans())
        vehicles = draw(st.lists(_ids, min_size=1, max_size=3, unique=True))
        times = (
            []
            if failed
            else draw(st.lists(_floats, min_size=1, max_size=3, unique=True))
        )
        for t in times:
            for k, vehicle_id in enumerate(vehicles):
                rows.append(
                    {
                        "episode_id": episode_id,
                        "t": t,
                        "vehicle_id": vehicle_id,
                        "is_ego": k == 0,
                        "x": draw(_floats),
                        "y": draw(_floats),
                        "lane": draw(st.integers(0, 2**40)),
                        "speed": draw(_floats),
                        "heading": draw(_floats),
                        "length": draw(st.floats(1e-3, 1e3)),
                        "width": draw(st.floats(1e-3, 1e3)),
                    }
                )
        episodes.append(
            {
                "episode_id": episode_id,
                "style": draw(st.none() | st.sampled_from(["aggressive", "évasif"])),
                "controller": draw(st.none() | st.just("potential")),
                "simulator": "sumo",
                "seed": draw(st.none() | st.integers(0, 2**62)),
                "status": "failed" if failed else "ok",
                "failure_reason": "boom" if failed else None,
                "n_steps": len(times),
                "n_collisions": draw(st.integers(0, 5)),
            }
        )
    columns = list(TRAJECTORY_COLUMNS)
    return pd.DataFrame(rows, columns=columns), pd.DataFrame(episodes)


@settings(
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(tables=_tables())
def test_roundtrip_property(tmp_path_factory, tables, dataset_manifest) -> None:
    traj, eps = tables
    out = tmp_path_factory.mktemp("prop") / "ds"
    write_dataset(out, traj, eps, dataset_manifest)
    back = read_dataset(out)
    key = ["episode_id", "t", "vehicle_id"]
    expected = traj.sort_values(key, kind="mergesort").reset_index(drop=True)
    pd.testing.assert_frame_equal(
        back.trajectories, expected, check_dtype=False, check_index_type=False
    )
    got_eps = back.episodes.set_index("episode_id")
    for row in eps.to_dict("records"):
        got = got_eps.loc[row["episode_id"]]
        for name in ("style", "controller", "seed", "failure_reason"):
            want = row[name]
            assert pd.isna(got[name]) if pd.isna(want) else got[name] == want
        assert got["status"] == row["status"] and got["n_steps"] == row["n_steps"]
