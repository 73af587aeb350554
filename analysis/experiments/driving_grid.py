"""Gridworld driving task: scripted drivers on the five-lane grid, clustered by BCIRL.

The paper's "Gridworld Driving Task" (Sec. 5): 25 aggressive and 25 evasive
demonstrations from the scripted stochastic policies of
:mod:`demo_gen.scripted`, no simulator. They are written as a dataset
folder (ego at cell centres, with the traffic), gridded back with
:func:`bcirl.driving.gridding.grid_dataset`, fitted with Nonparametric BCIRL and the
single-reward MaxEnt baseline (:func:`analysis.runs.fit_gridded`) and reported
(:func:`analysis.report.write_report`) with an alpha-sweep table (``alpha``
from 3 to 10 -> ``main_clusters``).

The defaults are the paper's setting (two styles, ``paper`` features). For
the three-style variant use ``--styles aggressive,evasive,passive --features
rich --lr 0.5``: the ``paper`` contexts do not tell the passive driver from
the evasive one well, and the ``rich`` set, with its larger feature counts per
step, needs the smaller step.

Output folder ``OUT``: the run folder (``report.md``, ``summary.json``,
``clusters.csv``, ``figures/``, ``tables/``, ``fit.*``, ``config.json``) and
``OUT/dataset`` (the demonstrations). ``OUT`` must not exist or be empty.
"""

from __future__ import annotations

import argparse
import logging
import os
import shutil
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from analysis.experiments._common import add_fit_arguments

log = logging.getLogger(__name__)

DEFAULT_ALPHAS: tuple[float, ...] = (3, 4, 5, 6, 7, 8, 9, 10)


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
        alphas: the alpha sweep (empty: no sweep).
        n_cells: columns of the scripted course (goal included).
        n_vehicles: other vehicles per episode.
    """

    out: str = "results/driving-grid"
    seed: int = 0
    styles: tuple[str, ...] = ("aggressive", "evasive")
    n_per_style: int = 25
    features: str = "paper"
    alpha: float = 3.0
    learning_rate: float = 1.0
    prior_scale: float = 0.5
    max_iter: int = 60
    alphas: tuple[float, ...] = DEFAULT_ALPHAS
    n_cells: int = 50
    n_vehicles: int = 12

    def validate(self) -> None:
        """Raise ``ValueError`` on impossible settings (before any work)."""
        from bcirl.driving.features import FEATURE_SETS
        from demo_gen.scripted import STYLES

        unknown = [s for s in self.styles if s not in STYLES]
        if unknown or not self.styles:
            choices = ",".join(STYLES)
            named = ",".join(unknown)
            raise ValueError(f"unknown or no styles {named}; choose from {choices}")
        if len(set(self.styles)) != len(self.styles):
            raise ValueError("each style may be named once")
        if self.features not in FEATURE_SETS:
            raise ValueError(f"unknown feature set {self.features!r}")
        if self.n_per_style < 1:
            raise ValueError("n-per-style must be >= 1")
        if self.max_iter < 1:
            raise ValueError("max-iter must be >= 1")
        for name in ("alpha", "learning_rate", "prior_scale"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0")
        if any(not a > 0 for a in self.alphas):
            raise ValueError("every alpha of the sweep must be > 0")
        if self.n_cells < 8 or self.n_vehicles < 0:
            raise ValueError("n-cells must be >= 8 and n-vehicles >= 0")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``bcirl reproduce driving-grid``."""
    d = DrivingGridConfig()
    parser.add_argument("--out", default=d.out, help="results folder (new or empty)")
    parser.add_argument("--seed", type=int, default=d.seed, help="random seed")
    parser.add_argument(
        "--styles",
        default=",".join(d.styles),
        help="comma-separated scripted styles (aggressive,evasive[,passive])",
    )
    parser.add_argument(
        "--n-per-style",
        type=int,
        default=d.n_per_style,
        help="demonstrations per style",
    )
    add_fit_arguments(parser, d)
    parser.add_argument(
        "--alphas",
        default=",".join(f"{a:g}" for a in d.alphas),
        help="alpha sweep, comma-separated ('' for none)",
    )
    parser.add_argument(
        "--n-cells", type=int, default=d.n_cells, help="columns of the course"
    )
    parser.add_argument(
        "--n-vehicles",
        type=int,
        default=d.n_vehicles,
        help="other vehicles per episode",
    )


def _floats(text: str, name: str) -> tuple[float, ...]:
    try:
        return tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise ValueError(f"{name} must be numbers and commas: {text!r}") from None


def config_from_args(args: argparse.Namespace) -> DrivingGridConfig:
    """The resolved config of the parsed arguments (validated)."""
    config = DrivingGridConfig(
        out=args.out,
        seed=args.seed,
        styles=tuple(s.strip() for s in args.styles.split(",") if s.strip()),
        n_per_style=args.n_per_style,
        features=args.features,
        alpha=args.alpha,
        learning_rate=args.lr,
        prior_scale=args.prior_scale,
        max_iter=args.max_iter,
        alphas=_floats(args.alphas, "alphas"),
        n_cells=args.n_cells,
        n_vehicles=args.n_vehicles,
    )
    config.validate()
    return config


