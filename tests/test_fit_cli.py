"""bcirl fit -> bcirl report -> bcirl classify on a tiny scripted driving dataset.

The command modules are analysis.cli.fit, analysis.cli.report and
analysis.cli.classify.
"""

from __future__ import annotations

import json
import os
import shutil

import numpy as np
import pandas as pd
import pytest

from analysis.cli import main
from analysis.config import FitConfig
from bcirl.driving.dataset import make_manifest, write_dataset
from bcirl.estimators import MaxEntIRL

gridding = pytest.importorskip("bcirl.driving.gridding")
scripted = pytest.importorskip("demo_gen.scripted")
from demo_gen.scripted import (  # noqa: E402
    ScriptedConfig,
    episodes_to_tables,
    generate_demonstrations,
)

WORLD = ScriptedConfig(n_cells=12, n_vehicles=3)


def _write_scripted(path, styles: dict[str, int], seed: int):
    """A dataset folder of scripted grid demonstrations (cell-centred ego)."""
    rng = np.random.default_rng(seed)
    episodes = generate_demonstrations(WORLD, styles, rng)
    traj, eps = episodes_to_tables(WORLD, episodes, seed=seed)
    manifest = make_manifest(
        scenario={"world": "scripted-grid", "n_cells": 12},
        generator={"styles": styles, "seed": seed},
    )
    return write_dataset(path, traj, eps, manifest)


def _fit_maxent(dataset, out) -> int:
    """``bcirl fit DATASET --method maxent --seed 0 --out OUT``: the exit status."""
    argv = ["fit", str(dataset), "--method", "maxent", "--seed", "0"]
    return main([*argv, "--out", str(out)])


@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    root = tmp_path_factory.mktemp("fitcli")
    train = _write_scripted(root / "train", {"aggressive": 5, "evasive": 5}, seed=1)
    new = _write_scripted(root / "new", {"aggressive": 2, "evasive": 2}, seed=2)
    return root, train.path, new.path


@pytest.fixture(scope="module")
def fitted_run(datasets):
    root, train, _ = datasets
    run = root / "run"
    rc = main(
        [
            "fit",
            str(train),
            "--method",
            "nonparametric",
            "--seed",
            "0",
            "--max-iter",
            "15",
            "--out",
            str(run),
        ]
    )
    assert rc == 0
    return run


def test_fit_writes_a_run_folder_with_its_config(fitted_run, datasets) -> None:
    _, train, _ = datasets
    assert sorted(p.name for p in fitted_run.iterdir()) == [
        "config.json",
        "fit.json",
        "fit.npz",
    ]
    config = json.loads((fitted_run / "config.json").read_text())
    # the dataset is named relative to the run folder
    assert config["dataset"] == os.path.relpath(train.resolve(), fitted_run.resolve())
    assert (fitted_run / config["dataset"]).resolve() == train.resolve()
    assert config["gridding"] == FitConfig().gridding()  # the defaults
    assert config["method"] == "nonparametric" and config["seed"] == 0
    assert config["estimator_params"]["max_iter"] == 15
    # the baseline is fitted to convergence, not to the model's budget
    assert config["baseline_params"]["max_iter"] == MaxEntIRL().max_iter
    assert 0.0 < config["gridding_result"]["exact_step_share"] <= 1.0
    fit = json.loads((fitted_run / "fit.json").read_text())
    assert fit["n_demos"] == 10 and fit["feature_set"] == FitConfig().feature_set
    # 15 iterations (or fewer, stopped) and the final step
    history = fit["model"]["history"]
    assert len(history) == 16 or history[-1]["iteration"] < 16


