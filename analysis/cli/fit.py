"""``bcirl fit DATASET [--method M] [--seed S] [--out RUN]``: dataset -> run folder.

:func:`~bcirl.driving.dataset.read_dataset` ->
:func:`analysis.pipeline.fit_dataset` -> :func:`analysis.pipeline.save_fit`.
The option defaults are :class:`analysis.config.FitConfig`'s (method
``nonparametric``, seed 0); without ``--out`` the run folder is the next
``DATASET-runs/run-NNN`` beside the dataset
(:func:`analysis.run_folder.next_run_dir`), so that a run never overwrites
another. The resolved options are saved in the run's ``config.json`` (with
the dataset's path relative to the run folder and the gridding, so that
``bcirl classify`` grids new data the same way; docs/ARCHITECTURE.md, "Run
folder"). A progress bar on stderr counts the iterations of the model, then
of the MaxEnt baseline (``--quiet``: none). ``--config FILE`` takes the fit
options' defaults from a run's ``config.json`` (:func:`read_fit_config`); the
options given on the command line override it. ``bcirl rerun``
(:mod:`analysis.cli.rerun`) runs through :func:`fit_and_print` too. The
held-out folds are independent fits: ``--workers``, ``--executor`` and
``--ray-address`` say where they run (:mod:`analysis.cli._parallel`); with
``--executor ray`` the fit's demonstrations are also sharded over the
cluster's CPUs (:mod:`bcirl.sharded`). The run is the same whichever.

Bad input raises ``ValueError`` before anything is written.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from analysis.cli._parallel import add_executor_arguments, parallel_from_args
from analysis.cli._parser import (
    add_heldout_folds,
    add_prior_scale,
    add_resolution,
    add_seed,
)
from analysis.cli._progress import Bars, add_quiet, is_quiet
from analysis.config import METHODS, FitConfig
from analysis.parallel import FOLD_WORKERS, Parallel, open_executor
from analysis.pipeline import fit_dataset, save_fit
from analysis.progress import GRIDDED, Progress
from analysis.run_folder import (
    RUNS_SUFFIX,
    check_run_dir_free,
    fit_record,
    load_run,
    next_run_dir,
)
from bcirl.driving.atomic import output_lock
from bcirl.driving.dataset import read_dataset
from bcirl.driving.mdps import ALL_FEATURE_SETS, MDPS

_DEFAULTS = FitConfig()


@dataclass(frozen=True)
class FitCommandConfig:
    """Resolved arguments of ``bcirl fit``.

    Attributes:
        dataset: the dataset folder (absolute path).
        out: the run folder to create (absolute path).
        fit: the method, its parameters, the feature set and the seed.
        parallel: how the held-out folds run (not recorded: the results do
            not depend on it).
    """

    dataset: str
    out: str
    fit: FitConfig = field(default_factory=FitConfig)
    parallel: Parallel = field(default_factory=lambda: Parallel(FOLD_WORKERS))

    def validate(self) -> None:
        """Raise ``ValueError`` on impossible arguments (before any work)."""
        self.fit.validate()
        self.parallel.validate()
        check_run_dir_free(self.out)


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``fit`` to the ``bcirl`` parser."""
    d = _DEFAULTS
    fit = sub.add_parser(
        "fit",
        help="grid a dataset and fit BCIRL (plus a MaxEnt baseline) into a run folder",
        description="Grid the demonstrations of DATASET into MDPs, fit the method and "
        "single-reward MaxEnt IRL as its baseline, and write the run folder RUN "
        f"(default: the next DATASET{RUNS_SUFFIX}/run-NNN beside the dataset, "
        "run-001 first; an existing run is never overwritten).",
    )
    fit.add_argument("dataset", metavar="DATASET", help="dataset folder")
    fit.add_argument("--method", default=d.method, choices=METHODS, help="method")
    fit.add_argument(
        "--k", type=int, default=d.k, help="clusters (parametric only; needed there)"
    )
    fit.add_argument("--alpha", type=float, default=d.alpha, help="CRP concentration")
    fit.add_argument(
        "--mdp",
        default=d.mdp,
        choices=MDPS,
        help="driving MDP: paper (the paper's grid) or kinematic",
    )
    fit.add_argument(
        "--features",
        default=d.features,
        choices=ALL_FEATURE_SETS,
        help="feature set: paper or rich for the paper MDP, kinematic for the "
        "kinematic MDP (default: the MDP's first)",
    )
    add_resolution(fit, d.cell_length_m, d.dt_s)
    fit.add_argument(
        "--lr",
        type=float,
        default=d.learning_rate,
        help="learning rate of the EM's gradient steps (nonparametric, parametric)",
    )
    add_prior_scale(fit, d.prior_scale)
    fit.add_argument(
        "--max-iter",
        type=int,
        default=d.max_iter,
        help="iteration budget of the EM (the partition search and MaxEnt run to "
        "convergence)",
    )
    fit.add_argument(
        "--split-merge",
        action="store_true",
        default=d.split_merge,
        help="nonparametric: propose a split and a merge of clusters per iteration",
    )
    add_heldout_folds(fit, d.heldout_folds)
    add_seed(fit, d.seed, "random seed")
    fit.add_argument(
        "--out",
        default=None,
        metavar="RUN",
        help="run folder to write, new or empty (default: the next "
        f"DATASET{RUNS_SUFFIX}/run-NNN)",
    )
    fit.add_argument(
        "--config",
        default=None,
        metavar="FILE",
        help="take the fit options' defaults from FILE, a run's config.json (or its "
        "run folder); the options given on the command line override it",
    )
    add_executor_arguments(fit, Parallel(FOLD_WORKERS), "held-out folds", sharded=True)
    add_quiet(fit)
    fit.set_defaults(func=run_fit)
    _defaults_from_config_file(fit)


