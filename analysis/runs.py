"""Fitting a gridded dataset and the run folder that holds the result.

A *run* is one fit of one method (``nonparametric``, ``parametric`` or
``maxent``) to one gridded dataset, always together with single-reward MaxEnt
IRL fitted to the same data as its baseline (DESIGN.md "Run folder"). A run
folder holds:

* ``fit.json``: human-readable: method, feature names, episode ids and styles,
  and for the model and the baseline each cluster's prior and reward weights
  by feature name plus the iteration history (clusters, log-likelihood,
  gradient norm, seconds, cluster sizes).
* ``fit.npz``: the arrays (``model_*`` and ``baseline_*``: reward weights
  ``[m, K]``, cluster weights ``[m]``, responsibilities ``[N, m]``, labels
  ``[N]``, per-demonstration log-likelihoods ``[N, m]``, history columns).
* ``config.json``: the resolved configuration (:func:`run_config` builds the
  standard one). Keys this module and the report read: ``dataset`` (path of
  the dataset folder, or ``None``), ``gridding`` (keyword arguments of
  :func:`bcirl.driving.gridding.grid_dataset`) and ``gridding_result`` (exact-step
  share, counts and the grid geometry ``grid``), so that the run can be
  re-gridded (:func:`regrid`) and new data gridded the same way
  (:func:`grid_like_run`); ``seed``.

Axis conventions: ``N`` demonstrations, ``m`` clusters, ``K`` features, ``I``
iterations. Log-likelihoods are natural logs of whole trajectories.
"""

from __future__ import annotations

import inspect
import json
import logging
import math
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import pandas as pd

from bcirl import __version__
from bcirl.estimators import (
    IterationStats,
    MaxEntIRL,
    NonparametricBCIRL,
    ParametricBCIRL,
)
from bcirl.mdp import Demonstrations, MDPBatch
from bcirl.softvi import evaluate_pairs

log = logging.getLogger(__name__)

#: version of the run-folder layout; :func:`load_run` refuses any other.
RUN_SCHEMA_VERSION = "1"

#: the methods :func:`fit_gridded` knows.
METHODS = ("nonparametric", "parametric", "maxent")

#: parameters of the requested method that the MaxEnt baseline shares.
BASELINE_SHARED_PARAMS = ("learning_rate", "max_iter")

_FILES = ("fit.json", "fit.npz", "config.json")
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


@dataclass(frozen=True)
class History:
    """Per-iteration metrics of one estimator, as columns.

    Attributes:
        iteration: int ``[I]``, 1-based.
        n_clusters: int ``[I]``, clusters after the iteration.
        loglik: float ``[I]``, mean per-demonstration log-likelihood [nats].
        grad_norm: float ``[I]``, largest per-step gradient inf-norm.
        seconds: float ``[I]``, wall time of the iteration [s].
        cluster_sizes: ``I`` tuples, demonstrations per cluster.
        feature_error: float ``[I]``, the estimator's feature-count error
            (NaN where it does not record one).
    """

    iteration: np.ndarray
    n_clusters: np.ndarray
    loglik: np.ndarray
    grad_norm: np.ndarray
    seconds: np.ndarray
    cluster_sizes: tuple[tuple[float, ...], ...]
    feature_error: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.feature_error is None:
            nan = np.full(self.iteration.shape[0], np.nan)
            object.__setattr__(self, "feature_error", nan)

    @classmethod
    def from_stats(cls, stats: list[IterationStats]) -> History:
        """Columns from an estimator's ``history_``."""
        return cls(
            np.array([s.iteration for s in stats], dtype=np.int64),
            np.array([s.n_clusters for s in stats], dtype=np.int64),
            np.array([s.loglik for s in stats], dtype=np.float64),
            np.array([s.grad_norm for s in stats], dtype=np.float64),
            np.array([s.seconds for s in stats], dtype=np.float64),
            tuple(tuple(float(x) for x in s.cluster_sizes) for s in stats),
            np.array(
                [getattr(s, "feature_error", np.nan) for s in stats], dtype=np.float64
            ),
        )

    @property
    def n_iterations(self) -> int:
        return int(self.iteration.shape[0])

    def main_clusters(self, n_demos: int, min_share: float = 0.1) -> np.ndarray:
        """``[I]`` clusters holding ``>= min_share`` of the demos, per iteration."""
        return np.array(
            [
                sum(1 for x in sizes if x >= min_share * n_demos - 1e-9)
                for sizes in self.cluster_sizes
            ],
            dtype=np.int64,
        )

    def to_records(self) -> list[dict[str, Any]]:
        """One JSON-ready dict per iteration."""
        return [
            {
                "iteration": int(self.iteration[i]),
                "n_clusters": int(self.n_clusters[i]),
                "loglik": _json_float(self.loglik[i]),
                "grad_norm": _json_float(self.grad_norm[i]),
                "seconds": float(self.seconds[i]),
                "feature_error": _json_float(self.feature_error[i]),
                "cluster_sizes": list(self.cluster_sizes[i]),
            }
            for i in range(self.n_iterations)
        ]


