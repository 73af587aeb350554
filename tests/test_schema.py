"""The dataset schema: coercion to the canonical dtypes, one-line validation errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from bcirl.driving.dataset import write_dataset
from bcirl.driving.schema import validate_tables


def _bad(traj: pd.DataFrame, eps: pd.DataFrame, change: str):
    traj, eps = traj.copy(), eps.copy()
    if change == "missing":
        traj = traj.drop(columns=["speed", "lane"])
    elif change == "dtype":
        traj["x"] = traj["x"].astype(object)
        traj.loc[3, "x"] = "far"
    elif change == "nan":
        traj.loc[2, "y"] = np.nan
    elif change == "lane_float":
        traj["lane"] = traj["lane"].astype(float)
        traj.loc[1, "lane"] = 1.5
    elif change == "duplicate":
        traj = pd.concat([traj, traj.iloc[[4]]], ignore_index=True)
    elif change == "two_egos":
        traj.loc[traj.index[1], "is_ego"] = True
    elif change == "no_ego":
        traj.loc[traj.index[0], "is_ego"] = False
    elif change == "orphan":
        eps = eps.iloc[1:]
    elif change == "no_rows":
        traj = traj[traj["episode_id"] != "ep001"]
    elif change == "status":
        eps.loc[0, "status"] = "done"
    elif change == "failed_no_reason":
        eps.loc[0, "status"] = "failed"
    elif change == "seed":
        eps["seed"] = eps["seed"].astype(object)
        eps.loc[1, "seed"] = "abc"
    return traj, eps


@pytest.mark.parametrize(
    "change,message",
    [
        ("missing", r"missing column\(s\) 'lane', 'speed'"),
        ("dtype", r"column 'x' must be numeric \(row 3: str 'far'\)"),
        ("nan", r"column 'y' has 1 missing value"),
        ("lane_float", r"column 'lane' must hold integers"),
        ("duplicate", r"1 duplicate \(episode_id, t, vehicle_id\)"),
        ("two_egos", r"has 2 ego rows"),
        ("no_ego", r"has 0 ego rows"),
        ("orphan", r"episode 'ep000' is not listed in episodes"),
        ("no_rows", r"ok episode 'ep001' has no trajectory rows"),
        ("status", r"'status' must be one of ok, failed"),
        ("failed_no_reason", r"failed episode 'ep000' has no failure_reason"),
        ("seed", r"column 'seed' must be numeric"),
    ],
)
def test_validation_names_the_problem(
    tmp_path: Path, rng, change: str, message: str, dataset_tables, dataset_manifest
) -> None:
    traj, eps = _bad(*dataset_tables(rng), change)
    with pytest.raises(ValueError, match=message) as info:
        validate_tables(traj, eps)
    assert "\n" not in str(info.value)
    with pytest.raises(ValueError, match=message):
        write_dataset(tmp_path / "ds", traj, eps, dataset_manifest)
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_infinite_position_rejected(rng, dataset_tables) -> None:
    traj, eps = dataset_tables(rng)
    traj.loc[5, "x"] = np.inf
    with pytest.raises(ValueError, match=r"column 'x' has 1 NaN/infinite"):
        validate_tables(traj, eps)


def test_casts_castable_columns(
    tmp_path: Path, rng, dataset_tables, dataset_manifest
) -> None:
    traj, eps = dataset_tables(rng)
    traj["lane"] = traj["lane"].astype(float)  # 2.0 -> 2
    traj["is_ego"] = traj["is_ego"].map({True: "true", False: "false"})
    traj["t"] = traj["t"].astype(str)
    ds = write_dataset(tmp_path / "ds", traj, eps, dataset_manifest)
    assert ds.trajectories["lane"].dtype == np.int64
    assert ds.trajectories["is_ego"].sum() == 3 * 4
