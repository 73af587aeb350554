"""Cluster-versus-truth metrics: purity, ARI and NMI (ARI/NMI from scikit-learn).

Also what counts as a *main* cluster: one holding at least
:data:`MAIN_CLUSTER_SHARE` of the demonstrations (docs/ARCHITECTURE.md), and
the style a cluster stands for: the majority style of its demonstrations
(:func:`cluster_styles`; the report names clusters by it, cross-sim maps
clusters to styles with it).
Labels and truths are 1-D sequences, one entry per demonstration.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd
from sklearn.metrics import adjusted_rand_score, normalized_mutual_info_score

#: share of the demonstrations a cluster needs to count as a main cluster
MAIN_CLUSTER_SHARE = 0.1
#: the style of a cluster that no labelled demonstration has
UNMAPPED = "unmapped"


def purity(truth: Sequence, labels: Sequence) -> float:
    """Share of items whose cluster's majority true class is their own.

    Args:
        truth: true class of each item.
        labels: predicted cluster of each item.

    Returns:
        Purity in ``(0, 1]``.

    Raises:
        ValueError: empty or unequal inputs.
    """
    table = confusion_table(truth, labels)
    return float(table.to_numpy().max(axis=1).sum() / table.to_numpy().sum())


def confusion_table(truth: Sequence, labels: Sequence) -> pd.DataFrame:
    """Counts of true classes (columns) within each cluster (rows)."""
    truth = np.asarray(truth)
    labels = np.asarray(labels)
    if truth.shape != labels.shape or truth.ndim != 1 or truth.size == 0:
        raise ValueError("truth and labels must be equal, non-empty 1-D sequences")
    return pd.crosstab(
        pd.Series(labels, name="cluster"), pd.Series(truth, name="style")
    )


def cluster_styles(
    truth: Sequence[str | None], labels: Sequence[int], n_clusters: int
) -> list[str]:
    """Majority style of each cluster's labelled demonstrations.

    Ties go to the style first in sorted order; a cluster without labelled
    demonstrations is :data:`UNMAPPED`.

    Args:
        truth: ``N`` true styles, ``None`` where unknown (left out).
        labels: ``[N]`` their clusters.
        n_clusters: number of clusters ``m``.

    Returns:
        ``m`` style names.
    """
    known = [(str(s), int(j)) for s, j in zip(truth, labels, strict=True) if s]
    table = pd.crosstab(
        pd.Series([j for _, j in known], name="cluster", dtype=np.int64),
        pd.Series([s for s, _ in known], name="style", dtype=object),
    )
    out = []
    for j in range(n_clusters):
        if j not in table.index or table.loc[j].sum() == 0:
            out.append(UNMAPPED)
            continue
        out.append(str(table.loc[j].sort_index().idxmax()))
    return out


def cluster_scores(truth: Sequence, labels: Sequence) -> dict[str, float]:
    """``{"purity", "ari", "nmi"}`` of a clustering against the truth."""
    return {
        "purity": purity(truth, labels),
        "ari": float(adjusted_rand_score(truth, labels)),
        "nmi": float(normalized_mutual_info_score(truth, labels)),
    }


def main_cluster_count(labels: Sequence, min_share: float = MAIN_CLUSTER_SHARE) -> int:
    """Clusters holding at least ``min_share`` of the items."""
    labels = np.asarray(labels)
    if labels.size == 0:
        return 0
    _, counts = np.unique(labels, return_counts=True)
    return int(np.sum(counts >= min_share * labels.size))


def iterations_to_true_k(
    main_clusters: Sequence[int], true_k: int, run: int | None = None
) -> int | None:
    """First 1-based iteration at which ``main_clusters`` reaches ``true_k``.

    Args:
        main_clusters: the estimate's number of main clusters per iteration.
        true_k: the number to reach.
        run: ``None``: the first iteration from which it stays ``true_k`` to
            the end (``None`` if the final count is not ``true_k``); else the
            first iteration that starts ``run`` iterations running at
            ``true_k`` (``None`` if there is none).
    """
    seq = list(main_clusters)
    if run is not None:
        if run < 1:
            raise ValueError("run must be >= 1")
        streak = 0
        for it, k in enumerate(seq, start=1):
            streak = streak + 1 if k == true_k else 0
            if streak == run:
                return it - run + 1
        return None
    if not seq or seq[-1] != true_k:
        return None
    it = len(seq)
    while it > 1 and seq[it - 2] == true_k:
        it -= 1
    return it
