"""DPM-BIRL: Dirichlet-process mixture of rewards, sampled by MCMC.

The baseline of the paper's gridworld comparison: "Nonparametric Bayesian
Inverse Reinforcement Learning for Multiple Reward Functions" (Choi & Kim,
NIPS 2012). The model:

* a CRP prior with concentration ``alpha`` on the assignment ``c_i`` of each
  demonstration to a cluster;
* a reward prior ``theta_j ~ N(0, prior_scale^2 I)`` for each cluster;
* the likelihood ``P(tau_i | theta_{c_i})`` of the finite-horizon MaxEnt
  (soft, Boltzmann) policy, from :func:`bcirl.softvi.evaluate_pairs`.

One iteration of the sampler (:meth:`DPMBIRL.fit`) is one sweep:

1. **Reassignment** of every demonstration, in random order, by Neal's (2000)
   Algorithm 8 with ``n_auxiliary`` auxiliary rewards drawn from the prior:
   ``P(c_i = j | ...) ~ n_j^{-i} P(tau_i | theta_j)`` for the occupied
   clusters and ``alpha / n_auxiliary * P(tau_i | theta_aux)`` for each
   auxiliary one (a demonstration alone in its cluster keeps that cluster's
   reward as the first auxiliary).
2. **Split-merge** (``split_merge=True``): one Jain–Neal (2007) split or
   merge proposal per sweep (:mod:`bcirl.estimators.jain_neal`), the
   data-driven move that opens or closes a whole cluster at once.
3. **Reward updates**: ``n_mh_steps`` Metropolis-Hastings steps on each
   cluster's reward, whose target is the cluster posterior
   ``N(theta; 0, prior_scale^2 I) * prod_{i in j} P(tau_i | theta)``. All
   clusters' proposals of one step are evaluated in one
   :func:`~bcirl.softvi.evaluate_pairs` call.

The point estimate (``labels_``, ``reward_weights_``) is the post-burn-in
sample closest to the posterior co-assignment matrix (Dahl 2006), not the
last sample: a DP mixture's chain keeps opening and closing small clusters,
and the last sample is one random draw of that.

Where this differs from the published algorithm, on purpose:

* **Langevin acceptance ratio.** Choi & Kim's Algorithm 1 accepts the
  Langevin proposal ``theta' = theta + tau^2/2 grad log f(theta) + tau eps``
  with ``min(1, f(theta') / f(theta))``, which is wrong: the proposal is not
  symmetric, and that chain does not leave the posterior invariant. Here the
  acceptance ratio is the standard MALA one, ``f(theta') q(theta | theta') /
  (f(theta) q(theta' | theta))`` with ``q`` the Gaussian proposal density.
* **Reassignment.** Choi & Kim reassign by MH with the CRP conditional prior
  as the proposal (Neal's Algorithm 7 style); Neal's Algorithm 8 used here
  samples the same conditional by Gibbs with auxiliary prior draws.
* **Likelihood.** Their likelihood is the Boltzmann policy of the *optimal*
  Q-function, ``exp(beta Q*(s, a))``; this toolkit's is the MaxEnt (soft)
  policy, the same one BCIRL uses, so that both methods fit the same model.
  The Langevin drift uses the MaxEnt gradient ``phi(tau) - E_pi[phi]``
  (exact for deterministic dynamics; see :mod:`bcirl.softvi`); any smooth
  drift keeps the chain exact because the acceptance ratio uses the true
  likelihood and the drift's own proposal densities.
* **Step size.** The proposal scale of cluster ``j`` is
  ``tau_j = proposal_scale / sqrt(T_j + 1 / prior_scale^2)`` with ``T_j`` the
  decisions in its demonstrations: the posterior narrows like
  ``1 / sqrt(T_j)``, so one ``proposal_scale`` suits clusters of any size.
  It depends only on the assignment, which the reward steps hold fixed, so
  detailed balance holds.

Axis conventions are those of :mod:`bcirl.softvi`: ``thetas[j, k]``, one
MDP per demonstration, ``assign[i]`` the cluster of demonstration ``i``.
"""

from __future__ import annotations

import logging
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
    log_gaussian_prior,
    posterior,
    prepare,
    report_iteration,
)
from bcirl.estimators.jain_neal import LaplaceCache, split_merge_step
from bcirl.mdp import Demonstrations, MDPBatch
from bcirl.softvi import evaluate_pairs

log = logging.getLogger(__name__)

PROPOSALS = ("langevin", "random-walk")


