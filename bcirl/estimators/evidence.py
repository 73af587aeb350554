"""The score of a partition that the split-merge moves raise, cluster by cluster.

A partition of the demonstrations into clusters scores
``sum_j [log P(D_j | theta_j) - penalty_j] + log CRP(z)``: each cluster's
log-likelihood less an information-criterion penalty, plus the Chinese
restaurant process's log prior of the partition,
``K log alpha + sum_j log Gamma(n_j)``. See ``docs/ARCHITECTURE.md``.
"""

from __future__ import annotations

import numpy as np
from scipy.special import gammaln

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
