"""``bcirl reproduce``'s options (:mod:`analysis.cli.reproduce`)."""

from __future__ import annotations

import argparse
import json
from dataclasses import replace

import pytest

from analysis.cli import main
from analysis.cli.reproduce import EXPERIMENTS
from analysis.cli.reproduce import cross_sim as cross_sim_cli
from analysis.cli.reproduce import driving_grid as driving_grid_cli
from analysis.cli.reproduce import driving_sumo as driving_sumo_cli
from analysis.cli.reproduce import gridworld as gridworld_cli
from analysis.cli.reproduce import sumo_drivers as sumo_drivers_cli
from analysis.cli.reproduce._options import names
from analysis.config import FitConfig
from analysis.experiments import cross_sim, driving_grid, driving_sumo, sumo_drivers
from analysis.experiments.gridworld import experiment as gridworld
from analysis.experiments.gridworld.config import GridworldConfig

#: experiment name -> (its command module, its experiment module, its config)
CASES = {
    "gridworld": (gridworld_cli, gridworld, GridworldConfig),
    "driving-grid": (driving_grid_cli, driving_grid, driving_grid.DrivingGridConfig),
    "driving-sumo": (driving_sumo_cli, driving_sumo, driving_sumo.DrivingSumoConfig),
    "cross-sim": (cross_sim_cli, cross_sim, cross_sim.CrossSimConfig),
    "sumo-drivers": (
        sumo_drivers_cli,
        sumo_drivers,
        sumo_drivers.SumoDriversConfig,
    ),
}


def _parser(module) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser()
    module.add_arguments(parser)
    return parser


def test_every_experiment_has_a_command_module() -> None:
    assert {name: cli for name, (cli, _, _) in CASES.items()} == EXPERIMENTS


@pytest.mark.parametrize("name", list(CASES))
def test_the_help_line_is_the_experiments_own(name) -> None:
    cli, experiment, _ = CASES[name]
    assert cli.__doc__.splitlines()[0] == experiment.__doc__.splitlines()[0]


@pytest.mark.parametrize("name", list(CASES))
def test_no_options_give_the_default_config(name) -> None:
    cli, _, config_cls = CASES[name]
    assert cli.config_from_args(_parser(cli).parse_args([])) == config_cls()


def test_names_strips_and_drops_empty_ones() -> None:
    assert names(" aggressive, ,evasive,") == ("aggressive", "evasive")
    assert names("") == ()


def test_gridworld_split_merge_options():
    parser = _parser(gridworld_cli)
    cfg = gridworld_cli.config_from_args(parser.parse_args([]))
    assert cfg.split_merge and cfg.split_criterion == "aic"
    assert cfg.converged_moves
    cfg = gridworld_cli.config_from_args(
        parser.parse_args(["--no-split-merge", "--split-criterion", "bic"])
    )
    assert not cfg.split_merge and cfg.split_criterion == "bic"
    assert not gridworld_cli.config_from_args(
        parser.parse_args(["--no-converged-moves"])
    ).converged_moves
    with pytest.raises(SystemExit):
        parser.parse_args(["--split-criterion", "aicc"])


def test_sumo_drivers_types_option():
    parser = _parser(sumo_drivers_cli)
    three = sumo_drivers_cli.config_from_args(parser.parse_args(["--types", "3"]))
    assert [t.name for t in three.types] == ["assertive", "moderate", "cautious"]
    named = sumo_drivers_cli.config_from_args(
        parser.parse_args(["--types", "cautious,moderate", "--lanes", "3"])
    )
    assert [t.name for t in named.types] == ["cautious", "moderate"]
    assert named.lanes == 3
    # the toolkit's default fit, only seeded
    assert named.fit_config() == replace(FitConfig(), seed=named.seed + 1)


