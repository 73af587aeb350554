"""``bcirl rerun RUN [--out OUT] [--force]``: repeat a fit from its own record.

The run folder's ``config.json`` records the dataset (relative to the run),
the whole :class:`analysis.config.FitConfig` (seed included) and the
dataset's content hash (:func:`analysis.run_folder.fit_record`); the rerun
fits that dataset with that configuration through the same code as
``bcirl fit`` (:func:`analysis.cli.fit.fit_and_print`) into a new run
folder: ``--out``, or by default the next free ``run-NNN`` beside ``RUN``
(:func:`analysis.run_folder.next_free_run`); it never overwrites one. The
new ``config.json`` says ``"command": "rerun"`` and ``rerun_of`` (``RUN``,
absolute).

Before any work the dataset's content hash
(:func:`bcirl.driving.dataset.dataset_sha256`) is compared with the
recorded one. If they differ the rerun is refused (exit status 2): a fit of
other data is no rerun. ``--force`` fits it anyway, with one warning line on
stderr. A run made before runs recorded the hash gets one warning line (its
dataset cannot be checked) and goes on.
"""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import dataclass
from pathlib import Path

from analysis.cli._progress import add_quiet, is_quiet
from analysis.cli.fit import FitCommandConfig, fit_and_print
from analysis.run_folder import fit_record, load_run, next_free_run
from bcirl.driving.dataset import dataset_sha256


@dataclass(frozen=True)
class RerunConfig:
    """Resolved arguments of ``bcirl rerun``.

    Attributes:
        run: the run folder to repeat (absolute path).
        out: the run folder to create (absolute path, not resolved: a link
            is refused).
        force: fit even if the dataset's content changed since.
    """

    run: Path
    out: Path
    force: bool = False


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``rerun`` to the ``bcirl`` parser."""
    parser = sub.add_parser(
        "rerun",
        help="repeat a fit from its run folder's record into a new run folder",
        description="Fit RUN's dataset again with RUN's recorded configuration and "
        "seed (its config.json) into a new run folder (default: the next run-NNN "
        "beside RUN; an existing run is never overwritten). Refused when the "
        "dataset's content differs from the one RUN was fitted on, unless --force.",
    )
    parser.add_argument("run", metavar="RUN", help="run folder of bcirl fit")
    parser.add_argument(
        "--out",
        default=None,
        metavar="OUT",
        help="run folder to create (default: the next run-NNN beside RUN)",
    )
    parser.add_argument(
        "--force",
        action="store_true",
        help="rerun even if the dataset changed since RUN (one warning on stderr)",
    )
    add_quiet(parser)
    parser.set_defaults(func=run_rerun)


def config_from_args(args: argparse.Namespace) -> RerunConfig:
    """The :class:`RerunConfig` of parsed ``bcirl rerun`` arguments."""
    run = Path(os.path.abspath(args.run))
    out = next_free_run(run.parent) if args.out is None else Path(args.out)
    return RerunConfig(run=run, out=Path(os.path.abspath(out)), force=args.force)


def fit_config_of(config: RerunConfig) -> tuple[FitCommandConfig, list[str]]:
    """The ``bcirl fit`` arguments that repeat ``config.run``, and warnings.

    Returns:
        The resolved fit arguments (dataset, the new run folder, the
        recorded fit), and the warning lines to print (the dataset cannot be
        checked, or it changed and ``force`` is set).

    Raises:
        ValueError: ``config.run`` is no run folder, records no fit or no
            dataset, its dataset changed (without ``force``), or the output
            is taken.
        OSError: a dataset file cannot be read.
    """
    record = fit_record(load_run(config.run).config, config.run)
    if record.dataset is None:
        raise ValueError(f"{config.run}: the run records no dataset folder to fit")
    if not record.dataset.is_dir():
        raise ValueError(f"{config.run}: its dataset {record.dataset} does not exist")
    command = FitCommandConfig(
        dataset=str(record.dataset), out=str(config.out), fit=record.fit
    )
    command.validate()
    warnings = []
    now = dataset_sha256(record.dataset)
    if record.dataset_sha256 is None:
        warnings.append(
            f"{config.run} records no content hash of its dataset (an older run); "
            f"{record.dataset} is fitted unchecked"
        )
    elif now != record.dataset_sha256:
        change = (
            f"{record.dataset} changed since {config.run} was fitted (sha256 "
            f"{record.dataset_sha256[:12]} then, {now[:12]} now)"
        )
        if not config.force:
            raise ValueError(f"{change}; --force reruns it on the data as it is now")
        warnings.append(f"{change}; rerun anyway (--force)")
    return command, warnings


def run_rerun(args: argparse.Namespace) -> int:
    """Handler of ``bcirl rerun``; returns the exit status."""
    config = config_from_args(args)
    command, warnings = fit_config_of(config)
    for line in warnings:
        sys.stderr.write(f"bcirl: warning: {line}\n")
    fit_and_print(
        command, quiet=is_quiet(args), command="rerun", rerun_of=str(config.run)
    )
    return 0
