"""``bcirl fit DATASET --method M --seed S --out RUN``: dataset folder -> run folder.

:func:`~bcirl.driving.dataset.read_dataset` ->
:func:`analysis.pipeline.fit_dataset` -> :func:`analysis.pipeline.save_fit`.
The option defaults are :class:`analysis.config.FitConfig`'s; the resolved
options are saved in the run's ``config.json`` (with the dataset's path
relative to the run folder and the gridding, so that ``bcirl classify``
grids new data the same way; docs/ARCHITECTURE.md, "Run folder").

Bad input raises ``ValueError`` before anything is written.
"""

from __future__ import annotations

import argparse
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

from analysis.config import FitConfig
from analysis.pipeline import fit_dataset, save_fit
from analysis.run_folder import check_run_dir_free, load_run
from bcirl.driving.atomic import output_lock
from bcirl.driving.dataset import read_dataset

_DEFAULTS = FitConfig()


@dataclass(frozen=True)
class FitCommandConfig:
    """Resolved arguments of ``bcirl fit``.

    Attributes:
        dataset: the dataset folder (absolute path).
        out: the run folder to create (absolute path).
        fit: the method, its parameters, the feature set and the seed.
    """

    dataset: str
    out: str
    fit: FitConfig = field(default_factory=FitConfig)

    def validate(self) -> None:
        """Raise ``ValueError`` on impossible arguments (before any work)."""
        self.fit.validate()
        check_run_dir_free(self.out)


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``fit`` to the ``bcirl`` parser."""
    d = _DEFAULTS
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
    fit.add_argument("--k", type=int, default=d.k, help="clusters (parametric)")
    fit.add_argument("--alpha", type=float, default=d.alpha, help="CRP concentration")
    fit.add_argument(
        "--mdp",
        default=d.mdp,
        help="driving MDP: paper (default, the paper's grid) or kinematic",
    )
    fit.add_argument(
        "--features",
        default=d.features,
        help="feature set: paper (default) or rich for the paper MDP; kinematic "
        "(default) for the kinematic MDP",
    )
    fit.add_argument("--lr", type=float, default=d.learning_rate, help="learning rate")
    fit.add_argument(
        "--prior-scale",
        type=float,
        default=d.prior_scale,
        help="std of a fresh cluster's reward weights (default: the estimator's)",
    )
    fit.add_argument(
        "--max-iter", type=int, default=d.max_iter, help="iteration budget"
    )
    fit.add_argument(
        "--split-merge",
        action="store_true",
        default=d.split_merge,
        help="nonparametric: propose a split and a merge of clusters per iteration",
    )
    fit.add_argument(
        "--heldout-folds",
        type=int,
        default=d.heldout_folds,
        help="folds of the held-out evidence (0: none)",
    )
    fit.add_argument("--seed", type=int, required=True, help="random seed")
    fit.add_argument("--out", required=True, metavar="RUN", help="run folder to create")
    fit.set_defaults(func=run_fit)


def config_from_args(args: argparse.Namespace) -> FitCommandConfig:
    """The :class:`FitCommandConfig` of parsed ``bcirl fit`` arguments."""
    return FitCommandConfig(
        dataset=str(Path(args.dataset).resolve()),
        out=os.path.abspath(args.out),  # not resolved: a link is refused
        fit=FitConfig(
            method=str(args.method),
            k=args.k,
            alpha=float(args.alpha),
            learning_rate=args.lr,
            prior_scale=args.prior_scale,
            max_iter=args.max_iter,
            mdp=str(args.mdp),
            features=args.features,
            split_merge=bool(args.split_merge),
            heldout_folds=int(args.heldout_folds),
            seed=int(args.seed),
        ),
    )


def fit_command(config: FitCommandConfig) -> Path:
    """Run ``bcirl fit``: read, grid, fit, save. Returns the run folder.

    Raises:
        ValueError: bad arguments or data, an output that is a symbolic link
            or that another process writes; nothing is written then.
        OSError: the output's folder cannot be written (checked first).
    """
    config.validate()
    with output_lock(config.out):
        fit = fit_dataset(read_dataset(config.dataset), config.fit)
        record = {"command": "fit", "out": config.out, **asdict(config.fit)}
        return save_fit(config.out, fit, config.dataset, **record)


def run_fit(args: argparse.Namespace) -> int:
    """Handler of ``bcirl fit``; returns the exit status."""
    config = config_from_args(args)
    run_dir = fit_command(config)
    outcome = load_run(run_dir).outcome
    model, base = outcome.model, outcome.baseline
    print(
        f"{run_dir}: {outcome.method}, {outcome.n_demos} demos, "
        f"{model.n_clusters} clusters after {model.history.n_iterations} iterations; "
        f"mean loglik {model.map_loglik.mean():.3f} "
        f"(MaxEnt {base.map_loglik.mean():.3f})"
    )
    return 0