@pytest.mark.parametrize(
    ("name", "mdp"),
    [
        ("driving-sumo", []),
        # cross-sim fits the paper's grid by default
        ("cross-sim", ["--mdp", "kinematic", "--features", "kinematic"]),
        ("sumo-drivers", []),
    ],
)
def test_the_kinematic_resolution_reaches_the_fit(name, mdp):
    cli = CASES[name][0]
    parser = _parser(cli)
    argv = [*mdp, "--cell-length", "2.5", "--dt", "0.5"]
    fit = cli.config_from_args(parser.parse_args(argv)).fit_config()
    assert (fit.cell_length_m, fit.dt_s) == (2.5, 0.5)
    assert fit.gridding()["cell_length_m"] == 2.5
    default = cli.config_from_args(parser.parse_args(mdp)).fit_config()
    assert (default.cell_length_m, default.dt_s) == (None, None)
    with pytest.raises(ValueError, match="--dt"):
        cli.config_from_args(parser.parse_args([*mdp, "--dt", "-1"]))


def test_the_resolution_needs_the_kinematic_mdp():
    parser = _parser(driving_sumo_cli)
    args = parser.parse_args(["--mdp", "paper", "--features", "paper", "--dt", "0.5"])
    with pytest.raises(ValueError, match="--mdp kinematic"):
        driving_sumo_cli.config_from_args(args)


def test_gridworld_dpm_split_merge_option():
    parser = _parser(gridworld_cli)
    assert gridworld_cli.config_from_args(parser.parse_args([])).dpm_split_merge
    off = gridworld_cli.config_from_args(parser.parse_args(["--no-dpm-split-merge"]))
    assert not off.dpm_split_merge


def _summary_dict(text: str) -> dict[str, str]:
    """The ``key: value`` lines of a closing summary, checked for form."""
    lines = text.strip().splitlines()
    assert all(": " in line for line in lines), text
    return dict(line.split(": ", 1) for line in lines)


#: what each experiment's (stand-in) run_experiment returns
FAKE_SUMMARIES = {
    "gridworld": {
        "results": {
            "ten/bcirl": {
                "median_iterations_to_true_k": 2.0,
                "median_sec_to_true_k": 1.5,
                "median_passes_to_true_k": 120.0,
                "found_true_k": 0.75,
                "mean_p_true_k": 0.6,
                "mean_ari": 0.86512,
                "mean_sec_per_iter": 0.0123,
                "not_printed": 1,
            }
        }
    },
    "driving-grid": {"n_demos": 50, "ari": 1.0, "cluster_sizes": [25, 25]},
    "driving-sumo": {"n_demos": 50, "ari": 0.5, "cluster_sizes": [30, 20]},
    "cross-sim": {
        "accuracy": {"rule": {"sumo->highway-env": 0.95}},
        "purity": {"rule": {"sumo": 1.0}},
        "n_clusters": {"rule/sumo": 2},
        "seconds": 12.0,
        "config": {"not": "printed"},
    },
    "sumo-drivers": {"n_demos": 48, "nmi": 0.25, "seconds_fit": 3.5},
}

EXPECTED_LINES = {
    "gridworld": {
        "ten/bcirl.median_iterations_to_true_k": "2",
        "ten/bcirl.median_sec_to_true_k": "1.5",
        "ten/bcirl.median_passes_to_true_k": "120",
        "ten/bcirl.found_true_k": "0.75",
        "ten/bcirl.mean_p_true_k": "0.6",
        "ten/bcirl.mean_ari": "0.8651",
        "ten/bcirl.mean_sec_per_iter": "0.0123",
    },
    "driving-grid": {"n_demos": "50", "cluster_sizes": "25,25", "ari": "1"},
    "driving-sumo": {"n_demos": "50", "cluster_sizes": "30,20", "ari": "0.5"},
    "cross-sim": {
        "accuracy.rule.sumo->highway-env": "0.95",
        "purity.rule.sumo": "1",
        "n_clusters.rule/sumo": "2",
        "seconds": "12",
    },
    "sumo-drivers": {"n_demos": "48", "nmi": "0.25", "seconds_fit": "3.5"},
}


