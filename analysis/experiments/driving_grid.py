"""Gridworld driving task: scripted drivers on the five-lane grid, clustered by BCIRL.

The paper's "Gridworld Driving Task" (Sec. 5): 25 aggressive and 25 evasive
demonstrations from the scripted stochastic policies of
:mod:`demo_gen.scripted`, no simulator. They are written as a dataset
folder (ego at cell centres, with the traffic), gridded back with
:func:`bcirl.driving.gridding.grid_dataset`, fitted with Nonparametric BCIRL and the
single-reward MaxEnt baseline (:func:`analysis.pipeline.fit_dataset`) and
reported (:func:`analysis.report.write_report`) with an alpha-sweep table
(``alpha`` from 3 to 10 -> ``main_clusters``). The fit's settings are
:data:`FIT`, explicit overrides of :class:`analysis.config.FitConfig`.

The defaults are the paper's setting (two styles, ``paper`` features). For
the three-style variant use ``--styles aggressive,evasive,passive --features
rich --lr 0.5``: the ``paper`` contexts do not tell the passive driver from
the evasive one well, and the ``rich`` set, with its larger feature counts per
step, needs the smaller step.

Output folder ``OUT``: the run folder (``report.md``, ``summary.json``,
``clusters.csv``, ``figures/``, ``tables/``, ``fit.*``, ``config.json``) and
``OUT/dataset`` (the demonstrations), built in a temporary sibling folder
and renamed into place (:func:`bcirl.driving.atomic.atomic_folder`); the
report is written into it then. ``OUT`` must not exist or be empty
(docs/ARCHITECTURE.md, "Conventions").
"""

from __future__ import annotations

import logging
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pandas as pd

from analysis.config import FitConfig
from analysis.experiments._common import experiment_fit, plain
from analysis.figures import plot_sweep
from analysis.metrics import cluster_scores, main_cluster_count
from analysis.outcome import EstimatorResult
from analysis.parallel import SERIAL, Executor, one_library_thread
from analysis.pipeline import (
    build_estimator,
    fit_dataset,
    resolve_prior_scale,
    write_fit,
)
from analysis.progress import Progress, Stages
from analysis.report import write_report
from analysis.run_folder import check_run_dir_free
from bcirl.driving.atomic import atomic_folder
from bcirl.driving.dataset import make_manifest, read_dataset, write_dataset
from bcirl.driving.gridding import GriddedDataset
from demo_gen.scripted import (
    STYLES,
    ScriptedConfig,
    episodes_to_tables,
    generate_demonstrations,
)

log = logging.getLogger(__name__)

DEFAULT_ALPHAS: tuple[float, ...] = (3, 4, 5, 6, 7, 8, 9, 10)

#: this experiment's fit: the toolkit's defaults with the values it has used
FIT = replace(
    FitConfig(),
    mdp="paper",
    features="paper",
    learning_rate=1.0,
    prior_scale=0.5,
    max_iter=60,
)

SWEEP_TITLE = "Alpha sweep (main clusters against the CRP concentration)"


@dataclass(frozen=True)
class DrivingGridConfig:
    """Resolved configuration of ``bcirl reproduce driving-grid``.

    Attributes:
        out: results folder.
        seed: seeds the demonstrations (``seed``) and the fits (``seed + 1``).
        styles: scripted styles (``demo_gen.scripted.STYLES``).
        n_per_style: demonstrations per style.
        features: ``paper`` or ``rich``.
        alpha: CRP concentration of the main fit.
        learning_rate: step on the per-step gradient (BCIRL and MaxEnt).
        prior_scale: standard deviation of a fresh cluster's weights.
        max_iter: iteration budget of every fit.
        heldout_folds: folds of the held-out evidence (0: none).
        alphas: the alpha sweep (empty: no sweep).
        n_cells: columns of the scripted course (goal included).
        n_vehicles: other vehicles per episode.
    """

    out: str = "results/driving-grid"
    seed: int = 0
    styles: tuple[str, ...] = ("aggressive", "evasive")
    n_per_style: int = 25
    mdp: str = FIT.mdp
    features: str | None = FIT.features
    alpha: float = FIT.alpha
    learning_rate: float | None = FIT.learning_rate
    prior_scale: float | str | None = FIT.prior_scale
    max_iter: int | None = FIT.max_iter
    heldout_folds: int = FIT.heldout_folds
    alphas: tuple[float, ...] = DEFAULT_ALPHAS
    n_cells: int = 50
    n_vehicles: int = 12

    def fit_config(self) -> FitConfig:
        """The main fit: :data:`FIT` with these settings, seeded ``seed + 1``."""
        return experiment_fit(FIT, self)

    def validate(self) -> None:
        """Raise ``ValueError`` on impossible settings (before any work)."""
        unknown = [s for s in self.styles if s not in STYLES]
        if unknown or not self.styles:
            choices = ",".join(STYLES)
            named = ",".join(unknown)
            raise ValueError(f"unknown or no styles {named}; choose from {choices}")
        if len(set(self.styles)) != len(self.styles):
            raise ValueError("each style may be named once")
        if self.n_per_style < 1:
            raise ValueError("episodes per style (--episodes) must be >= 1")
        self.fit_config().validate()
        if any(not a > 0 for a in self.alphas):
            raise ValueError("every alpha of the sweep must be > 0")
        if self.n_cells < 8 or self.n_vehicles < 0:
            raise ValueError("--n-cells must be >= 8 and --vehicles >= 0")