#: the ``bcirl fit`` option of each FitConfig field whose name differs
_FIELD_DESTS = {
    "learning_rate": "lr",
    "cell_length_m": "cell_length",
    "dt_s": "dt",
}


def read_fit_config(path: str | os.PathLike) -> FitConfig:
    """The fit a run's ``config.json`` records (``path``: the file or its run folder).

    Raises:
        ValueError: not JSON, not an object, or no complete fit
            (:func:`analysis.run_folder.fit_record`).
        OSError: the file cannot be read.
    """
    file = Path(path)
    if file.is_dir():
        file = file / "config.json"
    try:
        config = json.loads(file.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{file}: not a JSON file ({exc})") from None
    if not isinstance(config, dict):
        raise ValueError(f"{file}: not a JSON object")
    try:
        return fit_record(config, file.parent).fit
    except ValueError as exc:
        raise ValueError(f"{file}: {exc}") from None


def _defaults_from_config_file(parser: argparse.ArgumentParser) -> None:
    """Make ``--config FILE`` set the fit options' defaults before ``parser`` parses.

    A one-option pre-parse finds ``--config``; its fit
    (:func:`read_fit_config`) becomes the defaults
    (:meth:`argparse.ArgumentParser.set_defaults`), and then the command
    line is parsed, so that an option given there wins wherever it stands.
    A file that cannot be read is one argument error.
    """
    probe = argparse.ArgumentParser(add_help=False, exit_on_error=False)
    probe.add_argument("--config")
    parse = parser.parse_known_args

    def parse_known_args(args=None, namespace=None):  # type: ignore[no-untyped-def]
        try:
            path = probe.parse_known_args(args)[0].config
        except argparse.ArgumentError:  # --config without a value: parse says so
            path = None
        if path is not None:
            try:
                fit = read_fit_config(path)
            except OSError as exc:
                parser.error(f"--config: {exc.filename}: {exc.strerror}")
            except ValueError as exc:
                parser.error(f"--config: {exc}")
            parser.set_defaults(
                **{_FIELD_DESTS.get(k, k): v for k, v in asdict(fit).items()}
            )
        return parse(args, namespace)

    parser.parse_known_args = parse_known_args  # type: ignore[method-assign]


def config_from_args(args: argparse.Namespace) -> FitCommandConfig:
    """The :class:`FitCommandConfig` of parsed ``bcirl fit`` arguments."""
    out = next_run_dir(args.dataset) if args.out is None else args.out
    return FitCommandConfig(
        dataset=str(Path(args.dataset).resolve()),
        out=os.path.abspath(out),  # not resolved: a link is refused
        fit=FitConfig(
            method=str(args.method),
            k=args.k,
            alpha=float(args.alpha),
            learning_rate=args.lr,
            prior_scale=args.prior_scale,
            max_iter=args.max_iter,
            mdp=str(args.mdp),
            features=args.features,
            cell_length_m=args.cell_length,
            dt_s=args.dt,
            split_merge=bool(args.split_merge),
            heldout_folds=int(args.heldout_folds),
            seed=int(args.seed),
        ),
        parallel=parallel_from_args(args),
    )


def fit_command(
    config: FitCommandConfig, progress: Progress | None = None, **record: Any
) -> Path:
    """Run ``bcirl fit``: read, grid, fit, save. Returns the run folder.

    Args:
        config: the resolved arguments (validated first).
        progress: gets the fit's iterations (:func:`analysis.pipeline.fit_dataset`).
        **record: entries of ``config.json`` that replace or add to the
            command's own (``bcirl rerun``: ``command``, ``rerun_of``).

    Raises:
        ValueError: bad arguments or data, an output that is a symbolic link
            or that another process writes; nothing is written then.
        OSError: the output's folder cannot be written (checked first).
    """
    config.validate()
    parent = Path(config.out).parent
    new_parent = not parent.exists()  # e.g. the first run's DATASET-runs
    try:
        # Ray is connected before anything is written
        with open_executor(config.parallel) as executor, output_lock(config.out):
            dataset = read_dataset(config.dataset)
            fit = fit_dataset(dataset, config.fit, progress, executor=executor)
            entries = {
                "command": "fit",
                "out": config.out,
                **asdict(config.fit),
                **record,
            }
            return save_fit(config.out, fit, config.dataset, **entries)
    except BaseException:
        if new_parent:  # a failed first run leaves no empty folder behind
            with contextlib.suppress(OSError):
                parent.rmdir()
        raise


def run_fit(args: argparse.Namespace) -> int:
    """Handler of ``bcirl fit``; returns the exit status."""
    record = (
        {} if args.config is None else {"config_from": os.path.abspath(args.config)}
    )
    fit_and_print(config_from_args(args), quiet=is_quiet(args), **record)
    return 0


def fit_and_print(config: FitCommandConfig, quiet: bool, **record: Any) -> Path:
    """:func:`fit_command` with its bars on stderr, then its one line on stdout.

    Args:
        config: the resolved arguments.
        quiet: no progress bars.
        **record: passed to :func:`fit_command`.

    Returns:
        The run folder.
    """
    with Bars("fit", "iteration", quiet=quiet) as bars:
        run_dir = fit_command(config, progress=_iterations_only(bars), **record)
    outcome = load_run(run_dir).outcome
    model, base = outcome.model, outcome.baseline
    print(
        f"{run_dir}: {outcome.method}, {outcome.n_demos} demos, "
        f"{model.n_clusters} clusters after {model.history.n_iterations} iterations; "
        f"mean loglik {model.map_loglik.mean():.3f} "
        f"(MaxEnt {base.map_loglik.mean():.3f})"
    )
    return run_dir


def _iterations_only(bars: Bars) -> Progress:
    """``bars`` for the estimators' iterations; the gridding's report is left out."""

    def report(task: str, done: int, total: int) -> None:
        if task != GRIDDED:
            bars(task, done, total)

    return report
