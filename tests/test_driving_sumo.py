"""Quick ``bcirl reproduce driving-sumo``: real SUMO, small sizes, relaxed bounds."""

from __future__ import annotations

import json
import math

import pytest

from analysis.cli import main
from analysis.experiments.driving_sumo import (
    DrivingSumoConfig,
    partial_dataset_dir,
    run_experiment,
)
from bcirl.driving.dataset import read_dataset

pytestmark = pytest.mark.sumo

#: 2 held-out folds, as issue 12 allows quick tests on small data
SMALL = dict(
    n_per_style=6, course_length_m=200.0, n_vehicles=10, max_iter=20, heldout_folds=2
)


def test_quick_sumo_reproduction(tmp_path):
    out = tmp_path / "ds"
    summary = run_experiment(DrivingSumoConfig(out=str(out), seed=0, **SMALL))
    assert summary["n_demos"] == 12
    assert summary["exact_step_share"] >= 0.95
    assert summary["purity"] >= 0.8
    assert summary["main_clusters"] >= 2
    assert summary["mean_loglik_bcirl"] > summary["mean_loglik_maxent"]
    assert summary["heldout_folds"] == 2 and math.isfinite(summary["heldout_gain"])
    for name in ("report.md", "summary.json", "clusters.csv", "config.json"):
        assert (out / name).is_file(), name
    data = read_dataset(out / "dataset")
    assert set(data.episodes["controller"]) == {"potential"}
    assert len(data.episodes) == 12
    assert not partial_dataset_dir(out).exists()
    assert json.loads((out / "config.json").read_text())["dataset"] == "dataset"
    assert (out / "figures" / "road_grid.png").is_file()
    assert [p.name for p in tmp_path.iterdir()] == ["ds"]


def test_cli_bad_input_writes_nothing(tmp_path, capsys):
    out = tmp_path / "bad"
    assert (
        main(["reproduce", "driving-sumo", "--out", str(out), "--controller", "magic"])
        == 2
    )
    assert "magic" in capsys.readouterr().err
    assert (
        main(
            [
                "reproduce",
                "driving-sumo",
                "--out",
                str(out),
                "--styles",
                "aggressive,sleepy",
            ]
        )
        == 2
    )
    assert (
        main(["reproduce", "driving-sumo", "--out", str(out), "--course-length", "-5"])
        == 2
    )
    capsys.readouterr()
    folds = ["reproduce", "driving-sumo", "--out", str(out), "--heldout-folds", "-1"]
    assert main(folds) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--heldout-folds" in err
    assert not out.exists() and not partial_dataset_dir(out).exists()
