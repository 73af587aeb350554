"""The dataset folder: schema validation, atomic writes, EpisodeStore resume."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bcirl.driving.dataset import (
    EPISODE_COLUMNS,
    SCHEMA_VERSION,
    TRAJECTORY_COLUMNS,
    EpisodeStore,
    make_manifest,
    read_dataset,
    validate_tables,
    write_dataset,
)


def make_tables(
    rng: np.random.Generator, n_episodes: int = 3, n_steps: int = 4, n_traffic: int = 2
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Small valid tables: one ego and ``n_traffic`` cars per step."""
    rows = []
    episodes = []
    for e in range(n_episodes):
        episode_id = f"ep{e:03d}"
        for k in range(n_steps):
            t = 0.1 * k
            for v in range(n_traffic + 1):
                rows.append(
                    {
                        "episode_id": episode_id,
                        "t": t,
                        "vehicle_id": "ego" if v == 0 else f"car{v}",
                        "is_ego": v == 0,
                        "x": float(rng.uniform(0, 500)),
                        "y": float(rng.uniform(-16, 0)),
                        "lane": int(rng.integers(0, 5)),
                        "speed": float(rng.uniform(10, 30)),
                        "heading": float(rng.normal(0, 0.05)),
                        "length": 5.0,
                        "width": 1.8,
                    }
                )
        episodes.append(
            {
                "episode_id": episode_id,
                "style": ["aggressive", "evasive"][e % 2],
                "controller": "rule",
                "simulator": "sumo",
                "seed": 100 + e,
                "status": "ok",
                "failure_reason": None,
                "n_steps": n_steps,
                "n_collisions": 0,
            }
        )
    return pd.DataFrame(rows), pd.DataFrame(episodes)


MANIFEST = {"scenario": {"n_lanes": 5, "length_m": 500.0}, "generator": {"seed": 1}}


def test_write_read_roundtrip_dtypes_and_order(tmp_path: Path, rng) -> None:
    traj, eps = make_tables(rng)
    shuffled = traj.sample(frac=1.0, random_state=0)
    written = write_dataset(tmp_path / "ds", shuffled, eps.iloc[::-1], MANIFEST)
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
    assert back.manifest["n_ok"] == 3 and back.manifest["scenario"]["n_lanes"] == 5
    assert "toolkit_version" in back.manifest
    assert sorted(p.name for p in (tmp_path / "ds").iterdir()) == [
        "episodes.parquet",
        "manifest.json",
        "trajectories.parquet",
    ]
    assert [p.name for p in tmp_path.iterdir()] == ["ds"]  # no temp leftovers


def test_write_refuses_existing_dataset(tmp_path: Path, rng) -> None:
    traj, eps = make_tables(rng)
    write_dataset(tmp_path / "ds", traj, eps, MANIFEST)
    before = (tmp_path / "ds" / "trajectories.parquet").read_bytes()
    traj2, eps2 = make_tables(np.random.default_rng(5))
    with pytest.raises(ValueError, match="already holds a dataset"):
        write_dataset(tmp_path / "ds", traj2, eps2, MANIFEST)
    assert (tmp_path / "ds" / "trajectories.parquet").read_bytes() == before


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
    tmp_path: Path, rng, change: str, message: str
) -> None:
    traj, eps = _bad(*make_tables(rng), change)
    with pytest.raises(ValueError, match=message) as info:
        validate_tables(traj, eps)
    assert "\n" not in str(info.value)
    with pytest.raises(ValueError, match=message):
        write_dataset(tmp_path / "ds", traj, eps, MANIFEST)
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_infinite_position_rejected(rng) -> None:
    traj, eps = make_tables(rng)
    traj.loc[5, "x"] = np.inf
    with pytest.raises(ValueError, match=r"column 'x' has 1 NaN/infinite"):
        validate_tables(traj, eps)


def test_casts_castable_columns(tmp_path: Path, rng) -> None:
    traj, eps = make_tables(rng)
    traj["lane"] = traj["lane"].astype(float)  # 2.0 -> 2
    traj["is_ego"] = traj["is_ego"].map({True: "true", False: "false"})
    traj["t"] = traj["t"].astype(str)
    ds = write_dataset(tmp_path / "ds", traj, eps, MANIFEST)
    assert ds.trajectories["lane"].dtype == np.int64
    assert ds.trajectories["is_ego"].sum() == 3 * 4


