"""Quick ``bcirl reproduce driving-grid``: small sizes, relaxed thresholds."""

from __future__ import annotations

import json

import pandas as pd

from analysis.cli import main
from analysis.experiments.driving_grid import DrivingGridConfig, run_experiment
from bcirl.driving.dataset import read_dataset

SMALL = dict(
    n_per_style=8,
    n_cells=30,
    n_vehicles=8,
    max_iter=30,
    alphas=(3.0, 8.0),
    heldout_folds=2,
)


def test_quick_reproduction_separates_the_two_styles(tmp_path):
    out = tmp_path / "dg"
    summary = run_experiment(DrivingGridConfig(out=str(out), seed=0, **SMALL))
    assert summary["n_demos"] == 16
    assert summary["main_clusters"] == 2
    assert summary["purity"] >= 0.85 and summary["ari"] >= 0.5
    assert summary["mean_loglik_bcirl"] - summary["mean_loglik_maxent"] > 1.0
    assert summary["exact_step_share"] == 1.0
    for name in ("report.md", "summary.json", "clusters.csv", "fit.npz", "config.json"):
        assert (out / name).is_file(), name
    assert json.loads((out / "summary.json").read_text())["purity"] == summary["purity"]
    assert (out / "figures" / "road_grid.png").is_file()
    assert (out / "figures" / "alpha_sweep.png").is_file()
    data = read_dataset(out / "dataset")
    assert set(data.episodes["style"]) == {"aggressive", "evasive"}
    sweeps = [p for p in (out / "tables").glob("*.csv") if "alpha" in p.name]
    assert len(sweeps) == 1
    sweep = pd.read_csv(sweeps[0])
    assert sweep["alpha"].tolist() == [3.0, 8.0]
    assert sweep.loc[0, "main_clusters"] == summary["main_clusters"]
    assert "Alpha sweep" in (out / "report.md").read_text()
    # the run names its dataset relative to itself; nothing is left beside it
    assert json.loads((out / "config.json").read_text())["dataset"] == "dataset"
    assert [p.name for p in tmp_path.iterdir()] == ["dg"]


def test_cli_bad_input_writes_nothing(tmp_path, capsys):
    out = tmp_path / "bad"

    def reproduce(*options: str) -> int:
        return main(["reproduce", "driving-grid", "--out", str(out), *options])

    assert reproduce("--styles", "aggressive,reckless") == 2
    assert "reckless" in capsys.readouterr().err
    assert not out.exists()
    assert reproduce("--features", "fancy") == 2
    assert reproduce("--alphas", "3,x") == 2
    assert not out.exists()
    out.mkdir()
    (out / "keep.txt").write_text("finished result")
    assert reproduce("--episodes", "2", "--max-iter", "2", "--alphas", "") == 2
    assert [p.name for p in out.iterdir()] == ["keep.txt"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