@dataclass(frozen=True)
class EstimatorResult:
    """What one fitted estimator learned.

    Attributes:
        method: ``nonparametric``, ``parametric`` or ``maxent``.
        reward_weights: ``[m, K]`` ``theta_j``, clusters by decreasing size.
        cluster_weights: ``[m]`` prior ``Psi`` (sums to 1).
        responsibilities: ``[N, m]`` posterior ``beta_ij`` (rows sum to 1).
        labels: int ``[N]`` MAP cluster of each demonstration.
        demo_loglik: ``[N, m]`` ``log P(tau_i | theta_j)`` [nats].
        history: per-iteration metrics.
        params: the estimator's resolved constructor arguments.
    """

    method: str
    reward_weights: np.ndarray
    cluster_weights: np.ndarray
    responsibilities: np.ndarray
    labels: np.ndarray
    demo_loglik: np.ndarray
    history: History
    params: dict[str, Any] = field(default_factory=dict)

    @property
    def n_clusters(self) -> int:
        return int(self.reward_weights.shape[0])

    @property
    def map_loglik(self) -> np.ndarray:
        """``[N]`` log-likelihood of each demonstration under its MAP cluster."""
        n = self.labels.shape[0]
        return self.demo_loglik[np.arange(n), self.labels]

    @property
    def sec_per_iter(self) -> float:
        """Mean wall seconds per iteration (NaN without iterations)."""
        sec = self.history.seconds
        return float(sec.mean()) if sec.size else math.nan


@dataclass(frozen=True)
class FitOutcome:
    """A fit of one method plus its MaxEnt baseline on one gridded dataset.

    Attributes:
        method: the requested method.
        model: the requested method's result.
        baseline: single-reward MaxEnt IRL on the same data (the same object
            as ``model`` when ``method == "maxent"``).
        episode_ids: ``N`` episode ids, in demonstration order.
        styles: ``N`` ground-truth styles, ``None`` where unknown.
        feature_names: ``K`` feature names.
        feature_set: name of the feature set (``paper``, ``rich``, ...).
        seed: seed of ``np.random.default_rng`` that drove the fit.
    """

    method: str
    model: EstimatorResult
    baseline: EstimatorResult
    episode_ids: tuple[str, ...]
    styles: tuple[str | None, ...]
    feature_names: tuple[str, ...]
    feature_set: str
    seed: int

    @property
    def n_demos(self) -> int:
        return len(self.episode_ids)


@dataclass(frozen=True)
class Run:
    """A run folder read back by :func:`load_run`.

    Attributes:
        path: the run folder.
        outcome: the fit.
        config: the resolved configuration saved with it.
    """

    path: Path
    outcome: FitOutcome
    config: dict[str, Any]


def validate_method(method: str, k: int | None) -> None:
    """Raise ``ValueError`` unless ``method`` and ``k`` go together.

    Raises:
        ValueError: unknown method; ``k`` missing or < 1 for ``parametric``;
            ``k`` given for another method.
    """
    if method not in METHODS:
        raise ValueError(
            f"unknown method {method!r}; choose one of {', '.join(METHODS)}"
        )
    if method == "parametric":
        if k is None:
            raise ValueError("method 'parametric' needs the number of clusters k")
        if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 1:
            raise ValueError(f"k must be a positive integer, got {k!r}")
    elif k is not None:
        raise ValueError(f"k applies to method 'parametric' only, not {method!r}")