def test_failed_episode_without_rows(tmp_path: Path, rng) -> None:
    traj, eps = make_tables(rng)
    traj = traj[traj["episode_id"] != "ep002"]
    eps.loc[2, ["status", "failure_reason"]] = ["failed", "SUMO error: boom"]
    ds = write_dataset(tmp_path / "ds", traj, eps, MANIFEST)
    back = read_dataset(ds.path)
    failed = back.episodes.set_index("episode_id").loc["ep002"]
    assert (
        failed["status"] == "failed" and failed["failure_reason"] == "SUMO error: boom"
    )
    assert list(back.ok_episodes()["episode_id"]) == ["ep000", "ep001"]
    assert back.manifest["n_failed"] == 1


def test_read_rejects_other_schema_version_and_missing_files(
    tmp_path: Path, rng
) -> None:
    traj, eps = make_tables(rng)
    write_dataset(tmp_path / "ds", traj, eps, MANIFEST)
    manifest_path = tmp_path / "ds" / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    manifest["schema_version"] = "999"
    manifest_path.write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match="schema version '999'"):
        read_dataset(tmp_path / "ds")
    with pytest.raises(ValueError, match="does not exist"):
        read_dataset(tmp_path / "nowhere")
    (tmp_path / "half").mkdir()
    with pytest.raises(ValueError, match="no manifest.json"):
        read_dataset(tmp_path / "half")


def _split(traj: pd.DataFrame, eps: pd.DataFrame):
    for _, row in eps.iterrows():
        part = traj[traj["episode_id"] == row["episode_id"]].drop(columns="episode_id")
        yield row.to_dict(), part


def test_episode_store_resume_and_finalize(tmp_path: Path, rng) -> None:
    traj, eps = make_tables(rng, n_episodes=4)
    manifest = make_manifest(**MANIFEST)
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


def test_episode_store_resumes_after_interrupted_finalize(tmp_path: Path, rng) -> None:
    traj, eps = make_tables(rng, n_episodes=2)
    store = EpisodeStore(tmp_path / "ds", MANIFEST)
    store.open()
    for episode, part in _split(traj, eps):
        store.write_episode(episode, part)
    # killed inside finalize(): trajectories written, no manifest.json yet
    (tmp_path / "ds" / "trajectories.parquet").write_bytes(b"partial")
    with pytest.raises(ValueError, match="no manifest.json"):
        read_dataset(tmp_path / "ds")
    again = EpisodeStore(tmp_path / "ds", MANIFEST)
    assert again.open() == {"ep000", "ep001"}
    ds = again.finalize()
    assert read_dataset(tmp_path / "ds").episode_ids == ds.episode_ids
    assert len(ds.trajectories) == len(traj)


def test_episode_store_is_order_independent(tmp_path: Path, rng) -> None:
    traj, eps = make_tables(rng, n_episodes=3)
    outputs = []
    for name, order in (("a", [0, 1, 2]), ("b", [2, 0, 1])):
        store = EpisodeStore(tmp_path / name, MANIFEST)
        store.open()
        parts = list(_split(traj, eps))
        for i in order:
            store.write_episode(*parts[i])
        store.finalize()
        outputs.append((tmp_path / name / "trajectories.parquet").read_bytes())
        outputs.append((tmp_path / name / "episodes.parquet").read_bytes())
    assert outputs[0] == outputs[2] and outputs[1] == outputs[3]


def test_episode_store_failed_episode_and_bad_input(tmp_path: Path, rng) -> None:
    traj, eps = make_tables(rng, n_episodes=1)
    store = EpisodeStore(tmp_path / "ds", MANIFEST)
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


def test_episode_store_refuses_unrelated_folder(tmp_path: Path) -> None:
    (tmp_path / "ds").mkdir()
    (tmp_path / "ds" / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="not empty"):
        EpisodeStore(tmp_path / "ds", MANIFEST).open()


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
def test_roundtrip_property(tmp_path_factory, tables) -> None:
    traj, eps = tables
    out = tmp_path_factory.mktemp("prop") / "ds"
    write_dataset(out, traj, eps, MANIFEST)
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
