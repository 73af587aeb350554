"""analysis.report: summary keys and values, tables, figures, files of a report."""

from __future__ import annotations

import base64
import json
import logging
import re
import shutil

import numpy as np
import pandas as pd
import pytest

from analysis.cli import main
from analysis.config import FitConfig
from analysis.figures import plot_sweep
from analysis.pipeline import fit_dataset, fit_gridded, save_fit
from analysis.report import CAPTIONS, write_report
from analysis.road_figure import RoadFigure, RoadPanel
from analysis.run_folder import load_run, save_run
from analysis.tables import SUMMARY_KEYS


@pytest.fixture(scope="module")
def toy_run(tmp_path_factory, make_toy_gridded):
    """A nonparametric fit of the toy two-style road, saved as a run folder."""
    toy = make_toy_gridded(np.random.default_rng(7))
    out = fit_gridded(toy, "nonparametric", seed=2, max_iter=30)
    run_dir = tmp_path_factory.mktemp("report") / "run"
    save_run(run_dir, out, {"dataset": None, "gridding": {}, "seed": 2})
    return run_dir, out


def test_report_files_summary_and_tables(toy_run, tmp_path) -> None:
    run_dir, out = toy_run
    sweep = pd.DataFrame({"alpha": [3.0, 10.0], "main_clusters": [2, 2]})
    sweep_png = plot_sweep(sweep, "alpha", ["main_clusters"], tmp_path / "sweep.png")
    summary = write_report(
        run_dir,
        extra_tables={"Alpha sweep": sweep},
        extra_figures={"Main clusters against alpha": sweep_png},
    )
    assert set(SUMMARY_KEYS) <= set(summary)
    on_disk = json.loads((run_dir / "summary.json").read_text())
    assert on_disk == summary
    assert summary["n_demos"] == 16
    assert summary["main_clusters"] == 2 and summary["n_styles"] == 2
    assert summary["purity"] == 1.0 and summary["ari"] == 1.0
    assert summary["nmi"] == pytest.approx(1.0)
    assert summary["iterations"] == out.model.history.n_iterations
    to_k = summary["iterations_to_true_k"]
    assert to_k is not None and 1 <= to_k <= summary["iterations"]
    # the main-cluster count per iteration is 2 from iterations_to_true_k on
    sizes = out.model.history.cluster_sizes
    assert all(sum(x >= 1.6 for x in s) == 2 for s in sizes[to_k - 1 :])
    assert to_k == 1 or sum(x >= 1.6 for x in sizes[to_k - 2]) != 2
    assert summary["mean_loglik_bcirl"] == pytest.approx(out.model.map_loglik.mean())
    assert summary["mean_loglik_bcirl"] > summary["mean_loglik_maxent"] + 1.0
    assert summary["sec_per_iter_bcirl"] > 0 and summary["sec_per_iter_maxent"] > 0

    clusters = pd.read_csv(run_dir / "clusters.csv")
    assert list(clusters.columns) == ["episode_id", "style", "cluster", "posterior"]
    assert list(clusters["episode_id"]) == list(out.episode_ids)
    assert clusters.groupby("style")["cluster"].nunique().tolist() == [1, 1]
    assert clusters["posterior"].between(0.5, 1.0).all()

    for name in ("loglik", "n_clusters", "reward_weights"):
        png = run_dir / "figures" / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not (run_dir / "figures" / "road_grid.png").exists()
    assert summary["figures"] == [
        "figures/confusion.png",
        "figures/loglik.png",
        "figures/n_clusters.png",
        "figures/reward_weights.png",
        "figures/sweep.png",
    ]
    assert (run_dir / "figures" / "sweep.png").read_bytes() == sweep_png.read_bytes()

    report = (run_dir / "report.md").read_text()
    for text in (
        "## Clusters: sizes and style composition",
        "style=left",
        "## Alpha sweep",
        "| purity |",
        "MaxEnt",
        "figures/loglik.png",
        "steer_left",
        "No road grid",
        "![Main clusters against alpha](figures/sweep.png)",
        f"![{CAPTIONS['confusion']}](figures/confusion.png)",
    ):
        assert text in report
    names = sorted(
        {
            f"cluster {j} ({s})"
            for j, s in zip(out.model.labels, out.styles, strict=True)
        }
    )
    assert all(f"| {name} |" in report for name in names) and len(names) == 2
    tables = sorted(p.name for p in (run_dir / "tables").iterdir())
    assert tables == [
        "alpha_sweep.csv",
        "clusters.csv",
        "demo_loglik.csv",
        "reward_weights.csv",
        "scores.csv",
        "timing.csv",
    ]
    loglik = pd.read_csv(run_dir / "tables" / "demo_loglik.csv")
    np.testing.assert_allclose(loglik["loglik_maxent"], out.baseline.map_loglik)
    comp = pd.read_csv(run_dir / "tables" / "clusters.csv", index_col="cluster")
    assert comp["size"].sum() == 16
    assert sorted(comp[["style=left", "style=right"]].max(axis=1)) == [8, 8]
    assert sorted(comp["name"]) == names
    weights = pd.read_csv(run_dir / "tables" / "reward_weights.csv")
    assert sorted(weights.columns[1:-1]) == names
    assert all(
        name == f"cluster {j} ({style})"
        for name, j, style in loglik[["cluster_name", "cluster", "style"]].to_numpy()
    )
    _check_html(run_dir, summary["figures"], report)


