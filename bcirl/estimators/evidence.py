"""The score of a partition of the demonstrations, cluster by cluster.

A partition scores ``sum_j log p(D_j) + log CRP(z)``: each cluster's
evidence plus the Chinese restaurant process's log prior of the partition,
``K log alpha + sum_j log Gamma(n_j)`` (up to a constant).

* :func:`laplace_evidence`: the Laplace approximation of the marginal
  likelihood ``log int P(D_j | theta) N(theta; 0, sigma^2 I) dtheta`` around
  the MAP reward, with the Fisher information of :func:`fisher_information`
  (the principled score; the base measure ``N(0, sigma^2 I)`` is the one the
  fresh clusters are drawn from).
* :func:`cluster_evidence`: the log-likelihood less an AIC or BIC penalty
  (the split-merge moves' score during the stochastic EM).

See ``docs/ARCHITECTURE.md``.
"""

from __future__ import annotations

import numpy as np
from scipy.special import gammaln

from bcirl.causal import causal_hessian
from bcirl.mdp import Demonstrations, MDPBatch

CRITERIA = ("aic", "bic")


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
    :class:`~bcirl.estimators.NonparametricBCIRL`'s split-merge moves raise.

    Args:
        loglik: ``sum_i log P(tau_i | theta_j)`` over the cluster [nats].
        n_members: demonstrations in the cluster.
        n_decisions: their total length (decisions).
        n_features: reward features ``d``.
        alpha: CRP concentration.
        criterion: ``"aic"`` or ``"bic"``.

    Returns:
        The cluster's term [nats].

    Raises:
        ValueError: an unknown criterion.
    """
    if criterion == "aic":
        penalty = float(n_features)
    elif criterion == "bic":
        penalty = 0.5 * n_features * float(np.log(n_decisions))
    else:
        raise ValueError("criterion must be 'aic' or 'bic'")
    crp = float(gammaln(n_members)) + float(np.log(alpha))
    return loglik - penalty + crp


def crp_term(n_members: int, alpha: float) -> float:
    """One cluster's CRP factor of a partition: ``log alpha + log Gamma(n)``."""
    return float(np.log(alpha)) + float(gammaln(n_members))


def fisher_information(
    batch: MDPBatch,
    demos: Demonstrations,
    members: np.ndarray,
    theta: np.ndarray,
) -> np.ndarray:
    """``-d^2/dtheta^2 sum_i log P(tau_i | theta)`` over demonstrations ``members``.

    The exact Hessian of :func:`bcirl.causal.causal_hessian` (one backward
    pass and its derivative passes, no difference step). For deterministic
    moves this is the covariance of the trajectory feature counts under the
    policy, summed over the demonstrations (and their windows).

    Args:
        batch, demos: the data.
        members: the demonstrations.
        theta: ``[d]`` where.

    Returns:
        ``[d, d]`` symmetric.
    """
    members = np.asarray(members, dtype=np.int64)
    return -causal_hessian(batch.subset(members), demos.subset(members), theta)


def laplace_evidence(
    loglik: float, theta: np.ndarray, fisher: np.ndarray, prior_scale: float
) -> float:
    """Laplace approximation of one cluster's log marginal likelihood.

    ``log p(D) ~ l(theta) + log N(theta; 0, sigma^2 I) + d/2 log 2 pi
    - 1/2 log det H`` with ``H = F + I / sigma^2`` at the MAP reward
    ``theta``, which simplifies to ``l(theta) - |theta|^2 / (2 sigma^2)
    - 1/2 log det(I + sigma^2 F)``. A feature the cluster never visits has no
    Fisher information and costs nothing (unlike an AIC penalty).

    Args:
        loglik: ``sum_i log P(tau_i | theta)`` over the cluster [nats].
        theta: ``[d]`` the MAP reward under ``N(0, sigma^2 I)``.
        fisher: ``[d, d]`` :func:`fisher_information` at ``theta``.
        prior_scale: ``sigma``.

    Returns:
        The cluster's log evidence [nats].
    """
    d = theta.shape[0]
    sign, logdet = np.linalg.slogdet(np.eye(d) + prior_scale**2 * fisher)
    if sign <= 0:
        raise ValueError("the Fisher information is not positive semi-definite")
    return float(loglik - theta @ theta / (2.0 * prior_scale**2) - 0.5 * logdet)
