"""Parametric BCIRL: a known number of clusters, fitted by EM (paper Sec. 3).

:func:`em_step` is one EM iteration as a pure function; :class:`ParametricBCIRL`
loops over it. Axis conventions are those of :mod:`bcirl.estimators._base`.
See ``docs/ARCHITECTURE.md``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from bcirl.causal import causal_terms
from bcirl.estimators._base import (
    IterationCallback,
    IterationStats,
    RandomState,
    RewardMixture,
    as_generator,
    check_params,
    mixture_loglik,
    posterior,
    prepare,
    report_iteration,
)
from bcirl.mdp import Demonstrations, MDPBatch


@dataclass(frozen=True)
class EMStep:
    """The result of one EM iteration (:func:`em_step`).

    Attributes:
        thetas: ``[m, n_features]`` rewards after the M-step.
        weights: ``[m]`` cluster prior ``Psi`` after it (Eq. 10).
        beta: ``[n_demos, m]`` responsibilities of the E-step (Eq. 5).
        loglik: mean mixture log-likelihood [nats] under the parameters the
            iteration started from.
        grad_norm: largest ``||gradient||_inf`` over the clusters (per step).
        feature_error: ``sum_ij beta_ij ||phi(tau_i) - E_pi_j[phi]||^2 /
            n_demos`` (not yet per step squared).
    """

    thetas: np.ndarray
    weights: np.ndarray
    beta: np.ndarray
    loglik: float
    grad_norm: float
    feature_error: float


def em_step(
    batch: MDPBatch,
    demos: Demonstrations,
    phi_demo: np.ndarray,
    mean_h: float,
    thetas: np.ndarray,
    weights: np.ndarray,
    learning_rate: float,
) -> EMStep:
    """One EM iteration: responsibilities, then one weighted gradient step.

    The E-step computes ``beta_ij`` (Eq. 5) by log-sum-exp; the M-step sets
    ``Psi_j = sum_i beta_ij / n`` (Eq. 10) and takes one gradient-ascent step
    on each ``theta_j`` (Eq. 9) with the per-step gradient (the exact gradient
    of the log-likelihood, :mod:`bcirl.causal`).

    Args:
        batch, demos: the data.
        phi_demo: ``[n_demos, n_features]`` the demonstrations' feature counts.
        mean_h: mean horizon [decisions].
        thetas: ``[m, n_features]`` the current rewards.
        weights: ``[m]`` the current prior ``Psi``.
        learning_rate: step on the per-step gradient.

    Returns:
        The :class:`EMStep`.
    """
    n, m = demos.n_demos, thetas.shape[0]
    ct = causal_terms(batch, demos, thetas)
    loglik = ct.loglik.reshape(n, m)
    fe = -ct.grad.reshape(n, m, -1)  # the exact gradient is phi - fe
    beta = posterior(loglik, weights)  # E-step, Eq. 5
    mix = mixture_loglik(loglik, weights)
    sizes = beta.sum(axis=0)
    diff = phi_demo[:, None, :] - fe  # [n, m, K]
    grad = np.einsum("ij,ijk->jk", beta, diff) / (
        np.maximum(sizes, 1e-12)[:, None] * mean_h
    )
    thetas = thetas + learning_rate * grad  # M-step (ascent)
    weights = np.maximum(sizes / n, 1e-300)  # Eq. 10
    gnorm = float(np.max(np.abs(grad)))
    fe_err = float(np.sum(beta * np.sum(diff**2, axis=2)) / n)
    return EMStep(thetas, weights, beta, mix, gnorm, fe_err)


class ParametricBCIRL(RewardMixture):
    """Behaviour-clustering IRL with a known number of clusters (paper Sec. 3).

    EM (:func:`em_step`) from rewards drawn from ``N(0, init_scale^2 I)`` and
    the maximum-entropy prior ``Psi_j = 1 / m``.

    Args:
        n_clusters: ``m``.
        learning_rate: step on the per-step gradient.
        max_iter: EM iterations.
        tol: stop when every cluster's ``||gradient||_inf`` is below this.
        init_scale: standard deviation of the initial weights ``N(0, s^2)``.
        random_state: draws the initial weights: an int seed, a
            ``np.random.Generator`` (used and advanced) or None.
    """

    def __init__(
        self,
        n_clusters: int = 2,
        learning_rate: float = 0.5,
        max_iter: int = 100,
        tol: float = 1e-4,
        init_scale: float = 1.0,
        random_state: RandomState = None,
    ):
        self.n_clusters = n_clusters
        self.learning_rate = learning_rate
        self.max_iter = max_iter
        self.tol = tol
        self.init_scale = init_scale
        self.random_state = random_state

    def fit(
        self,
        batch: MDPBatch,
        demos: Demonstrations,
        *,
        callback: IterationCallback | None = None,
    ) -> ParametricBCIRL:
        """Fit ``n_clusters`` rewards and the cluster prior by EM.

        Args:
            batch: one MDP per demonstration.
            demos: the demonstrations.
            callback: called after each iteration with its
                :class:`~bcirl.estimators._base.IterationStats`
                (:data:`~bcirl.estimators._base.IterationCallback`).

        Returns:
            ``self``, fitted.

        Raises:
            ValueError: ``n_clusters < 1``, or data that do not fit.
        """
        check_params(self, at_least={"n_clusters": 1})
        rng = as_generator(self.random_state)
        phi_demo, mean_h = prepare(batch, demos)
        m = self.n_clusters
        thetas = rng.normal(0.0, self.init_scale, size=(m, batch.n_features))
        weights = np.full(m, 1.0 / m)  # Psi^(0): maximum-entropy prior
        history: list[IterationStats] = []
        for it in range(1, self.max_iter + 1):
            t0 = time.perf_counter()
            step = em_step(
                batch, demos, phi_demo, mean_h, thetas, weights, self.learning_rate
            )
            thetas, weights = step.thetas, step.weights
            history.append(
                IterationStats(
                    it,
                    m,
                    step.loglik,
                    step.grad_norm,
                    time.perf_counter() - t0,
                    tuple(float(x) for x in step.beta.sum(axis=0)),
                    step.feature_error / mean_h**2,
                    tuple(int(x) for x in np.argmax(step.beta, axis=1)),
                    thetas.copy(),
                )
            )
            report_iteration(callback, history[-1])
            if step.grad_norm < self.tol:
                break
        self.reward_weights_ = thetas
        self.cluster_weights_ = weights
        self.demo_loglik_ = self.predict_log_likelihood(batch, demos)
        self.responsibilities_ = posterior(self.demo_loglik_, weights)
        self.labels_ = np.argmax(self.responsibilities_, axis=1)
        self.history_ = history
        return self
