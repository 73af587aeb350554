"""Held-out evidence: k-fold mixture log-likelihoods of the model and of MaxEnt.

The in-sample log-likelihoods a fit reports favour the model with more
rewards. Here both are judged on demonstrations they never saw
(docs/ARCHITECTURE.md, "Report"):

1. The demonstrations are dealt into ``n_folds`` folds at random
   (:func:`fold_of`, seeded): a permutation, cut into folds whose sizes
   differ by at most one.
2. For every fold, the model (the fit's method and settings) and the
   single-reward MaxEnt baseline are refitted **without labels** on the other
   folds (:func:`analysis.pipeline.fit_gridded`, seed ``seed + 1 + fold``).
   The folds are independent tasks (:mod:`analysis.parallel`: in this
   process, in worker processes or on Ray); a fold's seed is its number's,
   so the evidence is the same whatever runs them.
3. Each left-out demonstration is scored by its mixture log-likelihood
   ``log sum_j Psi_j P(tau | theta_j)`` [nats], the learned cluster weights
   ``Psi`` included (for MaxEnt, ``log P(tau | theta)``).

The gain is the model's mean minus MaxEnt's, per fold; its mean and standard
deviation over the folds are reported, and ``exp(gain)`` is the paper's
likelihood ratio per demonstration.

Axis conventions: ``N`` demonstrations, ``F`` folds.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np
from scipy.special import logsumexp

from analysis.parallel import SERIAL, Executor, TaskProgress
from bcirl.softvi import evaluate_pairs

log = logging.getLogger(__name__)

#: the default number of folds
DEFAULT_FOLDS = 5


@dataclass(frozen=True)
class HeldOutEvidence:
    """Held-out mixture log-likelihoods of a fit (module docstring).

    Attributes:
        fold: int64 ``[N]`` the fold of each demonstration.
        model: float ``[N]`` each demonstration's held-out mixture
            log-likelihood under the model fitted without its fold [nats].
        maxent: float ``[N]`` the same under single-reward MaxEnt [nats].
    """

    fold: np.ndarray
    model: np.ndarray
    maxent: np.ndarray

    @property
    def n_folds(self) -> int:
        return int(self.fold.max()) + 1

    def per_fold(self, values: np.ndarray) -> np.ndarray:
        """``[F]`` mean of ``values`` over each fold's demonstrations."""
        sums = np.bincount(self.fold, values, minlength=self.n_folds)
        return sums / np.bincount(self.fold, minlength=self.n_folds)

    @property
    def gain(self) -> np.ndarray:
        """``[F]`` model minus MaxEnt, mean per demonstration of each fold [nats]."""
        return self.per_fold(self.model) - self.per_fold(self.maxent)


def fold_of(n_demos: int, n_folds: int, seed: int) -> np.ndarray:
    """int64 ``[N]``: a random fold per demonstration, sizes within one.

    Raises:
        ValueError: fewer than 2 folds, or fewer demonstrations than folds.
    """
    if n_folds < 2:
        raise ValueError(f"held-out evidence needs at least 2 folds, got {n_folds}")
    if n_demos < n_folds:
        raise ValueError(f"{n_folds} folds need at least {n_folds} demonstrations")
    order = np.random.default_rng(seed).permutation(n_demos)
    fold = np.empty(n_demos, dtype=np.int64)
    fold[order] = np.arange(n_demos) % n_folds
    return fold


def _subset(gridded: Any, idx: np.ndarray) -> SimpleNamespace:
    return SimpleNamespace(
        batch=gridded.batch.subset(idx),
        demos=gridded.demos.subset(idx),
        episode_ids=tuple(gridded.episode_ids[i] for i in idx),
        styles=tuple(gridded.styles[i] for i in idx),
        feature_names=gridded.feature_names,
        feature_set=gridded.feature_set,
    )


def mixture_scores(
    gridded: Any, idx: np.ndarray, thetas: np.ndarray, weights: np.ndarray
) -> np.ndarray:
    """``[len(idx)]`` ``log sum_j Psi_j P(tau_i | theta_j)`` of demos ``idx``."""
    sub = _subset(gridded, idx)
    thetas = np.atleast_2d(np.asarray(thetas, dtype=np.float64))
    ev = evaluate_pairs(sub.batch, thetas, demos=sub.demos, want_features=False)
    loglik = ev.loglik.reshape(len(idx), thetas.shape[0])
    with np.errstate(divide="ignore"):
        log_w = np.log(np.asarray(weights, dtype=np.float64))
    return logsumexp(loglik + log_w[None, :], axis=1)


