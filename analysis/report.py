"""The report of a run folder: tables (pandas), summary.json, figures, report.md.

:func:`write_report` reads a run folder (:func:`analysis.runs.load_run`) and writes
into it:

* ``report.md``: the tables below rendered as Markdown, and the figures;
* ``clusters.csv``: one row per demonstration: ``episode_id``, ``style``
  (empty where unknown), ``cluster`` (MAP), ``posterior`` (of that cluster);
* ``summary.json``: the keys of DESIGN.md (:data:`SUMMARY_KEYS`) and a few
  more (method, feature set, styles, cluster sizes, ratios);
* ``tables/*.csv``: every table of the report;
* ``figures/*.png``: log-likelihood and clusters against iteration, reward
  weights, and (for runs of a driving dataset) demonstrations and learned
  behaviours on the road grid, as in the paper's figure 2.

Without ground-truth styles the report shows the clusters alone and the
scores are ``null``. The report is derived data: writing it again replaces
the previous report files (each file atomically).
"""

from __future__ import annotations

import json
import logging
import math
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from analysis import figures
from analysis.markdown import to_markdown
from analysis.metrics import (
    cluster_scores,
    confusion_table,
    iterations_to_true_k,
    main_cluster_count,
)
from analysis.runs import FitOutcome, Run, load_run

log = logging.getLogger(__name__)

#: keys ``summary.json`` always carries (DESIGN.md "Run folder")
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

#: further summary keys shown in report.md's summary table (where present)
_SUMMARY_EXTRA_KEYS = (
    "loglik_gap",
    "likelihood_bcirl",
    "likelihood_maxent",
    "sec_per_iter_ratio",
    "exact_step_share",
)

#: share of the demonstrations a cluster needs to count as a main cluster
MAIN_CLUSTER_SHARE = 0.1


# --------------------------------------------------------------------------
# Files.


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file in the same folder."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def write_csv_atomic(path: str | os.PathLike, table: pd.DataFrame, index: bool) -> Path:
    """Write a DataFrame as CSV atomically."""
    return write_text_atomic(path, table.to_csv(index=index))


# --------------------------------------------------------------------------
# Tables and summary.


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


