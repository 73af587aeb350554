"""The fit pipeline: dataset -> grid -> fit -> outcome, and what the report draws.

:func:`fit_dataset` is the one way the toolkit fits a dataset: ``bcirl fit``
and every ``bcirl reproduce`` experiment call it with a
:class:`analysis.config.FitConfig` (docs/ARCHITECTURE.md, "Data flow"). It
grids the dataset (:func:`bcirl.driving.gridding.grid_dataset`), fits the
requested method and the single-reward MaxEnt baseline
(:func:`fit_gridded`), and computes at once what the report will draw
(:func:`analysis.road_figure.road_figure`,
:func:`analysis.trajectory_figure.ego_tracks`), so that a report never goes back
to the dataset. :func:`save_fit` and :func:`write_fit` put the result into a
run folder (:mod:`analysis.run_folder`).

Axis conventions: ``N`` demonstrations, ``m`` clusters, ``K`` features.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import pandas as pd

from analysis.baseline import statistics_baseline
from analysis.config import PRIOR_SCALE_EVIDENCE, FitConfig, validate_method
from analysis.heldout import HeldOutEvidence, heldout_started
from analysis.outcome import EstimatorResult, FitOutcome, History
from analysis.parallel import SERIAL, Executor, TaskProgress, one_library_thread
from analysis.progress import GRIDDED, Progress
from analysis.road_figure import RoadFigure, road_figure
from analysis.run_folder import dataset_reference, save_run, write_run
from analysis.trajectory_figure import EgoTracks, ego_tracks
from bcirl import __version__
from bcirl.driving.dataset import DATASET_FILES, dataset_sha256
from bcirl.driving.mdps import grid_any
from bcirl.driving.provenance import provenance
from bcirl.estimators import MaxEntIRL, NonparametricBCIRL, ParametricBCIRL
from bcirl.estimators.evidence import evidence_prior_scale
from bcirl.mdp import Demonstrations, MDPBatch
from bcirl.precompile import warm_up
from bcirl.sharded import ShardedBatch

log = logging.getLogger(__name__)


def baseline_params(estimator: Any) -> dict[str, Any]:
    """The MaxEnt baseline's arguments for the model ``estimator``.

    The baseline is fitted to convergence (L-BFGS), as the model's final
    rewards are, and under the model's reward prior ``N(0, prior_scale^2 I)``
    when it has one, so that both are the same kind of estimate (MAP rewards
    at convergence).
    """
    params = estimator.get_params()
    if params.get("prior_scale") is not None:
        return {"prior_scale": float(params["prior_scale"])}
    return {}


def resolve_prior_scale(
    params: dict[str, Any], batch: MDPBatch, demos: Demonstrations
) -> dict[str, Any]:
    """``params`` with ``prior_scale="evidence"`` replaced by the scale chosen.

    The scale of :func:`bcirl.estimators.evidence.evidence_prior_scale` on
    ``batch`` and ``demos`` (no labels); other values are kept.
    """
    return _resolve_prior_scale(params, batch, demos, None)[0]


#: the task :func:`fit_gridded` reports the prior scale's fits under
PRIOR_SCALE_TASK = "prior scale"


def _resolve_prior_scale(
    params: dict[str, Any],
    batch: MDPBatch,
    demos: Demonstrations,
    progress: Progress | None,
) -> tuple[dict[str, Any], np.ndarray | None]:
    """:func:`resolve_prior_scale` and the MaxEnt warm start it found (or None).

    ``progress`` gets ``(PRIOR_SCALE_TASK, fits, fits + 1)`` after each fit
    of the choice (its length is not known in advance) and ``(..., n, n)``
    at its end.
    """
    if params.get("prior_scale") != PRIOR_SCALE_EVIDENCE:
        return dict(params), None
    report = None
    if progress is not None:
        progress(PRIOR_SCALE_TASK, 0, 1)

        def report(fits: int) -> None:
            progress(PRIOR_SCALE_TASK, fits, fits + 1)

    choice = evidence_prior_scale(batch, demos, callback=report)
    if progress is not None:
        progress(PRIOR_SCALE_TASK, len(choice.evidence), len(choice.evidence))
    return {**params, "prior_scale": choice.prior_scale}, choice.theta


_DEFAULTS = FitConfig()
_ESTIMATORS = {
    "nonparametric": NonparametricBCIRL,
    "parametric": ParametricBCIRL,
    "maxent": MaxEntIRL,
}


class GriddedLike(Protocol):
    """What :func:`fit_gridded` needs of a gridded dataset (duck-typed).

    :class:`bcirl.driving.gridding.GriddedDataset` is one; tests use small stand-ins.
    """

    batch: MDPBatch
    demos: Demonstrations
    episode_ids: tuple[str, ...]
    styles: tuple[str | None, ...]
    feature_names: tuple[str, ...]
    feature_set: str


def build_estimator(method: str, params: dict[str, Any]) -> Any:
    """Construct the estimator of ``method``: the toolkit's one place that does.

    Args:
        method: ``nonparametric``, ``parametric`` or ``maxent``.
        params: its constructor arguments.

    Raises:
        ValueError: a parameter the estimator does not take.
    """
    estimator = _ESTIMATORS[method]()
    allowed = estimator.get_params()
    unknown = sorted(set(params) - set(allowed))
    if unknown:
        raise ValueError(
            f"unknown parameter(s) {', '.join(unknown)} for method {method!r}; "
            f"known: {', '.join(sorted(allowed))}"
        )
    return estimator.set_params(**params)


def _json_value(x: Any) -> Any:
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.floating):
        return float(x)
    if isinstance(x, np.ndarray):
        return x.tolist()
    return x


def _resolved_params(estimator: Any) -> dict[str, Any]:
    params = estimator.get_params()
    return {name: _json_value(params[name]) for name in sorted(params)}


def _result(method: str, estimator: Any) -> EstimatorResult:
    return EstimatorResult(
        method=method,
        reward_weights=np.asarray(estimator.reward_weights_, dtype=np.float64),
        cluster_weights=np.asarray(estimator.cluster_weights_, dtype=np.float64),
        responsibilities=np.asarray(estimator.responsibilities_, dtype=np.float64),
        labels=np.asarray(estimator.labels_, dtype=np.int64),
        demo_loglik=np.asarray(estimator.demo_loglik_, dtype=np.float64),
        history=History.from_stats(list(estimator.history_)),
        params=_resolved_params(estimator),
    )


def _check_gridded(gridded: GriddedLike) -> None:
    fields = ("batch", "demos", "episode_ids", "styles", "feature_names", "feature_set")
    for name in fields:
        if not hasattr(gridded, name):
            raise ValueError(f"gridded dataset lacks the field {name!r}")
    n = gridded.demos.n_demos
    if n == 0:
        raise ValueError("the dataset has no demonstrations to fit")
    if len(gridded.episode_ids) != n or len(gridded.styles) != n:
        raise ValueError("one episode id and one style per demonstration are needed")
    if len(set(gridded.episode_ids)) != n:
        raise ValueError("episode ids must be unique")
    if len(gridded.feature_names) != gridded.batch.n_features:
        raise ValueError("one feature name per feature is needed")


def _style(style: Any) -> str | None:
    """A style label, ``None`` for unknown (``None``, NaN, pandas NA, ``""``)."""
    if style is None or style is pd.NA or style == "":
        return None
    if isinstance(style, float) and math.isnan(style):
        return None
    return str(style)


def _fit(
    estimator: Any,
    task: str,
    batch: MDPBatch,
    demos: Demonstrations,
    progress: Progress | None,
    **fit_params: Any,
) -> None:
    """Fit ``estimator``, reporting its iterations to ``progress`` as ``task``.

    The fit starts with ``(task, 0, budget)``, each iteration reports
    ``(task, iteration, budget)``, and the fit ends with ``(task, n, n)``
    for its ``n`` iterations, also when it stopped early. The budget is
    ``max_iter`` plus the estimator's ``final_steps`` (nonparametric BCIRL's
    partition search is its last entry of ``history_``), so that a bar is
    not full while that step runs. ``fit_params`` go to ``estimator.fit``.
    """
    if progress is None:
        estimator.fit(batch, demos, **fit_params)
        return
    budget = int(estimator.get_params()["max_iter"])
    budget += int(getattr(estimator, "final_steps", 0))
    progress(task, 0, budget)

    def callback(stats: Any) -> None:
        progress(task, int(stats.iteration), budget)

    estimator.fit(batch, demos, callback=callback, **fit_params)
    n = len(estimator.history_)
    progress(task, n, n)


def fit_gridded(
    gridded: GriddedLike,
    method: str,
    *,
    alpha: float = _DEFAULTS.alpha,
    k: int | None = _DEFAULTS.k,
    seed: int = _DEFAULTS.seed,
    progress: Progress | None = None,
    executor: Executor = SERIAL,
    **estimator_params: Any,
) -> FitOutcome:
    """Fit ``method`` and the single-reward MaxEnt baseline to a gridded dataset.

    The requested estimator gets ``random_state=seed``; the
    baseline is deterministic (zeros start), fitted to convergence, and shares
    the model's reward prior (:func:`baseline_params`). The kernels are
    warmed up once beforehand, so that seconds per iteration do not include
    compilation.

    Args:
        gridded: anything with ``batch``, ``demos``, ``episode_ids``,
            ``styles``, ``feature_names``, ``feature_set``.
        method: ``nonparametric``, ``parametric`` or ``maxent``.
        alpha: CRP concentration (``nonparametric`` only).
        k: number of clusters (``parametric`` only; required there).
        seed: seed of the fit's random generator.
        progress: gets the fits of the prior scale's choice, if any (task:
            :data:`PRIOR_SCALE_TASK`), the iterations of the model (task:
            ``method``) and then of the baseline (task: ``maxent``), each
            against its iteration budget (:mod:`analysis.progress`).
        executor: where the fit's computations run: on Ray, the
            demonstrations are sharded over the cluster's CPUs for the prior
            scale's choice, the model and the baseline
            (:meth:`analysis.parallel.Executor.sharded_batch`); the results
            are the same, bit for bit.
        **estimator_params: further constructor arguments of the estimator
            (e.g. ``learning_rate``, ``max_iter``, ``tol``); ``prior_scale=
            "evidence"`` is chosen on ``gridded``'s demonstrations first
            (:func:`bcirl.estimators.evidence.evidence_prior_scale`), and the
            model and the baseline get the scale chosen.

    Returns:
        The :class:`analysis.outcome.FitOutcome`.

    Raises:
        ValueError: unknown method or parameter, bad ``k``, no demonstrations,
            inconsistent gridded data.
    """
    validate_method(method, k)
    _check_gridded(gridded)
    with (
        one_library_thread(),
        executor.sharded_batch(gridded.batch, gridded.demos) as batch,
    ):
        outcome = _fit_batch(
            gridded, batch, method, alpha, k, seed, progress, estimator_params
        )
    if isinstance(batch, ShardedBatch):
        stats = batch.stats
        log.info(
            "sharded over %d Ray workers: %d round trips, %.1f s, of which "
            "%.1f s transport overhead (%.0f ms per model iteration)",
            batch.n_shards,
            stats.calls,
            stats.seconds,
            stats.overhead_seconds,
            1e3 * stats.overhead_seconds / max(outcome.model.history.iteration.size, 1),
        )
    return outcome


def _fit_batch(
    gridded: GriddedLike,
    batch: MDPBatch | ShardedBatch,
    method: str,
    alpha: float,
    k: int | None,
    seed: int,
    progress: Progress | None,
    estimator_params: dict[str, Any],
) -> FitOutcome:
    """:func:`fit_gridded`'s fits, on ``batch`` (``gridded``'s, or it sharded)."""
    params = dict(estimator_params)
    demos = gridded.demos
    warm_up(batch, demos)
    # the MaxEnt reward at the chosen scale, fitted on the way: its warm start
    params, maxent_start = _resolve_prior_scale(params, batch, demos, progress)
    if method == "nonparametric":
        params["alpha"] = float(alpha)
    elif method == "parametric":
        params["n_clusters"] = int(k)  # type: ignore[arg-type]
    if method != "maxent":  # MaxEnt IRL is deterministic: no random_state
        params["random_state"] = int(seed)
    estimator = build_estimator(method, params)
    baseline_est = (
        build_estimator("maxent", baseline_params(estimator))
        if method != "maxent"
        else None
    )
    log.info("fitting %s to %d demonstrations", method, demos.n_demos)
    start = {"theta0": maxent_start} if maxent_start is not None else {}
    _fit(
        estimator,
        method,
        batch,
        demos,
        progress,
        **(start if method == "maxent" else {}),
    )
    model = _result(method, estimator)
    if baseline_est is None:
        baseline = model
    else:
        log.info("fitting the MaxEnt baseline")
        _fit(baseline_est, "maxent", batch, demos, progress, **start)
        baseline = _result("maxent", baseline_est)
    return FitOutcome(
        method=method,
        model=model,
        baseline=baseline,
        episode_ids=tuple(str(e) for e in gridded.episode_ids),
        styles=tuple(_style(s) for s in gridded.styles),
        feature_names=tuple(str(f) for f in gridded.feature_names),
        feature_set=str(gridded.feature_set),
        seed=int(seed),
    )


def gridding_result(gridded: Any) -> dict[str, Any]:
    """What the gridding produced, for a run's config: counts and the grid.

    Returns:
        ``{"n_demos", "exact_step_share", "n_inexact_steps", "n_steps",
        "grid"}`` (the keys the gridded dataset has).
    """
    out: dict[str, Any] = {"n_demos": int(gridded.demos.n_demos)}
    for name in ("exact_step_share", "n_inexact_steps", "n_steps"):
        value = getattr(gridded, name, None)
        if value is not None:
            out[name] = float(value) if name == "exact_step_share" else int(value)
    grid = getattr(gridded, "grid", None)
    if grid is not None and hasattr(grid, "to_dict"):
        out["grid"] = grid.to_dict()
    return out


@dataclass(frozen=True)
class DatasetFit:
    """A dataset gridded and fitted by :func:`fit_dataset`.

    Attributes:
        config: the fit's configuration.
        gridded: the gridded dataset (``N`` demonstrations).
        outcome: the model and its MaxEnt baseline.
        road: what the report's road figure draws.
        tracks: what the report's trajectory figure draws.
        dataset_sha256: the content hash of the dataset folder that was read
            (``None``: a dataset not read from a folder), taken when it was
            fitted, so that an experiment may move the folder afterwards.
    """

    config: FitConfig
    gridded: Any
    outcome: FitOutcome
    road: RoadFigure | None
    tracks: EgoTracks | None = None
    dataset_sha256: str | None = None

    def run_config(
        self,
        run_dir: str | os.PathLike,
        dataset: str | os.PathLike | None,
        **extra: Any,
    ) -> dict[str, Any]:
        """The standard ``config.json`` of the run folder ``run_dir``.

        Args:
            run_dir: where the run folder is (or will be): the dataset's
                path is recorded relative to it.
            dataset: the dataset folder that was gridded (``None``: none).
            **extra: further JSON-serialisable entries (command, ...).

        Returns:
            ``dataset``, ``gridding``, ``gridding_result``, ``toolkit_version``,
            ``seed``, ``method``, the estimators' parameters, ``fit_config``
            (the whole :class:`~analysis.config.FitConfig`, which
            ``bcirl rerun`` reads back), ``provenance`` (with the dataset's
            content hash) and ``extra``.
        """
        outcome = self.outcome
        digest = self.dataset_sha256
        if digest is None and dataset is not None:
            digest = dataset_sha256(dataset)
        return {
            "dataset": dataset_reference(dataset, run_dir),
            "gridding": self.config.gridding(),
            "gridding_result": gridding_result(self.gridded),
            "toolkit_version": __version__,
            "seed": outcome.seed,
            "method": outcome.method,
            "estimator_params": outcome.model.params,
            "baseline_params": outcome.baseline.params,
            "fit_config": asdict(self.config),
            "provenance": provenance(dataset_sha256=digest),
            **{k: _json_value(v) for k, v in extra.items()},
        }


def fit_dataset(
    dataset: Any,
    config: FitConfig,
    progress: Progress | None = None,
    executor: Executor = SERIAL,
) -> DatasetFit:
    """Grid ``dataset``, fit it as ``config`` says, and compute the report's figures.

    What the report draws and the run folder does not otherwise hold is
    computed here: the road figure (:mod:`analysis.road_figure`) and the
    subsampled ego trajectories (:mod:`analysis.trajectory_figure`).

    Args:
        dataset: a :class:`bcirl.driving.dataset.Dataset` (or anything with
            the DataFrames ``trajectories`` and ``episodes``).
        config: the fit (validated first).
        progress: gets :data:`analysis.progress.GRIDDED` once the gridding
            is done, then the iterations of :func:`fit_gridded`, then the
            held-out folds done (:data:`HELDOUT_TASK`).
        executor: runs the held-out folds (:mod:`analysis.parallel`; in
            local workers they start first, and the fit of every
            demonstration runs beside them on a worker's share of the kernel
            threads) and, on Ray, shards the fit's demonstrations
            (:func:`fit_gridded`); the results do not depend on it.

    Returns:
        The :class:`DatasetFit`.

    Raises:
        ValueError: bad configuration or data.
    """
    config.validate()
    gridded = grid_any(dataset, **config.gridding())
    log.info(
        "gridded %d demonstrations: %.1f%% of the steps exact",
        gridded.n_demos,
        100 * gridded.exact_step_share,
    )
    if progress is not None:
        progress(GRIDDED, 1, 1)
    # before the held-out folds' workers start, which then load what it compiled
    warm_up(gridded.batch, gridded.demos)
    folds = config.heldout_folds
    if folds and gridded.n_demos < folds:
        log.warning(
            "too few demonstrations (%d) for %d folds: no held-out evidence",
            gridded.n_demos,
            folds,
        )
        folds = 0
    # the held-out refits start first: with local workers they run beside
    # the fit of every demonstration (the same figures, sooner)
    with _heldout_started(gridded, config, folds, executor) as held:
        outcome = fit_gridded(
            gridded,
            config.method,
            alpha=config.alpha,
            k=config.k,
            seed=config.seed,
            progress=progress,
            executor=executor,
            **config.estimator_params(),
        )
        # the report's statistics baseline, from the dataset (analysis.baseline)
        stats = statistics_baseline(
            dataset.trajectories, outcome.episode_ids, config.seed
        )
        outcome = replace(outcome, gmm_baseline=stats)
        if held is not None:
            outcome = replace(outcome, heldout=held(_folds_done(progress)))
    road = road_figure(outcome, gridded, seed=outcome.seed)
    grid = gridded.grid
    tracks = ego_tracks(
        dataset.trajectories, outcome.episode_ids, grid.n_lanes, grid.lane_width_m
    )
    folder = getattr(dataset, "path", None)
    return DatasetFit(
        config=config,
        gridded=gridded,
        outcome=outcome,
        road=road,
        tracks=tracks,
        dataset_sha256=_read_from_folder_hash(folder),
    )


def _read_from_folder_hash(folder: Any) -> str | None:
    """The content hash of the dataset folder ``folder``; ``None`` if it has none."""
    if folder is None or not all(
        (Path(folder) / name).is_file() for name in DATASET_FILES
    ):
        return None
    return dataset_sha256(folder)


#: the task :func:`fit_dataset` reports its held-out refits under (folds done)
HELDOUT_TASK = "held-out folds"


@dataclass(frozen=True)
class FoldFit:
    """``fit_fold(train, seed)`` of :func:`analysis.heldout.heldout_evidence`.

    The fit's method and settings on a training fold, without progress
    reports (a module-level class: it travels to worker processes and Ray).

    Attributes:
        config: the fit.
    """

    config: FitConfig

    def __call__(self, train: Any, seed: int) -> FitOutcome:
        config = self.config
        return fit_gridded(
            train,
            config.method,
            alpha=config.alpha,
            k=config.k,
            seed=seed,
            **config.estimator_params(),
        )


@contextmanager
def _heldout_started(
    gridded: Any, config: FitConfig, folds: int, executor: Executor
) -> Iterator[Callable[[TaskProgress | None], HeldOutEvidence] | None]:
    """The fit's k-fold held-out evidence, started (:mod:`analysis.heldout`).

    Yields ``evidence(progress)``, or ``None`` for no folds.
    """
    if not folds:
        yield None
        return
    with heldout_started(
        gridded, FoldFit(config), folds, config.seed, executor
    ) as evidence:
        yield evidence


def _folds_done(progress: Progress | None) -> TaskProgress:
    """``progress`` as the held-out folds' task (:data:`HELDOUT_TASK`)."""

    def folds_done(done: int, total: int) -> None:
        if progress is not None:
            progress(HELDOUT_TASK, done, total)

    return folds_done