def run(args: argparse.Namespace) -> int:
    """Handler of ``bcirl reproduce driving-grid``; prints the summary."""
    import json

    summary = run_experiment(config_from_args(args))
    keys = (
        "n_demos",
        "main_clusters",
        "n_clusters",
        "purity",
        "ari",
        "mean_loglik_bcirl",
        "mean_loglik_maxent",
        "sec_per_iter_bcirl",
        "sec_per_iter_maxent",
        "iterations",
        "exact_step_share",
    )
    print(json.dumps({k: summary.get(k) for k in keys}, indent=1))
    return 0


def estimator_params(config: Any) -> dict[str, Any]:
    """Nonparametric-BCIRL parameters shared by the main fit and the sweep."""
    return {
        "learning_rate": config.learning_rate,
        "prior_scale": config.prior_scale,
        "max_iter": config.max_iter,
    }


def alpha_sweep(
    gridded: Any,
    alphas: tuple[float, ...],
    seed: int,
    params: dict[str, Any],
    done: dict[float, Any] | None = None,
) -> pd.DataFrame:
    """One Nonparametric-BCIRL fit per ``alpha``: main clusters and scores.

    Args:
        gridded: the gridded dataset.
        alphas: the CRP concentrations.
        seed: seed of every fit's generator.
        params: further estimator parameters.
        done: fits already made, by alpha (``analysis.runs.EstimatorResult``).

    Returns:
        One row per alpha: ``alpha``, ``main_clusters``, ``n_clusters``,
        ``purity``, ``ari``, ``mean_loglik``, ``iterations``.
    """
    from analysis.metrics import cluster_scores, main_cluster_count
    from bcirl.estimators import NonparametricBCIRL

    known = [i for i, s in enumerate(gridded.styles) if s is not None]
    truth = [gridded.styles[i] for i in known]
    rows = []
    for alpha in alphas:
        fit = (done or {}).get(float(alpha))
        if fit is not None:
            labels, loglik = fit.labels, fit.demo_loglik
            n_clusters, n_iter = fit.n_clusters, fit.history.n_iterations
        else:
            est = NonparametricBCIRL(alpha=float(alpha), **params).fit(
                gridded.batch, gridded.demos, rng=np.random.default_rng(seed)
            )
            labels, loglik = est.labels_, est.demo_loglik_
            n_clusters, n_iter = int(est.reward_weights_.shape[0]), len(est.history_)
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


def finish_run(
    out: Path,
    dataset_tmp: Path,
    gridded: Any,
    outcome: Any,
    config: dict[str, Any],
    gridding: dict[str, Any],
    sweep: pd.DataFrame | None,
) -> dict[str, Any]:
    """Save the run folder at ``out``, move the dataset into it, write the report."""
    from analysis.figures import plot_sweep
    from analysis.report import write_report
    from analysis.runs import run_config, save_run

    dataset_dir = out / "dataset"
    saved = run_config(dataset_dir, gridding, gridded, outcome, **config)
    save_run(out, outcome, saved)
    os.replace(dataset_tmp, dataset_dir)
    tables, figures = {}, {}
    if sweep is not None and len(sweep):
        tables["Alpha sweep (main clusters against the CRP concentration)"] = sweep
        with tempfile.TemporaryDirectory() as tmp:
            png = plot_sweep(
                sweep,
                "alpha",
                ["main_clusters", "n_clusters"],
                Path(tmp) / "alpha_sweep.png",
                title="Nonparametric BCIRL: clusters against alpha",
            )
            figures["Clusters against alpha"] = png
            return write_report(
                out, extra_tables=tables, gridded=gridded, extra_figures=figures
            )
    return write_report(out, extra_tables=tables, gridded=gridded)


def run_experiment(config: DrivingGridConfig) -> dict[str, Any]:
    """Generate, write, grid, fit and report; return the summary.

    Raises:
        ValueError: bad settings or an output folder that holds something.
    """
    from analysis.runs import check_run_dir_free, fit_gridded
    from bcirl.driving.dataset import make_manifest, read_dataset, write_dataset
    from bcirl.driving.gridding import grid_dataset
    from demo_gen.scripted import (
        ScriptedConfig,
        episodes_to_tables,
        generate_demonstrations,
    )

    config.validate()
    out = check_run_dir_free(config.out)
    world = ScriptedConfig(n_cells=config.n_cells, n_vehicles=config.n_vehicles)
    rng = np.random.default_rng(config.seed)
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
    out.parent.mkdir(parents=True, exist_ok=True)
    dataset_tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.dataset-", dir=out.parent))
    try:
        write_dataset(dataset_tmp / "dataset", trajectories, table, manifest)
        dataset = read_dataset(dataset_tmp / "dataset")
        gridding = {"feature_set": config.features}
        gridded = grid_dataset(dataset, **gridding)
        log.info(
            "generated and gridded %d demonstrations in %.1f s",
            gridded.n_demos,
            time.perf_counter() - t0,
        )
        params = estimator_params(config)
        outcome = fit_gridded(
            gridded, "nonparametric", alpha=config.alpha, seed=config.seed + 1, **params
        )
        sweep = None
        if config.alphas:
            sweep = alpha_sweep(
                gridded,
                config.alphas,
                config.seed + 1,
                params,
                done={float(config.alpha): outcome.model},
            )
        record = {"experiment": "driving-grid", "reproduce": _plain(asdict(config))}
        return finish_run(
            out, dataset_tmp / "dataset", gridded, outcome, record, gridding, sweep
        )
    finally:
        shutil.rmtree(dataset_tmp, ignore_errors=True)


def _plain(d: dict[str, Any]) -> dict[str, Any]:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}