def cluster_table(outcome: FitOutcome) -> pd.DataFrame:
    """Cluster sizes, prior and (where styles are known) style composition."""
    model = outcome.model
    clusters = np.arange(model.n_clusters)
    sizes = np.bincount(model.labels, minlength=model.n_clusters)
    table = pd.DataFrame(
        {"size": sizes, "prior": model.cluster_weights},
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
    """Per-demonstration log-likelihood under BCIRL (MAP cluster) and MaxEnt."""
    table = cluster_assignments(outcome)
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
    """Reward weights by feature name: one column per cluster, then MaxEnt."""
    table = pd.DataFrame(
        outcome.model.reward_weights.T,
        index=pd.Index(outcome.feature_names, name="feature"),
        columns=[f"cluster {j}" for j in range(outcome.model.n_clusters)],
    )
    if outcome.method != "maxent":
        table["MaxEnt"] = outcome.baseline.reward_weights[0]
    return table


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
    grid_res = (config or {}).get("gridding_result") or {}
    for key in ("exact_step_share", "n_inexact_steps"):
        if key in grid_res:
            summary[key] = grid_res[key]
    return summary


# --------------------------------------------------------------------------
# The driving-grid figure (needs the gridded dataset again).


def _regrid(run: Run) -> tuple[Any | None, str]:
    """The run's gridded dataset re-gridded from its config, or why not.

    Returns:
        ``(gridded or None, note for report.md when None)``.
    """
    dataset_path = run.config.get("dataset")
    if not dataset_path:
        return None, "No road grid: the run names no dataset to re-grid."
    from analysis.runs import regrid

    try:
        return regrid(run), ""
    except (ImportError, ValueError, OSError) as exc:
        log.warning("cannot re-grid %s for the road figure: %s", dataset_path, exc)
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        return None, f"No road grid: cannot re-grid `{dataset_path}` ({reason})."


def road_figure(
    outcome: FitOutcome, gridded: Any, path: str | os.PathLike, seed: int = 0
) -> Path | None:
    """Demonstrations and each cluster's learned behaviour on the road grid.

    One demonstration per style (per cluster without styles), then for each
    cluster (and the MaxEnt baseline) a rollout of its soft-optimal policy in
    the traffic of the first demonstration seated in it (paper figure 2).

    Returns:
        The PNG path, or ``None`` when ``gridded`` has no driving grid or
        :mod:`bcirl.driving.grid` lacks ``rollout`` / ``cell_to_lane_x``.
    """
    grid = getattr(gridded, "grid", None)
    if grid is None:
        return None
    try:
        from bcirl.driving import grid as driving
    except ImportError:
        return None
    cell_to_lane_x = getattr(driving, "cell_to_lane_x", None)
    rollout = getattr(driving, "rollout", None)
    if cell_to_lane_x is None or rollout is None:
        return None
    if list(gridded.episode_ids) != list(outcome.episode_ids):
        log.warning("re-gridded episodes differ from the run's; no road figure")
        return None
    n_lanes, n_cells = int(grid.n_lanes), int(grid.n_cells)
    occupancy = getattr(gridded, "occupancy", None)

    def cells(states: np.ndarray) -> np.ndarray:
        lane, x = cell_to_lane_x(grid, np.asarray(states, dtype=np.int64))
        return np.stack([np.asarray(lane), np.asarray(x)], axis=1).astype(np.int64)

    def traffic(b: int) -> np.ndarray | None:
        if occupancy is None:
            return None
        return np.asarray(occupancy[b, : int(gridded.batch.horizon[b]) + 1])

    demos = gridded.demos
    labels = outcome.model.labels
    panels: list[tuple[str, np.ndarray, np.ndarray | None]] = []
    groups = sorted({s for s in outcome.styles if s is not None})
    if groups:
        for style in groups:
            b = outcome.styles.index(style)
            states = demos.states[b, : demos.lengths[b] + 1]
            panels.append(
                (
                    f"demonstration {outcome.episode_ids[b]} ({style})",
                    cells(states),
                    traffic(b),
                )
            )
    rng = np.random.default_rng(seed)
    for j in range(outcome.model.n_clusters):
        members = np.flatnonzero(labels == j)
        if members.size == 0:
            continue
        b = int(members[0])
        if not groups:
            states = demos.states[b, : demos.lengths[b] + 1]
            panels.append(
                (
                    f"demonstration {outcome.episode_ids[b]} (cluster {j})",
                    cells(states),
                    traffic(b),
                )
            )
        states = rollout(gridded, b, outcome.model.reward_weights[j], rng)
        panels.append(
            (
                f"learned behaviour of cluster {j} ({members.size} demos), "
                f"in the traffic of {outcome.episode_ids[b]}",
                cells(np.asarray(states)),
                traffic(b),
            )
        )
    if outcome.method != "maxent":
        states = rollout(gridded, 0, outcome.baseline.reward_weights[0], rng)
        panels.append(
            (
                f"single learned behaviour (MaxEnt IRL), in the traffic of "
                f"{outcome.episode_ids[0]}",
                cells(np.asarray(states)),
                traffic(0),
            )
        )
    return figures.plot_road_panels(panels, n_lanes, n_cells, path)


# --------------------------------------------------------------------------
# The report.


def write_report(
    run_dir: str | os.PathLike,
    extra_tables: Mapping[str, pd.DataFrame] | None = None,
    gridded: Any | None = None,
    extra_figures: Mapping[str, str | os.PathLike] | None = None,
) -> dict[str, Any]:
    """Write the report files of a run folder; return the summary.

    Args:
        run_dir: a run folder written by :func:`analysis.runs.save_run`.
        extra_tables: further tables by title (e.g. an alpha sweep), rendered
            into ``report.md`` and saved as ``tables/<slug>.csv``.
        gridded: the run's gridded dataset, if at hand (for the road figure);
            otherwise it is re-gridded from the run's config where possible.
        extra_figures: further PNG files by caption (e.g. an alpha-sweep plot
            from :func:`analysis.figures.plot_sweep`); copied into
            ``figures/`` unless they are there already, and shown in
            ``report.md``.

    Returns:
        The summary (also written to ``summary.json``).

    Raises:
        ValueError: not a run folder, another schema version, or an extra
            table that is not a DataFrame.
    """
    run = load_run(run_dir)
    extra = dict(extra_tables or {})
    for title, table in extra.items():
        if not isinstance(table, pd.DataFrame):
            raise ValueError(f"extra table {title!r} is not a pandas DataFrame")
    extra_figs = {str(k): Path(v) for k, v in (extra_figures or {}).items()}
    for caption, png in extra_figs.items():
        if not png.is_file():
            raise ValueError(f"extra figure {caption!r}: no file {png}")
    outcome = run.outcome
    out = run.path
    summary = summarize(outcome, run.config)
    tables: dict[str, tuple[str, pd.DataFrame, bool]] = {
        "clusters": (
            "Clusters: sizes and style composition",
            cluster_table(outcome),
            True,
        ),
    }
    if summary["purity"] is not None:
        scores = pd.DataFrame(
            [
                {
                    "purity": summary["purity"],
                    "ari": summary["ari"],
                    "nmi": summary["nmi"],
                    "main_clusters": summary["main_clusters"],
                    "n_styles": summary["n_styles"],
                }
            ]
        )
        tables["scores"] = ("Clusters against the true styles", scores, False)
    tables["reward_weights"] = (
        "Reward weights by feature",
        reward_table(outcome),
        True,
    )
    tables["timing"] = ("Seconds per iteration", timing_table(outcome), True)
    tables["demo_loglik"] = (
        "Per-demonstration log-likelihood [nats] under BCIRL (MAP cluster) and MaxEnt",
        demo_loglik_table(outcome),
        False,
    )
    for title, table in extra.items():
        tables[_slug(title)] = (
            title,
            table,
            not isinstance(table.index, pd.RangeIndex),
        )

    fig_dir = out / "figures"
    figs: dict[str, Path] = {}
    figs["loglik"] = figures.plot_loglik(
        outcome.model.history,
        outcome.baseline.history,
        fig_dir / "loglik.png",
        model_label=_method_label(outcome.method),
    )
    figs["n_clusters"] = figures.plot_n_clusters(
        outcome.model.history, outcome.n_demos, fig_dir / "n_clusters.png"
    )
    weights = outcome.model.reward_weights
    labels = [f"cluster {j}" for j in range(outcome.model.n_clusters)]
    if outcome.method != "maxent":
        weights = np.vstack([weights, outcome.baseline.reward_weights])
        labels.append("MaxEnt")
    figs["reward_weights"] = figures.plot_reward_weights(
        weights, outcome.feature_names, fig_dir / "reward_weights.png", labels
    )
    road_note = "No road grid: the run's data is not a gridded driving dataset."
    if gridded is None:
        gridded, why = _regrid(run)
        road_note = why or road_note
    if gridded is not None:
        road = road_figure(
            outcome,
            gridded,
            fig_dir / "road_grid.png",
            seed=int(run.config.get("seed", outcome.seed)),
        )
        if road is not None:
            figs["road_grid"] = road
    captions = {}
    for caption, png in extra_figs.items():
        target = fig_dir / png.name
        if png.resolve() != target.resolve():
            _copy_atomic(png, target)
        key = f"extra:{caption}"
        figs[key] = target
        captions[key] = caption
    summary["figures"] = sorted(f"figures/{p.name}" for p in figs.values())

    table_dir = out / "tables"
    for slug, (_, table, index) in tables.items():
        write_csv_atomic(table_dir / f"{slug}.csv", table, index)
    write_csv_atomic(out / "clusters.csv", cluster_assignments(outcome), False)
    write_text_atomic(
        out / "summary.json", json.dumps(summary, indent=2, allow_nan=False) + "\n"
    )
    write_text_atomic(
        out / "report.md", _markdown(run, summary, tables, figs, road_note, captions)
    )
    log.info("wrote the report of %s", out)
    return summary


def _copy_atomic(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{dst.name}.", dir=dst.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(src.read_bytes())
        os.replace(tmp, dst)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _method_label(method: str) -> str:
    return {
        "nonparametric": "Nonparametric BCIRL",
        "parametric": "Parametric BCIRL",
        "maxent": "MaxEnt IRL",
    }.get(method, method)


def _slug(title: str) -> str:
    slug = "".join(c.lower() if c.isalnum() else "_" for c in title).strip("_")
    while "__" in slug:
        slug = slug.replace("__", "_")
    return slug or "table"


def _markdown(
    run: Run,
    summary: dict[str, Any],
    tables: dict[str, tuple[str, pd.DataFrame, bool]],
    figs: dict[str, Path],
    road_note: str,
    extra_captions: Mapping[str, str] | None = None,
) -> str:
    outcome = run.outcome
    cfg = run.config
    lines = [
        f"# Run report: {_method_label(outcome.method)}",
        "",
        f"- run folder: `{run.path}`",
        f"- dataset: `{cfg.get('dataset')}`",
        f"- method: {outcome.method}; baseline: single-reward MaxEnt IRL",
        f"- feature set: {outcome.feature_set} ({len(outcome.feature_names)} features)",
        f"- demonstrations: {outcome.n_demos}; seed: {outcome.seed}",
    ]
    if "exact_step_share" in summary:
        lines.append(
            f"- gridding: {100 * summary['exact_step_share']:.1f}% of the steps map "
            f"exactly to an action ({summary.get('n_inexact_steps')} inexact steps)"
        )
    if summary["purity"] is None:
        lines.append("- no ground-truth styles: the report shows the clusters alone")
    else:
        lines.append(f"- true styles: {', '.join(summary['styles'])}")
    keys = [k for k in (*SUMMARY_KEYS, *_SUMMARY_EXTRA_KEYS) if k in summary]
    summary_rows = pd.DataFrame(
        {"value": [summary[k] for k in keys]},
        index=pd.Index(keys, name="key"),
    )
    lines += ["", "## Summary", "", to_markdown(summary_rows), ""]
    for title, table, index in tables.values():
        lines += [f"## {title}", "", to_markdown(table, index=index), ""]
    lines += ["## Figures", ""]
    captions = {
        "loglik": "Mean log-likelihood per demonstration against iteration",
        "n_clusters": "Number of clusters against iteration",
        "reward_weights": "Reward weights of each cluster",
        "road_grid": "Demonstrations and learned behaviours on the road grid",
        **(extra_captions or {}),
    }
    for key, p in figs.items():
        lines += [f"![{captions.get(key, key)}](figures/{p.name})", ""]
    if "road_grid" not in figs:
        lines += [road_note, ""]
    return "\n".join(lines)
