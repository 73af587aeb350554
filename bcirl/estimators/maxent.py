"""Single-reward maximum-entropy IRL (Ziebart 2008), fitted to convergence.

The baseline of the clustering methods: one reward for all demonstrations,
the maximum of ``sum_i log P(tau_i | theta)`` (minus the prior's
``|theta|^2 / (2 prior_scale^2)`` when given) found by L-BFGS
(:func:`bcirl.estimators.mstep.fit_reward`, the exact gradient of
:mod:`bcirl.causal`) from zeros, preconditioned by the exact Hessian once
near the optimum. Axis conventions are those of
:mod:`bcirl.estimators._base`. See ``docs/ARCHITECTURE.md``.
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
from bcirl.estimators.mstep import fit_reward
from bcirl.mdp import Demonstrations, MDPBatch


class MaxEntIRL(RewardMixture):
    """Single-reward maximum-entropy IRL by L-BFGS (Ziebart 2008).

    Deterministic (it starts from zero weights), so it takes no
    ``random_state``. The fitted attributes are those of every estimator
    (:mod:`bcirl.estimators._base`) with one cluster; ``converged_`` says
    whether L-BFGS met ``tol``.

    Args:
        prior_scale: MAP under ``N(0, prior_scale^2 I)``; ``None``: maximum
            likelihood (a feature the demonstrations never touch then drives
            its weight towards minus infinity until ``tol`` is met).
        max_iter: L-BFGS iteration budget.
        tol: stop when the largest component of the per-step gradient falls
            below this.
    """

    def __init__(
        self,
        prior_scale: float | None = None,
        max_iter: int = 500,
        tol: float = 1e-6,
    ):
        self.prior_scale = prior_scale
        self.max_iter = max_iter
        self.tol = tol

    def fit(
        self,
        batch: MDPBatch,
        demos: Demonstrations,
        *,
        callback: IterationCallback | None = None,
        theta0: np.ndarray | None = None,
    ) -> MaxEntIRL:
        """Fit one reward to all demonstrations.

        Args:
            batch: one MDP per demonstration.
            demos: the demonstrations.
            callback: called after each L-BFGS iteration with its
                :class:`~bcirl.estimators._base.IterationStats`
                (:data:`~bcirl.estimators._base.IterationCallback`).
            theta0: ``[d]`` where L-BFGS starts (zeros by default), for
                example the same model's MAP reward fitted to a looser
                tolerance (:func:`~bcirl.estimators.evidence.
                evidence_prior_scale`'s): the same stopping rule in fewer
                iterations.

        Returns:
            ``self``, fitted.

        Raises:
            ValueError: data that do not fit.
        """
        prepare(batch, demos)
        history: list[IterationStats] = []
        n = demos.n_demos
        mean_h = float(np.mean(demos.steps))
        clock = [time.perf_counter()]

        def record(theta: np.ndarray, per_step: float, gnorm: float) -> None:
            now = time.perf_counter()
            history.append(
                IterationStats(
                    len(history) + 1,
                    1,
                    per_step * mean_h,
                    gnorm,
                    now - clock[0],
                    (float(n),),
                    float("nan"),
                    (0,) * n,
                    theta[None, :].copy(),
                )
            )
            clock[0] = now
            report_iteration(callback, history[-1])

        fit = fit_reward(
            batch,
            demos,
            np.arange(n),
            self.prior_scale,
            theta0,
            gtol=self.tol,
            max_iter=self.max_iter,
            callback=record,
        )
        self.reward_weights_ = fit.theta[None, :]
        self.cluster_weights_ = np.ones(1)
        self.demo_loglik_ = self.predict_log_likelihood(batch, demos)
        self.responsibilities_ = np.ones((n, 1))
        self.labels_ = np.zeros(n, dtype=np.int64)
        self.converged_ = fit.converged
        self.history_ = history
        return self
