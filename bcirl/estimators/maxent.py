"""Single-reward maximum-entropy IRL (Ziebart 2008) by gradient ascent.

The baseline of the clustering methods: one reward for all demonstrations,
``theta += lr * mean_i (phi(tau_i) - E_pi[phi]) / mean_h`` (the per-step
gradient of :mod:`bcirl.estimators.mstep`) from zeros. Axis conventions are
those of :mod:`bcirl.estimators._base`. See ``docs/ARCHITECTURE.md``.
"""

from __future__ import annotations

import time

import numpy as np

from bcirl.estimators._base import (
    IterationCallback,
    IterationStats,
    RewardMixture,
    prepare,
    report_iteration,
)
from bcirl.mdp import Demonstrations, MDPBatch
from bcirl.softvi import evaluate_pairs


class MaxEntIRL(RewardMixture):
    """Single-reward maximum-entropy IRL by gradient ascent (Ziebart 2008).

    Deterministic (it starts from zero weights), so it takes no
    ``random_state``. The fitted attributes are those of every estimator
    (:mod:`bcirl.estimators._base`) with one cluster.

    Args:
        learning_rate: step on the per-step log-likelihood gradient.
        max_iter: iteration budget.
        tol: stop when ``||gradient||_inf`` (per step) falls below this.
    """

    def __init__(
        self, learning_rate: float = 0.5, max_iter: int = 100, tol: float = 1e-4
    ):
        self.learning_rate = learning_rate
        self.max_iter = max_iter
        self.tol = tol

    def fit(
        self,
        batch: MDPBatch,
        demos: Demonstrations,
        *,
        callback: IterationCallback | None = None,
    ) -> MaxEntIRL:
        """Fit one reward to all demonstrations.

        Args:
            batch: one MDP per demonstration.
            demos: the demonstrations.
            callback: called after each iteration with its
                :class:`~bcirl.estimators._base.IterationStats`
                (:data:`~bcirl.estimators._base.IterationCallback`).

        Returns:
            ``self``, fitted.

        Raises:
            ValueError: data that do not fit.
        """
        phi_demo, mean_h = prepare(batch, demos)
        theta = np.zeros(batch.n_features)
        history: list[IterationStats] = []
        n = demos.n_demos
        for it in range(1, self.max_iter + 1):
            t0 = time.perf_counter()
            ev = evaluate_pairs(batch, theta[None], demos=demos, want_features=True)
            grad = (phi_demo - ev.feature_expectation).mean(axis=0) / mean_h
            gnorm = float(np.max(np.abs(grad)))
            theta = theta + self.learning_rate * grad
            fe_err = float(np.mean(np.sum((phi_demo - ev.feature_expectation) ** 2, 1)))
            history.append(
                IterationStats(
                    it,
                    1,
                    float(ev.loglik.mean()),
                    gnorm,
                    time.perf_counter() - t0,
                    (float(n),),
                    fe_err / mean_h**2,
                    (0,) * n,
                    theta[None, :].copy(),
                )
            )
            report_iteration(callback, history[-1])
            if gnorm < self.tol:
                break
        self.reward_weights_ = theta[None, :]
        self.cluster_weights_ = np.ones(1)
        self.demo_loglik_ = self.predict_log_likelihood(batch, demos)
        self.responsibilities_ = np.ones((n, 1))
        self.labels_ = np.zeros(n, dtype=np.int64)
        self.history_ = history
        return self
