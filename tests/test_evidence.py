"""The split-merge score (:mod:`bcirl.estimators.evidence`)."""

from __future__ import annotations

import math

import pytest

from bcirl.estimators import cluster_evidence


def test_cluster_evidence_is_loglik_less_the_penalty_plus_the_crp_factor():
    ll, n, decisions, d, alpha = -120.0, 6, 400.0, 16, 3.0
    crp = math.lgamma(n) + math.log(alpha)
    assert cluster_evidence(ll, n, decisions, d, alpha, "aic") == pytest.approx(
        ll - d + crp
    )
    assert cluster_evidence(ll, n, decisions, d, alpha, "bic") == pytest.approx(
        ll - 0.5 * d * math.log(decisions) + crp
    )
    # a partition's score: two clusters of 3 against one of 6 (no likelihood)
    split = 2 * cluster_evidence(0.0, 3, 200.0, d, alpha)
    merged = cluster_evidence(0.0, 6, 400.0, d, alpha)
    assert split - merged == pytest.approx(
        2 * math.lgamma(3) - math.lgamma(6) + math.log(alpha) - d
    )


def test_cluster_evidence_rejects_an_unknown_criterion():
    with pytest.raises(ValueError, match="criterion"):
        cluster_evidence(0.0, 2, 10.0, 4, 1.0, "aicc")