def _check_html(run_dir, figures, report: str) -> None:
    """report.html is report.md with every figure embedded, and nothing else."""
    html = (run_dir / "report.html").read_text()
    sources = re.findall(r'<img alt="([^"]*)" src="([^"]*)"', html)
    assert [alt for alt, _ in sources] == re.findall(r"!\[([^\]]*)\]", report)
    pngs = sorted(run_dir / f for f in figures)
    embedded = []
    for _, src in sources:
        assert src.startswith("data:image/png;base64,")
        embedded.append(base64.b64decode(src.split(",", 1)[1]))
    assert sorted(embedded) == sorted(p.read_bytes() for p in pngs)
    assert 'src="figures/' not in html  # no image left linked
    for heading in re.findall(r"^## (.*)$", report, flags=re.MULTILINE):
        assert f"<h2>{heading}</h2>" in html
    assert html.count("<table>") == report.count("\n| --- |") + report.count(
        "\n| ---: |"
    )


def test_report_without_labels_shows_clusters_alone(tmp_path, make_toy_gridded):
    toy = make_toy_gridded(np.random.default_rng(7), known=False)
    out = fit_gridded(toy, "parametric", k=2, seed=0, max_iter=10)
    run_dir = save_run(tmp_path / "run", out, {"dataset": None})
    summary = write_report(run_dir)
    for key in ("purity", "ari", "nmi", "iterations_to_true_k", "n_styles"):
        assert summary[key] is None
    assert summary["n_clusters"] == 2
    assert json.loads((run_dir / "summary.json").read_text())["purity"] is None
    clusters = pd.read_csv(run_dir / "clusters.csv", keep_default_na=False)
    assert (clusters["style"] == "").all()
    report = (run_dir / "report.md").read_text()
    assert "no ground-truth styles" in report and "style=" not in report
    assert not (run_dir / "tables" / "scores.csv").exists()