@dataclass(frozen=True)
class RewardState:
    """Per-cluster state of the reward chains.

    Attributes:
        thetas: ``[n_clusters, n_features]`` current rewards.
        log_post: ``[n_clusters]`` log prior + sum of the cluster's demo
            log-likelihoods [nats] at ``thetas``.
        grad: ``[n_clusters, n_features]`` gradient of ``log_post`` (the
            exact gradient of the log-likelihood, :mod:`bcirl.causal`, plus
            the prior's), zeros for the random walk.
        demo_loglik: ``[n_demos]`` each demo's log-likelihood under its
            cluster's current reward.
        demo_fe: ``[n_demos, n_features]`` the policy's side of each demo's
            gradient under its cluster's current reward (``phi - demo_fe``
            is the gradient; its expected feature counts when the observed
            moves are the predicted ones), or ``None`` (random walk).
    """

    thetas: np.ndarray
    log_post: np.ndarray
    grad: np.ndarray
    demo_loglik: np.ndarray
    demo_fe: np.ndarray | None


def langevin_log_q(
    theta_to: np.ndarray,
    theta_from: np.ndarray,
    grad_from: np.ndarray,
    step: np.ndarray,
) -> np.ndarray:
    """Log density of the Langevin proposal ``q(theta_to | theta_from)`` per row.

    The proposal is ``N(theta_from + step^2 / 2 * grad_from, step^2 I)``.

    Args:
        theta_to, theta_from, grad_from: ``[n, n_features]``.
        step: ``[n]`` proposal scales ``tau``.

    Returns:
        ``[n]`` log densities (the normalising constant cancels in the MH
        ratio because ``step`` is the same both ways, but it is included).
    """
    mean = theta_from + 0.5 * step[:, None] ** 2 * grad_from
    k = theta_to.shape[1]
    return -0.5 * np.sum((theta_to - mean) ** 2, axis=1) / step**2 - k * (
        np.log(step) + 0.5 * np.log(2 * np.pi)
    )


def evaluate_rewards(
    batch: MDPBatch,
    demos: Demonstrations,
    phi_demo: np.ndarray,
    thetas: np.ndarray,
    assign: np.ndarray,
    prior_scale: float,
    want_grad: bool,
) -> RewardState:
    """Log posterior (and its gradient) of every cluster's reward in one call.

    Args:
        batch, demos: the data.
        phi_demo: ``[n_demos, n_features]`` demo feature counts.
        thetas: ``[n_clusters, n_features]``.
        assign: ``[n_demos]`` cluster of each demonstration.
        prior_scale: reward prior std.
        want_grad: also compute the gradient (Langevin proposals).
    """
    m = thetas.shape[0]
    pairs = np.arange(demos.n_demos), assign
    if want_grad:
        ct = causal_terms(batch, demos, thetas, *pairs)
        loglik, fe = ct.loglik, -ct.grad  # the exact gradient is phi - fe
    else:
        loglik = evaluate_pairs(
            batch, thetas, *pairs, demos, want_features=False
        ).loglik
        fe = None
    log_post = np.bincount(assign, loglik, minlength=m) + log_gaussian_prior(
        thetas, prior_scale
    )
    grad = np.zeros_like(thetas)
    if want_grad:
        np.add.at(grad, assign, phi_demo - fe)
        grad -= thetas / prior_scale**2
    return RewardState(thetas, log_post, grad, loglik, fe)


def reward_mh_step(
    batch: MDPBatch,
    demos: Demonstrations,
    phi_demo: np.ndarray,
    state: RewardState,
    assign: np.ndarray,
    step: np.ndarray,
    prior_scale: float,
    proposal: str,
    rng: np.random.Generator,
) -> tuple[RewardState, np.ndarray]:
    """One MH step on every cluster's reward at once (one batched evaluation).

    Args:
        batch, demos, phi_demo: the data and its feature counts.
        state: the current :class:`RewardState` (consistent with ``assign``).
        assign: ``[n_demos]`` cluster of each demonstration (held fixed).
        step: ``[n_clusters]`` proposal scales ``tau_j``.
        prior_scale: reward prior std.
        proposal: ``"langevin"`` (MALA) or ``"random-walk"`` (Gaussian).
        rng: draws the proposals and the acceptance coins.

    Returns:
        ``(new_state, accepted[n_clusters] bool)``.
    """
    langevin = proposal == "langevin"
    eps = rng.standard_normal(state.thetas.shape)
    drift = 0.5 * step[:, None] ** 2 * state.grad if langevin else 0.0
    cand = state.thetas + drift + step[:, None] * eps
    new = evaluate_rewards(
        batch, demos, phi_demo, cand, assign, prior_scale, want_grad=langevin
    )
    log_ratio = new.log_post - state.log_post
    if langevin:  # the correction Choi & Kim's Algorithm 1 leaves out
        log_ratio += langevin_log_q(state.thetas, cand, new.grad, step)
        log_ratio -= langevin_log_q(cand, state.thetas, state.grad, step)
    accept = np.log(rng.random(cand.shape[0])) < log_ratio
    take_demo = accept[assign]
    thetas = np.where(accept[:, None], cand, state.thetas)
    out = RewardState(
        thetas,
        np.where(accept, new.log_post, state.log_post),
        np.where(accept[:, None], new.grad, state.grad),
        np.where(take_demo, new.demo_loglik, state.demo_loglik),
        None
        if state.demo_fe is None
        else np.where(take_demo[:, None], new.demo_fe, state.demo_fe),
    )
    return out, accept


