"""The examples: a controller of your own through ``bcirl generate``, the notebook."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from analysis.cli import main
from bcirl.driving.dataset import read_dataset

pytestmark = pytest.mark.sumo

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
#: a short road: episodes of about 15 simulated seconds
SMALL_ARGS = ["--course-length", "400", "--vehicles", "6", "--time-limit", "40"]
#: the example controller, by module (importable from the repository root)
#: and by file
BY_MODULE = "examples.my_controller:LaneKeeper"
BY_FILE = f"{EXAMPLES / 'my_controller.py'}:LaneKeeper"


def _generate_args(controller: str, out: Path, workers: int) -> list[str]:
    return [
        "generate",
        "--controller",
        controller,
        "--styles",
        "cruiser,weaver",
        "--episodes",
        "3",
        "--seed",
        "1",
        "--workers",
        str(workers),
        *SMALL_ARGS,
        "--quiet",
        "--out",
        str(out),
    ]


def _lane_changes(trajectories: pd.DataFrame) -> pd.Series:
    ego = trajectories[trajectories["is_ego"]]
    return ego.groupby("episode_id")["lane"].apply(lambda s: int(s.diff().abs().sum()))


def test_own_controller_and_its_styles_through_bcirl_generate(tmp_path, capsys):
    # by module, as `python -m analysis.cli` from the repository root, in
    # worker processes (which import it again)
    by_module = tmp_path / "module"
    env = dict(os.environ, PYTHONPATH=str(ROOT), NUMBA_NUM_THREADS="1")
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "analysis.cli",
            *_generate_args(BY_MODULE, by_module, 2),
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    # by file, in this process
    by_file = tmp_path / "file"
    assert main(_generate_args(BY_FILE, by_file, 1)) == 0
    assert "6 episodes (0 failed" in capsys.readouterr().out
    a, b = read_dataset(by_module), read_dataset(by_file)
    pd.testing.assert_frame_equal(a.trajectories, b.trajectories, check_exact=True)
    eps = b.episodes
    assert list(eps["style"]) == ["cruiser"] * 3 + ["weaver"] * 3
    assert set(eps["controller"]) == {BY_FILE}
    assert set(a.episodes["controller"]) == {BY_MODULE}
    assert (eps["status"] == "ok").all()
    assert a.manifest["generator"]["styles"] == ["cruiser", "weaver"]
    # the styles drive as declared: the cruiser keeps its lane, the weaver
    # passes, and is faster
    changes = _lane_changes(b.trajectories)
    assert (changes[changes.index.str.startswith("cruiser")] == 0).all()
    assert changes[changes.index.str.startswith("weaver")].sum() >= 2
    ego = b.trajectories[b.trajectories["is_ego"]]
    speed = ego.groupby(ego["episode_id"].str.split("-").str[0])["speed"].mean()
    assert speed["weaver"] > speed["cruiser"] + 2.0


@pytest.mark.parametrize(
    "styles, message",
    [
        (
            "aggressive",
            f"unknown style 'aggressive' for controller '{BY_FILE}' "
            "(choose from cruiser, weaver)",
        ),
        ("cruiser,cruiser", "styles repeat: cruiser,cruiser"),
    ],
)
def test_styles_the_controller_does_not_declare_are_one_line(
    styles, message, tmp_path, capsys
):
    out = tmp_path / "bad"
    args = ["generate", "--controller", BY_FILE, "--styles", styles]
    assert main([*args, "--quiet", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"bcirl: error: {message}"
    assert not out.exists()


@pytest.mark.slow
def test_the_pipeline_notebook_runs_and_writes_its_report(tmp_path):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    nb = nbformat.read(EXAMPLES / "pipeline.ipynb", as_version=4)
    client = nbclient.NotebookClient(
        nb,
        timeout=300,
        kernel_name="python3",
        resources={"metadata": {"path": str(tmp_path)}},
    )
    client.execute()
    outputs = [
        out for cell in nb.cells if cell.cell_type == "code" for out in cell.outputs
    ]
    assert not [out for out in outputs if out.output_type == "error"]
    # it wrote the dataset, a run folder and its report where it ran
    run = tmp_path / "pipeline-demo-runs" / "run-001"
    assert (tmp_path / "pipeline-demo" / "manifest.json").is_file()
    assert (run / "report.md").is_file() and (run / "figures/road_grid.png").is_file()
    summary = json.loads((run / "summary.json").read_text())
    clusters = pd.read_csv(run / "clusters.csv")
    assert len(clusters) == 6 and set(clusters["style"]) == {"aggressive", "evasive"}
    assert clusters["cluster"].notna().all()
    assert 0.5 <= summary["purity"] <= 1.0
    # ... and showed them: the episode table, the scores, the style x cluster
    # table and the road figure
    html = "".join(
        out.get("data", {}).get("text/html", "")
        for out in outputs
        if out.output_type == "execute_result"
    )
    assert "aggressive-0000" in html and "evasive-0002" in html
    # the controller defined in the notebook drove its own styles, in process
    own = read_dataset(tmp_path / "pipeline-demo-own")
    assert (own.episodes["status"] == "ok").all()
    assert set(own.episodes["controller"]) == {"__main__:Steady"}
    ego = own.trajectories[own.trajectories["is_ego"]]
    speed = ego.groupby("episode_id")["speed"].mean()
    assert speed["brisk-0000"] > speed["calm-0000"] + 4.0  # 28 against 20 m/s
    assert "calm-0000" in html and "brisk-0000" in html
    scores = {
        line.split()[0]: float(line.split()[-1])
        for out in outputs
        if out.output_type == "execute_result"
        for line in out["data"].get("text/plain", "").splitlines()
        if line.split() and line.split()[0] in ("purity", "ari")
    }
    assert scores == pytest.approx({"purity": summary["purity"], "ari": summary["ari"]})
    assert any("image/png" in out.get("data", {}) for out in outputs)
    printed = "".join(out.get("text", "") for out in outputs if "text" in out)
    assert f"report: {run / 'report.md'}" in printed