def save_fit(
    run_dir: str | os.PathLike,
    fit: DatasetFit,
    dataset: str | os.PathLike | None = None,
    **extra: Any,
) -> Path:
    """Write ``fit`` as a new run folder, atomically.

    Args:
        run_dir: the run folder to create (absent or empty).
        fit: the fit.
        dataset: the dataset folder it was gridded from.
        **extra: further entries of ``config.json``.

    Raises:
        ValueError: ``run_dir`` holds something; ``extra`` is not JSON.
    """
    config = fit.run_config(run_dir, dataset, **extra)
    return save_run(run_dir, fit.outcome, config, fit.road, fit.tracks)


def write_fit(
    folder: str | os.PathLike,
    fit: DatasetFit,
    dataset: str | os.PathLike | None = None,
    **extra: Any,
) -> Path:
    """Write ``fit``'s run files into ``folder``, a folder being built.

    Use it inside :func:`bcirl.driving.atomic.atomic_folder` when the run
    folder holds more (an experiment's dataset); give ``dataset`` as a path
    in the same folder tree, so that the relative path stays right after the
    rename.

    Args:
        folder: the (temporary) run folder; it exists.
        fit: the fit.
        dataset: the dataset folder it was gridded from.
        **extra: further entries of ``config.json``.

    Raises:
        ValueError: ``extra`` is not JSON.
        FileExistsError: a run file exists already in ``folder``.
    """
    config = fit.run_config(folder, dataset, **extra)
    return write_run(folder, fit.outcome, config, fit.road, fit.tracks)
