"""``bcirl reproduce``'s options (:mod:`analysis.cli.reproduce`)."""

from __future__ import annotations

import argparse
from dataclasses import replace

import pytest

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
