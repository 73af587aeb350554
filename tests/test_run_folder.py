"""analysis.run_folder: the run folder round trip, refusals, the dataset path."""

from __future__ import annotations

import json
import os
from dataclasses import replace

import numpy as np
import pytest

from analysis.config import FitConfig
from analysis.pipeline import fit_gridded
from analysis.road_figure import RoadFigure, RoadPanel
from analysis.run_folder import (
    RUN_SCHEMA_VERSION,
    dataset_reference,
    fit_record,
    load_run,
    next_free_run,
    next_run_dir,
    save_run,
    write_run,
)
from analysis.trajectory_figure import EgoTracks


def test_save_load_round_trip(tmp_path, toy) -> None:
    out = fit_gridded(toy, "nonparametric", seed=1, max_iter=12)
    run_dir = tmp_path / "run"
    save_run(run_dir, out, {"dataset": None, "gridding": {}, "seed": 1})
    assert sorted(p.name for p in run_dir.iterdir()) == [
        "config.json",
        "fit.json",
        "fit.npz",
    ]
    assert [p.name for p in tmp_path.iterdir()] == ["run"]  # no temp folder left
    run = load_run(run_dir)
    assert run.config["run_schema_version"] == RUN_SCHEMA_VERSION
    assert run.config["seed"] == 1
    assert run.road is None
    got = run.outcome
    assert got.episode_ids == toy.episode_ids and got.styles == toy.styles
    assert got.feature_names == toy.feature_names
    for res_a, res_b in ((out.model, got.model), (out.baseline, got.baseline)):
        np.testing.assert_array_equal(res_a.reward_weights, res_b.reward_weights)
        np.testing.assert_array_equal(res_a.responsibilities, res_b.responsibilities)
        np.testing.assert_array_equal(res_a.labels, res_b.labels)
        np.testing.assert_array_equal(res_a.demo_loglik, res_b.demo_loglik)
        np.testing.assert_array_equal(res_a.history.seconds, res_b.history.seconds)
        assert res_a.history.cluster_sizes == res_b.history.cluster_sizes
    fit = json.loads((run_dir / "fit.json").read_text())
    cl0 = fit["model"]["clusters"][0]
    assert set(cl0["reward_weights"]) == set(toy.feature_names)
    assert cl0["reward_weights"]["steer_left"] == pytest.approx(
        out.model.reward_weights[0, 0]
    )
    assert len(fit["model"]["history"]) == out.model.history.n_iterations


def test_the_road_figure_round_trips(tmp_path, toy) -> None:
    out = fit_gridded(toy, "maxent", max_iter=3)
    traffic = np.zeros((4, 3, 8), dtype=bool)
    traffic[0, 1, 5] = True
    road = RoadFigure(
        3,
        8,
        (
            RoadPanel("a demo", np.array([[1, 0], [1, 1], [2, 2]]), traffic),
            RoadPanel("no traffic", np.array([[0, 0], [0, 1]]), None),
        ),
    )
    run = load_run(save_run(tmp_path / "run", out, {}, road))
    assert (run.road.n_lanes, run.road.n_cells) == (3, 8)
    assert [p.title for p in run.road.panels] == ["a demo", "no traffic"]
    np.testing.assert_array_equal(run.road.panels[0].cells, road.panels[0].cells)
    np.testing.assert_array_equal(run.road.panels[0].traffic, traffic)
    assert run.road.panels[0].traffic.dtype == bool
    assert run.road.panels[1].traffic is None


def test_the_trajectories_round_trip_and_are_checked(tmp_path, toy) -> None:
    out = fit_gridded(toy, "maxent", max_iter=3)
    n = out.n_demos
    tracks = EgoTracks(
        demo=np.repeat(np.arange(n), 2),
        x=np.tile(np.array([0.0, 50.0], dtype=np.float32), n),
        y=np.full(2 * n, 4.8, dtype=np.float32),
        speed=np.linspace(10, 30, 2 * n).astype(np.float32),
        n_lanes=4,
        lane_width_m=3.5,
    )
    run = load_run(save_run(tmp_path / "run", out, {}, tracks=tracks))
    assert (run.tracks.n_lanes, run.tracks.lane_width_m) == (4, 3.5)
    for name in ("demo", "x", "y", "speed"):
        np.testing.assert_array_equal(getattr(run.tracks, name), getattr(tracks, name))
    assert run.tracks.x.dtype == np.float32  # small run folders
    assert load_run(save_run(tmp_path / "none", out, {})).tracks is None
    bad = EgoTracks(tracks.demo + 1, tracks.x, tracks.y, tracks.speed, 4, 3.5)
    save_run(tmp_path / "bad", out, {}, tracks=bad)
    with pytest.raises(ValueError, match="trajectories disagree"):
        load_run(tmp_path / "bad")


