"""The command line's progress bars: :mod:`analysis.progress` reports as tqdm bars.

Every command takes ``-q``/``--quiet`` (:func:`add_quiet`; ``bcirl generate``
also its older name ``--no-progress``), which turns the bars off; so does
``bcirl --quiet COMMAND``. Bars go to stderr, with elapsed and remaining
time, and leave stdout to the command's results. A bar appears with the
first report of a job, which comes only after its arguments were checked,
so that an argument error is the only line printed (docs/ARCHITECTURE.md,
"Conventions").
"""

from __future__ import annotations

import argparse
import sys
from types import TracebackType

from tqdm import tqdm

QUIET_HELP = "no progress bars on stderr"


def add_quiet(parser: argparse.ArgumentParser, *aliases: str) -> None:
    """Add ``-q``/``--quiet`` (and ``aliases``) to ``parser``.

    The option has no default, so that it may stand before or after a
    subcommand (``bcirl -q fit`` and ``bcirl fit -q``); read it with
    :func:`is_quiet`.
    """
    parser.add_argument(
        "-q",
        "--quiet",
        *aliases,
        dest="quiet",
        action="store_true",
        default=argparse.SUPPRESS,
        help=QUIET_HELP,
    )


def is_quiet(args: argparse.Namespace) -> bool:
    """Whether ``-q``/``--quiet`` was given anywhere on the command line."""
    return bool(getattr(args, "quiet", False))


class Bars:
    """A :data:`analysis.progress.Progress` that draws tqdm bars on stderr.

    Each report ``(task, done, total)`` sets the bar to ``done`` of ``total``;
    a bar closes when ``done`` reaches ``total``. With ``one_bar`` every task
    shares one bar, labelled with the task now running (the stages of a
    job); otherwise each task gets its own bar, the last one closed when the
    next task reports (the estimators of a fit). No bar is made before the
    first report, nor ever when ``quiet``.

    Args:
        label: what the bars are labelled with (the command).
        unit: what a bar counts (``iteration``, ``stage``, ``trial``).
        quiet: draw nothing.
        one_bar: one bar for every task.
    """

    def __init__(self, label: str, unit: str, quiet: bool, one_bar: bool = False):
        self.label = label
        self.unit = unit
        self.quiet = quiet
        self.one_bar = one_bar
        self._bar: tqdm | None = None
        self._task: str | None = None

    def __call__(self, task: str, done: int, total: int) -> None:
        if self.quiet or (self._bar is None and task == self._task):
            return  # quiet, or a task already finished
        desc = f"{self.label}: {task}" if task else self.label
        if self._bar is not None and task != self._task and not self.one_bar:
            self.close()
        if self._bar is None:
            # smoothing 0: the rate is the mean since the start, a steadier
            # estimate for steps whose cost varies (a fit's clusters, stages)
            self._bar = tqdm(
                total=total, desc=desc, unit=self.unit, file=sys.stderr, smoothing=0
            )
        relabel = task != self._task
        if relabel:
            self._bar.set_description_str(desc, refresh=False)
        self._task = task
        if self._bar.total != total:
            self._bar.total = total
        if done != self._bar.n:
            self._bar.update(done - self._bar.n)  # update(): tqdm's rate stays right
        if relabel:  # a new stage shows at once; iterations as tqdm paces them
            self._bar.refresh()
        if done >= total:  # finished: closed now, so its time is its own
            self.close()

    def close(self) -> None:
        """Close the bar that is open, if any."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __enter__(self) -> Bars:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc is not None and self._bar is not None:
            self._bar.leave = False  # on a terminal the error line stands alone
        self.close()
