"""Simulator driving task: SUMO demonstrations, gridded, clustered by BCIRL.

The paper's "Simulator Driving Task" (Sec. 5) with SUMO in place of Gazebo:
``n_per_style`` demonstrations per style generated headless by
:func:`demo_gen.batch.generate` (``potential`` field or ``rule``-based ego
controllers, constant-speed traffic), gridded into per-demonstration MDPs
(:func:`bcirl.driving.gridding.grid_dataset`), fitted with Nonparametric BCIRL and
the single-reward MaxEnt baseline (:func:`analysis.pipeline.fit_dataset`, with
:data:`FIT`, explicit overrides of :class:`analysis.config.FitConfig`) and
reported (:func:`analysis.report.write_report`).

The scenario is a short version of the toolkit's highway (a 200 m course,
40 cells, with 11 cars at 12 m/s) so that a BCIRL iteration stays cheap (the
cost grows with the reachable (time, cell) pairs, about course length times
horizon); every scenario parameter can be changed on the command line
(``--course-length 300 --n-vehicles 16`` gives longer demonstrations with
more interactions).

Output folder ``OUT``: the run folder (``report.md``, ``summary.json``,
``clusters.csv``, ``figures/``, ``tables/``, ``fit.*``, ``config.json``) and
``OUT/dataset`` (the generated demonstrations). ``OUT`` must not exist or be
empty; the run files appear at once (:func:`analysis.pipeline.save_fit`),
then the dataset moves in and the report is written. While the
demonstrations are generated they live in the hidden sibling folder
``.OUT.dataset-partial``; a run that is interrupted resumes from it when
started again with the same settings (docs/ARCHITECTURE.md, "Conventions").
"""

from __future__ import annotations

import logging
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from analysis.config import FitConfig
from analysis.experiments._common import experiment_fit, plain
from analysis.parallel import Parallel, open_executor
from analysis.pipeline import fit_dataset, save_fit
from analysis.progress import Progress, Stages
from analysis.report import write_report
from analysis.run_folder import check_run_dir_free
from demo_gen.batch import GenerateConfig, generate
from demo_gen.controllers import CONTROLLERS, STYLES
from sumo_scenarios import ScenarioParams

log = logging.getLogger(__name__)

#: this experiment's fit: the toolkit's defaults (:class:`FitConfig`), unchanged
FIT = FitConfig()


@dataclass(frozen=True)
class DrivingSumoConfig:
    """Resolved configuration of ``bcirl reproduce driving-sumo``.

    Attributes:
        out: results folder.
        seed: batch seed of the generation; the fit uses ``seed + 1``.
        controller: ``potential`` (the paper's) or ``rule``.
        styles: styles to demonstrate.
        n_per_style: demonstrations per style.
        workers: simulation processes, then the processes of the held-out
            folds' fits.
        mdp: the driving MDP (``kinematic`` or ``paper``).
        features: its feature set (``None``: the MDP's default).
        alpha: CRP concentration.
        learning_rate: step on the per-step gradient of the EM.
        prior_scale: ``sigma`` of the reward prior (:class:`FitConfig`).
        max_iter: iteration budget of the EM.
        heldout_folds: folds of the held-out evidence (0: none).
        cell_length_m: kinematic MDP: cell length [m] (``None``: its default).
        dt_s: kinematic MDP: decision interval [s] (``None``: its default).
        course_length_m: length of the course [m].
        n_vehicles: other vehicles.
        vehicle_speed_mps: their constant speed [m/s].
    """

    out: str = "results/driving-sumo"
    seed: int = 0
    controller: str = "potential"
    styles: tuple[str, ...] = ("aggressive", "evasive")
    n_per_style: int = 25
    workers: int = 2
    mdp: str = FIT.mdp
    features: str | None = FIT.features
    alpha: float = FIT.alpha
    learning_rate: float | None = FIT.learning_rate
    prior_scale: float | str | None = FIT.prior_scale
    max_iter: int | None = FIT.max_iter
    heldout_folds: int = FIT.heldout_folds
    cell_length_m: float | None = FIT.cell_length_m
    dt_s: float | None = FIT.dt_s
    course_length_m: float = 200.0
    n_vehicles: int = 11
    vehicle_speed_mps: float = 12.0

    def fit_config(self) -> FitConfig:
        """The fit: :data:`FIT` with these settings, seeded ``seed + 1``."""
        return experiment_fit(FIT, self)

    def validate(self) -> None:
        """Raise ``ValueError`` on impossible settings (before any work)."""
        if self.controller not in CONTROLLERS:
            raise ValueError(
                f"unknown controller {self.controller!r}; choose from "
                f"{', '.join(sorted(CONTROLLERS))}"
            )
        unknown = [s for s in self.styles if s not in STYLES]
        if unknown or not self.styles:
            raise ValueError(
                f"unknown or no styles {','.join(unknown)}; choose from "
                f"{','.join(STYLES)}"
            )
        if len(set(self.styles)) != len(self.styles):
            raise ValueError("each style may be named once")
        if self.n_per_style < 1 or self.workers < 1:
            raise ValueError("--episodes (per style) and --workers must be >= 1")
        self.fit_config().validate()
        self.generate_config()  # validates the scenario and generator settings

    def scenario_dict(self) -> dict[str, Any]:
        return {
            "course_length_m": float(self.course_length_m),
            "n_vehicles": int(self.n_vehicles),
            "vehicle_speed_mps": float(self.vehicle_speed_mps),
        }

    def generate_config(self) -> GenerateConfig:
        """The :class:`demo_gen.batch.GenerateConfig` of the demonstrations."""
        return GenerateConfig(
            sim="sumo",
            styles=tuple(self.styles),
            controller=self.controller,
            episodes=int(self.n_per_style),
            seed=int(self.seed),
            scenario=ScenarioParams(**self.scenario_dict()),
            workers=int(self.workers),
        )


def partial_dataset_dir(out: Path) -> Path:
    """Where the demonstrations are generated before they move into ``out``."""
    return out.parent / f".{out.name}.dataset-partial"


#: the stages :func:`run_experiment` reports
STAGES = ("generate", "grid", "fit", "report")


def run_experiment(
    config: DrivingSumoConfig, progress: Progress | None = None
) -> dict[str, Any]:
    """Generate, grid, fit and report; return the summary.

    Args:
        config: the experiment's settings (validated first).
        progress: gets each of :data:`STAGES` as it starts
            (:class:`analysis.progress.Stages`).

    Raises:
        ValueError: bad settings or an output folder that holds something.
    """
    config.validate()
    out = check_run_dir_free(config.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    partial = partial_dataset_dir(out)
    stages = Stages(progress, STAGES)
    stages.start("generate")
    summary = generate(config.generate_config(), partial)
    if summary.n_failed:
        log.warning("%d episodes failed and are left out", summary.n_failed)
    stages.start("grid")
    # the held-out folds are independent fits: on the simulation's workers
    with open_executor(Parallel(workers=config.workers)) as executor:
        fit = fit_dataset(
            summary.dataset, config.fit_config(), stages.fit_progress(), executor
        )
    record = {
        "experiment": "driving-sumo",
        "reproduce": plain(asdict(config)),
        "n_failed_episodes": int(summary.n_failed),
    }
    save_fit(out, fit, out / "dataset", **record)
    os.replace(partial, out / "dataset")  # a rename: the finished dataset moves in
    stages.start("report")
    report = write_report(out)
    stages.finish()
    return report
