"""Drivers the toolkit did not script: SUMO's own driver types, clustered by BCIRL.

``bcirl reproduce sumo-drivers`` (docs/ARCHITECTURE.md, "analysis/"): no
controller of the toolkit drives. SUMO's own car-following and lane-change
models (Krauss, LC2013) drive every vehicle on the scenario's road, with two
or three vType parameter sets that differ no more than real driver types do
(:data:`sumo_scenarios.drivers.DRIVER_TYPES`; or any set from a vType file)
and SUMO's default driver imperfection and speed spread, so drivers vary
within a type as well. :func:`demo_gen.drivers.generate_drivers` runs the
episodes headless with the ``sumo`` binary to FCD and imports them as a user
would (``bcirl import fcd FCD --demonstrators '^(?:assertive|cautious)\\.'
--label-from vtype --vtypes ... --net ...``); the dataset is fitted with the
toolkit's default fit (:class:`analysis.config.FitConfig` as it is, seeded
``seed + 1``; :func:`analysis.pipeline.fit_dataset`) and reported
(:func:`analysis.report.write_report`, with a table of the driver types).

Defaults: a 1.5 km road of five lanes (lane width of
:mod:`bcirl.driving.road`) with a 120 km/h limit; three episodes of 100
vehicles entering at 4000 vehicles per hour, each vehicle driving the whole
course; 24 demonstrators per type (8 per type and episode), the other
vehicles SUMO's default passenger drivers. Every one of these is an option.

Output folder ``OUT`` (must not exist or be empty): the run folder
(``report.md``, ``summary.json``, ``clusters.csv``, ``figures/``,
``tables/``, ``fit.*``, ``config.json``), ``OUT/dataset`` (the imported
demonstrations) and ``OUT/sumo/episode-<k>/`` (each episode's network,
vTypes, routes, ``.sumocfg`` and FCD: ``sumo -c episode.sumocfg`` there runs
it again). The run files appear at once (:func:`analysis.pipeline.save_fit`),
then the dataset and the SUMO files move in and the report is written. Until
then they live in the hidden sibling folder ``.OUT.sumo-drivers-partial``; a
run that is interrupted resumes from it when started again with the same
settings (docs/ARCHITECTURE.md, "Conventions").
"""

from __future__ import annotations

import logging
import os
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import pandas as pd

from analysis.config import FitConfig
from analysis.experiments._common import plain
from analysis.parallel import Parallel, open_executor
from analysis.pipeline import fit_dataset, save_fit
from analysis.progress import Progress, Stages
from analysis.report import write_report
from analysis.run_folder import check_run_dir_free
from bcirl.driving.dataset import Dataset
from bcirl.driving.road import LANE_WIDTH_M, N_LANES
from demo_gen.drivers import DriversConfig, generate_drivers
from sumo_scenarios.drivers import (
    DEFAULT_SPEED_LIMIT_MPS,
    DriversScenario,
    DriverType,
    type_set,
    vtype_attributes,
)

log = logging.getLogger(__name__)

#: the table of the driver types in ``report.md`` (and ``tables/``)
TYPES_TABLE = "Driver types"


@dataclass(frozen=True)
class SumoDriversConfig:
    """Resolved configuration of ``bcirl reproduce sumo-drivers``.

    Attributes:
        out: results folder.
        seed: batch seed of the episodes; the fit uses ``seed + 1``.
        types: the driver types (:func:`sumo_scenarios.drivers.driver_types`).
        n_per_type: demonstrations per type, over all episodes.
        episodes: SUMO runs, each with its own seed.
        n_vehicles: vehicles per episode, demonstrators included.
        flow_vph: rate at which they enter [vehicles per hour].
        course_length_m: length of the road [m].
        lanes: lanes of the road.
        lane_width_m: lane width [m].
        speed_limit_mps: the road's speed limit [m/s].
        workers: SUMO processes at once, then the processes of the held-out
            folds' fits.
        max_iter: iteration budget of the fit; ``None`` = the toolkit's
            default (:class:`analysis.config.FitConfig`).
        heldout_folds: folds of the held-out evidence (0: none).
        cell_length_m: the kinematic MDP's cell length [m]; ``None``: its
            default.
        dt_s: its decision interval [s]; ``None``: its default.
    """

    out: str = "results/sumo-drivers"
    seed: int = 0
    types: tuple[DriverType, ...] = type_set(2)
    n_per_type: int = 24
    episodes: int = 3
    n_vehicles: int = 100
    flow_vph: float = 4000.0
    course_length_m: float = 1500.0
    lanes: int = N_LANES
    lane_width_m: float = LANE_WIDTH_M
    speed_limit_mps: float = DEFAULT_SPEED_LIMIT_MPS
    workers: int = 2
    max_iter: int | None = None
    heldout_folds: int = FitConfig().heldout_folds
    cell_length_m: float | None = None
    dt_s: float | None = None

    def fit_config(self) -> FitConfig:
        """The toolkit's default fit, seeded ``seed + 1`` (``max_iter``, the
        held-out folds and the resolution where given)."""
        fit = replace(
            FitConfig(),
            seed=self.seed + 1,
            heldout_folds=self.heldout_folds,
            cell_length_m=self.cell_length_m,
            dt_s=self.dt_s,
        )
        if self.max_iter is not None:
            fit = replace(fit, max_iter=self.max_iter)
        return fit

    def scenario(self) -> DriversScenario:
        """The road and traffic of each episode (validated)."""
        return DriversScenario(
            course_length_m=float(self.course_length_m),
            n_lanes=self.lanes,
            lane_width_m=float(self.lane_width_m),
            speed_limit_mps=float(self.speed_limit_mps),
            n_vehicles=self.n_vehicles,
            flow_vph=float(self.flow_vph),
        )

    def drivers_config(self) -> DriversConfig:
        """The :class:`demo_gen.drivers.DriversConfig` of the demonstrations."""
        return DriversConfig(
            types=tuple(self.types),
            scenario=self.scenario(),
            n_per_type=self.n_per_type,
            episodes=self.episodes,
            seed=self.seed,
            workers=self.workers,
        )

    def validate(self) -> None:
        """Raise ``ValueError`` on impossible settings (before any work)."""
        self.fit_config().validate()
        self.drivers_config().validate()