def test_report_cli_and_bad_run_folder(toy_run, tmp_path, capsys) -> None:
    run_dir, _ = toy_run
    assert main(["report", str(run_dir)]) == 0
    assert "2 clusters" in capsys.readouterr().out
    assert main(["report", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("bcirl: error:") and err.count("\n") == 1
    assert not (tmp_path / "missing").exists()
    fit = json.loads((run_dir / "fit.json").read_text())
    other = tmp_path / "other"
    other.mkdir()
    for name in ("config.json", "fit.npz"):
        (other / name).write_bytes((run_dir / name).read_bytes())
    (other / "fit.json").write_text(json.dumps({**fit, "schema_version": "999"}))
    assert main(["report", str(other)]) == 2
    assert "schema version" in capsys.readouterr().err
    assert sorted(p.name for p in other.iterdir()) == [
        "config.json",
        "fit.json",
        "fit.npz",
    ]


def test_report_of_a_maxent_run(tmp_path, make_toy_gridded) -> None:
    toy = make_toy_gridded(np.random.default_rng(7))
    out = fit_gridded(toy, "maxent", max_iter=8)
    summary = write_report(save_run(tmp_path / "run", out, {}))
    assert summary["n_clusters"] == 1 and summary["main_clusters"] == 1
    assert summary["mean_loglik_bcirl"] == summary["mean_loglik_maxent"]
    assert summary["likelihood_maxent"] == pytest.approx(
        np.exp(out.baseline.map_loglik.mean())
    )
    # one style per demo half, one cluster: purity 0.5, no true k reached
    assert summary["purity"] == 0.5 and summary["iterations_to_true_k"] is None
    weights = pd.read_csv(tmp_path / "run" / "tables" / "reward_weights.csv")
    # one cluster, 8 demos of each style: the tie goes to the first style
    assert list(weights.columns) == ["feature", "cluster 0 (left)"]
    timing = pd.read_csv(tmp_path / "run" / "tables" / "timing.csv", index_col="role")
    # L-BFGS to convergence, within its budget of 8
    n_iter = out.model.history.n_iterations
    assert 1 <= n_iter <= 8 and timing.loc["model", "iterations"] == n_iter
    assert timing.loc["model", "sec_per_iter_first_25"] == pytest.approx(
        timing.loc["model", "sec_per_iter_mean"]
    )


def test_report_draws_the_saved_road_figure(tmp_path, make_toy_gridded) -> None:
    toy = make_toy_gridded(np.random.default_rng(7))
    out = fit_gridded(toy, "maxent", max_iter=3)
    traffic = np.zeros((3, 3, 8), dtype=bool)
    traffic[:, 2, 4] = True
    cells = np.array([[1, 0], [1, 1], [0, 2]])
    road = RoadFigure(3, 8, (RoadPanel("the saved demonstration", cells, traffic),))
    summary = write_report(save_run(tmp_path / "run", out, {"dataset": "gone"}, road))
    assert "figures/road_grid.png" in summary["figures"]
    png = (tmp_path / "run" / "figures" / "road_grid.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    report = (tmp_path / "run" / "report.md").read_text()
    assert "![Demonstrations and learned behaviours on the road grid]" in report
    assert "No road grid" not in report
    # the same figure data draws the same picture
    other = save_run(tmp_path / "other", out, {}, road)
    write_report(other)
    assert (other / "figures" / "road_grid.png").read_bytes() == png


def test_report_of_a_gridded_run_without_figure_data_says_so(tmp_path, toy) -> None:
    out = fit_gridded(toy, "maxent", max_iter=2)
    config = {"gridding_result": {"grid": {"n_cells": 8}}}
    summary = write_report(save_run(tmp_path / "run", out, config))
    assert "figures/road_grid.png" not in summary["figures"]
    report = (tmp_path / "run" / "report.md").read_text()
    assert "No road grid: the run folder holds no road-figure data" in report


def test_report_of_a_dataset_fit_draws_its_trajectories_and_statistics(
    scripted_dataset, tmp_path
) -> None:
    fit = fit_dataset(scripted_dataset, FitConfig(max_iter=6, heldout_folds=0))
    run_dir = save_fit(tmp_path / "run", fit, scripted_dataset.path)
    # the run folder alone, moved away from its dataset, draws every figure
    moved = tmp_path / "elsewhere" / "run"
    shutil.copytree(run_dir, moved)
    run = load_run(moved)
    tracks = run.tracks
    assert tracks is not None and (tracks.n_lanes, tracks.lane_width_m) == (5, 3.2)
    traj = scripted_dataset.trajectories
    for b, episode in enumerate(run.outcome.episode_ids):
        ego = traj[(traj["episode_id"] == episode) & traj["is_ego"]].sort_values("t")
        assert len(ego) <= 200  # short demonstrations: every sample kept
        rows = tracks.rows(b)
        np.testing.assert_allclose(tracks.x[rows], ego["x"], rtol=1e-6)
        np.testing.assert_allclose(tracks.y[rows], ego["y"], rtol=1e-6)
        np.testing.assert_allclose(tracks.speed[rows], ego["speed"], rtol=1e-6)
    summary = write_report(moved)
    for name in ("confusion", "road_grid", "trajectories", "distributions"):
        assert f"figures/{name}.png" in summary["figures"]
        assert (
            f"![{CAPTIONS[name]}](figures/{name}.png)"
            in (moved / "report.md").read_text()
        )
    _check_html(moved, summary["figures"], (moved / "report.md").read_text())
    text = (moved / "report.md").read_text()
    assert (
        "No held-out evidence was computed for this run (`--heldout-folds 0`)." in text
    )


def test_a_fit_with_fewer_demonstrations_than_folds_says_why_it_has_none(
    scripted_dataset, tmp_path, caplog
) -> None:
    with caplog.at_level(logging.WARNING, logger="analysis.pipeline"):
        fit = fit_dataset(scripted_dataset, FitConfig(max_iter=2, heldout_folds=7))
    assert fit.outcome.heldout is None
    assert "too few demonstrations (6) for 7 folds: no held-out evidence" in caplog.text
    run_dir = save_fit(tmp_path / "run", fit, scripted_dataset.path)
    write_report(run_dir)
    assert (
        "No held-out evidence was computed for this run (7 folds were asked for, "
        "and there are 6 demonstrations)." in (run_dir / "report.md").read_text()
    )


def test_the_timing_title_says_when_held_out_refits_may_share_the_cores(
    tmp_path, make_toy_gridded
) -> None:
    """The folds start before the fit of every demonstration and run beside
    it on workers (analysis.pipeline.fit_dataset), so a report with held-out
    evidence says its seconds may be shared; one without says nothing."""
    from dataclasses import replace

    from analysis.heldout import heldout_evidence
    from analysis.pipeline import FoldFit

    toy = make_toy_gridded(np.random.default_rng(3))
    out = fit_gridded(toy, "nonparametric", seed=1, max_iter=3)
    held = heldout_evidence(toy, FoldFit(FitConfig(max_iter=3)), n_folds=2)
    titles = {}
    for name, outcome in (("alone", out), ("folds", replace(out, heldout=held))):
        run_dir = tmp_path / name
        save_run(run_dir, outcome, {"dataset": None, "gridding": {}, "seed": 1})
        write_report(run_dir)
        report = (run_dir / "report.md").read_text()
        titles[name] = re.findall(r"^## (Seconds per iteration.*)$", report, re.M)
    assert titles["alone"] == ["Seconds per iteration (wall clock)"]
    assert titles["folds"] == [
        "Seconds per iteration (wall clock; with more than one worker the "
        "held-out refits ran beside)"
    ]
