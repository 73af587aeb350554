"""``bcirl reproduce NAME``: the paper's experiments, one command each.

One module per experiment: :mod:`.gridworld`, :mod:`.driving_grid`,
:mod:`.driving_sumo`, :mod:`.cross_sim` and :mod:`.sumo_drivers` each define
``add_arguments(parser)``, ``config_from_args(args)`` (the experiment's frozen
config, from :mod:`analysis.experiments`) and ``run(args) -> int``, which runs
the experiment's ``run_experiment(config, progress)`` with a progress bar and
prints its summary; :mod:`._options` holds the options the driving
experiments share, the bar and the summary's form.
"""

from __future__ import annotations

import argparse
from types import ModuleType

from analysis.cli._progress import add_quiet
from analysis.cli.reproduce import (
    cross_sim,
    driving_grid,
    driving_sumo,
    gridworld,
    sumo_drivers,
)

#: experiment name -> its module (``add_arguments(parser)``, ``run(args) -> int``;
#: the first line of its docstring is the command's help)
EXPERIMENTS: dict[str, ModuleType] = {
    "gridworld": gridworld,
    "driving-grid": driving_grid,
    "driving-sumo": driving_sumo,
    "cross-sim": cross_sim,
    "sumo-drivers": sumo_drivers,
}


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``reproduce`` with one sub-command per experiment."""
    parser = sub.add_parser("reproduce", help="reproduce a paper experiment")
    add_quiet(parser)
    exp_sub = parser.add_subparsers(dest="experiment", metavar="EXPERIMENT")
    exp_sub.required = True
    for name, module in EXPERIMENTS.items():
        summary = (module.__doc__ or "").splitlines()[0]
        exp_parser = exp_sub.add_parser(name, help=summary)
        module.add_arguments(exp_parser)
        add_quiet(exp_parser)
        exp_parser.set_defaults(func=module.run)