def _build_estimator(method: str, params: dict[str, Any]) -> Any:
    cls = _ESTIMATORS[method]
    allowed = set(inspect.signature(cls.__init__).parameters) - {"self"}
    unknown = sorted(set(params) - allowed)
    if unknown:
        raise ValueError(
            f"unknown parameter(s) {', '.join(unknown)} for method {method!r}; "
            f"known: {', '.join(sorted(allowed))}"
        )
    return cls(**params)


def _resolved_params(estimator: Any) -> dict[str, Any]:
    names = set(inspect.signature(type(estimator).__init__).parameters) - {"self"}
    return {name: _json_value(getattr(estimator, name)) for name in sorted(names)}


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


def _warm_up(batch: MDPBatch, demos: Demonstrations) -> None:
    """Compile/load the kernels once so no fit's first iteration pays for it."""
    zero = np.zeros((1, batch.n_features))
    one = np.zeros(1, dtype=np.int64)
    evaluate_pairs(batch, zero, one, one, demos=demos, want_features=True)


def fit_gridded(
    gridded: GriddedLike,
    method: str,
    *,
    alpha: float = 3.0,
    k: int | None = None,
    seed: int = 0,
    **estimator_params: Any,
) -> FitOutcome:
    """Fit ``method`` and the single-reward MaxEnt baseline to a gridded dataset.

    The requested estimator gets ``np.random.default_rng(seed)``; the
    baseline is deterministic (zeros start) and shares ``learning_rate`` and
    ``max_iter`` with it (:data:`BASELINE_SHARED_PARAMS`). The kernels are
    warmed up once beforehand, so that seconds per iteration do not include
    compilation.

    Args:
        gridded: anything with ``batch``, ``demos``, ``episode_ids``,
            ``styles``, ``feature_names``, ``feature_set``.
        method: ``nonparametric``, ``parametric`` or ``maxent``.
        alpha: CRP concentration (``nonparametric`` only).
        k: number of clusters (``parametric`` only; required there).
        seed: seed of the fit's random generator.
        **estimator_params: further constructor arguments of the estimator
            (e.g. ``learning_rate``, ``max_iter``, ``tol``).

    Returns:
        The :class:`FitOutcome`.

    Raises:
        ValueError: unknown method or parameter, bad ``k``, no demonstrations,
            inconsistent gridded data.
    """
    validate_method(method, k)
    _check_gridded(gridded)
    params = dict(estimator_params)
    if method == "nonparametric":
        params["alpha"] = float(alpha)
    elif method == "parametric":
        params["n_clusters"] = int(k)  # type: ignore[arg-type]
    estimator = _build_estimator(method, params)
    base_params = {p: params[p] for p in BASELINE_SHARED_PARAMS if p in params}
    baseline_est = MaxEntIRL(**base_params) if method != "maxent" else None
    batch, demos = gridded.batch, gridded.demos
    _warm_up(batch, demos)
    rng = np.random.default_rng(seed)
    log.info("fitting %s to %d demonstrations", method, demos.n_demos)
    estimator.fit(batch, demos, rng=rng)
    model = _result(method, estimator)
    if baseline_est is None:
        baseline = model
    else:
        log.info("fitting the MaxEnt baseline")
        baseline_est.fit(batch, demos, rng=np.random.default_rng(seed))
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


def _style(style: Any) -> str | None:
    """A style label, ``None`` for unknown (``None``, NaN, pandas NA, ``""``)."""
    if style is None or style is pd.NA or style == "":
        return None
    if isinstance(style, float) and math.isnan(style):
        return None
    return str(style)


# --------------------------------------------------------------------------
# The run folder.


def _json_float(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _json_value(x: Any) -> Any:
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.floating):
        return float(x)
    if isinstance(x, np.ndarray):
        return x.tolist()
    return x