def test_fit_at_another_resolution_grids_and_records_it(datasets, tmp_path) -> None:
    """--cell-length and --dt reach the kinematic grid, config.json records
    them, and --config takes them back as defaults."""
    _, train, _ = datasets
    run = tmp_path / "run"
    base = ["fit", str(train), "--method", "maxent", "--heldout-folds", "2"]
    argv = [*base, "--cell-length", "2.5", "--dt", "0.5", "--seed", "0"]
    assert main([*argv, "--out", str(run)]) == 0
    config = json.loads((run / "config.json").read_text())
    assert (config["cell_length_m"], config["dt_s"]) == (2.5, 0.5)
    assert config["gridding"]["cell_length_m"] == 2.5
    grid = config["gridding_result"]["grid"]
    assert (grid["cell_length_m"], grid["dt_s"]) == (2.5, 0.5)
    default = tmp_path / "default"
    assert main([*base, "--out", str(default)]) == 0
    plain = json.loads((default / "config.json").read_text())["gridding_result"]
    assert (plain["grid"]["cell_length_m"], plain["grid"]["dt_s"]) == (5.0, 1.0)
    # twice the decisions at half the interval
    assert config["gridding_result"]["n_steps"] > 1.5 * plain["n_steps"]
    again = tmp_path / "again"
    assert main(["fit", str(train), "--config", str(run), "--out", str(again)]) == 0
    redone = json.loads((again / "config.json").read_text())
    assert (redone["cell_length_m"], redone["dt_s"]) == (2.5, 0.5)


def test_fit_with_split_merge_records_it(datasets, tmp_path, capsys) -> None:
    _, train, _ = datasets
    run = tmp_path / "run"
    argv = ["fit", str(train), "--method", "nonparametric", "--split-merge"]
    argv += ["--seed", "0", "--max-iter", "15", "--out", str(run)]
    assert main(argv) == 0
    config = json.loads((run / "config.json").read_text())
    assert config["split_merge"] is True
    assert config["estimator_params"]["split_merge"] is True
    assert "split_merge" not in config["baseline_params"]
    assert main(["report", str(run)]) == 0
    capsys.readouterr()
    summary = json.loads((run / "summary.json").read_text())
    assert summary["n_demos"] == 10 and summary["n_clusters"] >= 1


def test_report_of_the_run(fitted_run, capsys) -> None:
    assert main(["report", str(fitted_run)]) == 0
    summary = json.loads((fitted_run / "summary.json").read_text())
    assert summary["n_demos"] == 10 and summary["n_styles"] == 2
    assert summary["feature_set"] == FitConfig().feature_set
    assert 0.5 <= summary["purity"] <= 1.0
    assert summary["iterations"] >= 10
    # at worst one cluster: the MaxEnt fit itself, equal to L-BFGS's tolerance
    assert summary["mean_loglik_bcirl"] >= summary["mean_loglik_maxent"] - 1e-4
    assert "figures/road_grid.png" in summary["figures"]
    config = json.loads((fitted_run / "config.json").read_text())
    share = config["gridding_result"]["exact_step_share"]
    assert summary["exact_step_share"] == share
    assert (
        f"{100 * share:.1f}% of the steps map exactly"
        in (fitted_run / "report.md").read_text()
    )
    assert (fitted_run / "figures" / "road_grid.png").stat().st_size > 1000
    clusters = pd.read_csv(fitted_run / "clusters.csv")
    assert sorted(clusters["style"].unique()) == ["aggressive", "evasive"]
    assert clusters["cluster"].max() < summary["n_clusters"]


