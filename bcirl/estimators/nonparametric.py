"""Nonparametric BCIRL: CRP prior and stochastic EM (paper Algorithm 1).

:class:`NonparametricBCIRL` is a thin loop over named steps: the E-step's
fresh draws and CRP reseating (:mod:`bcirl.estimators.crp`), the M-step's
gradient steps (:mod:`bcirl.estimators.mstep`) and the optional split-merge
moves (:mod:`bcirl.estimators.split_merge`). Axis conventions are those of
:mod:`bcirl.estimators.crp`. See ``docs/ARCHITECTURE.md``.
"""

from __future__ import annotations

import logging
import time
from dataclasses import replace

import numpy as np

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
from bcirl.estimators.crp import RESEAT_RULES, CRPRule, e_step
from bcirl.estimators.evidence import CRITERIA
from bcirl.estimators.mstep import MStep, StepRule, converge_clusters, m_step
from bcirl.estimators.search import evidence_search
from bcirl.estimators.split_merge import (
    MoveContext,
    final_merges,
    move_residuals,
    split_merge_step,
)
from bcirl.mdp import Demonstrations, MDPBatch

log = logging.getLogger(__name__)


class NonparametricBCIRL(RewardMixture):
    """Nonparametric BCIRL: CRP prior and stochastic EM (paper Algorithm 1).

    Each iteration draws fresh clusters from the prior, reseats every
    demonstration by sampling from its CRP posterior (the ``bootStrap`` of
    Algorithm 1), removes empty clusters and takes gradient-ascent steps on
    each cluster's reward. Errata of the published pseudo-code, fixed here
    (see ``docs/ARCHITECTURE.md``):

    1. the reward update is gradient *ascent*,
       ``theta_j += lr * (phi_D,j - phi_pi_j)``;
    2. the learning rate is its own parameter, not the CRP ``alpha``;
    3. the fit stops when *all* clusters' gradients are below ``tol`` (or the
       likelihood has converged), not at the first cluster that is;
    4. each ``pi_j`` is computed once per iteration, not once per
       demonstration;
    5. every likelihood stays in log space.

    Args:
        alpha: CRP concentration (paper: 3).
        learning_rate: step on the per-step gradient.
        n_bootstrap: draws from ``beta'_i`` per demonstration and iteration;
            1 gives hard stochastic-EM assignments.
        n_steps: gradient steps per cluster and iteration (the paper's "one (or
            multi-) step update"); each costs one forward pass per seated demo.
        n_fresh: fresh clusters drawn from the prior each iteration, each with
            CRP mass ``alpha / n_fresh`` (Neal's Algorithm 8 with ``m``
            auxiliary components); 1 is Algorithm 1. More draws make it
            likelier that one of them explains a group of demonstrations that
            the current clusters lump together, at the cost of one value
            iteration each.
        prior_scale: standard deviation of a fresh cluster's weights,
            ``theta_new ~ N(0, prior_scale^2 I)``.
        map_prior: also use the fresh-cluster prior ``N(0, prior_scale^2 I)``
            in the M-step (MAP instead of maximum-likelihood rewards), which
            keeps clusters of few demonstrations from over-fitting them. The
            paper's algorithm is ``False``.
        reseat: the CRP prior of a reseated demonstration
            (:func:`~bcirl.estimators.crp.reseat`): ``"paper"`` follows line 9
            literally, ``p = normalize(nc + [alpha])`` computed once per
            iteration from the seats at its start (so it counts the
            demonstration itself, and a cluster it holds alone keeps prior
            ``1 / (n + alpha)``); ``"sequential"`` uses the leave-one-out
            counts ``nc_j^{-i}`` of Eq. 11, updated as the sweep goes, as a
            collapsed Gibbs sweep would (a cluster that ``i`` held alone then
            has prior 0 and only the fresh cluster, with ``alpha``, can take it
            back: singleton clusters cannot persist); ``"algorithm8"`` is
            Neal's Algorithm 8 (a singleton's reward stays as an auxiliary
            component). The default stays ``"sequential"``: on the report's
            toy problem ``"algorithm8"`` kept a third cluster after 30
            iterations, and it is not yet measured on the reproductions.
        split_merge: after each M-step, propose one split and one merge
            (:mod:`bcirl.estimators.split_merge`; not in Algorithm 1,
            ``False`` is the paper's algorithm): a fresh reward drawn from the
            prior can seldom beat a fitted cluster on long demonstrations, so
            without moves a cluster that lumps two styles together is split
            late, and clusters that hold one style between them are merged
            late. A move is kept if it raises
            ``sum_j [log P(D_j | theta_j) - penalty_j] + log CRP(z)``
            (:func:`~bcirl.estimators.evidence.cluster_evidence`). After the
            last iteration, merges are proposed until one is refused, so that
            a demonstration the last E-step seated in a fresh cluster is not
            left there alone. A move costs about one value iteration and
            ``n_steps`` forward passes per demonstration it touches. Clusters
            of one demonstration seldom pay the penalty.
        split_criterion: the penalty, ``"aic"`` (default; ``d`` per cluster)
            or ``"bic"`` (``d/2 log N_j`` for ``N_j`` decisions, more
            conservative).
        converged_moves: a split or merge that the proposal's few gradient
            steps accept must also raise the score when every group it
            touches is fitted to convergence
            (:func:`~bcirl.estimators.mstep.fit_reward`, warm-started, cached
            by membership); a kept move's clusters take those rewards. Rewards
            a few steps from their start can misjudge a move on
            ill-conditioned problems. Costs a few L-BFGS fits per accepted
            move. Use it with ``map_prior`` unless every group visits every
            feature.
        search: after the last iteration, search partitions on converged
            rewards (:func:`~bcirl.estimators.search.evidence_search`): every
            cluster's MAP reward under ``N(0, prior_scale^2 I)`` fitted to
            convergence, data-driven splits, merges and reseats kept while
            the Laplace evidence plus the CRP prior rises. Not in Algorithm
            1; ``False`` keeps the EM's partition and only fits its rewards
            to convergence (reseating until stable,
            :func:`~bcirl.estimators.mstep.converge_clusters`). Either way the
            reported rewards are MAP rewards at convergence.
        max_iter: iteration budget.
        tol: gradient threshold of the stopping rule (per step, inf-norm).
        loglik_tol: also stop when the mean log-likelihood changed by less than
            this for ``patience`` iterations in a row while the number of
            clusters stayed the same.
        patience: see ``loglik_tol``.
        min_iter: never stop before this many iterations.
        random_state: the only source of randomness (fresh clusters,
            reseating, the split's cluster): an int seed, a
            ``np.random.Generator`` (used and advanced) or None.
    """

    #: entries of ``history_`` after the EM's iterations: the final step
    #: (the partition search, or the converged rewards)
    final_steps = 1

    def __init__(
        self,
        alpha: float = 3.0,
        learning_rate: float = 0.5,
        n_bootstrap: int = 1,
        n_steps: int = 1,
        n_fresh: int = 1,
        prior_scale: float = 1.0,
        map_prior: bool = False,
        reseat: str = "sequential",
        split_merge: bool = False,
        split_criterion: str = "aic",
        converged_moves: bool = False,
        search: bool = True,
        max_iter: int = 100,
        tol: float = 1e-3,
        loglik_tol: float = 1e-4,
        patience: int = 5,
        min_iter: int = 10,
        random_state: RandomState = None,
    ):
        self.alpha = alpha
        self.learning_rate = learning_rate
        self.n_bootstrap = n_bootstrap
        self.n_steps = n_steps
        self.n_fresh = n_fresh
        self.prior_scale = prior_scale
        self.map_prior = map_prior
        self.reseat = reseat
        self.split_merge = split_merge
        self.split_criterion = split_criterion
        self.converged_moves = converged_moves
        self.search = search
        self.max_iter = max_iter
        self.tol = tol
        self.loglik_tol = loglik_tol
        self.patience = patience
        self.min_iter = min_iter
        self.random_state = random_state

    def _check_params(self) -> None:
        check_params(
            self,
            positive=("alpha", "learning_rate", "prior_scale"),
            at_least={"n_bootstrap": 1, "n_steps": 1, "n_fresh": 1, "max_iter": 1},
            options={
                "reseat": RESEAT_RULES,
                "split_criterion": CRITERIA,
            },
            flags=("split_merge", "converged_moves", "search"),
        )

    def fit(
        self,
        batch: MDPBatch,
        demos: Demonstrations,
        *,
        callback: IterationCallback | None = None,
    ) -> NonparametricBCIRL:
        """Cluster the demonstrations and learn one reward per cluster.

        Args:
            batch: one MDP per demonstration.
            demos: the demonstrations.
            callback: called after each iteration with its
                :class:`~bcirl.estimators._base.IterationStats`
                (:data:`~bcirl.estimators._base.IterationCallback`).

        Returns:
            ``self``, fitted. The last entry of ``history_`` is the final step
            (the partition search, or the converged rewards without it), with
            its seconds, its clusters and its moves (``"search: ..."``).

        Raises:
            ValueError: a bad parameter, or data that do not fit.
        """
        self._check_params()
        rng = as_generator(self.random_state)
        phi_demo, mean_h = prepare(batch, demos)
        n = demos.n_demos
        crp, ctx = self._crp_rule(), self._move_context(batch, demos, phi_demo, mean_h)
        span_rows = float(batch.reachable_counts().mean())
        thetas, seat = np.zeros((0, batch.n_features)), np.zeros((n, 0))
        history: list[IterationStats] = []
        for it in range(1, self.max_iter + 1):
            t0 = time.perf_counter()
            e = e_step(rng, batch, demos, thetas, seat, crp, span_rows)
            sizes = e.seat.sum(axis=0)
            step = m_step(
                batch,
                demos,
                phi_demo,
                mean_h,
                ctx.rule,
                e.thetas,
                e.seat,
                sizes,
                e.stored,
            )
            mix = mixture_loglik(e.loglik, sizes / n)  # Psi(c_j), line 26
            thetas, seat, moves = step.thetas, e.seat, ()
            if self.split_merge:
                resid = move_residuals(
                    seat, step.pair_i, step.pair_j, step.diff, demos.steps
                )
                thetas, seat, moves = split_merge_step(
                    ctx, e.thetas, thetas, seat, e.loglik, resid, rng
                )
            history.append(_stats(it, t0, mix, step, thetas, seat, mean_h, moves))
            report_iteration(callback, history[-1])
            log.info(
                "iteration %d: %d clusters, loglik %.3f, |g| %.2e",
                it,
                thetas.shape[0],
                mix,
                step.grad_norm,
            )
            if it >= self.min_iter and should_stop(
                history, self.tol, self.loglik_tol, self.patience
            ):
                break
        if self.split_merge:
            thetas, seat, final = final_merges(ctx, thetas, seat)
            if final:
                history[-1] = replace(history[-1], moves=history[-1].moves + final)
        t0 = time.perf_counter()
        z = np.argmax(seat, axis=1)
        if self.search:
            thetas, z, found = evidence_search(
                batch, demos, thetas, z, self.prior_scale, self.alpha, rng
            )
            final = tuple(f"search: {m}" for m in found)
        else:
            thetas, z = converge_clusters(batch, demos, thetas, z, self.prior_scale)
            final = ("converged rewards",)
        sizes = np.bincount(z, minlength=thetas.shape[0]).astype(float)
        order = np.argsort(-sizes, kind="stable")
        self.reward_weights_ = thetas[order]
        self.cluster_weights_ = sizes[order] / n
        self.demo_loglik_ = self.predict_log_likelihood(batch, demos)
        self.responsibilities_ = posterior(self.demo_loglik_, self.cluster_weights_)
        self.labels_ = np.argmax(self.responsibilities_, axis=1)
        # the final step is the history's last entry: its time counts
        history.append(
            IterationStats(
                len(history) + 1,
                thetas.shape[0],
                mixture_loglik(self.demo_loglik_, self.cluster_weights_),
                float("nan"),  # not a gradient step: the rewards are at optimum
                time.perf_counter() - t0,
                tuple(float(x) for x in sizes[order]),
                float("nan"),
                tuple(int(x) for x in self.labels_),
                self.reward_weights_.copy(),
                final,
            )
        )
        report_iteration(callback, history[-1])
        self.history_ = history
        return self

    def _crp_rule(self) -> CRPRule:
        """The E-step's settings."""
        return CRPRule(
            self.alpha,
            self.n_fresh,
            self.prior_scale,
            self.n_bootstrap,
            self.reseat,
        )

    def _move_context(
        self,
        batch: MDPBatch,
        demos: Demonstrations,
        phi_demo: np.ndarray,
        mean_h: float,
    ) -> MoveContext:
        """The data and the settings of the M-step and the split-merge moves."""
        rule = StepRule(
            self.n_steps,
            self.learning_rate,
            self.prior_scale if self.map_prior else None,
        )
        return MoveContext(
            batch,
            demos,
            phi_demo,
            mean_h,
            rule,
            self.alpha,
            self.split_criterion,
            self.converged_moves,
        )


