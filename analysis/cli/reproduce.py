"""``bcirl reproduce NAME``: the paper's experiments, one command each."""

from __future__ import annotations

import argparse
import importlib

#: experiment name -> module in ``analysis.experiments`` (``add_arguments``, ``run``)
EXPERIMENTS: dict[str, str] = {}
EXPERIMENTS["gridworld"] = "analysis.experiments.gridworld.cli"
EXPERIMENTS["driving-grid"] = "analysis.experiments.driving_grid"
EXPERIMENTS["driving-sumo"] = "analysis.experiments.driving_sumo"
EXPERIMENTS["cross-sim"] = "analysis.experiments.cross_sim"


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``reproduce`` with one sub-command per experiment."""
    parser = sub.add_parser("reproduce", help="reproduce a paper experiment")
    exp_sub = parser.add_subparsers(dest="experiment", metavar="EXPERIMENT")
    exp_sub.required = True
    for name, module_name in EXPERIMENTS.items():
        module = importlib.import_module(module_name)
        summary = (module.__doc__ or "").splitlines()[0]
        exp_parser = exp_sub.add_parser(name, help=summary)
        module.add_arguments(exp_parser)
        exp_parser.set_defaults(func=module.run)