def test_classify_new_demonstrations(fitted_run, datasets, capsys) -> None:
    root, train, new = datasets
    out = root / "posterior.csv"
    capsys.readouterr()
    assert main(["classify", str(fitted_run), str(new), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    table = pd.read_csv(out)
    assert len(table) == 4 and "episode_id" in printed
    probs = table.filter(like="p_cluster_").to_numpy()
    np.testing.assert_allclose(probs.sum(axis=1), 1.0, atol=1e-6)
    assert (table["cluster"] == probs.argmax(axis=1)).all()
    # classifying the training data reproduces the run's own assignments
    assert main(["classify", str(fitted_run), str(train)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()[1:]
    run_clusters = pd.read_csv(fitted_run / "clusters.csv")["cluster"].tolist()
    assert [int(line.split()[2]) for line in lines] == run_clusters
    # refuses to overwrite its output
    before = out.read_text()
    assert main(["classify", str(fitted_run), str(new), "--out", str(out)]) == 2
    assert out.read_text() == before


def test_classify_refuses_data_of_another_road(fitted_run, datasets, capsys) -> None:
    root, _, new = datasets
    other = root / "three-lanes"
    shutil.copytree(new, other)
    manifest = json.loads((other / "manifest.json").read_text())
    manifest["scenario"] = {**manifest.get("scenario", {}), "n_lanes": 3}
    (other / "manifest.json").write_text(json.dumps(manifest))
    out = root / "other-road.csv"
    capsys.readouterr()
    assert main(["classify", str(fitted_run), str(other), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert (
        err.count("\n") == 1 and "(3 lanes of 3.2 m) is not the fitted run's (5 " in err
    )
    assert not out.exists()


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--method", "kmeans"], "invalid choice: 'kmeans'"),
        (["--method", "parametric"], "needs the number of clusters"),
        (["--method", "maxent", "--features", "fancy"], "invalid choice: 'fancy'"),
        (["--method", "maxent", "--max-iter", "0"], "--max-iter"),
        (["--method", "maxent", "--split-merge"], "--split-merge needs"),
        (["--method", "maxent", "--dt", "1e-9"], "choose a longer decision interval"),
        (["--method", "maxent", "--cell-length", "1e9"], "rounds to level 0"),
    ],
)
def test_fit_bad_arguments_exit_2_and_write_nothing(
    datasets, tmp_path, capsys, extra, message
) -> None:
    _, train, _ = datasets
    out = tmp_path / "run"
    assert main(["fit", str(train), "--seed", "0", "--out", str(out), *extra]) == 2
    err = capsys.readouterr().err
    assert err.startswith("bcirl: error:") and message in err and err.count("\n") == 1
    assert list(tmp_path.iterdir()) == []


def test_fit_bad_data_exit_2_and_no_partial_run(datasets, tmp_path, capsys) -> None:
    root, train, _ = datasets
    # a dataset folder whose every episode failed: no demonstrations
    traj, eps = episodes_to_tables(
        WORLD, generate_demonstrations(WORLD, {"evasive": 1}, np.random.default_rng(0))
    )
    eps = eps.assign(status="failed", failure_reason="collision")
    empty = write_dataset(
        tmp_path / "empty", traj.iloc[:0], eps, make_manifest(scenario={}, generator={})
    ).path
    assert _fit_maxent(empty, tmp_path / "run") == 2
    assert "bcirl: error:" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".run")]
    # an existing run is never overwritten
    assert _fit_maxent(train, root / "run") == 2
    assert "already exists" in capsys.readouterr().err
    # a missing dataset
    assert _fit_maxent(tmp_path / "nope", tmp_path / "run") == 2
    assert not (tmp_path / "run").exists()


def test_run_from_another_schema_version_exits_2(
    fitted_run, datasets, tmp_path, capsys
) -> None:
    _, _, new = datasets
    other = tmp_path / "old"
    other.mkdir()
    for name in ("config.json", "fit.npz"):
        (other / name).write_bytes((fitted_run / name).read_bytes())
    fit = json.loads((fitted_run / "fit.json").read_text())
    (other / "fit.json").write_text(json.dumps({**fit, "schema_version": "0"}))
    for argv in (["report", str(other)], ["classify", str(other), str(new)]):
        assert main(argv) == 2
        assert "schema version" in capsys.readouterr().err
    assert not (other / "report.md").exists()


def _scripted_tables(n: int = 2, seed: int = 4):
    rng = np.random.default_rng(seed)
    eps = generate_demonstrations(WORLD, {"aggressive": n}, rng)
    return episodes_to_tables(WORLD, eps, seed=seed)


def _bad_nan(traj, eps, path):
    write_dataset(path, traj, eps, make_manifest(scenario={}, generator={}))
    traj = pd.read_parquet(path / "trajectories.parquet")
    traj.loc[3, "x"] = np.nan
    traj.to_parquet(path / "trajectories.parquet")


def _bad_lane(traj, eps, path):
    traj = traj.copy()
    traj.loc[traj["is_ego"], "lane"] = 7  # the recorded road has 5 lanes
    write_dataset(path, traj, eps, make_manifest(scenario={"n_lanes": 5}, generator={}))


def _bad_short(traj, eps, path):
    first = traj.groupby("episode_id")["t"].transform("min")
    write_dataset(
        path,
        traj[traj["t"] == first],
        eps.assign(n_steps=0),
        make_manifest(scenario={}, generator={}),
    )


@pytest.mark.parametrize(
    "spoil",
    [_bad_nan, _bad_lane, _bad_short],
    ids=["nan-positions", "lane-outside-road", "one-sample"],
)
def test_fit_bad_demonstrations_exit_2(tmp_path, capsys, spoil) -> None:
    traj, eps = _scripted_tables()
    spoil(traj, eps, tmp_path / "data")
    out = tmp_path / "run"
    assert _fit_maxent(tmp_path / "data", out) == 2
    err = capsys.readouterr().err
    assert err.startswith("bcirl: error:") and err.count("\n") == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data"]


def test_a_run_moved_alone_still_gets_its_road_figure(fitted_run, tmp_path, capsys):
    assert main(["report", str(fitted_run)]) == 0
    moved = tmp_path / "run"
    moved.mkdir()
    for name in ("config.json", "fit.json", "fit.npz"):
        shutil.copy(fitted_run / name, moved / name)
    assert not (
        moved / json.loads((moved / "config.json").read_text())["dataset"]
    ).exists()
    assert main(["report", str(moved)]) == 0
    summary = json.loads((moved / "summary.json").read_text())
    assert "figures/road_grid.png" in summary["figures"]
    assert "No road grid" not in (moved / "report.md").read_text()
    original = (fitted_run / "figures" / "road_grid.png").read_bytes()
    assert (moved / "figures" / "road_grid.png").read_bytes() == original


def test_a_run_moved_with_its_dataset_still_finds_it(fitted_run, datasets, tmp_path):
    root, train, new = datasets
    pair = tmp_path / "pair"
    shutil.copytree(root / "run", pair / "run")
    shutil.copytree(train, pair / "train")
    config = json.loads((pair / "run" / "config.json").read_text())
    assert (pair / "run" / config["dataset"]).resolve() == (pair / "train").resolve()
    out = tmp_path / "moved.csv"
    assert (
        main(["classify", str(pair / "run"), str(pair / "train"), "--out", str(out)])
        == 0
    )
    run_clusters = pd.read_csv(fitted_run / "clusters.csv")["cluster"].tolist()
    assert pd.read_csv(out)["cluster"].tolist() == run_clusters
    sidecar = json.loads(out.with_suffix(".config.json").read_text())
    assert sidecar["command"] == "classify" and sidecar["out"] == str(out.resolve())


def test_fit_shows_its_iterations_on_stderr_and_quiet_silences_them(
    datasets, tmp_path, capsys
) -> None:
    _, train, _ = datasets
    argv = ["fit", str(train), "--max-iter", "3", "--heldout-folds", "2", "--seed", "0"]
    assert main([*argv, "--out", str(tmp_path / "loud")]) == 0
    captured = capsys.readouterr()
    # a bar for the prior scale's fits, then one per estimator, with the time
    # estimate, on stderr only
    lines = [line for line in captured.err.replace("\r", "\n").splitlines() if line]
    assert lines[0].startswith("fit: prior scale:") and "0/1" in lines[0]
    assert any(line.startswith("fit: prior scale: 100%") for line in lines)
    model = [line for line in lines if line.startswith("fit: nonparametric:")]
    assert "0/4" in model[0]  # 3 iterations and the partition search
    assert any("4/4" in line for line in model)
    model_done = [line for line in lines if line.startswith("fit: nonparametric: 100%")]
    assert model_done and "<" in model_done[-1]  # elapsed<remaining
    assert any(line.startswith("fit: maxent: 100%") for line in lines)
    assert "fit:" not in captured.out and captured.out.count("\n") == 1
    for quiet in (["--quiet"], ["-q"]):
        out = tmp_path / f"quiet{quiet[0]}"
        assert main([*argv, *quiet, "--out", str(out)]) == 0
        captured = capsys.readouterr()
        assert captured.err == "" and str(out) in captured.out
    # before the command name too
    assert main(["--quiet", *argv, "--out", str(tmp_path / "before")]) == 0
    assert capsys.readouterr().err == ""


def test_fit_argument_error_is_one_line_without_a_bar(datasets, tmp_path, capsys):
    data = tmp_path / "data"
    shutil.copytree(datasets[1], data)
    for bad in (["--max-iter", "0"], ["--method", "kmeans"], ["--alpha", "-1"]):
        assert main(["fit", str(data), *bad]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("bcirl: error:"), err
        assert "\r" not in err and "%|" not in err
    # nothing written, not even the runs folder
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data"]


def test_fit_dataset_alone_uses_the_defaults_and_a_new_run_folder(
    datasets, tmp_path, capsys
) -> None:
    data = tmp_path / "data"
    shutil.copytree(datasets[1], data)
    # as typed: no --method, --seed or --out
    assert main(["fit", str(data), "--max-iter", "2", "-q"]) == 0
    first = tmp_path / "data-runs" / "run-001"
    assert f"{first}: nonparametric" in capsys.readouterr().out
    config = json.loads((first / "config.json").read_text())
    assert config["method"] == "nonparametric" and config["seed"] == 0
    assert (first / config["dataset"]).resolve() == data.resolve()
    # a second run never overwrites the first: the next number
    before = (first / "fit.json").read_bytes()
    assert main(["fit", str(data) + os.sep, "--max-iter", "2", "-q"]) == 0
    assert str(tmp_path / "data-runs" / "run-002") in capsys.readouterr().out
    assert (first / "fit.json").read_bytes() == before
    assert sorted(p.name for p in (tmp_path / "data-runs").iterdir()) == [
        "run-001",
        "run-002",
    ]
    # a failed first run leaves no empty runs folder behind
    broken = shutil.copytree(data, tmp_path / "broken")
    (broken / "trajectories.parquet").unlink()
    assert main(["fit", str(broken)]) == 2
    assert capsys.readouterr().err.count("\n") == 1
    assert not (tmp_path / "broken-runs").exists()


def test_classify_shows_its_stages_and_quiet_silences_them(
    fitted_run, datasets, capsys
) -> None:
    _, _, new = datasets
    capsys.readouterr()
    assert main(["classify", str(fitted_run), str(new)]) == 0
    captured = capsys.readouterr()
    err = captured.err.replace("\r", "\n")
    assert "classify: grid:   0%" in err and "classify: posterior: 100%" in err
    assert "classify:" not in captured.out and "episode_id" in captured.out
    assert main(["classify", str(fitted_run), str(new), "-q"]) == 0
    assert capsys.readouterr().err == ""


def test_a_fit_without_a_maximum_exits_3_in_one_line_and_writes_nothing(
    datasets, tmp_path, capsys, monkeypatch
) -> None:
    """A Fisher information that makes every fit a saddle point, where no step
    off it rises: the fit fails (evidence.NoMaximum), which is not bad input."""
    from bcirl.estimators import evidence

    def saddle(batch, demos, members, theta):
        return -100.0 * np.eye(theta.size)

    monkeypatch.setattr(evidence, "fisher_information", saddle)
    _, train, _ = datasets
    out = tmp_path / "run"
    argv = ["fit", str(train), "--seed", "0", "--heldout-folds", "0", "-q"]
    assert main([*argv, "--out", str(out)]) == 3
    err = capsys.readouterr().err
    assert err.startswith("bcirl: error: the fit failed: ") and err.count("\n") == 1
    assert "saddle point" in err
    assert list(tmp_path.iterdir()) == []