def test_save_refuses_to_overwrite(tmp_path, toy) -> None:
    out = fit_gridded(toy, "maxent", max_iter=5)
    save_run(tmp_path / "run", out, {})
    before = (tmp_path / "run" / "fit.json").read_text()
    with pytest.raises(ValueError, match="already exists"):
        save_run(tmp_path / "run", out, {"other": 1})
    assert (tmp_path / "run" / "fit.json").read_text() == before
    with pytest.raises(ValueError, match="JSON"):
        save_run(tmp_path / "run2", out, {"bad": object()})
    assert not (tmp_path / "run2").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]
    # writing into an existing folder never replaces a run file either
    with pytest.raises(FileExistsError):
        write_run(tmp_path / "run", out, {})
    assert (tmp_path / "run" / "fit.json").read_text() == before


def test_the_files_respect_the_umask(tmp_path, toy) -> None:
    out = fit_gridded(toy, "maxent", max_iter=2)
    old = os.umask(0o027)
    try:
        run_dir = save_run(tmp_path / "run", out, {})
    finally:
        os.umask(old)
    assert run_dir.stat().st_mode & 0o777 == 0o750
    assert (run_dir / "fit.npz").stat().st_mode & 0o777 == 0o640


def test_load_rejects_missing_corrupt_and_other_versions(tmp_path, toy) -> None:
    with pytest.raises(ValueError, match="does not exist"):
        load_run(tmp_path / "nothing")
    (tmp_path / "a-file").write_text("")
    with pytest.raises(ValueError, match="a-file is not a folder"):
        load_run(tmp_path / "a-file")
    out = fit_gridded(toy, "maxent", max_iter=5)
    run_dir = save_run(tmp_path / "run", out, {})
    fit_path = run_dir / "fit.json"
    fit = json.loads(fit_path.read_text())
    fit["schema_version"] = "0"
    fit_path.write_text(json.dumps(fit))
    with pytest.raises(ValueError, match="schema version '0'"):
        load_run(run_dir)
    fit_path.write_text("{not json")
    with pytest.raises(ValueError, match="unreadable JSON"):
        load_run(run_dir)
    run2 = save_run(tmp_path / "run2", out, {})
    (run2 / "fit.npz").write_bytes(b"garbage")
    with pytest.raises(ValueError, match="run2: fit.npz is corrupt or truncated"):
        load_run(run2)
    whole = (run_dir / "fit.npz").read_bytes()
    (run2 / "fit.npz").write_bytes(whole[: len(whole) // 2])  # a cut-off zip
    with pytest.raises(ValueError, match=r"run2: fit.npz is corrupt or truncated"):
        load_run(run2)
    run3 = save_run(tmp_path / "run3", out, {})
    (run3 / "config.json").unlink()
    with pytest.raises(ValueError, match="missing config.json"):
        load_run(run3)


def test_dataset_reference_is_relative_to_the_run(tmp_path) -> None:
    data = tmp_path / "data" / "sumo"
    assert dataset_reference(data, tmp_path / "runs" / "r1") == "../../data/sumo"
    assert dataset_reference(tmp_path / "r" / "dataset", tmp_path / "r") == "dataset"
    assert dataset_reference(None, tmp_path) is None
    # it stays right when both move together
    rel = dataset_reference(data, tmp_path / "runs" / "r1")
    moved = tmp_path / "elsewhere" / "runs" / "r1"
    assert (moved / rel).resolve() == (tmp_path / "elsewhere" / "data" / "sumo")


def test_next_run_dir_is_beside_the_dataset_and_one_past_every_run(
    tmp_path, monkeypatch
) -> None:
    data = tmp_path / "data"
    runs = tmp_path / "data-runs"
    assert next_run_dir(data) == runs / "run-001"  # neither needs to exist yet
    assert next_run_dir(str(data) + os.sep) == runs / "run-001"
    runs.mkdir()
    (runs / "run-001").mkdir()
    (runs / "run-004").mkdir()  # a gap is never filled: runs sort by time
    (runs / "notes.txt").write_text("not a run")
    assert next_run_dir(data) == runs / "run-005"
    # a run still being written (its lock or temporary) is taken too
    (runs / ".run-005.lock").write_text("123\n")
    (runs / ".run-006.host-1.abc.tmp").mkdir()
    assert next_run_dir(data) == runs / "run-007"
    # relative paths become absolute; links are not followed
    monkeypatch.chdir(tmp_path)
    assert next_run_dir("data") == runs / "run-007"
    with pytest.raises(ValueError, match="--out"):
        next_run_dir(os.sep)


def test_next_free_run_in_any_folder(tmp_path) -> None:
    assert next_free_run(tmp_path / "none") == tmp_path / "none" / "run-001"
    (tmp_path / "run-002").mkdir()
    (tmp_path / ".run-007.lock").write_text("1\n")
    assert next_free_run(tmp_path) == tmp_path / "run-008"
    assert next_run_dir(tmp_path / "x") == next_free_run(tmp_path / "x-runs")


def test_every_run_records_provenance(tmp_path, toy) -> None:
    out = fit_gridded(toy, "maxent", seed=1, max_iter=3)
    run = load_run(save_run(tmp_path / "run", out, {"dataset": None, "seed": 1}))
    block = run.config["provenance"]
    assert {"toolkit", "python", "versions", "git_commit", "argv", "date"} <= set(block)
    # a block given by the caller (the pipeline's, with the dataset hash) is kept
    given = {"dataset": None, "provenance": {"dataset_sha256": "ab"}}
    run = load_run(save_run(tmp_path / "other", out, given))
    assert run.config["provenance"] == {"dataset_sha256": "ab"}


def test_fit_record_reads_new_and_older_records(tmp_path) -> None:
    fit = FitConfig(method="parametric", k=2, max_iter=4, seed=9)
    fields = {
        "method": "parametric",
        "k": 2,
        "alpha": 3.0,
        "learning_rate": FitConfig().learning_rate,
        "prior_scale": FitConfig().prior_scale,
        "max_iter": 4,
        "mdp": FitConfig().mdp,
        "features": None,
        "split_merge": False,
        "search": True,
        "seed": 9,
        "heldout_folds": 5,
    }
    new = {
        "dataset": "../data",
        "fit_config": fields,
        "seed": 0,  # the top level is not read where fit_config is
        "provenance": {"dataset_sha256": "ab"},
    }
    record = fit_record(new, tmp_path / "runs" / "r")
    assert record.fit == fit and record.dataset_sha256 == "ab"
    assert record.dataset == (tmp_path / "runs" / "data").resolve()
    # bcirl fit's runs before fit_config: the fields at the top level, no hash
    older = fit_record({"dataset": None, "command": "fit", **fields}, tmp_path)
    assert older.fit == fit and older.dataset is None
    assert older.dataset_sha256 is None
    with pytest.raises(ValueError, match="records no 'heldout_folds'"):
        fit_record({k: v for k, v in fields.items() if k != "heldout_folds"}, tmp_path)
    # the kinematic resolution came later: a record without it had the default
    finer = {**fields, "cell_length_m": 2.5, "dt_s": 0.5}
    assert fit_record({"fit_config": finer}, tmp_path).fit == replace(
        fit, cell_length_m=2.5, dt_s=0.5
    )
    with pytest.raises(ValueError, match="unknown fit setting 'beta'"):
        fit_record({"fit_config": {**fields, "beta": 1}}, tmp_path)
    with pytest.raises(ValueError, match="needs the number of clusters"):
        fit_record({"fit_config": {**fields, "k": None}}, tmp_path)
