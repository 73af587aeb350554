"""Progress reports of long jobs, as plain callables; the command line draws them.

The pipeline (:func:`analysis.pipeline.fit_dataset`,
:func:`analysis.pipeline.fit_gridded`), the experiments, classification and
the benchmark take an optional ``progress`` (a :data:`Progress`) and call
``progress(task, done, total)``: ``done`` of the ``total`` units of ``task``
are finished. A fit reports its iterations (task: the method, total: its
iteration budget; a last report ``done == total`` when it stops early); an
experiment reports its stages (:class:`Stages`: task: the stage that runs
now, ``done``: the stages before it). Nothing here prints: only
``analysis/cli`` turns reports into progress bars (docs/ARCHITECTURE.md,
"Conventions"), and a job reports only after its inputs were checked, so
that an error found first is the only thing a user sees.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

#: ``progress(task, done, total)``: ``done`` of ``total`` units of ``task`` finished
Progress = Callable[[str, int, int], None]

#: the task :func:`analysis.pipeline.fit_dataset` reports once its gridding is done
GRIDDED = "grid"


class Stages:
    """The named stages of a job, reported in order to a :data:`Progress`.

    Args:
        progress: where the reports go (``None``: nowhere).
        names: every stage, in the order they run.
    """

    def __init__(self, progress: Progress | None, names: Sequence[str]):
        if len(set(names)) != len(names) or not names:
            raise ValueError("stages need distinct names, at least one")
        self.progress = progress
        self.names = tuple(names)

    def start(self, name: str) -> None:
        """Report that stage ``name`` runs now (the stages before it are done).

        Raises:
            ValueError: ``name`` is none of the stages (also without
                ``progress``, so that every run checks the list).
        """
        index = self.names.index(name)
        if self.progress is not None:
            self.progress(name, index, len(self.names))

    def finish(self) -> None:
        """Report that every stage is done."""
        if self.progress is not None:
            self.progress(self.names[-1], len(self.names), len(self.names))

    def fit_progress(self, fit: str = "fit") -> Progress:
        """A :data:`Progress` for :func:`analysis.pipeline.fit_dataset`.

        When the pipeline reports that its gridding is done (:data:`GRIDDED`),
        the stage ``fit`` starts. The fit's own reports after it (the prior
        scale's fits, the iterations, the held-out folds) stay in that stage:
        each is reported as the stage ``"fit (task done/total)"`` with the
        stage's count, so that a stage bar shows what the fit is doing
        without counting it as stages. The caller starts the gridding's
        stage itself, before the call.

        Args:
            fit: the stage of the fit.
        """
        index = self.names.index(fit)
        started = False

        def report(task: str, done: int, total: int) -> None:
            nonlocal started
            if task == GRIDDED:
                self.start(fit)
                started = True
            elif started and self.progress is not None:
                self.progress(f"{fit} ({task} {done}/{total})", index, len(self.names))

        return report