@pytest.mark.parametrize("name", list(CASES))
def test_every_experiment_ends_with_the_same_summary_and_shows_its_stages(
    name, tmp_path, monkeypatch, capsys
) -> None:
    cli = CASES[name][0]

    def fake_run(config, progress=None, **_):
        for done, stage in enumerate(("generate", "fit")):
            progress(stage, done, 2)
        progress("fit", 2, 2)
        return FAKE_SUMMARIES[name]

    monkeypatch.setattr(cli, "run_experiment", fake_run)
    out = tmp_path / "out"
    assert main(["reproduce", name, "--out", str(out)]) == 0
    captured = capsys.readouterr()
    printed = _summary_dict(captured.out)
    assert list(printed)[0] == "experiment" and printed["experiment"] == name
    assert list(printed)[-1] == "report"
    assert printed["report"] == str(out / "report.md")
    body = {k: v for k, v in printed.items() if k not in ("experiment", "report")}
    assert body == EXPECTED_LINES[name]
    assert f"reproduce {name}: generate:" in captured.err
    assert f"reproduce {name}: fit: 100%" in captured.err.replace("\r", "\n")
    # --quiet (after the experiment or before the command): no bar at all
    for argv in (
        ["reproduce", name, "--out", str(out), "--quiet"],
        ["-q", "reproduce", name, "--out", str(out)],
    ):
        assert main(argv) == 0
        captured = capsys.readouterr()
        assert captured.err == "" and _summary_dict(captured.out) == printed


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["gridworld", "--trials", "0"], "--trials"),
        (["driving-grid", "--styles", "reckless"], "reckless"),
        (["driving-sumo", "--controller", "magic"], "magic"),
        (["sumo-drivers", "--types", "4"], "4"),
        (["cross-sim", "--styles", "aggressive"], "two styles"),
    ],
)
def test_an_argument_error_is_one_line_without_a_bar(argv, message, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["reproduce", *argv, "--out", str(out)]) == 2
    captured = capsys.readouterr()
    assert captured.err.startswith("bcirl: error:") and message in captured.err
    assert captured.err.count("\n") == 1 and "\r" not in captured.err
    assert captured.out == "" and not out.exists()


def test_a_small_gridworld_shows_its_trials_and_ends_with_its_summary(
    tmp_path, capsys
) -> None:
    out = tmp_path / "gw"
    argv = ["reproduce", "gridworld", "--out", str(out), "--trials", "2"]
    argv += ["--settings", "paper,ten", "--methods", "bcirl", "--max-iter", "2"]
    assert main([*argv, "--horizon", "6"]) == 0
    captured = capsys.readouterr()
    err = captured.err.replace("\r", "\n")
    assert "reproduce gridworld: paper:   0%" in err and "0/4" in err
    assert "reproduce gridworld: ten: 100%" in err and "4/4" in err
    printed = _summary_dict(captured.out)
    saved = json.loads((out / "summary.json").read_text())["results"]
    for key in ("paper/bcirl", "ten/bcirl"):
        assert float(printed[f"{key}.mean_ari"]) == pytest.approx(
            saved[key]["mean_ari"], abs=1e-3
        )
    assert printed["report"] == str(out / "report.md")


def test_a_small_driving_grid_run_shows_its_stages(tmp_path, capsys) -> None:
    out = tmp_path / "dg"
    argv = ["reproduce", "driving-grid", "--out", str(out), "--episodes", "2"]
    argv += ["--max-iter", "2", "--alphas", "3,4", "--n-cells", "10"]
    assert main(argv) == 0
    captured = capsys.readouterr()
    err = captured.err.replace("\r", "\n")
    labels = [
        line.split(":")[1].strip()
        for line in err.splitlines()
        if line.startswith("reproduce driving-grid:")
    ]
    # the fit's own reports label its stage, "fit (task done/total)"
    stages = [label.split(" (")[0] for label in labels]
    assert list(dict.fromkeys(stages)) == list(
        driving_grid.stages(driving_grid.DrivingGridConfig(alphas=(3, 4)))
    )
    inner = [label for label in labels if label.startswith("fit (")]
    assert "fit (nonparametric 3/3)" in inner  # 2 iterations and the search
    assert any(label.startswith("fit (maxent ") for label in inner)
    assert "5/5" in err
    printed = _summary_dict(captured.out)
    saved = json.loads((out / "summary.json").read_text())
    assert int(printed["n_demos"]) == saved["n_demos"] == 4
    assert printed["cluster_sizes"] == ",".join(
        f"{x:.4g}" for x in saved["cluster_sizes"]
    )
