"""What every estimator shares: iteration metrics, data checks, the posterior.

Also the reward prior's density (:func:`log_gaussian_prior`), which
DPM-BIRL's reward steps and its split-merge moves both use.

The estimators follow scikit-learn's conventions (``sklearn.base.BaseEstimator``):
``__init__`` stores its arguments, ``fit(batch, demos)`` validates them and
returns ``self``, randomness comes in as ``random_state`` and learned
attributes end in ``_``:

* ``reward_weights_``: ``[n_clusters, n_features]`` (``theta_j``).
* ``cluster_weights_``: ``[n_clusters]`` prior ``Psi`` (paper Eq. 10).
* ``responsibilities_``: ``[n_demos, n_clusters]`` posterior ``beta_ij``
  (Eq. 5) under the final parameters.
* ``labels_``: ``[n_demos]`` MAP cluster of each demonstration.
* ``demo_loglik_``: ``[n_demos, n_clusters]`` ``log P(tau_i | theta_j)``.
* ``history_``: one :class:`IterationStats` per iteration.

Every ``fit`` also takes the keyword ``callback`` (an
:data:`IterationCallback`): called once after each iteration with that
iteration's :class:`IterationStats`, so that a caller can follow a long fit
(the command line draws a progress bar from it). It is an argument of
``fit``, not of ``__init__``, in the way of scikit-learn's fit parameters: it
observes one fit and is no setting of the estimator, so ``get_params``,
``clone`` and the recorded parameters of a run do not carry it. Its return
value is ignored and it must not change its argument; ``history_`` stays
the record of the fit.

Axis conventions are those of :mod:`bcirl.softvi`: one MDP per
demonstration, ``thetas[j, k]`` the weight of feature ``k`` in cluster ``j``,
``loglik[i, j]`` demonstration ``i`` under cluster ``j``. See
``docs/ARCHITECTURE.md``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.special import logsumexp
from sklearn.base import BaseEstimator
from sklearn.utils.validation import check_is_fitted

from bcirl.mdp import Demonstrations, MDPBatch, check_demonstrations
from bcirl.softvi import demo_feature_counts, evaluate_pairs

#: what ``random_state`` may be: a seed, a generator, or None (fresh entropy)
RandomState = int | np.random.Generator | None


@dataclass(frozen=True)
class IterationStats:
    """Metrics of one iteration of a fit.

    Attributes:
        iteration: 1-based iteration number.
        n_clusters: clusters after the iteration.
        loglik: mean per-demonstration log-likelihood [nats] under the
            parameters the iteration started from (mixture likelihood
            ``log sum_j Psi_j P(tau_i | theta_j)`` for the BCIRL methods).
        grad_norm: largest ``||gradient||_inf`` over the clusters (per step).
        seconds: wall time of the iteration [s].
        cluster_sizes: demonstrations seated in each cluster (nonparametric:
            the bootstrap counts; parametric: the soft sums ``sum_i beta_ij``).
        feature_error: mean over demonstrations of the squared norm of
            ``phi(tau_i) - E_pi_j[phi]`` for their cluster(s) ``j`` (weighted by
            ``beta_ij``), per step squared: the paper's Fig. 1 metric with the
            empirical counts standing in for the expert's.
        assignments: MAP cluster of each demonstration after the iteration.
        reward_weights: ``[n_clusters, n_features]`` after the iteration.
        moves: split-merge moves taken in the iteration (nonparametric BCIRL
            with ``split_merge``), e.g. ``"split 2 -> 12 + 9"``.
    """

    iteration: int
    n_clusters: int
    loglik: float
    grad_norm: float
    seconds: float
    cluster_sizes: tuple[float, ...] = ()
    feature_error: float = float("nan")
    assignments: tuple[int, ...] = ()
    reward_weights: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    moves: tuple[str, ...] = ()


#: ``callback(stats)`` after each iteration of a fit (see the module docstring)
IterationCallback = Callable[[IterationStats], None]


def report_iteration(callback: IterationCallback | None, stats: IterationStats) -> None:
    """Hand ``stats`` to ``callback`` (the ``fit`` keyword), if there is one."""
    if callback is not None:
        callback(stats)


def as_generator(random_state: RandomState) -> np.random.Generator:
    """The generator of a fit: ``np.random.default_rng(random_state)``.

    An int (or a sequence of ints) seeds a new generator, so the fit is the
    same as with ``np.random.default_rng(seed)``; a ``Generator`` is used
    itself (and advanced by the fit); ``None`` draws fresh entropy.
    """
    return np.random.default_rng(random_state)


def check_params(
    estimator: BaseEstimator,
    positive: tuple[str, ...] = (),
    at_least: dict[str, int] | None = None,
    options: dict[str, tuple[str, ...]] | None = None,
    flags: tuple[str, ...] = (),
) -> None:
    """Check an estimator's parameters (in ``fit``, as scikit-learn does).

    Args:
        estimator: the estimator whose attributes are checked.
        positive: parameters that must be finite and ``> 0``.
        at_least: parameters and their smallest allowed value.
        options: parameters and their allowed values.
        flags: parameters that must be ``True`` or ``False``.

    Raises:
        ValueError: naming the first parameter out of its range.
    """
    for name in positive:
        value = getattr(estimator, name)
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    for name, low in (at_least or {}).items():
        if getattr(estimator, name) < low:
            raise ValueError(f"{name} must be >= {low}")
    for name, allowed in (options or {}).items():
        if getattr(estimator, name) not in allowed:
            raise ValueError(f"{name} must be one of {allowed}")
    for name in flags:
        if not isinstance(getattr(estimator, name), bool):
            raise ValueError(f"{name} must be True or False")


def prepare(batch: MDPBatch, demos: Demonstrations) -> tuple[np.ndarray, float]:
    """Validate the data; return the demonstrations' feature counts and mean horizon.

    Returns:
        ``(phi_demo [n_demos, n_features], mean_h)``.

    Raises:
        ValueError: no demonstrations, or demonstrations that do not fit the
            MDPs (:func:`bcirl.mdp.check_demonstrations`).
    """
    if demos.n_demos == 0:
        raise ValueError("no demonstrations to fit")
    check_demonstrations(batch, demos)
    return demo_feature_counts(batch, demos), float(np.mean(demos.steps))


def posterior(loglik: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Responsibilities ``beta_ij`` (paper Eq. 5) by log-sum-exp.

    Args:
        loglik: ``[n_demos, n_clusters]`` ``log P(tau_i | theta_j)``.
        weights: ``[n_clusters]`` the cluster prior ``Psi`` (zeros allowed).

    Returns:
        ``[n_demos, n_clusters]``; rows sum to 1.
    """
    with np.errstate(divide="ignore"):
        joint = loglik + np.log(weights)[None, :]
    return np.exp(joint - logsumexp(joint, axis=1, keepdims=True))


