"""The paper's "Simple Gridworld Task": many seeded trials, two settings.

:func:`run_experiment` runs the trials
(:mod:`analysis.experiments.gridworld.trials`) of a
:class:`~analysis.experiments.gridworld.config.GridworldConfig` and writes
the results folder (:mod:`analysis.experiments.gridworld.report`)
atomically: it appears whole or not at all. Two settings: the paper's (one
demonstration per reward) and ten per reward. Per method and setting the
report gives the iterations needed to find the correct number of clusters
(median and spread), the feature-expectation error against iteration (the
paper's Fig. 1), the number of clusters against iteration, purity and ARI
against the planted reward of each demonstration, and wall seconds.
"""

from __future__ import annotations

import json
from dataclasses import asdict
from typing import Any

from analysis.experiments.gridworld.config import GridworldConfig
from analysis.experiments.gridworld.report import write_results
from analysis.experiments.gridworld.trials import run_trials
from analysis.parallel import SERIAL, Executor
from analysis.progress import Progress
from analysis.run_folder import check_run_dir_free
from bcirl.driving.atomic import atomic_folder, write_atomic


def run_experiment(
    cfg: GridworldConfig,
    progress: Progress | None = None,
    executor: Executor = SERIAL,
) -> dict[str, Any]:
    """Run the trials and write the results folder ``cfg.out``.

    Args:
        cfg: the validated configuration.
        progress: gets the trials done (:func:`run_trials`).
        executor: runs the trials (:mod:`analysis.parallel`; the results do
            not depend on it).

    Returns:
        The content of ``summary.json``.

    Raises:
        ValueError: the results folder exists and is not empty (checked
            before any trial runs, :func:`analysis.run_folder.check_run_dir_free`).
    """
    with atomic_folder(check_run_dir_free(cfg.out)) as tmp:
        trials, iters = run_trials(cfg, progress, executor)
        write_atomic(tmp / "config.json", json.dumps(asdict(cfg), indent=2))
        summary = write_results(cfg, trials, iters, tmp)
    return summary