def _stats(
    it: int,
    t0: float,
    mix: float,
    step: MStep,
    thetas: np.ndarray,
    seat: np.ndarray,
    mean_h: float,
    moves: tuple[str, ...],
) -> IterationStats:
    """The metrics of iteration ``it``, which started at ``t0``."""
    return IterationStats(
        it,
        thetas.shape[0],
        mix,
        step.grad_norm,
        time.perf_counter() - t0,
        tuple(float(x) for x in seat.sum(axis=0)),
        step.feature_error / mean_h**2,
        tuple(int(x) for x in np.argmax(seat, axis=1)),
        thetas.copy(),
        moves,
    )


def should_stop(
    history: list[IterationStats], tol: float, loglik_tol: float, patience: int
) -> bool:
    """The stopping rule, after the last iteration in ``history`` (erratum 3).

    Stop when *all* clusters' gradients are below ``tol`` (the largest
    ``grad_norm``), or when the mean log-likelihood changed by less than
    ``loglik_tol`` for ``patience`` iterations in a row while the number of
    clusters stayed the same.
    """
    if history[-1].grad_norm < tol:
        return True
    calm = 0
    for t in range(len(history) - 1, 0, -1):
        if calm >= patience:
            break
        cur, prev = history[t], history[t - 1]
        if cur.n_clusters != prev.n_clusters or not (
            abs(cur.loglik - prev.loglik) < loglik_tol
        ):
            break
        calm += 1
    return calm >= patience