def mixture_loglik(loglik: np.ndarray, weights: np.ndarray) -> float:
    """Mean over demonstrations of ``log sum_j Psi_j P(tau_i | theta_j)`` [nats].

    Args:
        loglik: ``[n_demos, n_clusters]``.
        weights: ``[n_clusters]`` the cluster prior ``Psi``.
    """
    with np.errstate(divide="ignore"):
        return float(np.mean(logsumexp(loglik + np.log(weights)[None, :], axis=1)))


class RewardMixture(BaseEstimator):
    """Prediction code shared by the fitted estimators (a mixture of rewards)."""

    reward_weights_: np.ndarray
    cluster_weights_: np.ndarray

    def predict_log_likelihood(
        self, batch: MDPBatch, demos: Demonstrations
    ) -> np.ndarray:
        """Log-likelihoods of new demonstrations under the learned rewards.

        Args:
            batch: one MDP per new demonstration, built like the training one.
            demos: the new demonstrations.

        Returns:
            ``[n_demos, n_clusters]`` ``log P(tau_i | theta_j)``.

        Raises:
            sklearn.exceptions.NotFittedError: before ``fit``.
            ValueError: demonstrations that do not fit the MDPs.
        """
        check_is_fitted(self)
        check_demonstrations(batch, demos)
        ev = evaluate_pairs(
            batch, self.reward_weights_, demos=demos, want_features=False
        )
        return ev.loglik.reshape(batch.n_mdps, -1)

    def predict_proba(self, batch: MDPBatch, demos: Demonstrations) -> np.ndarray:
        """Posterior over the learned clusters for new demonstrations (Eq. 5).

        Args:
            batch: one MDP per new demonstration, built like the training one.
            demos: the new demonstrations.

        Returns:
            ``[n_demos, n_clusters]``; rows sum to 1.

        Raises:
            sklearn.exceptions.NotFittedError: before ``fit``.
        """
        check_is_fitted(self)
        loglik = self.predict_log_likelihood(batch, demos)
        return posterior(loglik, self.cluster_weights_)

    def predict(self, batch: MDPBatch, demos: Demonstrations) -> np.ndarray:
        """MAP cluster of each new demonstration.

        Returns:
            ``[n_demos]`` cluster indices.

        Raises:
            sklearn.exceptions.NotFittedError: before ``fit``.
        """
        check_is_fitted(self)
        return np.argmax(self.predict_proba(batch, demos), axis=1)


def log_gaussian_prior(thetas: np.ndarray, prior_scale: float) -> np.ndarray:
    """``log N(theta_j; 0, prior_scale^2 I)`` of each row ``[n_clusters]``."""
    k = thetas.shape[1]
    return -0.5 * np.sum(thetas**2, axis=1) / prior_scale**2 - k * (
        np.log(prior_scale) + 0.5 * np.log(2 * np.pi)
    )
