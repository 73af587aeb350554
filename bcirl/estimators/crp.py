"""The E-step of nonparametric BCIRL: fresh clusters and the CRP reseating sweep.

One E-step (paper Algorithm 1, lines 8-19) draws ``n_fresh`` fresh rewards
(:func:`draw_fresh`), evaluates every demonstration under every candidate
reward, and reseats every demonstration by sampling from its posterior under
the Chinese restaurant process prior (:func:`reseat`, the ``bootStrap`` of
Algorithm 1). See ``docs/ARCHITECTURE.md``.

Axis conventions: ``seat[i, j]`` is demonstration ``i``'s share of cluster
``j`` (its bootstrap draws in ``j`` over ``n_bootstrap``; rows sum to 1);
``loglik[i, j]`` is ``log P(tau_i | theta_j)``; the last ``n_fresh`` columns
are the fresh clusters.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass

import numpy as np

from bcirl import softvi
from bcirl.mdp import Demonstrations, MDPBatch
from bcirl.softvi import PolicyBuffer, StoredPolicies, evaluate_pairs

#: a cluster count at or below this is empty
EMPTY = 1e-12
logger = logging.getLogger(__name__)

#: each thread's E-steps keep their policies in one reused buffer
_BUFFERS = threading.local()
RESEAT_RULES = ("paper", "sequential", "algorithm8")


@dataclass(frozen=True)
class CRPRule:
    """The settings of the E-step (see :class:`~bcirl.estimators.NonparametricBCIRL`).

    Attributes:
        alpha: CRP concentration.
        n_fresh: fresh clusters per E-step.
        prior_scale: standard deviation of a fresh reward's draw.
        n_bootstrap: draws per demonstration (:func:`reseat`).
        reseat: ``"paper"``, ``"sequential"`` or ``"algorithm8"``
            (:func:`reseat`).
    """

    alpha: float
    n_fresh: int
    prior_scale: float
    n_bootstrap: int
    reseat: str


@dataclass(frozen=True)
class EStep:
    """The result of one E-step (:func:`e_step`), empty clusters removed.

    Attributes:
        thetas: ``[m, n_features]`` the candidate rewards that hold a seat.
        seat: ``[n_demos, m]`` the new seats.
        loglik: ``[n_demos, m]`` log-likelihoods under ``thetas``.
        stored: ``(policies, column, n_columns)`` for
            :func:`bcirl.estimators.mstep.m_step`: every candidate's policy on
            every demonstration (pair ``i * n_columns + c``) and the candidate
            ``column[j]`` of each kept cluster (valid until the next E-step of
            the thread, which reuses their memory); ``None`` when the policies
            were too large to keep.
    """

    thetas: np.ndarray
    seat: np.ndarray
    loglik: np.ndarray
    stored: tuple[StoredPolicies, np.ndarray, int] | None


def draw_fresh(
    rng: np.random.Generator, n_fresh: int, n_features: int, prior_scale: float
) -> np.ndarray:
    """Fresh rewards for one E-step (Algorithm 1 line 8), from the prior.

    Args:
        rng: draws the rewards.
        n_fresh: fresh rewards to draw.
        n_features: weights per reward.
        prior_scale: ``theta_new ~ N(0, prior_scale^2 I)``.

    Returns:
        ``[n_fresh, n_features]`` the fresh rewards.
    """
    return rng.normal(0.0, prior_scale, size=(n_fresh, n_features))


def crp_prior(counts: np.ndarray, own: np.ndarray, m: int, alpha: float) -> np.ndarray:
    """The leave-one-out CRP prior of one demonstration (Neal's Algorithm 8).

    Args:
        counts: ``[m + n_fresh]`` seat counts without the demonstration.
        own: ``[m + n_fresh]`` its seats before the draw (its share of each).
        m: existing clusters (the rest are the fresh, auxiliary ones).
        alpha: CRP concentration.

    Returns:
        ``[m + n_fresh]`` unnormalised prior: an occupied cluster its count
        ``nc_j^{-i}`` (Eq. 11); each of the ``n_fresh`` auxiliary components
        ``alpha / n_fresh``. A cluster the demonstration held alone is the
        first auxiliary component (its reward is kept, Algorithm 8), and one
        still-empty fresh draw gives up its place so that there stay
        ``n_fresh`` auxiliaries; other empty clusters have prior 0.
    """
    n_new = counts.shape[0] - m
    new_mass = alpha / n_new
    prior = np.maximum(counts, 0.0)
    empty = prior <= EMPTY
    prior[empty] = 0.0
    singleton = np.flatnonzero(empty[:m] & (own[:m] > EMPTY))
    free_new = np.flatnonzero(empty[m:]) + m
    prior[free_new] = new_mass
    for j, k in zip(singleton, free_new[::-1], strict=False):
        prior[j] = new_mass  # the singleton's reward is an auxiliary
        prior[k] = 0.0  # in place of one fresh draw
    return prior


def reseat(
    rng: np.random.Generator,
    loglik: np.ndarray,
    seat: np.ndarray,
    alpha: float,
    n_bootstrap: int,
    rule: str,
) -> tuple[np.ndarray, np.ndarray]:
    """One sweep that reseats every demonstration, in random order (lines 9-19).

    Demonstration ``i`` draws ``n_bootstrap`` clusters from its posterior
    ``p_j P(tau_i | theta_j)``; each of the ``n_fresh`` fresh clusters has
    CRP mass ``alpha / n_fresh`` (Neal's Algorithm 8 with ``n_fresh``
    auxiliary components). The prior ``p`` of the existing clusters is, by
    ``rule``: ``"paper"``, line 9 literally, ``normalize(nc + [alpha])`` from
    the seats at the start of the sweep (it counts ``i`` itself);
    ``"sequential"``, the leave-one-out counts ``nc_j^{-i}`` of Eq. 11,
    updated as the sweep goes (a cluster that ``i`` held alone has prior 0;
    a fresh cluster that a demonstration has taken keeps its count);
    ``"algorithm8"``, the same with Neal's Algorithm 8 for a cluster that
    ``i`` held alone (:func:`crp_prior`: its reward stays as an auxiliary
    component in place of one fresh draw).

    Args:
        rng: the visit order and the draws.
        loglik: ``[n_demos, m + n_fresh]`` log-likelihoods of every candidate.
        seat: ``[n_demos, m]`` the seats before the sweep.
        alpha: CRP concentration.
        n_bootstrap: draws per demonstration.
        rule: ``"paper"``, ``"sequential"`` or ``"algorithm8"``.

    Returns:
        ``(seat [n_demos, m + n_fresh], counts [m + n_fresh])``: the new seats
        and the seat counts as the sweep kept them (clusters whose count is at
        most :data:`EMPTY` are empty).
    """
    n, n_cand = loglik.shape
    m = seat.shape[1]
    n_new = n_cand - m
    seat = np.hstack([seat, np.zeros((n, n_new))])
    counts = seat.sum(axis=0)
    new_mass = alpha / n_new  # each fresh draw gets alpha / n_fresh
    # Line 9: p = normalize(merge(nc, [alpha])), once per iteration.
    p_sweep = counts.copy()
    p_sweep[m:] = new_mass
    for i in rng.permutation(n):  # lines 10-19
        counts -= seat[i]
        if rule == "paper":
            prior = p_sweep
        elif rule == "algorithm8":  # leave-one-out, singletons auxiliary
            prior = crp_prior(counts, seat[i], m, alpha)
        else:  # "sequential": leave-one-out counts, updated as we go
            prior = np.maximum(counts, 0.0)
            empty_new = prior[m:] <= EMPTY
            prior[m:][empty_new] = new_mass
        with np.errstate(divide="ignore"):
            logp = np.log(prior) + loglik[i]
        # the normalised posterior: exp of the max-shifted logs over their sum
        # (exp(logp - logsumexp(logp)) up to rounding, without its overhead)
        post = np.exp(logp - logp.max())
        post /= post.sum()
        draws = rng.choice(n_cand, size=n_bootstrap, p=post)  # bootStrap
        seat[i] = np.bincount(draws, minlength=n_cand) / n_bootstrap
        counts += seat[i]
    return seat, counts


def e_step(
    rng: np.random.Generator,
    batch: MDPBatch,
    demos: Demonstrations,
    thetas: np.ndarray,
    seat: np.ndarray,
    rule: CRPRule,
    span_rows: float,
) -> EStep:
    """Fresh draws, every candidate's likelihood, the reseating sweep (lines 8-19).

    Every candidate's policy is computed once for all demonstrations
    (erratum 4) and kept for the M-step when it fits in
    :data:`bcirl.softvi.POLICY_BYTES`, in memory that the next E-step of the
    same thread reuses (:class:`~bcirl.softvi.PolicyBuffer`): an E-step's
    kept policies are valid until the next E-step.

    Args:
        rng: the draws.
        batch, demos: the data.
        thetas: ``[m, n_features]`` the current clusters' rewards.
        seat: ``[n_demos, m]`` the current seats.
        rule: the settings.
        span_rows: mean reachable ``(t, s)`` rows per MDP
            (``batch.reachable_counts().mean()``), to size the policies.

    Returns:
        The :class:`EStep`.
    """
    n = demos.n_demos
    fresh = draw_fresh(rng, rule.n_fresh, thetas.shape[1], rule.prior_scale)
    cand = np.vstack([thetas, fresh])  # line 8: theta_(m+1) from the prior
    n_cand = cand.shape[0]
    policy_bytes = n * n_cand * span_rows * batch.n_actions * 8
    keep_pi = policy_bytes <= softvi.POLICY_BYTES
    if not keep_pi:
        logger.info(
            "E-step policies (%.0f MiB) above the %.0f MiB cap (POLICY_BYTES): "
            "not kept, the M-step redoes its backward passes",
            policy_bytes / 2**20,
            softvi.POLICY_BYTES / 2**20,
        )
    buffer = getattr(_BUFFERS, "policies", None)
    if buffer is None:
        buffer = _BUFFERS.policies = PolicyBuffer()
    ev = evaluate_pairs(
        batch,
        cand,
        demos=demos,
        want_features=False,
        keep_policies=keep_pi,
        policy_buffer=buffer,
    )
    loglik = ev.loglik.reshape(n, n_cand)
    seat, counts = reseat(rng, loglik, seat, rule.alpha, rule.n_bootstrap, rule.reseat)
    keep = counts > EMPTY  # line 19: nc.sparsify()
    stored = None
    if ev.policies is not None:
        stored = (ev.policies, np.flatnonzero(keep), n_cand)
    return EStep(cand[keep], seat[:, keep], loglik[:, keep], stored)
