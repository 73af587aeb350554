"""Estimators: MaxEnt IRL, parametric BCIRL (EM) and nonparametric BCIRL (CRP).

Thin classes over :mod:`bcirl.softvi`, in the scikit-learn manner: ``__init__``
stores its arguments, ``fit(batch, demos, rng=...)`` returns ``self``, learned
attributes end in ``_``:

* ``reward_weights_``: ``[n_clusters, n_features]`` (``theta_j``).
* ``cluster_weights_``: ``[n_clusters]`` prior ``Psi`` (paper Eq. 10).
* ``responsibilities_``: ``[n_demos, n_clusters]`` posterior ``beta_ij``
  (Eq. 5) under the final parameters.
* ``labels_``: ``[n_demos]`` MAP cluster of each demonstration.
* ``demo_loglik_``: ``[n_demos, n_clusters]`` ``log P(tau_i | theta_j)``.
* ``history_``: one :class:`IterationStats` per iteration.

Step size. Every gradient is that of the *per-step* log-likelihood: the
weighted mean over demonstrations of ``phi(tau_i) - E_pi[phi]`` divided by the
mean horizon, so that one ``learning_rate`` suits short and long
demonstrations alike. The update is gradient *ascent* (DESIGN.md erratum 1).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import minimize
from scipy.special import gammaln, logsumexp

from bcirl.mdp import Demonstrations, MDPBatch, check_demonstrations
from bcirl.softvi import (
    demo_feature_counts,
    evaluate_pairs,
    stored_feature_expectations,
)

log = logging.getLogger(__name__)

_EMPTY = 1e-12  # a cluster count at or below this is empty
_POLICY_BYTES = 1 << 30  # keep the E-step's policies for the M-step up to 1 GiB
_SPLIT_ROUNDS = 3  # restricted-EM rounds of a split proposal
_PRECOND_FLOOR = 0.3  # precondition: occupancy floor, as a share of the mean
_VERIFY_ITER = 100  # converged_moves: L-BFGS iterations per refit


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


def _prepare(batch: MDPBatch, demos: Demonstrations) -> tuple[np.ndarray, float]:
    """Validate the data; return demo feature counts and the mean horizon."""
    if demos.n_demos == 0:
        raise ValueError("no demonstrations to fit")
    check_demonstrations(batch, demos)
    return demo_feature_counts(batch, demos), float(np.mean(demos.lengths))


@dataclass(frozen=True)
class RewardFit:
    """A reward fitted to convergence to a group of demonstrations.

    Attributes:
        theta: ``[n_features]`` the weights.
        loglik: ``sum_i log P(tau_i | theta)`` over the group [nats].
        iterations: L-BFGS iterations.
        converged: whether L-BFGS met its tolerance.
    """

    theta: np.ndarray
    loglik: float
    iterations: int
    converged: bool


def fit_reward(
    batch: MDPBatch,
    demos: Demonstrations,
    members: np.ndarray,
    prior_scale: float | None = None,
    theta0: np.ndarray | None = None,
    gtol: float = 1e-5,
    max_iter: int = 500,
) -> RewardFit:
    """The reward that the M-step's gradient ascent converges to, by L-BFGS.

    Maximises the MaxEnt dual ``sum_i [theta . phi(tau_i) - V_0^theta(s_0,i)]``
    over demonstrations ``members`` (minus ``|theta|^2 / (2 prior_scale^2)``
    when ``prior_scale`` is given). Its gradient is exactly the M-step's
    ``sum_i phi(tau_i) - E_pi[phi]`` and it is concave, so the optimum is
    unique and L-BFGS reaches in tens of iterations what plain gradient steps
    approach over hundreds. (Under stochastic dynamics this is not the maximum
    of the log-likelihood itself, whose gradient that is only in expectation.)
    Without a prior the optimum is finite only if no feature's demonstrated
    count lies at the edge of what a policy can produce: a feature the group
    never touches drives its weight to minus infinity. Give small groups a
    prior.

    Args:
        batch, demos: the data.
        members: the demonstrations of the group.
        prior_scale: MAP under ``N(0, prior_scale^2 I)``; ``None``: none.
        theta0: starting weights (zeros by default).
        gtol: tolerance on the per-step gradient's largest component.
        max_iter: L-BFGS iteration budget.
    """
    members = np.asarray(members, dtype=np.int64)
    if members.size == 0:
        raise ValueError("fit_reward needs at least one demonstration")
    sub_b, sub_d = batch.subset(members), demos.subset(members)
    phi = demo_feature_counts(sub_b, sub_d).sum(axis=0)
    scale = float(sub_d.lengths.sum())  # per step, as the M-step's gradient

    def negative(theta: np.ndarray) -> tuple[float, np.ndarray]:
        ev = evaluate_pairs(sub_b, theta[None])
        value = theta @ phi - ev.log_z.sum()
        grad = phi - ev.feature_expectation.sum(axis=0)
        if prior_scale is not None:
            value -= theta @ theta / (2.0 * prior_scale**2)
            grad = grad - theta / prior_scale**2
        return -value / scale, -grad / scale

    start = np.zeros(batch.n_features) if theta0 is None else np.asarray(theta0, float)
    res = minimize(
        negative,
        start,
        jac=True,
        method="L-BFGS-B",
        options={"maxiter": max_iter, "gtol": gtol, "ftol": 1e-14},
    )
    ll = evaluate_pairs(sub_b, res.x[None], demos=sub_d, want_features=False).loglik
    return RewardFit(res.x, float(ll.sum()), int(res.nit), bool(res.success))


def cluster_evidence(
    loglik: float,
    n_members: int,
    n_decisions: float,
    n_features: int,
    alpha: float,
    criterion: str = "aic",
) -> float:
    """One cluster's term of the split-merge score of a partition.

    ``loglik - penalty + log alpha + log Gamma(n_members)``: the cluster's
    log-likelihood, less ``n_features`` (``"aic"``) or
    ``n_features / 2 * log(n_decisions)`` (``"bic"``), plus its factor of the
    CRP prior of the partition. Summed over the clusters, this is what
    :class:`NonparametricBCIRL`'s split-merge moves raise.
    """
    if criterion == "aic":
        penalty = float(n_features)
    elif criterion == "bic":
        penalty = 0.5 * n_features * float(np.log(n_decisions))
    else:
        raise ValueError("criterion must be 'aic' or 'bic'")
    crp = float(gammaln(n_members)) + float(np.log(alpha))
    return loglik - penalty + crp


class _Base:
    """Shared prediction code for the fitted estimators."""

    reward_weights_: np.ndarray
    cluster_weights_: np.ndarray

    def predict_log_likelihood(
        self, batch: MDPBatch, demos: Demonstrations
    ) -> np.ndarray:
        """``[n_demos, n_clusters]`` log-likelihoods of new demonstrations."""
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
        """
        loglik = self.predict_log_likelihood(batch, demos)
        return _posterior(loglik, self.cluster_weights_)

    def predict(self, batch: MDPBatch, demos: Demonstrations) -> np.ndarray:
        """MAP cluster of each new demonstration."""
        return np.argmax(self.predict_proba(batch, demos), axis=1)


