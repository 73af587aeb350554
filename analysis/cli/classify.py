"""``bcirl classify RUN DATASET [--out FILE.csv]``: new demonstrations -> clusters.

Grids the new demonstrations as the run was gridded and prints (or writes)
each episode's posterior over the run's clusters
(:func:`analysis.classify.classify`; docs/ARCHITECTURE.md, "analysis/"), with
a bar of its stages on stderr (``--quiet``: none).
With ``--out`` the table goes to ``FILE.csv`` and the resolved arguments to
``FILE.config.json``; neither may exist.

Bad input raises ``ValueError`` before anything is written.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import pandas as pd

from analysis.classify import classify
from analysis.cli._progress import Bars, add_quiet, is_quiet
from analysis.progress import Progress
from analysis.run_folder import load_run
from bcirl.driving.atomic import check_new_output, write_atomic
from bcirl.driving.dataset import read_dataset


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

    def sidecar(self) -> Path | None:
        """The file beside ``out`` that records these arguments."""
        return None if self.out is None else Path(self.out).with_suffix(".config.json")

    def validate(self) -> None:
        """Check the outputs before any work.

        Raises:
            ValueError: an output file exists already or is a symbolic link
                (:func:`bcirl.driving.atomic.check_new_output`).
            OSError: the output's folder cannot be written.
        """
        for path in (self.out, self.sidecar()):
            if path is not None:
                check_new_output(path, folder=False)


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``classify`` to the ``bcirl`` parser."""
    cls = sub.add_parser(
        "classify",
        help="posterior over a run's clusters for new demonstrations",
        description="Grid the demonstrations of DATASET as the run was gridded and "
        "give each episode's posterior over the run's clusters.",
    )
    cls.add_argument("run", metavar="RUN", help="run folder written by bcirl fit")
    cls.add_argument("dataset", metavar="DATASET", help="dataset folder")
    cls.add_argument(
        "--out",
        default=None,
        metavar="FILE.csv",
        help="CSV to write, new, with FILE.config.json beside it (default: print only)",
    )
    add_quiet(cls)
    cls.set_defaults(func=run_classify)


def classify_command(
    config: ClassifyConfig, progress: Progress | None = None
) -> pd.DataFrame:
    """Run ``bcirl classify``: the posterior table, written where ``out`` says.

    Args:
        config: the resolved arguments (the outputs are checked first).
        progress: gets the stages of :func:`analysis.classify.classify`.

    Returns:
        The table of :func:`analysis.classify.classify`.

    Raises:
        ValueError: an output file exists, a bad run or dataset, or features
            that differ from the run's.
    """
    config.validate()
    table = classify(load_run(config.run), read_dataset(config.dataset), progress)
    sidecar = config.sidecar()
    if config.out is not None and sidecar is not None:
        out = Path(config.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        csv = table.to_csv(index=False, float_format="%.6g")
        write_atomic(out, csv, overwrite=False)
        record = {"command": "classify", **asdict(config)}
        write_atomic(sidecar, json.dumps(record, indent=2) + "\n", overwrite=False)
    return table


def run_classify(args: argparse.Namespace) -> int:
    """Handler of ``bcirl classify``; returns the exit status."""
    config = ClassifyConfig(
        run=str(Path(args.run).resolve()),
        dataset=str(Path(args.dataset).resolve()),
        # not resolved: an output that is a link is refused, not followed
        out=None if args.out is None else os.path.abspath(args.out),
    )
    with Bars("classify", "stage", quiet=is_quiet(args), one_bar=True) as bars:
        table = classify_command(config, progress=bars)
    sys.stdout.write(table.to_string(index=False, float_format=lambda v: f"{v:.4f}"))
    sys.stdout.write("\n")
    return 0