def _estimator_json(res: EstimatorResult, feature_names: tuple[str, ...]) -> dict:
    sizes = np.bincount(res.labels, minlength=res.n_clusters)
    return {
        "method": res.method,
        "n_clusters": res.n_clusters,
        "params": res.params,
        "cluster_prior": [float(w) for w in res.cluster_weights],
        "clusters": [
            {
                "cluster": j,
                "prior": float(res.cluster_weights[j]),
                "map_size": int(sizes[j]),
                "reward_weights": dict(
                    zip(feature_names, map(float, res.reward_weights[j]), strict=True)
                ),
            }
            for j in range(res.n_clusters)
        ],
        "sec_per_iter": _json_float(res.sec_per_iter),
        "history": res.history.to_records(),
    }


def _estimator_arrays(prefix: str, res: EstimatorResult) -> dict[str, np.ndarray]:
    hist = res.history
    width = max((len(s) for s in hist.cluster_sizes), default=0)
    sizes = np.full((hist.n_iterations, width), np.nan)
    for i, row in enumerate(hist.cluster_sizes):
        sizes[i, : len(row)] = row
    return {
        f"{prefix}_reward_weights": res.reward_weights,
        f"{prefix}_cluster_weights": res.cluster_weights,
        f"{prefix}_responsibilities": res.responsibilities,
        f"{prefix}_labels": res.labels,
        f"{prefix}_demo_loglik": res.demo_loglik,
        f"{prefix}_history_iteration": hist.iteration,
        f"{prefix}_history_n_clusters": hist.n_clusters,
        f"{prefix}_history_loglik": hist.loglik,
        f"{prefix}_history_grad_norm": hist.grad_norm,
        f"{prefix}_history_seconds": hist.seconds,
        f"{prefix}_history_cluster_sizes": sizes,
        f"{prefix}_history_feature_error": hist.feature_error,
    }


def check_run_dir_free(run_dir: str | os.PathLike) -> Path:
    """Raise ``ValueError`` if ``run_dir`` already holds something.

    An absent path or an empty folder is free.

    Returns:
        ``run_dir`` as a :class:`~pathlib.Path`.
    """
    path = Path(run_dir)
    if path.exists() and (not path.is_dir() or any(path.iterdir())):
        raise ValueError(f"output {path} already exists; refusing to overwrite it")
    return path