def reassign_algorithm8(
    batch: MDPBatch,
    demos: Demonstrations,
    thetas: np.ndarray,
    assign: np.ndarray,
    alpha: float,
    n_auxiliary: int,
    prior_scale: float,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One Gibbs sweep over the assignments (Neal 2000, Algorithm 8).

    The occupied clusters' rewards are held fixed during the sweep; each
    demonstration gets its own ``n_auxiliary`` prior draws (independent of the
    state, so they are all evaluated in one batched call up front).

    Args:
        batch, demos: the data.
        thetas: ``[n_clusters, n_features]`` rewards of the occupied clusters.
        assign: ``[n_demos]`` current clusters (every cluster occupied).
        alpha: CRP concentration.
        n_auxiliary: auxiliary clusters ``m`` of Algorithm 8.
        prior_scale: reward prior std.
        rng: visit order, auxiliary draws and the Gibbs draws.

    Returns:
        ``(thetas, assign, loglik)``: the occupied clusters' rewards after the
        sweep (relabelled ``0..m'-1``), the new assignment, and
        ``loglik[n_demos, m]``: the log-likelihoods under the clusters the
        sweep started from (for the iteration's statistics).
    """
    n, n_feat = demos.n_demos, thetas.shape[1]
    m0 = thetas.shape[0]
    aux = rng.normal(0.0, prior_scale, size=(n * n_auxiliary, n_feat))
    all_thetas = np.vstack([thetas, aux])
    pair_i = np.concatenate(
        [np.repeat(np.arange(n), m0), np.repeat(np.arange(n), n_auxiliary)]
    )
    pair_c = np.concatenate([np.tile(np.arange(m0), n), m0 + np.arange(aux.shape[0])])
    ev = evaluate_pairs(batch, all_thetas, pair_i, pair_c, demos, want_features=False)
    ll_exist = ev.loglik[: n * m0].reshape(n, m0)
    ll_aux = ev.loglik[n * m0 :].reshape(n, n_auxiliary)
    # Cluster table: rewards and log-likelihood columns grow as clusters open.
    table_thetas = list(thetas)
    table_ll = [ll_exist[:, j].copy() for j in range(m0)]
    counts = np.bincount(assign, minlength=m0).astype(float).tolist()
    assign = assign.copy()
    log_alpha_share = np.log(alpha / n_auxiliary)
    for i in rng.permutation(n):
        c = int(assign[i])
        counts[c] -= 1
        occupied = [j for j in range(len(counts)) if counts[j] > 0]
        aux_ll = ll_aux[i].copy()
        aux_thetas = list(aux[i * n_auxiliary : (i + 1) * n_auxiliary])
        singleton = counts[c] == 0
        if singleton:  # i's own reward is the first auxiliary
            aux_ll[0] = table_ll[c][i]
            aux_thetas[0] = table_thetas[c]
        logp = np.concatenate(
            [
                np.log([counts[j] for j in occupied])
                + [table_ll[j][i] for j in occupied],
                log_alpha_share + aux_ll,
            ]
        )
        weights = np.exp(logp - logp.max())  # Gibbs draw by inverse CDF
        cdf = np.cumsum(weights)
        pick = min(int(np.searchsorted(cdf, rng.random() * cdf[-1])), logp.size - 1)
        if pick < len(occupied):
            new_c = occupied[pick]
        elif singleton and pick == len(occupied):
            new_c = c  # back into its own cluster
        else:
            theta_new = aux_thetas[pick - len(occupied)]
            col = evaluate_pairs(
                batch,
                theta_new[None],
                np.arange(n),
                np.zeros(n, dtype=np.int64),
                demos,
                want_features=False,
            ).loglik
            table_thetas.append(theta_new)
            table_ll.append(col)
            counts.append(0.0)
            new_c = len(counts) - 1
        assign[i] = new_c
        counts[new_c] += 1
    keep = [j for j in range(len(counts)) if counts[j] > 0]
    relabel = np.full(len(counts), -1, dtype=np.int64)
    relabel[keep] = np.arange(len(keep))
    return np.array([table_thetas[j] for j in keep]), relabel[assign], ll_exist


def least_squares_sample(history: list[IterationStats], coassign: np.ndarray) -> int:
    """Index of the sample whose co-assignment is closest to ``coassign``.

    Dahl (2006): ``argmin_s sum_ij (delta(c_i^s = c_j^s) - coassign_ij)^2``
    over the sampled partitions; the first one wins ties.

    Args:
        history: the sweeps to choose from (their ``assignments``).
        coassign: ``[n, n]`` posterior similarity matrix.
    """
    if not history:
        raise ValueError("no samples to choose from")
    loss = []
    for h in history:
        c = np.asarray(h.assignments)
        loss.append(float(np.sum(((c[:, None] == c[None, :]) - coassign) ** 2)))
    return int(np.argmin(loss))


class DPMBIRL(RewardMixture):
    """DPM-BIRL (Choi & Kim 2012): CRP mixture of rewards, MCMC inference.

    See the module docstring for the sampler and where it departs from the
    published pseudo-code (the Langevin acceptance ratio among others).

    Args:
        alpha: CRP concentration (the same role as BCIRL's ``alpha``).
        n_iter: sweeps (one reassignment sweep + the reward steps each).
        n_mh_steps: MH steps on each cluster's reward per sweep.
        proposal: ``"langevin"`` (MALA, Choi & Kim's choice) or
            ``"random-walk"``.
        proposal_scale: ``tau`` per decision: cluster ``j`` proposes with
            ``tau_j = proposal_scale / sqrt(T_j + 1 / prior_scale^2)``.
        prior_scale: reward prior ``N(0, prior_scale^2 I)``; also the
            auxiliary clusters' and the initial cluster's distribution.
        n_auxiliary: auxiliary clusters per reassignment (Algorithm 8's ``m``).
        split_merge: one Jain–Neal split-merge proposal per sweep
            (:mod:`bcirl.estimators.jain_neal`).
        burn_in: sweeps left out of ``coassignment_``; default ``n_iter // 2``.
        random_state: the only source of randomness: an int seed, a
            ``np.random.Generator`` (used and advanced) or None.
    """

    def __init__(
        self,
        alpha: float = 3.0,
        n_iter: int = 30,
        n_mh_steps: int = 3,
        proposal: str = "langevin",
        proposal_scale: float = 2.0,
        prior_scale: float = 1.0,
        n_auxiliary: int = 2,
        split_merge: bool = True,
        burn_in: int | None = None,
        random_state: RandomState = None,
    ):
        self.alpha = alpha
        self.n_iter = n_iter
        self.n_mh_steps = n_mh_steps
        self.proposal = proposal
        self.proposal_scale = proposal_scale
        self.prior_scale = prior_scale
        self.n_auxiliary = n_auxiliary
        self.split_merge = split_merge
        self.burn_in = burn_in
        self.random_state = random_state

    def _check_params(self) -> None:
        check_params(
            self,
            positive=("alpha", "proposal_scale", "prior_scale"),
            at_least={"n_iter": 1, "n_mh_steps": 0, "n_auxiliary": 1},
            options={"proposal": PROPOSALS},
        )
        if self.burn_in is not None and not 0 <= self.burn_in < self.n_iter:
            raise ValueError("burn_in must be in [0, n_iter)")

    def fit(
        self,
        batch: MDPBatch,
        demos: Demonstrations,
        *,
        callback: IterationCallback | None = None,
    ) -> DPMBIRL:
        """Run the sampler; keep every sweep's sample and a point estimate.

        Sets ``coassignment_[n, n]`` (share of the post-burn-in sweeps in
        which two demonstrations share a cluster: the posterior similarity
        matrix) and, from the post-burn-in sample closest to it in squared
        error (Dahl's 2006 least-squares clustering, the usual point
        estimate of a DP mixture; its sweep is ``chosen_iteration_``):
        ``labels_``, ``reward_weights_`` and ``cluster_weights_`` (clusters
        by decreasing size), and ``responsibilities_`` (Eq. 5 under that
        sample; its argmax can differ from ``labels_`` for a demo that the
        chain moves between clusters). Also ``n_clusters_trace_``,
        ``acceptance_rate_`` (of the reward steps), ``split_merge_moves_``
        (``{"split": (proposed, accepted), "merge": (...)}``) and
        ``history_`` (every sweep's sample).

        Args:
            batch: one MDP per demonstration.
            demos: the demonstrations.
            callback: called after each sweep with its
                :class:`~bcirl.estimators._base.IterationStats`
                (:data:`~bcirl.estimators._base.IterationCallback`).

        Returns:
            ``self``, fitted.

        Raises:
            ValueError: a bad parameter, or data that do not fit.
        """
        self._check_params()
        rng = as_generator(self.random_state)
        phi_demo, mean_h = prepare(batch, demos)
        n, n_feat = demos.n_demos, batch.n_features
        lengths = demos.steps.astype(float)
        langevin = self.proposal == "langevin"
        burn_in = self.n_iter // 2 if self.burn_in is None else self.burn_in
        thetas = rng.normal(0.0, self.prior_scale, size=(1, n_feat))
        assign = np.zeros(n, dtype=np.int64)
        co = np.zeros((n, n))
        n_kept = 0
        accepted = proposed = 0
        moves = {"split": [0, 0], "merge": [0, 0]}  # [proposed, accepted]
        cache = LaplaceCache(batch, demos, self.prior_scale)
        history: list[IterationStats] = []
        for it in range(1, self.n_iter + 1):
            t0 = time.perf_counter()
            sizes0 = np.bincount(assign, minlength=thetas.shape[0]).astype(float)
            thetas, assign, ll0 = reassign_algorithm8(
                batch,
                demos,
                thetas,
                assign,
                self.alpha,
                self.n_auxiliary,
                self.prior_scale,
                rng,
            )
            if self.split_merge and n >= 2:
                move = split_merge_step(cache, thetas, assign, self.alpha, rng)
                thetas, assign = move.thetas, move.assign
                moves[move.kind][0] += 1
                moves[move.kind][1] += int(move.accepted)
            m = thetas.shape[0]
            sizes = np.bincount(assign, minlength=m).astype(float)
            steps = self.proposal_scale / np.sqrt(
                np.bincount(assign, lengths, minlength=m) + 1.0 / self.prior_scale**2
            )
            state = evaluate_rewards(
                batch, demos, phi_demo, thetas, assign, self.prior_scale, langevin
            )
            for _ in range(self.n_mh_steps):
                state, acc = reward_mh_step(
                    batch,
                    demos,
                    phi_demo,
                    state,
                    assign,
                    steps,
                    self.prior_scale,
                    self.proposal,
                    rng,
                )
                accepted += int(acc.sum())
                proposed += acc.size
            thetas = state.thetas
            if it > burn_in:
                co += assign[:, None] == assign[None, :]
                n_kept += 1
            grad_norm = float(np.max(np.abs(state.grad))) / mean_h if langevin else 0.0
            fe_err = (
                float(np.mean(np.sum((phi_demo - state.demo_fe) ** 2, axis=1)))
                / mean_h**2
                if state.demo_fe is not None
                else float("nan")
            )
            # mixture log-likelihood under the sample the sweep started from
            joint = ll0 + np.log(sizes0 / n)
            top = joint.max(axis=1)
            mix = float(np.mean(top + np.log(np.exp(joint - top[:, None]).sum(1))))
            history.append(
                IterationStats(
                    it,
                    m,
                    mix,
                    grad_norm,
                    time.perf_counter() - t0,
                    tuple(float(x) for x in sizes),
                    fe_err,
                    tuple(int(x) for x in assign),
                    thetas.copy(),
                )
            )
            report_iteration(callback, history[-1])
            log.info(
                "sweep %d: %d clusters, sizes %s, acceptance %.2f",
                it,
                m,
                sizes.astype(int).tolist(),
                accepted / max(proposed, 1),
            )
        coassign = co / max(n_kept, 1)
        best = history[least_squares_sample(history[burn_in:], coassign) + burn_in]
        assign = np.asarray(best.assignments, dtype=np.int64)
        thetas = best.reward_weights
        sizes = np.bincount(assign, minlength=thetas.shape[0])
        order = np.argsort(-sizes, kind="stable")
        rank = np.empty_like(order)
        rank[order] = np.arange(order.size)
        self.reward_weights_ = thetas[order]
        self.cluster_weights_ = sizes[order] / n
        self.labels_ = rank[assign]
        self.chosen_iteration_ = best.iteration
        self.demo_loglik_ = self.predict_log_likelihood(batch, demos)
        self.responsibilities_ = posterior(self.demo_loglik_, self.cluster_weights_)
        self.coassignment_ = coassign
        self.n_clusters_trace_ = np.array([h.n_clusters for h in history])
        self.acceptance_rate_ = accepted / max(proposed, 1)
        self.split_merge_moves_ = {k: tuple(v) for k, v in moves.items()}
        self.history_ = history
        return self