def partial_dir(out: Path) -> Path:
    """Where the dataset and SUMO files are made before they move into ``out``."""
    return out.parent / f".{out.name}.sumo-drivers-partial"


def types_table(config: SumoDriversConfig, dataset: Dataset) -> pd.DataFrame:
    """One row per driver type: its vType attributes and its demonstrations.

    Columns: ``type``, each attribute a type sets (empty = SUMO's default),
    ``demonstrations`` (ok ones), ``failed``, and the ok demonstrations'
    ``mean_speed_mps`` and ``lane_changes`` (mean per demonstration).
    """
    scenario = config.scenario()
    episodes = dataset.episodes
    traj = dataset.trajectories
    ego = traj[traj["is_ego"]].sort_values(["episode_id", "t"])
    per_demo = ego.groupby("episode_id").agg(
        speed=("speed", "mean"),
        lane_changes=("lane", lambda lane: int((lane.diff().fillna(0) != 0).sum())),
    )
    rows = []
    for driver in config.types:
        own = episodes[episodes["style"] == driver.name]
        ok_ids = own.loc[own["status"] == "ok", "episode_id"]
        stats = per_demo.reindex(ok_ids)
        row: dict[str, Any] = {"type": driver.name}
        attributes = vtype_attributes(scenario, driver)
        row.update({key: attributes[key] for key, _ in driver.attributes})
        row["demonstrations"] = int(len(ok_ids))
        row["failed"] = int(len(own) - len(ok_ids))
        row["mean_speed_mps"] = round(float(stats["speed"].mean()), 2)
        row["lane_changes"] = round(float(stats["lane_changes"].mean()), 2)
        rows.append(row)
    return pd.DataFrame(rows).fillna("")


#: the stages :func:`run_experiment` reports
STAGES = ("generate", "grid", "fit", "report")


def run_experiment(
    config: SumoDriversConfig, progress: Progress | None = None
) -> dict[str, Any]:
    """Generate, import, fit and report; return the summary.

    The summary is ``summary.json``'s plus ``seconds_generation`` (SUMO runs
    and imports of this call) and ``seconds_fit`` (gridding and fit).

    Args:
        config: the experiment's settings (validated first).
        progress: gets each of :data:`STAGES` as it starts
            (:class:`analysis.progress.Stages`).

    Raises:
        ValueError: bad settings, an output folder that holds something, or
            a SUMO run that failed.
    """
    config.validate()
    out = check_run_dir_free(config.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    partial = partial_dir(out)
    stages = Stages(progress, STAGES)
    stages.start("generate")
    started = time.perf_counter()
    summary = generate_drivers(
        config.drivers_config(), partial / "dataset", partial / "sumo"
    )
    generated = time.perf_counter()
    if summary.n_failed:
        log.warning(
            "%d demonstrations did not drive the whole course and are left out",
            summary.n_failed,
        )
    stages.start("grid")
    # the held-out folds are independent fits: on the simulation's workers
    with open_executor(Parallel(workers=config.workers)) as executor:
        fit = fit_dataset(
            summary.dataset, config.fit_config(), stages.fit_progress(), executor
        )
    fitted = time.perf_counter()
    record = {
        "experiment": "sumo-drivers",
        "reproduce": plain(asdict(config)),
        "demonstrators": config.drivers_config().demonstrators,
        "n_failed_episodes": int(summary.n_failed),
    }
    save_fit(out, fit, out / "dataset", **record)
    table = types_table(config, summary.dataset)
    for name in ("dataset", "sumo"):  # renames: the finished files move in
        os.replace(partial / name, out / name)
    partial.rmdir()
    stages.start("report")
    report = write_report(out, extra_tables={TYPES_TABLE: table})
    stages.finish()
    return {
        **report,
        "seconds_generation": round(generated - started, 2),
        "seconds_fit": round(fitted - generated, 2),
    }