def _sweep_fit(shared: tuple[Any, dict[str, Any], int], alpha: float) -> tuple:
    """One sweep fit: ``(labels, demo_loglik, n_clusters, n_iterations)``.

    Args:
        shared: ``(gridded, estimator_params, seed)``.
        alpha: its CRP concentration.
    """
    gridded, params, seed = shared
    est = build_estimator(
        "nonparametric", {"alpha": float(alpha), "random_state": seed, **params}
    )
    with one_library_thread():
        est.fit(gridded.batch, gridded.demos)
    return (
        est.labels_,
        est.demo_loglik_,
        int(est.reward_weights_.shape[0]),
        len(est.history_),
    )


def alpha_sweep(
    gridded: GriddedDataset,
    alphas: tuple[float, ...],
    fit: FitConfig,
    done: dict[float, EstimatorResult] | None = None,
    executor: Executor = SERIAL,
) -> pd.DataFrame:
    """One Nonparametric-BCIRL fit per ``alpha``: main clusters and scores.

    Args:
        gridded: the gridded dataset.
        alphas: the CRP concentrations.
        fit: every other setting of the fits (its seed seeds each one).
        done: fits already made, by alpha.
        executor: runs the fits still to make (:mod:`analysis.parallel`;
            every fit has the seed ``fit.seed``, so the table does not
            depend on it).

    Returns:
        One row per alpha: ``alpha``, ``main_clusters``, ``n_clusters``,
        ``purity``, ``ari``, ``mean_loglik``, ``iterations``.
    """
    known = [i for i, s in enumerate(gridded.styles) if s is not None]
    truth = [gridded.styles[i] for i in known]
    done = done or {}
    todo = [float(a) for a in alphas if float(a) not in done]
    # only what the fits read travels to the workers
    shared = (
        SimpleNamespace(batch=gridded.batch, demos=gridded.demos),
        resolve_prior_scale(fit.estimator_params(), gridded.batch, gridded.demos),
        fit.seed,
    )
    fitted = dict(zip(todo, executor.map(_sweep_fit, shared, todo), strict=True))
    rows = []
    for alpha in alphas:
        result = done.get(float(alpha))
        if result is not None:
            labels, loglik = result.labels, result.demo_loglik
            n_clusters, n_iter = result.n_clusters, result.history.n_iterations
        else:
            labels, loglik, n_clusters, n_iter = fitted[float(alpha)]
        row = {
            "alpha": float(alpha),
            "main_clusters": main_cluster_count(labels),
            "n_clusters": n_clusters,
        }
        if known:
            scores = cluster_scores(truth, labels[known])
            row.update(purity=scores["purity"], ari=scores["ari"])
        row["mean_loglik"] = float(loglik[np.arange(labels.shape[0]), labels].mean())
        row["iterations"] = n_iter
        rows.append(row)
        log.info("alpha %g: %d main clusters", alpha, row["main_clusters"])
    return pd.DataFrame(rows)


def _report(out: Path, sweep: pd.DataFrame | None) -> dict[str, Any]:
    """Write the report of the run folder ``out``, with the sweep if any."""
    if sweep is None or not len(sweep):
        return write_report(out)
    png = plot_sweep(
        sweep,
        "alpha",
        ["main_clusters", "n_clusters"],
        out / "figures" / "alpha_sweep.png",
        title="Nonparametric BCIRL: clusters against alpha",
    )
    return write_report(
        out,
        extra_tables={SWEEP_TITLE: sweep},
        extra_figures={"Clusters against alpha": png},
    )


def stages(config: DrivingGridConfig) -> tuple[str, ...]:
    """The stages :func:`run_experiment` reports (``sweep`` where it has one)."""
    sweep = ("sweep",) if config.alphas else ()
    return ("generate", "grid", "fit", *sweep, "report")


def run_experiment(
    config: DrivingGridConfig,
    progress: Progress | None = None,
    executor: Executor = SERIAL,
) -> dict[str, Any]:
    """Generate, write, grid, fit and report; return the summary.

    Args:
        config: the experiment's settings (validated first).
        progress: gets each of :func:`stages` as it starts
            (:class:`analysis.progress.Stages`).
        executor: runs the held-out folds and the sweep's fits
            (:mod:`analysis.parallel`; the results do not depend on it).

    Raises:
        ValueError: bad settings or an output folder that holds something.
    """
    config.validate()
    out = check_run_dir_free(config.out)
    fit_config = config.fit_config()
    world = ScriptedConfig(n_cells=config.n_cells, n_vehicles=config.n_vehicles)
    rng = np.random.default_rng(config.seed)
    steps = Stages(progress, stages(config))
    steps.start("generate")
    t0 = time.perf_counter()
    episodes = generate_demonstrations(
        world, {s: config.n_per_style for s in config.styles}, rng
    )
    trajectories, table = episodes_to_tables(world, episodes, seed=config.seed)
    manifest = make_manifest(
        scenario={"kind": "scripted-grid", **asdict(world)},
        generator={
            "styles": list(config.styles),
            "n_per_style": config.n_per_style,
            "seed": config.seed,
        },
    )
    with atomic_folder(out) as tmp:
        write_dataset(tmp / "dataset", trajectories, table, manifest)
        steps.start("grid")
        fit = fit_dataset(
            read_dataset(tmp / "dataset"),
            fit_config,
            steps.fit_progress(),
            executor=executor,
        )
        log.info(
            "generated, gridded and fitted %d demonstrations in %.1f s",
            fit.gridded.n_demos,
            time.perf_counter() - t0,
        )
        sweep = None
        if config.alphas:
            steps.start("sweep")
            sweep = alpha_sweep(
                fit.gridded,
                config.alphas,
                fit_config,
                done={float(config.alpha): fit.outcome.model},
                executor=executor,
            )
        record = {"experiment": "driving-grid", "reproduce": plain(asdict(config))}
        write_fit(tmp, fit, tmp / "dataset", **record)
    steps.start("report")
    report = _report(out, sweep)
    steps.finish()
    return report
