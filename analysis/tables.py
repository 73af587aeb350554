"""The report's tables and summary of a fit (pandas), derived from its outcome.

:func:`summarize` gives ``summary.json``: the keys of
docs/ARCHITECTURE.md ("Report", :data:`SUMMARY_KEYS`) and a few more
(method, feature set, styles, cluster sizes, ratios) and, where the run has
the statistics baseline (:mod:`analysis.baseline`),
:data:`BASELINE_SUMMARY_KEYS`. The other functions give one table each;
:mod:`analysis.report` writes them. Without ground-truth styles the scores
are ``None``.

Axis conventions: one table row per demonstration (``N``), per cluster
(``m``), per feature (``K``) or per estimator role, as each function says.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import pandas as pd

from analysis.config import method_label
from analysis.metrics import (
    MAIN_CLUSTER_SHARE,
    cluster_scores,
    cluster_styles,
    confusion_table,
    iterations_to_true_k,
    main_cluster_count,
)
from analysis.outcome import FitOutcome

#: how the tables name the statistics baseline (:mod:`analysis.baseline`)
BASELINE_LABEL = "statistics baseline (GMM)"

#: ARIs closer than this count as equal in :func:`baseline_comparison`
ARI_TOLERANCE = 1e-9

#: keys ``summary.json`` always carries (docs/ARCHITECTURE.md, "Report")
SUMMARY_KEYS = (
    "n_demos",
    "n_clusters",
    "main_clusters",
    "purity",
    "ari",
    "nmi",
    "mean_loglik_bcirl",
    "mean_loglik_maxent",
    "sec_per_iter_bcirl",
    "sec_per_iter_maxent",
    "iterations",
    "iterations_to_true_k",
)

#: the held-out evidence's keys of ``summary.json`` (:mod:`analysis.heldout`)
HELDOUT_SUMMARY_KEYS = (
    "heldout_folds",
    "heldout_loglik_bcirl",
    "heldout_loglik_maxent",
    "heldout_gain",
    "heldout_gain_std",
    "heldout_likelihood_ratio",
)
#: summary keys of the statistics baseline (:mod:`analysis.baseline`), where
#: the run has one: its clusters and its scores against the true styles
BASELINE_SUMMARY_KEYS = (
    "baseline_n_clusters",
    "baseline_purity",
    "baseline_ari",
    "baseline_nmi",
)

#: further summary keys shown in report.md's summary table (where present)
SUMMARY_EXTRA_KEYS = (
    *BASELINE_SUMMARY_KEYS,
    *HELDOUT_SUMMARY_KEYS,
    "loglik_gap",
    "likelihood_bcirl",
    "likelihood_maxent",
    "sec_per_iter_ratio",
    "exact_step_share",
)

#: summary keys measured on the demonstrations the models were fitted to: the
#: clusterings' scores against the true styles and the in-sample
#: log-likelihoods (report.md's summary table says so beside each)
IN_SAMPLE_SUMMARY_KEYS = (
    "purity",
    "ari",
    "nmi",
    "mean_loglik_bcirl",
    "mean_loglik_maxent",
    "baseline_purity",
    "baseline_ari",
    "baseline_nmi",
    "loglik_gap",
    "likelihood_bcirl",
    "likelihood_maxent",
)


def measured_on(key: str) -> str:
    """What a summary figure was measured on, for report.md's summary table.

    ``"in-sample"`` (:data:`IN_SAMPLE_SUMMARY_KEYS`), ``"held out"``
    (:data:`HELDOUT_SUMMARY_KEYS` but the fold count) or ``""`` (a count, a
    setting or a time).
    """
    if key in IN_SAMPLE_SUMMARY_KEYS:
        return "in-sample"
    if key in HELDOUT_SUMMARY_KEYS and key != "heldout_folds":
        return "held out"
    return ""


def _json_num(x: Any) -> Any:
    if x is None:
        return None
    if isinstance(x, np.integer | int) and not isinstance(x, bool):
        return int(x)
    x = float(x)
    return x if math.isfinite(x) else None


def cluster_assignments(outcome: FitOutcome) -> pd.DataFrame:
    """``clusters.csv``: episode_id, style, MAP cluster, its posterior."""
    model = outcome.model
    n = outcome.n_demos
    return pd.DataFrame(
        {
            "episode_id": list(outcome.episode_ids),
            "style": [s if s is not None else "" for s in outcome.styles],
            "cluster": model.labels,
            "posterior": model.responsibilities[np.arange(n), model.labels],
        }
    )


def cluster_names(outcome: FitOutcome) -> list[str]:
    """How the report names the model's clusters: ``cluster j (majority style)``.

    The majority style of the cluster's labelled demonstrations (MAP labels;
    :func:`analysis.metrics.cluster_styles`); plain ``cluster j`` where no
    demonstration has a style.
    """
    m = outcome.model.n_clusters
    if all(s is None for s in outcome.styles):
        return [f"cluster {j}" for j in range(m)]
    styles = cluster_styles(outcome.styles, outcome.model.labels, m)
    return [f"cluster {j} ({style})" for j, style in enumerate(styles)]


def style_confusion(outcome: FitOutcome) -> pd.DataFrame | None:
    """Labelled demonstrations by true style (rows) and MAP cluster (columns).

    Columns are every cluster of the model, named by :func:`cluster_names`;
    ``None`` where no demonstration has a style.
    """
    known = [i for i, s in enumerate(outcome.styles) if s is not None]
    if not known:
        return None
    truth = [outcome.styles[i] for i in known]
    m = outcome.model.n_clusters
    conf = confusion_table(truth, outcome.model.labels[known]).T
    conf = conf.reindex(columns=range(m), fill_value=0)
    conf.columns = cluster_names(outcome)
    conf.index.name = "style"
    return conf.astype(np.int64)


def cluster_table(outcome: FitOutcome) -> pd.DataFrame:
    """Cluster names, sizes, prior and (where styles are known) style composition."""
    model = outcome.model
    clusters = np.arange(model.n_clusters)
    sizes = np.bincount(model.labels, minlength=model.n_clusters)
    table = pd.DataFrame(
        {"name": cluster_names(outcome), "size": sizes, "prior": model.cluster_weights},
        index=pd.Index(clusters, name="cluster"),
    )
    known = np.array([s is not None for s in outcome.styles], dtype=bool)
    if known.any():
        styles = np.array([s for s in outcome.styles if s is not None])
        conf = confusion_table(styles, model.labels[known])
        conf = conf.reindex(clusters, fill_value=0)
        conf.columns = [f"style={c}" for c in conf.columns]
        table = table.join(conf)
        if not known.all():
            table["style=unknown"] = np.bincount(
                model.labels[~known], minlength=model.n_clusters
            )
    return table


def demo_loglik_table(outcome: FitOutcome) -> pd.DataFrame:
    """Per-demonstration log-likelihood under BCIRL (MAP cluster) and MaxEnt.

    Beside each MAP cluster its name (:func:`cluster_names`).
    """
    table = cluster_assignments(outcome)
    names = cluster_names(outcome)
    table.insert(3, "cluster_name", [names[j] for j in outcome.model.labels])
    table["loglik_bcirl"] = outcome.model.map_loglik
    table["loglik_maxent"] = outcome.baseline.map_loglik
    table["loglik_gap"] = table["loglik_bcirl"] - table["loglik_maxent"]
    return table


def timing_table(outcome: FitOutcome, window: int = 25) -> pd.DataFrame:
    """Iterations and seconds per iteration of the model and the baseline.

    Besides the mean and median, the means over the first and the last
    ``window`` iterations (the paper reports both for BCIRL).
    """
    rows = []
    for role, res in (("model", outcome.model), ("baseline", outcome.baseline)):
        sec = res.history.seconds

        def mean(x: np.ndarray) -> float:
            return float(x.mean()) if x.size else math.nan

        rows.append(
            {
                "role": role,
                "method": res.method,
                "iterations": res.history.n_iterations,
                "sec_per_iter_mean": mean(sec),
                "sec_per_iter_median": float(np.median(sec)) if sec.size else math.nan,
                f"sec_per_iter_first_{window}": mean(sec[:window]),
                f"sec_per_iter_last_{window}": mean(sec[-window:]),
                "seconds_total": float(sec.sum()),
            }
        )
    return pd.DataFrame(rows).set_index("role")


def reward_table(outcome: FitOutcome) -> pd.DataFrame:
    """Reward weights by feature name: one column per cluster, then MaxEnt.

    Clusters are named by :func:`cluster_names`.
    """
    table = pd.DataFrame(
        outcome.model.reward_weights.T,
        index=pd.Index(outcome.feature_names, name="feature"),
        columns=cluster_names(outcome),
    )
    if outcome.method != "maxent":
        table["MaxEnt"] = outcome.baseline.reward_weights[0]
    return table


def score_table(outcome: FitOutcome, summary: Mapping[str, Any]) -> pd.DataFrame:
    """Scores against the true styles: the model, then the statistics baseline.

    One row per clustering (``clustering``: the method's label, or
    ``statistics baseline (GMM)``); columns ``n_clusters``, ``main_clusters``,
    ``purity``, ``ari``, ``nmi``, ``n_styles``. The baseline's row is there
    where the run has one.

    Args:
        outcome: the fit.
        summary: its :func:`summarize`.
    """
    rows = [
        {
            "clustering": method_label(outcome.method),
            "n_clusters": summary["n_clusters"],
            "main_clusters": summary["main_clusters"],
            "purity": summary["purity"],
            "ari": summary["ari"],
            "nmi": summary["nmi"],
            "n_styles": summary["n_styles"],
        }
    ]
    gmm = outcome.gmm_baseline
    if gmm is not None:
        rows.append(
            {
                "clustering": BASELINE_LABEL,
                "n_clusters": gmm.n_components,
                "main_clusters": main_cluster_count(gmm.labels, MAIN_CLUSTER_SHARE),
                "purity": summary["baseline_purity"],
                "ari": summary["baseline_ari"],
                "nmi": summary["baseline_nmi"],
                "n_styles": summary["n_styles"],
            }
        )
    return pd.DataFrame(rows)


def baseline_comparison(summary: Mapping[str, Any]) -> str | None:
    """Whether the model's ARI is ``above``, ``equal to`` or ``below`` the baseline's.

    Equal within :data:`ARI_TOLERANCE`; ``None`` without both ARIs (no
    baseline, or no ground-truth styles).
    """
    ari, base = summary.get("ari"), summary.get("baseline_ari")
    if ari is None or base is None:
        return None
    if abs(ari - base) <= ARI_TOLERANCE:
        return "equal to"
    return "above" if ari > base else "below"


def summarize(
    outcome: FitOutcome, config: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """The summary of a fit: the keys of :data:`SUMMARY_KEYS` and more.

    Args:
        outcome: the fit.
        config: the run's config; its ``gridding_result`` adds
            ``exact_step_share`` and ``n_inexact_steps`` where recorded.
    """
    model, base = outcome.model, outcome.baseline
    n = outcome.n_demos
    known = [i for i, s in enumerate(outcome.styles) if s is not None]
    true_styles = sorted({outcome.styles[i] for i in known})  # type: ignore[type-var]
    if known:
        truth = [outcome.styles[i] for i in known]
        scores = cluster_scores(truth, model.labels[known])
        true_k: int | None = len(true_styles)
        per_iter = model.history.main_clusters(n, MAIN_CLUSTER_SHARE)
        to_true_k = iterations_to_true_k(per_iter.tolist(), true_k)
    else:
        scores = {"purity": None, "ari": None, "nmi": None}
        true_k, to_true_k = None, None
    ll_model = float(model.map_loglik.mean())
    ll_base = float(base.map_loglik.mean())
    sec_model, sec_base = model.sec_per_iter, base.sec_per_iter
    summary: dict[str, Any] = {
        "n_demos": n,
        "n_clusters": model.n_clusters,
        "main_clusters": main_cluster_count(model.labels, MAIN_CLUSTER_SHARE),
        "purity": _json_num(scores["purity"]),
        "ari": _json_num(scores["ari"]),
        "nmi": _json_num(scores["nmi"]),
        "mean_loglik_bcirl": _json_num(ll_model),
        "mean_loglik_maxent": _json_num(ll_base),
        "sec_per_iter_bcirl": _json_num(sec_model),
        "sec_per_iter_maxent": _json_num(sec_base),
        "iterations": model.history.n_iterations,
        "iterations_to_true_k": to_true_k,
        # further context
        "method": outcome.method,
        "feature_set": outcome.feature_set,
        "n_features": len(outcome.feature_names),
        "seed": outcome.seed,
        "styles": true_styles,
        "n_styles": true_k,
        "n_labelled_demos": len(known),
        "cluster_sizes": np.bincount(model.labels, minlength=model.n_clusters).tolist(),
        "loglik_gap": _json_num(ll_model - ll_base),
        # the paper's way of quoting them: exp(mean log-likelihood) per demo
        "likelihood_bcirl": _json_num(math.exp(ll_model)),
        "likelihood_maxent": _json_num(math.exp(ll_base)),
        "sec_per_iter_ratio": _json_num(sec_model / sec_base if sec_base else math.nan),
        "iterations_maxent": base.history.n_iterations,
    }
    gmm = outcome.gmm_baseline
    if gmm is not None:
        summary["baseline_n_clusters"] = gmm.n_components
        gmm_scores = (
            cluster_scores(truth, gmm.labels[known]) if known else dict.fromkeys(scores)
        )
        for key in ("purity", "ari", "nmi"):
            summary[f"baseline_{key}"] = _json_num(gmm_scores[key])
    held = outcome.heldout
    if held is not None:
        gain = held.gain
        summary["heldout_folds"] = held.n_folds
        summary["heldout_loglik_bcirl"] = _json_num(float(held.model.mean()))
        summary["heldout_loglik_maxent"] = _json_num(float(held.maxent.mean()))
        summary["heldout_gain"] = _json_num(float(gain.mean()))
        summary["heldout_gain_std"] = _json_num(float(gain.std(ddof=1)))
        summary["heldout_likelihood_ratio"] = _json_num(math.exp(float(gain.mean())))
    grid_res = (config or {}).get("gridding_result") or {}
    for key in ("exact_step_share", "n_inexact_steps"):
        if key in grid_res:
            summary[key] = grid_res[key]
    return summary
