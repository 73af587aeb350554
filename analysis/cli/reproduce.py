"""``bcirl reproduce NAME``: the paper's experiments, one command each."""

from __future__ import annotations

import argparse
from types import ModuleType

from analysis.experiments import cross_sim, driving_grid, driving_sumo
from analysis.experiments.gridworld import cli as gridworld

#: experiment name -> its module (``add_arguments(parser)``, ``run(args) -> int``;
#: the first line of its docstring is the command's help)
EXPERIMENTS: dict[str, ModuleType] = {
    "gridworld": gridworld,
    "driving-grid": driving_grid,
    "driving-sumo": driving_sumo,
    "cross-sim": cross_sim,
}


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``reproduce`` with one sub-command per experiment."""
    parser = sub.add_parser("reproduce", help="reproduce a paper experiment")
    exp_sub = parser.add_subparsers(dest="experiment", metavar="EXPERIMENT")
    exp_sub.required = True
    for name, module in EXPERIMENTS.items():
        summary = (module.__doc__ or "").splitlines()[0]
        exp_parser = exp_sub.add_parser(name, help=summary)
        module.add_arguments(exp_parser)
        exp_parser.set_defaults(func=module.run)
