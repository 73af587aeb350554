"""What a fit learned: the containers of a fit outcome (docs/ARCHITECTURE.md).

A fit is one method (``nonparametric``, ``parametric`` or ``maxent``) fitted
to one gridded dataset, always together with single-reward MaxEnt IRL as its
baseline: :class:`FitOutcome` holds both :class:`EstimatorResult`, each with
its per-iteration :class:`History`, and, for a fit of a dataset, the
statistics baseline (:class:`analysis.baseline.BaselineResult`).
:func:`analysis.pipeline.fit_gridded` makes them (and
:func:`analysis.pipeline.fit_dataset` adds the statistics baseline);
:mod:`analysis.run_folder` saves and loads them.

Axis conventions: ``N`` demonstrations, ``m`` clusters, ``K`` features, ``I``
iterations. Log-likelihoods are natural logs of whole trajectories.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from analysis.baseline import BaselineResult
from analysis.heldout import HeldOutEvidence
from analysis.metrics import MAIN_CLUSTER_SHARE
from bcirl.estimators import IterationStats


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

    def main_clusters(
        self, n_demos: int, min_share: float = MAIN_CLUSTER_SHARE
    ) -> np.ndarray:
        """``[I]`` clusters holding ``>= min_share`` of the demos, per iteration."""
        return np.array(
            [
                sum(1 for x in sizes if x >= min_share * n_demos - 1e-9)
                for sizes in self.cluster_sizes
            ],
            dtype=np.int64,
        )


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
        gmm_baseline: the statistics baseline's clustering of the same ``N``
            demonstrations (:mod:`analysis.baseline`); ``None`` where the fit
            had no dataset (:func:`analysis.pipeline.fit_gridded` alone) or
            the run folder predates it.
        heldout: k-fold held-out mixture log-likelihoods of the model and
            MaxEnt (:mod:`analysis.heldout`); ``None`` where not computed.
    """

    method: str
    model: EstimatorResult
    baseline: EstimatorResult
    episode_ids: tuple[str, ...]
    styles: tuple[str | None, ...]
    feature_names: tuple[str, ...]
    feature_set: str
    seed: int
    gmm_baseline: BaselineResult | None = None
    heldout: HeldOutEvidence | None = None

    @property
    def n_demos(self) -> int:
        return len(self.episode_ids)
