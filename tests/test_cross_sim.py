"""bcirl reproduce cross-sim: majority-style mapping, and a small real run."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from analysis.cli import main
from analysis.experiments.cross_sim import confusion, transfer_accuracy
from analysis.metrics import UNMAPPED, cluster_styles
from analysis.run_folder import load_run


def test_clusters_map_to_the_majority_style_of_their_train_demos():
    styles = ["a", "a", "a", "e", "e", "e", "e"]
    labels = np.array([0, 0, 1, 1, 1, 1, 0])
    assert cluster_styles(styles, labels, 3) == ["a", "e", UNMAPPED]
    # a tie goes to the first style in sorted order
    assert cluster_styles(["e", "a"], np.array([0, 0]), 1) == ["a"]
    # unknown styles are left out: a cluster of unlabelled demos is unmapped
    assert cluster_styles([None, "e", None], np.array([0, 1, 0]), 2) == [
        UNMAPPED,
        "e",
    ]


def test_accuracy_and_confusion_count_the_mapped_styles():
    mapping = ["a", "e", UNMAPPED]
    test_styles = ["a", "a", "e", "e", "e"]
    test_labels = np.array([0, 1, 1, 2, 1])
    assert transfer_accuracy(test_styles, test_labels, mapping) == pytest.approx(3 / 5)
    table = confusion(test_styles, test_labels, mapping, ("a", "e"))
    expected = pd.DataFrame(
        [[1, 1, 0], [0, 2, 1]],
        index=pd.Index(["a", "e"], name="true_style"),
        columns=["c0:a", "c1:e", f"c2:{UNMAPPED}"],
    )
    pd.testing.assert_frame_equal(table, expected)


#: Potential-field styles, 4 demonstrations per style and simulator, the default
#: road (300 m, 16 cars at 12 m/s); two simulators, four fits, 2 held-out folds
#: (marked slow).
SMALL = [
    "--controllers",
    "potential",
    "--episodes",
    "4",
    "--max-iter",
    "40",
    "--heldout-folds",
    "2",
    "--seed",
    "0",
]


@pytest.mark.slow
@pytest.mark.highway
@pytest.mark.sumo
def test_small_cross_sim_run_reports_both_directions(tmp_path, capsys):
    out = tmp_path / "xs"
    assert main(["reproduce", "cross-sim", "--out", str(out), *SMALL]) == 0
    summary = json.loads((out / "summary.json").read_text())
    acc = summary["accuracy"]["potential"]
    for key in (
        "sumo->highway-env",
        "highway-env->sumo",
        "sumo->sumo",
        "highway-env->highway-env",
    ):
        assert 0.0 <= acc[key] <= 1.0
    # relaxed thresholds (the full-size targets are 0.9 / 0.85)
    assert summary["purity"]["potential"]["highway-env"] >= 0.75
    assert acc["sumo->highway-env"] >= 0.75 and acc["highway-env->sumo"] >= 0.75
    # the same episodes in the other simulator are classified about as well
    assert abs(acc["sumo->highway-env"] - acc["sumo->sumo"]) <= 0.25
    assert abs(acc["highway-env->sumo"] - acc["highway-env->highway-env"]) <= 0.25
    table = pd.read_csv(out / "accuracy.csv")
    assert len(table) == 4 and set(table["test_sim"]) == {"sumo", "highway-env"}
    for name in ("potential_sumo-to-highway-env", "potential_highway-env-to-sumo"):
        counts = pd.read_csv(out / "confusion" / f"{name}.csv", index_col=0)
        assert counts.to_numpy().sum() == 8
        assert list(counts.index) == ["aggressive", "evasive"]
    report = (out / "report.md").read_text()
    assert "## Confusion potential_sumo-to-highway-env" in report
    # a heatmap of every confusion table, a frame of each simulator, in the report
    names = [p.stem for p in sorted((out / "confusion").iterdir())]
    assert len(names) == 4
    figures = {f"confusion_{name}.png" for name in names}
    figures |= {"frame_sumo.png", "frame_highway-env.png"}
    assert {p.name for p in (out / "figures").iterdir()} == figures
    for name in figures:
        assert f"](figures/{name})" in report
    html = (out / "report.html").read_text()
    assert html.count('src="data:image/png;base64,') == len(figures)
    assert "<h2>Confusion potential_sumo-to-highway-env</h2>" in html
    run = load_run(out / "runs" / "potential-highway-env")
    assert set(run.outcome.episode_ids) == {
        f"{s}-{k:04d}" for s in ("aggressive", "evasive") for k in range(4)
    }
    # the run names its dataset relative to itself, and carries its road figure
    assert run.config["dataset"] == "../../datasets/highway-env-potential"
    assert (run.path / run.config["dataset"] / "manifest.json").is_file()
    assert run.road is not None and run.road.n_cells > 0
    assert [p.name for p in tmp_path.iterdir()] == ["xs"]
    # a finished result is never overwritten
    assert main(["reproduce", "cross-sim", "--out", str(out), *SMALL]) == 2
    assert json.loads((out / "summary.json").read_text()) == summary


@pytest.mark.parametrize(
    "changes, message",
    [
        (["--styles", "aggressive"], "at least two styles"),
        (["--controllers", "neural"], "unknown controller"),
        (["--episodes", "0"], "--episodes"),
        (["--lr", "-1"], "learning_rate"),
        (["--vehicles", "500"], "do not fit"),
    ],
)
def test_bad_input_exits_2_and_writes_nothing(changes, message, tmp_path, capsys):
    out = tmp_path / "bad"
    assert main(["reproduce", "cross-sim", "--out", str(out), *changes]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()
    assert not list(tmp_path.iterdir())