def save_run(run_dir: str | os.PathLike, outcome: FitOutcome, config: dict) -> Path:
    """Write a run folder atomically (temporary folder beside it, then rename).

    Args:
        run_dir: the folder to create; it must not exist (or be empty).
        outcome: the fit.
        config: the resolved configuration (JSON-serialisable); should hold
            ``dataset`` and ``gridding`` so that the run can be re-gridded.

    Returns:
        The run folder.

    Raises:
        ValueError: ``run_dir`` already holds something; ``config`` is not
            JSON-serialisable.
    """
    path = check_run_dir_free(run_dir)
    config = {"run_schema_version": RUN_SCHEMA_VERSION, **config}
    try:
        config_text = json.dumps(config, indent=2, sort_keys=True, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"config is not JSON-serialisable: {exc}") from exc
    fit = {
        "schema_version": RUN_SCHEMA_VERSION,
        "method": outcome.method,
        "seed": outcome.seed,
        "n_demos": outcome.n_demos,
        "feature_set": outcome.feature_set,
        "feature_names": list(outcome.feature_names),
        "episode_ids": list(outcome.episode_ids),
        "styles": list(outcome.styles),
        "model": _estimator_json(outcome.model, outcome.feature_names),
        "baseline": _estimator_json(outcome.baseline, outcome.feature_names),
    }
    arrays = _estimator_arrays("model", outcome.model)
    arrays.update(_estimator_arrays("baseline", outcome.baseline))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.tmp-", dir=path.parent))
    try:
        (tmp / "config.json").write_text(config_text + "\n")
        (tmp / "fit.json").write_text(json.dumps(fit, indent=2, allow_nan=False) + "\n")
        with open(tmp / "fit.npz", "wb") as fh:
            np.savez(fh, **arrays)
        check_run_dir_free(path)
        if path.exists():
            path.rmdir()  # empty (checked): rename cannot replace it otherwise
        os.rename(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    log.info("wrote run %s", path)
    return path


def _estimator_from(prefix: str, meta: dict, arrays: Any) -> EstimatorResult:
    sizes = arrays[f"{prefix}_history_cluster_sizes"]
    hist = History(
        iteration=arrays[f"{prefix}_history_iteration"].astype(np.int64),
        n_clusters=arrays[f"{prefix}_history_n_clusters"].astype(np.int64),
        loglik=arrays[f"{prefix}_history_loglik"].astype(np.float64),
        grad_norm=arrays[f"{prefix}_history_grad_norm"].astype(np.float64),
        seconds=arrays[f"{prefix}_history_seconds"].astype(np.float64),
        cluster_sizes=tuple(
            tuple(float(x) for x in row if not np.isnan(x)) for row in sizes
        ),
        feature_error=arrays.get(f"{prefix}_history_feature_error"),
    )
    return EstimatorResult(
        method=str(meta["method"]),
        reward_weights=arrays[f"{prefix}_reward_weights"],
        cluster_weights=arrays[f"{prefix}_cluster_weights"],
        responsibilities=arrays[f"{prefix}_responsibilities"],
        labels=arrays[f"{prefix}_labels"].astype(np.int64),
        demo_loglik=arrays[f"{prefix}_demo_loglik"],
        history=hist,
        params=dict(meta.get("params", {})),
    )


def load_run(run_dir: str | os.PathLike) -> Run:
    """Read a run folder written by :func:`save_run`.

    Raises:
        ValueError: missing folder or file, unreadable or inconsistent
            contents, or another :data:`RUN_SCHEMA_VERSION`.
    """
    path = Path(run_dir)
    if not path.is_dir():
        raise ValueError(f"run folder {path} does not exist")
    missing = [name for name in _FILES if not (path / name).is_file()]
    if missing:
        raise ValueError(f"{path} is not a run folder: missing {', '.join(missing)}")
    try:
        fit = json.loads((path / "fit.json").read_text())
        config = json.loads((path / "config.json").read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"run folder {path}: unreadable JSON ({exc})") from exc
    if not isinstance(fit, dict) or not isinstance(config, dict):
        raise ValueError(f"run folder {path}: fit.json/config.json must hold objects")
    version = fit.get("schema_version")
    if version != RUN_SCHEMA_VERSION:
        raise ValueError(
            f"run folder {path} has schema version {version!r}; this toolkit reads "
            f"version {RUN_SCHEMA_VERSION!r} (re-run bcirl fit)"
        )
    try:
        with np.load(path / "fit.npz", allow_pickle=False) as npz:
            arrays = {name: npz[name] for name in npz.files}
        model = _estimator_from("model", fit["model"], arrays)
        baseline = _estimator_from("baseline", fit["baseline"], arrays)
        outcome = FitOutcome(
            method=str(fit["method"]),
            model=model,
            baseline=baseline,
            episode_ids=tuple(str(e) for e in fit["episode_ids"]),
            styles=tuple(None if s is None else str(s) for s in fit["styles"]),
            feature_names=tuple(str(f) for f in fit["feature_names"]),
            feature_set=str(fit["feature_set"]),
            seed=int(fit["seed"]),
        )
    except (OSError, KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"run folder {path}: corrupt fit files ({exc!r})") from exc
    _check_consistent(path, outcome)
    return Run(path=path, outcome=outcome, config=config)


def _check_consistent(path: Path, outcome: FitOutcome) -> None:
    n, n_feat = outcome.n_demos, len(outcome.feature_names)
    for res in (outcome.model, outcome.baseline):
        m = res.n_clusters
        ok = (
            res.reward_weights.shape == (m, n_feat)
            and res.cluster_weights.shape == (m,)
            and res.responsibilities.shape == (n, m)
            and res.labels.shape == (n,)
            and res.demo_loglik.shape == (n, m)
            and len(outcome.styles) == n
            and (n == 0 or (res.labels.min() >= 0 and res.labels.max() < m))
        )
        if not ok:
            raise ValueError(f"run folder {path}: array shapes disagree with fit.json")


def cluster_posterior(
    batch: MDPBatch, demos: Demonstrations, run: Run | FitOutcome
) -> np.ndarray:
    """Posterior over a run's clusters for (new) demonstrations (paper Eq. 5).

    Args:
        batch: one MDP per demonstration, gridded like the run's data.
        demos: the demonstrations.
        run: the fitted run (its model's reward weights and cluster prior).

    Returns:
        ``[n_demos, m]``; rows sum to 1.

    Raises:
        ValueError: the batch's feature count differs from the run's.
    """
    from scipy.special import logsumexp

    from bcirl.mdp import check_demonstrations

    outcome = run.outcome if isinstance(run, Run) else run
    model = outcome.model
    if batch.n_features != model.reward_weights.shape[1]:
        raise ValueError(
            f"the demonstrations have {batch.n_features} features, the run "
            f"{model.reward_weights.shape[1]}"
        )
    if demos.n_demos == 0:
        raise ValueError("no demonstrations to classify")
    check_demonstrations(batch, demos)
    ev = evaluate_pairs(batch, model.reward_weights, demos=demos, want_features=False)
    loglik = ev.loglik.reshape(batch.n_mdps, -1)
    with np.errstate(divide="ignore"):
        joint = loglik + np.log(model.cluster_weights)[None, :]
    return np.exp(joint - logsumexp(joint, axis=1, keepdims=True))


# --------------------------------------------------------------------------
# Gridding again (report figures, classification).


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


def run_config(
    dataset: str | os.PathLike | None,
    gridding: dict[str, Any],
    gridded: Any,
    outcome: FitOutcome,
    **extra: Any,
) -> dict[str, Any]:
    """The standard ``config.json`` of a run (what ``bcirl fit`` saves).

    Experiments that call :func:`fit_gridded` and :func:`save_run` themselves
    should save this too, so that ``bcirl report`` can re-grid the run (road
    figure) and ``bcirl classify`` grids new data the same way.

    Args:
        dataset: the dataset folder the run was gridded from (``None``: none).
        gridding: keyword arguments given to :func:`bcirl.driving.gridding.grid_dataset`
            (e.g. ``{"feature_set": "paper"}``).
        gridded: the gridded dataset (its counts and grid are recorded).
        outcome: the fit (its resolved estimator parameters are recorded).
        **extra: further JSON-serialisable entries (command, seed, ...).
    """
    return {
        "dataset": None if dataset is None else str(Path(dataset).resolve()),
        "gridding": dict(gridding),
        "gridding_result": gridding_result(gridded),
        "toolkit_version": __version__,
        "seed": outcome.seed,
        "method": outcome.method,
        "estimator_params": outcome.model.params,
        "baseline_params": outcome.baseline.params,
        **{k: _json_value(v) for k, v in extra.items()},
    }


def grid_like_run(config: dict, dataset: Any) -> Any:
    """Grid a dataset the way a run's config says.

    Uses the gridding options ``config["gridding"]`` and, where the run
    recorded it (``config["gridding_result"]["grid"]``), the run's own grid
    geometry and decision interval, so that new demonstrations get the same
    states and features as the run's.

    Args:
        config: a run's config (``load_run(...).config``).
        dataset: a :class:`bcirl.driving.dataset.Dataset`.

    Returns:
        The :class:`bcirl.driving.gridding.GriddedDataset`.

    Raises:
        ValueError: bad dataset or gridding options.
    """
    from bcirl.driving.gridding import grid_dataset

    options = dict(config.get("gridding") or {})
    grid = (config.get("gridding_result") or {}).get("grid")
    if grid is not None and "grid" not in options:
        from bcirl.driving.grid import DrivingGrid

        try:
            options["grid"] = DrivingGrid.from_dict(grid)
        except (KeyError, TypeError) as exc:
            raise ValueError(f"the run's config has a malformed grid ({exc})") from exc
    return grid_dataset(dataset, **options)


def regrid(run: Run, dataset_path: str | os.PathLike | None = None) -> Any:
    """Re-grid a run's own dataset (``config["dataset"]``, or ``dataset_path``).

    Raises:
        ValueError: the run names no dataset, or it cannot be read or gridded.
    """
    from bcirl.driving.dataset import read_dataset

    path = dataset_path if dataset_path is not None else run.config.get("dataset")
    if not path:
        raise ValueError(f"run {run.path} names no dataset to re-grid")
    return grid_like_run(run.config, read_dataset(path))
