"""The resumable incremental writer: resume, finalize, order independence."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from bcirl.driving.dataset import make_manifest, read_dataset
from bcirl.driving.episode_store import EpisodeStore


def _split(traj: pd.DataFrame, eps: pd.DataFrame):
    for _, row in eps.iterrows():
        part = traj[traj["episode_id"] == row["episode_id"]].drop(columns="episode_id")
        yield row.to_dict(), part


def test_episode_store_resume_and_finalize(
    tmp_path: Path, rng, dataset_tables, dataset_manifest
) -> None:
    traj, eps = dataset_tables(rng, n_episodes=4)
    manifest = make_manifest(**dataset_manifest)
    out = tmp_path / "ds"
    store = EpisodeStore(out, manifest)
    assert store.open() == set()
    parts = list(_split(traj, eps))
    for episode, part in parts[:2]:
        store.write_episode(episode, part)
    # a killed batch: a new store with an equal manifest resumes
    again = EpisodeStore(out, json.loads(json.dumps(manifest)))
    assert again.open() == {"ep000", "ep001"}
    with pytest.raises(ValueError, match="holds another dataset"):
        EpisodeStore(out, {**manifest, "generator": {"seed": 2}}).open()
    for episode, part in reversed(parts[1:]):  # rewrite ep001: no duplicate
        again.write_episode(episode, part)
    ds = again.finalize()
    assert not (out / ".parts").exists()
    expected = traj.sort_values(["episode_id", "t", "vehicle_id"]).reset_index(
        drop=True
    )
    pd.testing.assert_frame_equal(ds.trajectories, expected, check_dtype=False)
    assert ds.episode_ids == ("ep000", "ep001", "ep002", "ep003")
    first = (out / "trajectories.parquet").read_bytes()
    # idempotent: re-open and finalize returns the same dataset, bytes unchanged
    third = EpisodeStore(out, manifest)
    assert third.open() == set(ds.episode_ids)
    pd.testing.assert_frame_equal(third.finalize().trajectories, ds.trajectories)
    assert (out / "trajectories.parquet").read_bytes() == first
    with pytest.raises(ValueError, match="holds another dataset"):
        EpisodeStore(out, {**manifest, "scenario": {"n_lanes": 4}}).open()


def test_episode_store_resumes_after_interrupted_finalize(
    tmp_path: Path, rng, dataset_tables, dataset_manifest
) -> None:
    traj, eps = dataset_tables(rng, n_episodes=2)
    store = EpisodeStore(tmp_path / "ds", dataset_manifest)
    store.open()
    for episode, part in _split(traj, eps):
        store.write_episode(episode, part)
    # killed inside finalize(): trajectories written, no manifest.json yet
    (tmp_path / "ds" / "trajectories.parquet").write_bytes(b"partial")
    with pytest.raises(ValueError, match="no manifest.json"):
        read_dataset(tmp_path / "ds")
    again = EpisodeStore(tmp_path / "ds", dataset_manifest)
    assert again.open() == {"ep000", "ep001"}
    ds = again.finalize()
    assert read_dataset(tmp_path / "ds").episode_ids == ds.episode_ids
    assert len(ds.trajectories) == len(traj)


def test_episode_store_is_order_independent(
    tmp_path: Path, rng, dataset_tables, dataset_manifest
) -> None:
    traj, eps = dataset_tables(rng, n_episodes=3)
    outputs = []
    for name, order in (("a", [0, 1, 2]), ("b", [2, 0, 1])):
        store = EpisodeStore(tmp_path / name, dataset_manifest)
        store.open()
        parts = list(_split(traj, eps))
        for i in order:
            store.write_episode(*parts[i])
        store.finalize()
        outputs.append((tmp_path / name / "trajectories.parquet").read_bytes())
        outputs.append((tmp_path / name / "episodes.parquet").read_bytes())
    assert outputs[0] == outputs[2] and outputs[1] == outputs[3]


def test_episode_store_failed_episode_and_bad_input(
    tmp_path: Path, rng, dataset_tables, dataset_manifest
) -> None:
    traj, eps = dataset_tables(rng, n_episodes=1)
    store = EpisodeStore(tmp_path / "ds", dataset_manifest)
    with pytest.raises(ValueError, match=r"open\(\) must be called"):
        store.write_episode({}, None)
    store.open()
    ((episode, part),) = _split(traj, eps)
    bad = part.copy()
    bad.loc[bad.index[0], "x"] = np.nan
    with pytest.raises(ValueError, match="column 'x'"):
        store.write_episode(episode, bad)
    assert not list((tmp_path / "ds" / ".parts").glob("ep-*"))
    store.write_episode(episode, part)
    store.write_episode(
        {
            "episode_id": "crash/1",
            "simulator": "sumo",
            "status": "failed",
            "failure_reason": "controller raised ZeroDivisionError",
            "n_steps": 0,
            "n_collisions": 0,
            "style": "evasive",
            "controller": "rule",
            "seed": 7,
        },
        None,
    )
    ds = store.finalize()
    assert ds.episode_ids == ("crash/1", "ep000")
    row = ds.episodes.set_index("episode_id").loc["crash/1"]
    assert row["status"] == "failed" and row["seed"] == 7


def test_episode_store_refuses_unrelated_folder(
    tmp_path: Path, dataset_manifest
) -> None:
    (tmp_path / "ds").mkdir()
    (tmp_path / "ds" / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="not empty"):
        EpisodeStore(tmp_path / "ds", dataset_manifest).open()