def _fold_task(shared: tuple[Any, np.ndarray, Any, int], f: int) -> tuple:
    """Refit without fold ``f`` and score it: ``(model, maxent)`` scores of its demos.

    Args:
        shared: ``(gridded, fold, fit_fold, seed)`` as in :func:`heldout_evidence`.
        f: the fold.
    """
    gridded, fold, fit_fold, seed = shared
    test = np.flatnonzero(fold == f)
    train = np.flatnonzero(fold != f)
    outcome = fit_fold(_subset(gridded, train), seed + 1 + f)
    res, base = outcome.model, outcome.baseline
    return (
        mixture_scores(gridded, test, res.reward_weights, res.cluster_weights),
        mixture_scores(gridded, test, base.reward_weights, base.cluster_weights),
    )


def heldout_evidence(
    gridded: Any,
    fit_fold: Any,
    n_folds: int = DEFAULT_FOLDS,
    seed: int = 0,
    executor: Executor = SERIAL,
    progress: TaskProgress | None = None,
) -> HeldOutEvidence:
    """k-fold held-out mixture log-likelihoods (module docstring).

    Args:
        gridded: the gridded dataset (``batch``, ``demos``, ``episode_ids``,
            ``styles``, ``feature_names``, ``feature_set``).
        fit_fold: ``fit_fold(train, seed) -> FitOutcome``, the fit's method
            and settings on a training subset (the pipeline passes
            :func:`analysis.pipeline.fit_gridded` with the fit's config);
            picklable (module-level) for an executor with workers or Ray.
        n_folds: folds.
        seed: seed of the folds; fold ``f`` is refitted with ``seed + 1 + f``.
        executor: runs the folds (:mod:`analysis.parallel`).
        progress: gets ``(folds done, n_folds)`` as folds finish.

    Returns:
        The :class:`HeldOutEvidence`.

    Raises:
        ValueError: too few folds or demonstrations.
    """
    with heldout_started(gridded, fit_fold, n_folds, seed, executor) as evidence:
        return evidence(progress)


@contextmanager
def heldout_started(
    gridded: Any,
    fit_fold: Any,
    n_folds: int = DEFAULT_FOLDS,
    seed: int = 0,
    executor: Executor = SERIAL,
) -> Iterator[Callable[[TaskProgress | None], HeldOutEvidence]]:
    """:func:`heldout_evidence`'s folds, started now; the block gets the evidence.

    Yields ``evidence(progress)``, which waits for the folds. With local
    workers they run from the start of the block
    (:meth:`analysis.parallel.Executor.started`), so that the fit of every
    demonstration can run beside them, and once ``evidence`` is called this
    process runs the folds that no worker has started; the evidence is the
    same.

    Raises:
        ValueError: too few folds or demonstrations (before anything starts).
    """
    n = gridded.demos.n_demos
    fold = fold_of(n, n_folds, seed)
    # only what the folds read travels to the workers
    shared = (_subset(gridded, np.arange(n)), fold, fit_fold, seed)
    # join_in: the fit beside them is done once the evidence is asked for,
    # and this process then takes the folds no worker has started
    with executor.started(_fold_task, shared, range(n_folds), join_in=True) as scores:
        yield lambda progress=None: _evidence(fold, scores(progress))


def _evidence(fold: np.ndarray, scores: list[tuple]) -> HeldOutEvidence:
    """The :class:`HeldOutEvidence` of every fold's ``(model, maxent)`` scores."""
    n_folds = len(scores)
    model = np.empty(fold.size)
    maxent = np.empty(fold.size)
    for f, (model_f, maxent_f) in enumerate(scores):
        test = np.flatnonzero(fold == f)
        model[test], maxent[test] = model_f, maxent_f
        log.info(
            "held-out fold %d/%d: model %.3f, MaxEnt %.3f nats per demonstration",
            f + 1,
            n_folds,
            float(model_f.mean()),
            float(maxent_f.mean()),
        )
    return HeldOutEvidence(fold=fold, model=model, maxent=maxent)