def _posterior(loglik: np.ndarray, weights: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore"):
        joint = loglik + np.log(weights)[None, :]
    return np.exp(joint - logsumexp(joint, axis=1, keepdims=True))


def _mixture_loglik(loglik: np.ndarray, weights: np.ndarray) -> float:
    with np.errstate(divide="ignore"):
        return float(np.mean(logsumexp(loglik + np.log(weights)[None, :], axis=1)))


class MaxEntIRL(_Base):
    """Single-reward maximum-entropy IRL by gradient ascent (Ziebart 2008).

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
        rng: np.random.Generator | None = None,
        init: np.ndarray | None = None,
    ) -> MaxEntIRL:
        """Fit one reward to all demonstrations.

        Args:
            batch: one MDP per demonstration.
            demos: the demonstrations.
            rng: unused (the fit is deterministic from ``init``); accepted for
                a uniform interface.
            init: initial weights, default zeros.
        """
        phi_demo, mean_h = _prepare(batch, demos)
        theta = np.zeros(batch.n_features) if init is None else np.array(init, float)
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
            if gnorm < self.tol:
                break
        self.reward_weights_ = theta[None, :]
        self.cluster_weights_ = np.ones(1)
        self.demo_loglik_ = self.predict_log_likelihood(batch, demos)
        self.responsibilities_ = np.ones((n, 1))
        self.labels_ = np.zeros(n, dtype=np.int64)
        self.history_ = history
        return self


class ParametricBCIRL(_Base):
    """Behaviour-clustering IRL with a known number of clusters (paper Sec. 3).

    EM: the E-step computes ``beta_ij`` (Eq. 5) by log-sum-exp; the M-step sets
    ``Psi_j = sum_i beta_ij / n`` (Eq. 10) and takes ``n_steps`` weighted
    gradient-ascent steps on each ``theta_j`` (Eq. 9).

    Args:
        n_clusters: ``m``.
        learning_rate: step on the per-step gradient.
        max_iter: EM iterations.
        tol: stop when every cluster's ``||gradient||_inf`` is below this.
        init_scale: standard deviation of the initial weights ``N(0, s^2)``.
    """

    def __init__(
        self,
        n_clusters: int = 2,
        learning_rate: float = 0.5,
        max_iter: int = 100,
        tol: float = 1e-4,
        init_scale: float = 1.0,
    ):
        self.n_clusters = n_clusters
        self.learning_rate = learning_rate
        self.max_iter = max_iter
        self.tol = tol
        self.init_scale = init_scale

    def fit(
        self,
        batch: MDPBatch,
        demos: Demonstrations,
        rng: np.random.Generator,
        init: np.ndarray | None = None,
    ) -> ParametricBCIRL:
        """Fit ``n_clusters`` rewards and the cluster prior by EM.

        Args:
            batch: one MDP per demonstration.
            demos: the demonstrations.
            rng: draws the initial weights.
            init: ``[n_clusters, n_features]`` initial weights (overrides rng).
        """
        if self.n_clusters < 1:
            raise ValueError("n_clusters must be >= 1")
        phi_demo, mean_h = _prepare(batch, demos)
        m, n = self.n_clusters, demos.n_demos
        if init is not None:
            thetas = np.array(init, dtype=float).reshape(m, batch.n_features)
        else:
            thetas = rng.normal(0.0, self.init_scale, size=(m, batch.n_features))
        weights = np.full(m, 1.0 / m)  # Psi^(0): maximum-entropy prior
        history: list[IterationStats] = []
        for it in range(1, self.max_iter + 1):
            t0 = time.perf_counter()
            ev = evaluate_pairs(batch, thetas, demos=demos, want_features=True)
            loglik = ev.loglik.reshape(n, m)
            fe = ev.feature_expectation.reshape(n, m, -1)
            beta = _posterior(loglik, weights)  # E-step, Eq. 5
            mix = _mixture_loglik(loglik, weights)
            sizes = beta.sum(axis=0)
            diff = phi_demo[:, None, :] - fe  # [n, m, K]
            grad = np.einsum("ij,ijk->jk", beta, diff) / (
                np.maximum(sizes, 1e-12)[:, None] * mean_h
            )
            thetas = thetas + self.learning_rate * grad  # M-step (ascent)
            weights = np.maximum(sizes / n, 1e-300)  # Eq. 10
            gnorm = float(np.max(np.abs(grad)))
            fe_err = float(np.sum(beta * np.sum(diff**2, axis=2)) / n)
            history.append(
                IterationStats(
                    it,
                    m,
                    mix,
                    gnorm,
                    time.perf_counter() - t0,
                    tuple(float(x) for x in sizes),
                    fe_err / mean_h**2,
                    tuple(int(x) for x in np.argmax(beta, axis=1)),
                    thetas.copy(),
                )
            )
            if gnorm < self.tol:
                break
        self.reward_weights_ = thetas
        self.cluster_weights_ = weights
        self.demo_loglik_ = self.predict_log_likelihood(batch, demos)
        self.responsibilities_ = _posterior(self.demo_loglik_, weights)
        self.labels_ = np.argmax(self.responsibilities_, axis=1)
        self.history_ = history
        return self


class NonparametricBCIRL(_Base):
    """Nonparametric BCIRL: CRP prior and stochastic EM (paper Algorithm 1).

    Each iteration draws one fresh cluster from the prior, reseats every
    demonstration by sampling from its CRP posterior (the ``bootStrap`` of
    Algorithm 1), removes empty clusters and takes one gradient-ascent step
    per cluster. Errata of the published pseudo-code, fixed here
    (DESIGN.md):

    1. the reward update is gradient *ascent*,
       ``theta_j += lr * (phi_D,j - phi_pi_j)``;
    2. the learning rate is its own parameter, not the CRP ``alpha``;
    3. the fit stops when *all* clusters' gradients are below ``tol`` (or the
       likelihood has converged), not at the first cluster that is;
    4. each ``pi_j`` is computed once per iteration, not once per
       demonstration;
    5. every likelihood stays in log space.

    The CRP prior of a reseated demonstration (``reseat``): ``"paper"``
    follows line 9 literally, ``p = normalize(nc + [alpha])`` computed once per
    iteration from the seats at its start (so it counts the demonstration
    itself, and a cluster it holds alone keeps prior ``1 / (n + alpha)``);
    ``"sequential"`` uses the leave-one-out counts ``nc_j^{-i}`` of Eq. 11,
    updated as the sweep goes, as a collapsed Gibbs sweep would (a cluster
    that ``i`` held alone then has prior 0 and only the fresh cluster, with
    ``alpha``, can take it back: singleton clusters cannot persist).

    Args:
        alpha: CRP concentration (paper: 3; 3..10 behave alike).
        learning_rate: step on the per-step gradient.
        n_bootstrap: draws from ``beta'_i`` per demonstration and iteration;
            1 gives hard stochastic-EM assignments.
        n_steps: gradient steps per cluster and iteration (the paper's "one (or
            multi-) step update"); each costs one forward pass per seated demo.
        n_fresh: fresh clusters drawn from the prior each iteration, each with
            CRP mass ``alpha / n_fresh`` (Neal's Algorithm 8 with ``m``
            auxiliary components); 1 is Algorithm 1. More draws make it likelier
            that one of them explains a group of demonstrations that the current
            clusters lump together, at the cost of one value iteration each.
        fresh_from: ``"prior"`` draws a fresh reward from ``N(0, prior_scale^2
            I)`` (Algorithm 1 line 8); ``"cluster"`` centres that draw on an
            existing cluster's reward, chosen with probability proportional
            to its size (an empirical-Bayes prior that proposes to split a
            cluster). A draw from the zero-mean prior can rarely compete with
            a fitted cluster on long demonstrations, so clusters that lump
            two styles together are then seldom split.
        prior_scale: standard deviation of a fresh cluster's weights,
            ``theta_new ~ N(0, prior_scale^2 I)``.
        reseat: ``"paper"`` or ``"sequential"``, see above.
        map_prior: also use the fresh-cluster prior ``N(0, prior_scale^2 I)``
            in the M-step (MAP instead of maximum-likelihood rewards), which
            keeps clusters of few demonstrations from over-fitting them. The
            paper's algorithm is ``False``.
        split_merge: after each M-step, propose one split and one merge
            (not in Algorithm 1; ``False`` is the paper's algorithm). A fresh
            reward drawn from the prior can seldom beat a fitted cluster on
            long demonstrations, so a cluster that lumps two styles together is
            split late, and clusters born of fresh draws that hold one style
            between them are merged late. The *split* picks a cluster (with
            probability proportional to the scatter of its demonstrations'
            per-step gradient terms ``phi(tau_i) - E_pi[phi]``), bisects its
            demonstrations along the principal direction of those terms
            (refined by 2-means), and gives each half ``n_steps`` gradient
            steps from the cluster's reward. The *merge* picks the pair of
            clusters whose demonstrations lose least log-likelihood under each
            other's reward and gives their size-weighted mean reward
            ``n_steps`` steps on the union. The merged alternative of either
            move is the M-step's own result, so both sides took the same
            number of steps from the same start. A move is kept if it raises
            ``sum_j [log P(D_j | theta_j) - penalty_j] + log CRP(z)``
            (:func:`cluster_evidence`): a penalised log-likelihood (see
            ``split_criterion``; ``d`` features, ``N_j`` decisions of cluster
            ``j``) plus the CRP's log prior of the partition
            (``K log alpha + sum_j log Gamma(n_j)``). Demonstrations
            move with their whole seat (the argmax cluster when
            ``n_bootstrap > 1``). After the last iteration, merges are
            proposed until one is refused, so that a demonstration the last
            E-step seated in a fresh cluster is not left there alone. A move
            costs about one value iteration and ``n_steps`` forward passes per
            demonstration it touches (on the gridworld, iterations take about
            twice as long). It cannot keep clusters of one demonstration: their
            likelihood gain seldom pays the penalty.
        split_criterion: ``"aic"`` (default; penalty ``d`` per cluster) or
            ``"bic"`` (``d/2 log N_j``, more conservative).
        converged_moves: a split or merge that the proposal's few gradient
            steps accept must also raise the score when every group it
            touches is fitted to convergence (:func:`fit_reward`, warm-started,
            cached by membership); a kept move's clusters take those rewards.
            Rewards a few steps from their start can misjudge a move by tens
            of nats either way on ill-conditioned problems, so that styles
            whose demonstrations reach different places are split and
            distinct styles merged. Costs a few L-BFGS fits per accepted move
            (on the gridworld about twice the time per iteration). Use it with
            ``map_prior`` unless every group visits every feature (see
            :func:`fit_reward`).
        precondition: scale each indicator feature's gradient step by the
            inverse of its occupancy per step (:func:`_precondition`, a
            diagonal natural-gradient step; dense features keep the plain
            step). The plain gradient is slow on rarely visited features: a
            style whose demonstrations reach one of two rewarding places,
            depending on where they start, is then fitted better by two
            clusters than by one for many iterations. Not in the paper;
            ``False`` is its step. About half the plain learning rate suits.
        max_iter: iteration budget.
        tol: gradient threshold of the stopping rule (per step, inf-norm).
        loglik_tol: also stop when the mean log-likelihood changed by less than
            this for ``patience`` iterations in a row while the number of
            clusters stayed the same.
        patience: see ``loglik_tol``.
        min_iter: never stop before this many iterations.
    """

    def __init__(
        self,
        alpha: float = 3.0,
        learning_rate: float = 0.5,
        n_bootstrap: int = 1,
        n_steps: int = 1,
        n_fresh: int = 1,
        fresh_from: str = "prior",
        prior_scale: float = 1.0,
        map_prior: bool = False,
        reseat: str = "sequential",
        split_merge: bool = False,
        split_criterion: str = "aic",
        precondition: bool = False,
        converged_moves: bool = False,
        max_iter: int = 100,
        tol: float = 1e-3,
        loglik_tol: float = 1e-4,
        patience: int = 5,
        min_iter: int = 10,
    ):
        self.alpha = alpha
        self.learning_rate = learning_rate
        self.n_bootstrap = n_bootstrap
        self.n_steps = n_steps
        self.n_fresh = n_fresh
        self.fresh_from = fresh_from
        self.prior_scale = prior_scale
        self.map_prior = map_prior
        self.reseat = reseat
        self.split_merge = split_merge
        self.split_criterion = split_criterion
        self.precondition = precondition
        self.converged_moves = converged_moves
        self.max_iter = max_iter
        self.tol = tol
        self.loglik_tol = loglik_tol
        self.patience = patience
        self.min_iter = min_iter

    def _check_params(self) -> None:
        if not self.alpha > 0:
            raise ValueError("alpha must be > 0")
        if not self.learning_rate > 0:
            raise ValueError("learning_rate must be > 0")
        if self.n_bootstrap < 1:
            raise ValueError("n_bootstrap must be >= 1")
        if self.n_steps < 1:
            raise ValueError("n_steps must be >= 1")
        if self.n_fresh < 1:
            raise ValueError("n_fresh must be >= 1")
        if self.fresh_from not in ("prior", "cluster"):
            raise ValueError("fresh_from must be 'prior' or 'cluster'")
        if self.reseat not in ("paper", "sequential"):
            raise ValueError("reseat must be 'paper' or 'sequential'")
        if not self.prior_scale > 0:
            raise ValueError("prior_scale must be > 0")
        if self.max_iter < 1:
            raise ValueError("max_iter must be >= 1")
        if not isinstance(self.split_merge, bool):
            raise ValueError("split_merge must be True or False")
        if self.split_criterion not in ("aic", "bic"):
            raise ValueError("split_criterion must be 'aic' or 'bic'")
        if not isinstance(self.converged_moves, bool):
            raise ValueError("converged_moves must be True or False")

    def fit(
        self, batch: MDPBatch, demos: Demonstrations, rng: np.random.Generator
    ) -> NonparametricBCIRL:
        """Cluster the demonstrations and learn one reward per cluster.

        Args:
            batch: one MDP per demonstration.
            demos: the demonstrations.
            rng: the only source of randomness (fresh clusters, reseating).
        """
        self._check_params()
        phi_demo, mean_h = _prepare(batch, demos)
        n, n_feat = demos.n_demos, batch.n_features
        span_rows = float(batch.reachable_counts().mean())
        ctx = _MoveContext(batch, demos, phi_demo, mean_h)
        n_ind = batch.features.n_indicator
        thetas = np.zeros((0, n_feat))
        seat = np.zeros((n, 0))  # beta_i after bootstrap: [n, m]
        history: list[IterationStats] = []
        calm = 0
        prev_ll = -np.inf
        for it in range(1, self.max_iter + 1):
            t0 = time.perf_counter()
            m = thetas.shape[0]
            n_new = self.n_fresh
            fresh = rng.normal(0.0, self.prior_scale, size=(n_new, n_feat))
            if self.fresh_from == "cluster" and m > 0:
                # a perturbation of an existing reward, picked by size: it
                # proposes to split that cluster along a random direction
                held = seat.sum(axis=0)
                parent = rng.choice(m, size=n_new, p=held / held.sum())
                fresh += thetas[parent]
            cand = np.vstack([thetas, fresh])  # line 8: theta_(m+1) from the prior
            n_cand = m + n_new
            # Erratum 4: every pi_j once per iteration, for all demonstrations.
            keep_pi = n * n_cand * span_rows * batch.n_actions * 8 <= _POLICY_BYTES
            ev = evaluate_pairs(
                batch, cand, demos=demos, want_features=False, keep_policies=keep_pi
            )
            loglik = ev.loglik.reshape(n, n_cand)
            seat = np.hstack([seat, np.zeros((n, n_new))])
            counts = seat.sum(axis=0)
            new_mass = self.alpha / n_new  # each fresh draw gets alpha / n_fresh
            # Line 9: p = normalize(merge(nc, [alpha])), once per iteration.
            p_sweep = counts.copy()
            p_sweep[m:] = new_mass
            for i in rng.permutation(n):  # lines 10-19
                counts -= seat[i]
                if self.reseat == "paper":
                    prior = p_sweep
                else:  # "sequential": leave-one-out counts, updated as we go
                    prior = np.maximum(counts, 0.0)
                    empty_new = prior[m:] <= _EMPTY
                    prior[m:][empty_new] = new_mass
                with np.errstate(divide="ignore"):
                    logp = np.log(prior) + loglik[i]
                post = np.exp(logp - logsumexp(logp))
                draws = rng.choice(n_cand, size=self.n_bootstrap, p=post)  # bootStrap
                seat[i] = np.bincount(draws, minlength=n_cand) / self.n_bootstrap
                counts += seat[i]
            keep = counts > _EMPTY  # line 19: nc.sparsify()
            cand_index = np.flatnonzero(keep)
            cand, seat, loglik = cand[keep], seat[:, keep], loglik[:, keep]
            sizes = seat.sum(axis=0)
            weights = sizes / n  # Psi(c_j), line 26
            # M-step: n_steps gradient steps per cluster, from the pairs it holds.
            pair_i, pair_j = np.nonzero(seat > 0)
            thetas = cand
            for step in range(self.n_steps):
                if step == 0 and ev.policies is not None:
                    # the E-step's policies of these pairs: no second backward pass
                    which = pair_i * n_cand + cand_index[pair_j]
                    fe = stored_feature_expectations(batch, ev.policies, which)
                else:
                    fe = evaluate_pairs(
                        batch, thetas, pair_i, pair_j, demos=demos
                    ).feature_expectation
                diff = phi_demo[pair_i] - fe
                raw, grad = _cluster_step(
                    thetas,
                    pair_j,
                    seat[pair_i, pair_j],
                    phi_demo[pair_i],
                    fe,
                    sizes,
                    mean_h,
                    self.prior_scale if self.map_prior else None,
                    n_ind if self.precondition else None,
                )
                thetas = thetas + self.learning_rate * grad  # erratum 1: ascent
                if step == 0:
                    diff0 = diff
                    gnorm = float(np.max(np.abs(raw)))
                    fe_err = float(
                        np.sum(seat[pair_i, pair_j] * np.sum(diff**2, axis=1)) / n
                    )
            mix = _mixture_loglik(loglik, weights)
            moves: tuple[str, ...] = ()
            if self.split_merge:
                own = np.argmax(seat, axis=1)
                mine = pair_j == own[pair_i]
                resid = np.zeros((n, n_feat))
                resid[pair_i[mine]] = diff0[mine] / demos.lengths[pair_i[mine], None]
                thetas, seat, moves = self._split_merge(
                    ctx, cand, thetas, seat, loglik, resid, rng
                )
                sizes = seat.sum(axis=0)
            history.append(
                IterationStats(
                    it,
                    thetas.shape[0],
                    mix,
                    gnorm,
                    time.perf_counter() - t0,
                    tuple(float(x) for x in sizes),
                    fe_err / mean_h**2,
                    tuple(int(x) for x in np.argmax(seat, axis=1)),
                    thetas.copy(),
                    moves,
                )
            )
            log.info(
                "iteration %d: %d clusters, loglik %.3f, |g| %.2e",
                it,
                thetas.shape[0],
                mix,
                gnorm,
            )
            same_k = len(history) > 1 and history[-2].n_clusters == thetas.shape[0]
            calm = calm + 1 if (same_k and abs(mix - prev_ll) < self.loglik_tol) else 0
            prev_ll = mix
            if it >= self.min_iter and (gnorm < self.tol or calm >= self.patience):
                break  # erratum 3: all clusters converged, or the likelihood has
        if self.split_merge and history:
            thetas, seat, final = self._final_merges(ctx, thetas, seat)
            if final:
                history[-1] = replace(history[-1], moves=history[-1].moves + final)
        order = np.argsort(-seat.sum(axis=0), kind="stable")
        self.reward_weights_ = thetas[order]
        self.cluster_weights_ = seat.sum(axis=0)[order] / n
        self.seat_counts_ = seat.sum(axis=0)[order]
        self.demo_loglik_ = self.predict_log_likelihood(batch, demos)
        self.responsibilities_ = _posterior(self.demo_loglik_, self.cluster_weights_)
        self.labels_ = np.argmax(self.responsibilities_, axis=1)
        self.history_ = history
        return self

    def _evidence(self, ctx: _MoveContext, ll_sum: float, members: np.ndarray) -> float:
        """Penalised log-likelihood of one cluster plus its CRP factor."""
        return cluster_evidence(
            ll_sum,
            members.size,
            float(ctx.demos.lengths[members].sum()),
            ctx.batch.n_features,
            self.alpha,
            self.split_criterion,
        )

    def _refine(
        self, ctx: _MoveContext, theta0: np.ndarray, groups: list[np.ndarray]
    ) -> np.ndarray:
        return _refine(
            ctx.batch,
            ctx.demos,
            ctx.phi_demo,
            theta0,
            groups,
            self.n_steps,
            self.learning_rate,
            self.prior_scale if self.map_prior else None,
            ctx.mean_h,
            self.precondition,
        )

    def _propose_split(
        self,
        ctx: _MoveContext,
        start: np.ndarray,
        z: np.ndarray,
        own: np.ndarray,
        resid: np.ndarray,
        rng: np.random.Generator,
    ) -> tuple[int, np.ndarray, np.ndarray, np.ndarray] | None:
        """A kept split ``(cluster, half A, half B, [2, d] rewards)``, or None."""
        hard = np.bincount(z, minlength=start.shape[0])
        able = np.flatnonzero(hard >= 2)
        scatter = np.array(
            [np.sum((resid[z == c] - resid[z == c].mean(axis=0)) ** 2) for c in able]
        )
        if not able.size or not scatter.sum() > 0:
            return None
        c = int(rng.choice(able, p=scatter / scatter.sum()))
        members = np.flatnonzero(z == c)
        side = _bisect(resid[members])
        if side is None:
            return None
        for _ in range(_SPLIT_ROUNDS):
            # restricted EM: fit both halves from the cluster's reward, then
            # reseat the cluster's demonstrations between the two
            two = self._refine(
                ctx, np.vstack([start[c], start[c]]), [members[side], members[~side]]
            )
            both = evaluate_pairs(
                ctx.batch,
                two,
                np.repeat(members, 2),
                np.tile([0, 1], members.size),
                demos=ctx.demos,
                want_features=False,
            ).loglik.reshape(-1, 2)
            new = both[:, 0] >= both[:, 1]
            if np.array_equal(new, side) or new.all() or not new.any():
                break
            side = new
        ll = np.where(side, both[:, 0], both[:, 1])
        ga, gb = members[side], members[~side]
        gain = (
            self._evidence(ctx, float(ll[side].sum()), ga)
            + self._evidence(ctx, float(ll[~side].sum()), gb)
            - self._evidence(ctx, float(own[members].sum()), members)
        )
        log.debug("split proposal %d -> %d + %d: gain %.1f", c, ga.size, gb.size, gain)
        return (c, ga, gb, two) if gain > 0 else None

    def _propose_merge(
        self,
        ctx: _MoveContext,
        start: np.ndarray,
        z: np.ndarray,
        own: np.ndarray,
        loglik: np.ndarray,
    ) -> tuple[int, int, np.ndarray] | None:
        """A merge ``(j, k, merged reward)`` with ``j < k`` that is kept, or None."""
        n, m = loglik.shape
        alive = np.flatnonzero(np.bincount(z, minlength=m) >= 1)
        if alive.size < 2:
            return None
        # log-likelihood each cluster's demonstrations lose under another's reward
        loss = np.zeros((m, m))
        np.add.at(loss, z, loglik - loglik[np.arange(n), z][:, None])
        cross = np.full((m, m), -np.inf)
        sub = np.ix_(alive, alive)
        cross[sub] = (loss + loss.T)[sub]
        np.fill_diagonal(cross, -np.inf)
        j, k = sorted(int(x) for x in np.unravel_index(np.argmax(cross), cross.shape))
        gj, gk = np.flatnonzero(z == j), np.flatnonzero(z == k)
        union = np.concatenate([gj, gk])
        theta0 = (gj.size * start[j] + gk.size * start[k]) / union.size
        one = self._refine(ctx, theta0[None, :], [union])
        ll = evaluate_pairs(
            ctx.batch,
            one,
            union,
            np.zeros(union.size, dtype=np.int64),
            demos=ctx.demos,
            want_features=False,
        ).loglik
        gain = (
            self._evidence(ctx, float(ll.sum()), union)
            - self._evidence(ctx, float(own[gj].sum()), gj)
            - self._evidence(ctx, float(own[gk].sum()), gk)
        )
        log.debug("merge proposal %d + %d: gain %.1f", j, k, gain)
        return (j, k, one[0]) if gain > 0 else None

    def _split_merge(
        self,
        ctx: _MoveContext,
        start: np.ndarray,
        thetas: np.ndarray,
        seat: np.ndarray,
        loglik: np.ndarray,
        resid: np.ndarray,
        rng: np.random.Generator,
    ) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
        """One split and one merge proposal (see ``split_merge``).

        Args:
            ctx: the data.
            start: ``[m, d]`` rewards before the M-step.
            thetas: ``[m, d]`` rewards after it.
            seat: ``[n, m]`` seats after the E-step.
            loglik: ``[n, m]`` E-step log-likelihoods (under ``start``).
            resid: ``[n, d]`` per-step ``phi(tau_i) - E_pi[phi]`` of each
                demonstration under its argmax cluster's ``start`` reward.

        Returns:
            The rewards, the seats and a description of each move kept.
        """
        n = seat.shape[0]
        z = np.argmax(seat, axis=1)
        hard = np.bincount(z, minlength=seat.shape[1])
        # each demonstration under its own cluster's M-step reward
        own = evaluate_pairs(
            ctx.batch, thetas, np.arange(n), z, demos=ctx.demos, want_features=False
        ).loglik
        split = self._propose_split(ctx, start, z, own, resid, rng)
        merge = self._propose_merge(ctx, start, z, own, loglik)
        if self.converged_moves:
            split, merge = self._verify(ctx, thetas, z, split, merge)
        if merge is not None and split is not None and split[0] in merge[:2]:
            merge = None
        moves = []
        if split is not None:
            c, ga, gb, two = split
            thetas = np.vstack([thetas, two[1]])
            thetas[c] = two[0]
            seat = np.hstack([seat, np.zeros((n, 1))])
            seat[gb] = 0.0
            seat[gb, -1] = 1.0
            moves.append(f"split {c} -> {ga.size} + {gb.size}")
        if merge is not None:
            j, k, theta = merge
            thetas, seat = _merge_columns(thetas, seat, j, k, theta)
            moves.append(f"merge {j} + {k} -> {int(hard[j] + hard[k])}")
        for mv in moves:
            log.info("%s", mv)
        return thetas, seat, tuple(moves)

    def _converged(
        self, ctx: _MoveContext, members: np.ndarray, theta0: np.ndarray
    ) -> RewardFit:
        """``fit_reward`` of a group, remembered for the rest of the fit."""
        key = tuple(int(i) for i in np.sort(members))
        hit = ctx.fits.get(key)
        if hit is None:
            hit = fit_reward(
                ctx.batch,
                ctx.demos,
                members,
                self.prior_scale if self.map_prior else None,
                theta0,
                max_iter=_VERIFY_ITER,
            )
            ctx.fits[key] = hit
        return hit

    def _verify(
        self,
        ctx: _MoveContext,
        thetas: np.ndarray,
        z: np.ndarray,
        split: tuple | None,
        merge: tuple | None,
    ) -> tuple[tuple | None, tuple | None]:
        """Keep a proposed move only if it also raises the score at converged fits.

        The proposals compare rewards a few gradient steps from where they
        started, which are far from converged on this ill-conditioned problem;
        their gains then mislead by tens of nats either way. Every group the
        accepted proposals touch is refitted by L-BFGS (warm-started, and
        cached by membership), and the move must raise the score again; a kept
        move's clusters take the converged rewards.
        """
        if split is not None:
            c, ga, gb, two = split
            members = np.flatnonzero(z == c)
            fa = self._converged(ctx, ga, two[0])
            fb = self._converged(ctx, gb, two[1])
            fc = self._converged(ctx, members, thetas[c])
            gain = (
                self._evidence(ctx, fa.loglik, ga)
                + self._evidence(ctx, fb.loglik, gb)
                - self._evidence(ctx, fc.loglik, members)
            )
            log.debug("converged split gain %.1f", gain)
            split = (c, ga, gb, np.vstack([fa.theta, fb.theta])) if gain > 0 else None
        if merge is not None:
            j, k, theta = merge
            gj, gk = np.flatnonzero(z == j), np.flatnonzero(z == k)
            union = np.concatenate([gj, gk])
            fu = self._converged(ctx, union, theta)
            fj = self._converged(ctx, gj, thetas[j])
            fk = self._converged(ctx, gk, thetas[k])
            gain = (
                self._evidence(ctx, fu.loglik, union)
                - self._evidence(ctx, fj.loglik, gj)
                - self._evidence(ctx, fk.loglik, gk)
            )
            log.debug("converged merge gain %.1f", gain)
            merge = (j, k, fu.theta) if gain > 0 else None
        return split, merge

    def _final_merges(
        self, ctx: _MoveContext, thetas: np.ndarray, seat: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
        """Merge proposals on the fitted clusters until one is refused.

        The last E-step may have seated a demonstration in a fresh cluster that
        no later iteration could merge back; these merges use the same
        criterion as the moves during the fit.
        """
        moves = []
        n = seat.shape[0]
        while seat.shape[1] >= 2:
            z = np.argmax(seat, axis=1)
            loglik = evaluate_pairs(
                ctx.batch, thetas, demos=ctx.demos, want_features=False
            ).loglik.reshape(n, -1)
            merge = self._propose_merge(ctx, thetas, z, loglik[np.arange(n), z], loglik)
            if merge is not None and self.converged_moves:
                _, merge = self._verify(ctx, thetas, z, None, merge)
            if merge is None:
                break
            j, k, theta = merge
            size = int(np.sum((z == j) | (z == k)))
            thetas, seat = _merge_columns(thetas, seat, j, k, theta)
            moves.append(f"final merge {j} + {k} -> {size}")
            log.info("%s", moves[-1])
        return thetas, seat, tuple(moves)


@dataclass(frozen=True)
class _MoveContext:
    """The data a split or merge proposal works on."""

    batch: MDPBatch
    demos: Demonstrations
    phi_demo: np.ndarray
    mean_h: float
    fits: dict = field(default_factory=dict)  # converged_moves: fits by membership


def _merge_columns(
    thetas: np.ndarray, seat: np.ndarray, j: int, k: int, theta: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Cluster ``j`` takes ``k``'s seats and the merged reward; ``k`` goes."""
    thetas = thetas.copy()
    seat = seat.copy()
    thetas[j] = theta
    seat[:, j] += seat[:, k]
    return np.delete(thetas, k, axis=0), np.delete(seat, k, axis=1)


def _refine(
    batch: MDPBatch,
    demos: Demonstrations,
    phi_demo: np.ndarray,
    theta0: np.ndarray,
    groups: list[np.ndarray],
    n_steps: int,
    learning_rate: float,
    prior_scale: float | None,
    mean_h: float,
    precondition: bool = False,
) -> np.ndarray:
    """Gradient-ascent steps of reward ``theta0[g]`` on demonstrations ``groups[g]``.

    The step is the M-step's: per-step gradient, the prior's gradient when
    ``prior_scale`` is given, :func:`_precondition` when asked. Returns the
    rewards.
    """
    pair_i = np.concatenate(groups)
    pair_j = np.repeat(np.arange(len(groups)), [g.size for g in groups])
    sizes = np.array([g.size for g in groups], dtype=float)
    thetas = np.array(theta0, dtype=float)
    for _ in range(n_steps):
        fe = evaluate_pairs(batch, thetas, pair_i, pair_j).feature_expectation
        _, grad = _cluster_step(
            thetas,
            pair_j,
            np.ones(pair_i.size),
            phi_demo[pair_i],
            fe,
            sizes,
            mean_h,
            prior_scale,
            batch.features.n_indicator if precondition else None,
        )
        thetas = thetas + learning_rate * grad
    return thetas


def _cluster_step(
    thetas: np.ndarray,
    pair_j: np.ndarray,
    weight: np.ndarray,
    phi: np.ndarray,
    fe: np.ndarray,
    sizes: np.ndarray,
    mean_h: float,
    prior_scale: float | None,
    n_ind: int | None,
) -> tuple[np.ndarray, np.ndarray]:
    """Per-step gradient of each cluster's log-likelihood, and the step to take.

    Args:
        thetas: ``[m, d]`` the clusters' rewards.
        pair_j, weight: cluster and seat weight of each (demo, cluster) pair.
        phi, fe: ``[n_pairs, d]`` the pair's demonstration feature counts and
            its policy's expected counts.
        sizes: ``[m]`` total seat weight of each cluster.
        mean_h: mean horizon (the gradient is per step).
        prior_scale: add the gradient of ``log N(theta; 0, prior_scale^2 I)``.
        n_ind: precondition the first ``n_ind`` features (:func:`_precondition`).

    Returns:
        The plain gradient (for the stopping rule) and the ascent direction.
    """
    grad = np.zeros_like(thetas)
    np.add.at(grad, pair_j, weight[:, None] * (phi - fe))
    if prior_scale is not None:
        grad -= thetas / prior_scale**2
    grad /= sizes[:, None] * mean_h
    if n_ind is None:
        return grad, grad
    occ = np.zeros_like(thetas)
    np.add.at(occ, pair_j, weight[:, None] * (phi + fe))
    return grad, _precondition(grad, occ / (2.0 * sizes[:, None] * mean_h), n_ind)


def _precondition(grad: np.ndarray, occ: np.ndarray, n_ind: int) -> np.ndarray:
    """Scale each indicator feature's step by the inverse of its occupancy.

    ``occ[j, k]`` is feature ``k``'s mean count per step in cluster ``j`` (the
    mean of the demonstrations' and the policy's). For an indicator feature
    that is about its Fisher information per step, so this is a diagonal
    natural-gradient step: rarely visited features, whose gradient is small,
    move as fast as common ones. Scaled to the mean occupancy, so the step
    size stays comparable with the plain gradient; floored at
    ``_PRECOND_FLOOR`` of the mean. Dense features keep the plain step.
    """
    out = grad.copy()
    if n_ind == 0:
        return out
    ind = occ[:, :n_ind]
    mean = ind.mean(axis=1, keepdims=True)
    out[:, :n_ind] *= mean / np.maximum(ind, _PRECOND_FLOOR * mean)
    return out


def _bisect(resid: np.ndarray, max_iter: int = 10) -> np.ndarray | None:
    """Two groups of rows: the sign along the principal direction, then 2-means.

    Returns a boolean side per row, or ``None`` when the rows do not split.
    """
    centred = resid - resid.mean(axis=0)
    if not np.any(centred):
        return None
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    side = centred @ vt[0] > 0
    for _ in range(max_iter):
        if side.all() or not side.any():
            return None
        a, b = resid[side].mean(axis=0), resid[~side].mean(axis=0)
        new = np.sum((resid - a) ** 2, axis=1) < np.sum((resid - b) ** 2, axis=1)
        if np.array_equal(new, side):
            break
        side = new
    if side.all() or not side.any():
        return None
    return side
