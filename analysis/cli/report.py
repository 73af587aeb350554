"""``bcirl report RUN``: write the report of a run folder (:mod:`analysis.report`).

The report is drawn from the run folder alone (docs/ARCHITECTURE.md,
"Report"): a run folder moved without its dataset still gets every figure.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

from analysis.cli._progress import add_quiet
from analysis.report import write_report


@dataclass(frozen=True)
class ReportConfig:
    """Resolved arguments of ``bcirl report``.

    Attributes:
        run: the run folder written by ``bcirl fit``.
    """

    run: Path


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``report`` to the ``bcirl`` parser."""
    parser = sub.add_parser(
        "report",
        help="write report.md, clusters.csv, summary.json and figures of a run",
        description="Write report.md, clusters.csv, summary.json, tables/*.csv and "
        "figures/*.png into a run folder written by bcirl fit.",
    )
    parser.add_argument("run", type=Path, metavar="RUN", help="run folder")
    add_quiet(parser)  # accepted everywhere; the report shows no bar
    parser.set_defaults(func=run_report)


def run_report(args: argparse.Namespace) -> int:
    """Handler of ``bcirl report``; returns the exit status."""
    config = ReportConfig(run=Path(args.run))
    summary = write_report(config.run)
    scores = (
        f"purity {summary['purity']:.3f}, ARI {summary['ari']:.3f}, "
        if summary["purity"] is not None
        else ""
    )
    print(
        f"{config.run}: {summary['n_demos']} demos, {summary['n_clusters']} clusters "
        f"({summary['main_clusters']} main), {scores}"
        f"mean loglik {summary['mean_loglik_bcirl']:.3f} vs MaxEnt "
        f"{summary['mean_loglik_maxent']:.3f}; wrote {config.run / 'report.md'}"
    )
    return 0
