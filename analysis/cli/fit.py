"""``bcirl fit`` and ``bcirl classify``: dataset folder -> grid -> fit -> run folder.

* ``bcirl fit DATASET --method M --seed S --out RUN``:
  :func:`~bcirl.driving.dataset.read_dataset` ->
  :func:`~bcirl.driving.gridding.grid_dataset` ->
  :func:`analysis.runs.fit_gridded` -> :func:`analysis.runs.save_run`. The resolved
  :class:`FitConfig` (plus the dataset path and gridding options, so that the
  run can be re-gridded) is saved as the run's ``config.json``.
* ``bcirl classify RUN DATASET [--out FILE.csv]``: grids the new
  demonstrations as the run's config says and prints (or writes) the posterior
  over the run's clusters per episode.

Bad input raises ``ValueError`` before anything is written.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

log = logging.getLogger(__name__)

FEATURE_SETS = ("paper", "rich")


@dataclass(frozen=True)
class FitConfig:
    """Resolved arguments of ``bcirl fit``.

    Attributes:
        dataset: the dataset folder (absolute path).
        method: ``nonparametric``, ``parametric`` or ``maxent``.
        out: the run folder to create (absolute path).
        seed: seed of the fit's ``np.random.default_rng``.
        k: number of clusters (``parametric`` only).
        alpha: CRP concentration (``nonparametric`` only).
        features: feature set of the gridding, ``paper`` or ``rich``.
        learning_rate: gradient step (``None``: the estimator's default).
        max_iter: iteration budget (``None``: the estimator's default).
        split_merge: nonparametric BCIRL proposes a split and a merge per
            iteration (:class:`bcirl.estimators.NonparametricBCIRL`).
    """

    dataset: str
    method: str
    out: str
    seed: int = 0
    k: int | None = None
    alpha: float = 3.0
    features: str = "paper"
    learning_rate: float | None = None
    max_iter: int | None = None
    split_merge: bool = False

    def validate(self) -> None:
        """Raise ``ValueError`` on impossible arguments (before any work)."""
        from analysis.runs import check_run_dir_free, validate_method

        validate_method(self.method, self.k)
        if self.features not in FEATURE_SETS:
            raise ValueError(
                f"unknown feature set {self.features!r}; choose paper or rich"
            )
        if not self.alpha > 0:
            raise ValueError(f"alpha must be > 0, got {self.alpha}")
        if self.learning_rate is not None and not self.learning_rate > 0:
            raise ValueError(f"--lr must be > 0, got {self.learning_rate}")
        if self.max_iter is not None and self.max_iter < 1:
            raise ValueError(f"--max-iter must be >= 1, got {self.max_iter}")
        if self.split_merge and self.method != "nonparametric":
            raise ValueError("--split-merge needs --method nonparametric")
        check_run_dir_free(self.out)

    def gridding(self) -> dict[str, Any]:
        """Keyword arguments of :func:`bcirl.driving.gridding.grid_dataset`."""
        return {"feature_set": self.features}

    def estimator_params(self) -> dict[str, Any]:
        """Estimator arguments given on the command line."""
        params: dict[str, Any] = {}
        if self.learning_rate is not None:
            params["learning_rate"] = self.learning_rate
        if self.max_iter is not None:
            params["max_iter"] = self.max_iter
        if self.split_merge:
            params["split_merge"] = True
        return params


@dataclass(frozen=True)
class ClassifyConfig:
    """Resolved arguments of ``bcirl classify``.

    Attributes:
        run: the run folder.
        dataset: the dataset folder with the new demonstrations.
        out: CSV file to write (``None``: print only).
    """

    run: str
    dataset: str
    out: str | None = None


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``fit`` and ``classify`` to the ``bcirl`` parser."""
    fit = sub.add_parser(
        "fit",
        help="grid a dataset and fit BCIRL (plus a MaxEnt baseline) into a run folder",
        description="Grid the demonstrations of DATASET into MDPs, fit the method and "
        "single-reward MaxEnt IRL as its baseline, and write the run folder RUN.",
    )
    fit.add_argument("dataset", metavar="DATASET", help="dataset folder")
    fit.add_argument(
        "--method", required=True, help="nonparametric, parametric or maxent"
    )
    fit.add_argument("--k", type=int, default=None, help="clusters (parametric)")
    fit.add_argument("--alpha", type=float, default=3.0, help="CRP concentration")
    fit.add_argument("--features", default="paper", help="feature set: paper or rich")
    fit.add_argument("--lr", type=float, default=None, help="learning rate")
    fit.add_argument("--max-iter", type=int, default=None, help="iteration budget")
    fit.add_argument(
        "--split-merge",
        action="store_true",
        help="nonparametric: propose a split and a merge of clusters per iteration",
    )
    fit.add_argument("--seed", type=int, required=True, help="random seed")
    fit.add_argument("--out", required=True, metavar="RUN", help="run folder to create")
    fit.set_defaults(func=run_fit)

    cls = sub.add_parser(
        "classify",
        help="posterior over a run's clusters for new demonstrations",
        description="Grid the demonstrations of DATASET as the run was gridded and "
        "give each episode's posterior over the run's clusters.",
    )
    cls.add_argument("run", metavar="RUN", help="run folder written by bcirl fit")
    cls.add_argument("dataset", metavar="DATASET", help="dataset folder")
    cls.add_argument("--out", default=None, metavar="FILE.csv", help="CSV to write")
    cls.set_defaults(func=run_classify)


def fit_config_from_args(args: argparse.Namespace) -> FitConfig:
    """The :class:`FitConfig` of parsed ``bcirl fit`` arguments."""
    return FitConfig(
        dataset=str(Path(args.dataset).resolve()),
        method=str(args.method),
        out=str(Path(args.out).resolve()),
        seed=int(args.seed),
        k=args.k,
        alpha=float(args.alpha),
        features=str(args.features),
        learning_rate=args.lr,
        max_iter=args.max_iter,
        split_merge=bool(args.split_merge),
    )


def fit_dataset(config: FitConfig) -> Path:
    """Run ``bcirl fit``: read, grid, fit, save. Returns the run folder.

    Raises:
        ValueError: bad arguments or data; nothing is written then.
    """
    from analysis.runs import fit_gridded, run_config, save_run
    from bcirl.driving.dataset import read_dataset
    from bcirl.driving.gridding import grid_dataset

    config.validate()
    dataset = read_dataset(config.dataset)
    gridded = grid_dataset(dataset, **config.gridding())
    if gridded.demos.n_demos == 0:
        raise ValueError(f"dataset {config.dataset} has no demonstrations")
    outcome = fit_gridded(
        gridded,
        config.method,
        alpha=config.alpha,
        k=config.k,
        seed=config.seed,
        **config.estimator_params(),
    )
    args = {k: v for k, v in asdict(config).items() if k != "dataset"}
    saved = run_config(
        config.dataset, config.gridding(), gridded, outcome, command="fit", **args
    )
    return save_run(config.out, outcome, saved)


def run_fit(args: argparse.Namespace) -> int:
    """Handler of ``bcirl fit``; returns the exit status."""
    from analysis.runs import load_run

    config = fit_config_from_args(args)
    run_dir = fit_dataset(config)
    outcome = load_run(run_dir).outcome
    model, base = outcome.model, outcome.baseline
    print(
        f"{run_dir}: {outcome.method}, {outcome.n_demos} demos, "
        f"{model.n_clusters} clusters after {model.history.n_iterations} iterations; "
        f"mean loglik {model.map_loglik.mean():.3f} "
        f"(MaxEnt {base.map_loglik.mean():.3f})"
    )
    return 0


def classify_dataset(config: ClassifyConfig) -> pd.DataFrame:
    """Posterior over the run's clusters for each episode of ``config.dataset``.

    Returns:
        One row per episode: ``episode_id``, ``style``, ``cluster`` (MAP),
        ``posterior`` (of the MAP cluster), then ``p_cluster_j`` per cluster.

    Raises:
        ValueError: bad run or dataset, or features that differ from the run's.
    """
    from analysis.runs import cluster_posterior, grid_like_run, load_run
    from bcirl.driving.dataset import read_dataset

    if config.out is not None and Path(config.out).exists():
        raise ValueError(
            f"output {config.out} already exists; refusing to overwrite it"
        )
    run = load_run(config.run)
    gridded = grid_like_run(run.config, read_dataset(config.dataset))
    if gridded.demos.n_demos == 0:
        raise ValueError(f"dataset {config.dataset} has no demonstrations")
    if tuple(gridded.feature_names) != run.outcome.feature_names:
        raise ValueError("the dataset was gridded into other features than the run's")
    post = cluster_posterior(gridded.batch, gridded.demos, run)
    labels = np.argmax(post, axis=1)
    table = pd.DataFrame(
        {
            "episode_id": list(gridded.episode_ids),
            "style": [s if s is not None else "" for s in gridded.styles],
            "cluster": labels,
            "posterior": post[np.arange(len(labels)), labels],
        }
    )
    for j in range(post.shape[1]):
        table[f"p_cluster_{j}"] = post[:, j]
    return table


def run_classify(args: argparse.Namespace) -> int:
    """Handler of ``bcirl classify``; returns the exit status."""
    config = ClassifyConfig(
        run=str(Path(args.run).resolve()),
        dataset=str(Path(args.dataset).resolve()),
        out=None if args.out is None else str(Path(args.out).resolve()),
    )
    table = classify_dataset(config)
    if config.out is not None:
        out = Path(config.out)
        sidecar = out.with_suffix(".config.json")
        if sidecar.exists():
            raise ValueError(f"output {sidecar} already exists; refusing to overwrite")
        _write_atomic(out, table.to_csv(index=False, float_format="%.6g"))
        _write_atomic(
            sidecar,
            json.dumps({"command": "classify", **asdict(config)}, indent=2) + "\n",
        )
    sys.stdout.write(table.to_string(index=False, float_format=lambda v: f"{v:.4f}"))
    sys.stdout.write("\n")
    return 0


def _write_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
