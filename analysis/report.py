"""The report writer: a run folder's report files, from the run folder alone.

:func:`write_report` reads a run folder (:func:`analysis.run_folder.load_run`)
and writes into it (docs/ARCHITECTURE.md, "Report"):

* ``report.md``: the tables of :mod:`analysis.tables` rendered as Markdown
  (:mod:`analysis.markdown`), and the figures; clusters are named by their
  majority style (:func:`analysis.tables.cluster_names`);
* ``report.html``: ``report.md`` as one self-contained HTML page, its
  figures embedded (:func:`analysis.markdown.to_html`);
* ``clusters.csv``: one row per demonstration: ``episode_id``, ``style``
  (empty where unknown), ``cluster`` (MAP), ``posterior`` (of that cluster);
* ``summary.json``: :func:`analysis.tables.summarize`;
* the statistics baseline (:mod:`analysis.baseline`), where the run has one:
  its scores beside the model's and a sentence comparing their ARIs;
* ``tables/*.csv``: every table of the report;
* ``figures/*.png`` (:mod:`analysis.figures`): log-likelihood and clusters
  against iteration, reward weights, the true styles against the clusters
  (a heatmap, where styles are known), and for runs of a driving dataset:
  demonstrations and learned behaviours on the road grid, as in the paper's
  figure 2; each demonstration's ego in road coordinates (``x`` against
  ``y``, speed against ``x``) and the distributions of the statistics
  baseline's per-demonstration speed, time headway, lane changes per km and
  acceleration (:data:`DISTRIBUTIONS`), each coloured by cluster and by
  style. All are drawn from what the fit saved: the report never reads the
  dataset.

The report is derived data: writing it again replaces the previous report
files. They are written as one step (:func:`bcirl.driving.atomic.atomic_files`):
all into a hidden staging folder of the run, then each moved into place, so
that a report that fails half-way (a full disk, Ctrl-C) leaves the run folder
as it was. Nothing is written through a symbolic link (a linked ``figures/``
would lead out of the run): such a link is refused before any file moves.
"""

from __future__ import annotations

import json
import logging
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from analysis import figures
from analysis.config import method_label
from analysis.markdown import to_html, to_markdown
from analysis.outcome import FitOutcome
from analysis.run_folder import Run, load_run
from analysis.tables import (
    BASELINE_LABEL,
    SUMMARY_EXTRA_KEYS,
    SUMMARY_KEYS,
    baseline_comparison,
    cluster_assignments,
    cluster_names,
    cluster_table,
    demo_loglik_table,
    measured_on,
    reward_table,
    score_table,
    style_confusion,
    summarize,
    timing_table,
)
from bcirl.driving.atomic import atomic_files, refuse_symlink, write_atomic

log = logging.getLogger(__name__)

_NO_GRID = "No road grid: the run's data is not a gridded driving dataset."
_NO_ROAD_DATA = "No road grid: the run folder holds no road-figure data (fit.npz)."

#: the statistics baseline's per-demonstration statistics the report draws
#: by group (:mod:`analysis.baseline`), each with its axis label
DISTRIBUTIONS: dict[str, str] = {
    "speed_p50": "median speed [m/s]",
    "thw_p50": "median time headway [s]",
    "lane_changes_per_km": "lane changes per km [1/km]",
    "accel_rms": "RMS acceleration [m/s²]",
}

#: the caption of each of the report's own figures, by key
CAPTIONS: dict[str, str] = {
    "loglik": "Mean log-likelihood per demonstration against iteration",
    "n_clusters": "Number of clusters against iteration",
    "reward_weights": "Reward weights of each cluster",
    "confusion": "Demonstrations by true style and cluster",
    "road_grid": "Demonstrations and learned behaviours on the road grid",
    "trajectories": "Each demonstration's ego in road coordinates, by cluster "
    "and by style",
    "distributions": "Per-demonstration driving statistics by cluster and by style",
}

#: how a demonstration without a style is grouped in the figures
UNKNOWN_STYLE = "unknown"


def write_report(
    run_dir: str | os.PathLike,
    extra_tables: Mapping[str, pd.DataFrame] | None = None,
    extra_figures: Mapping[str, str | os.PathLike] | None = None,
) -> dict[str, Any]:
    """Write the report files of a run folder; return the summary.

    Args:
        run_dir: a run folder written by :func:`analysis.run_folder.save_run`.
        extra_tables: further tables by title (e.g. an alpha sweep), rendered
            into ``report.md`` and saved as ``tables/<slug>.csv``.
        extra_figures: further PNG files by caption (e.g. an alpha-sweep plot
            from :func:`analysis.figures.plot_sweep`); copied into
            ``figures/`` unless they are there already, and shown in
            ``report.md``.

    Returns:
        The summary (also written to ``summary.json``).

    Raises:
        ValueError: not a run folder, another schema version, an extra table
            that is not a DataFrame or an extra figure that is not a file; the
            run folder, or a report file or folder in it, is a symbolic link.
        OSError: a file could not be written (the run folder is left as it
            was).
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
    refuse_symlink(out)
    summary = summarize(outcome, run.config)
    tables = _tables(run, summary, extra)
    with atomic_files(out) as staging:
        figs, captions = _figures(run, staging / "figures", extra_figs)
        summary["figures"] = sorted(f"figures/{p.name}" for p in figs.values())
        table_dir = staging / "tables"
        table_dir.mkdir()
        for slug, (_, table, index) in tables.items():
            write_atomic(table_dir / f"{slug}.csv", table.to_csv(index=index))
        write_atomic(
            staging / "clusters.csv", cluster_assignments(outcome).to_csv(index=False)
        )
        write_atomic(
            staging / "summary.json",
            json.dumps(summary, indent=2, allow_nan=False) + "\n",
        )
        text = _markdown(run, summary, tables, figs, captions)
        write_atomic(staging / "report.md", text)
        title = f"Run report: {method_label(outcome.method)}"
        write_atomic(staging / "report.html", to_html(text, staging, title))
    log.info("wrote the report of %s", out)
    return summary


def _figures(
    run: Run, fig_dir: Path, extra_figs: dict[str, Path]
) -> tuple[dict[str, Path], dict[str, str]]:
    """Draw the report's figures into ``fig_dir``; ``(figures by key, captions)``."""
    outcome = run.outcome
    figs: dict[str, Path] = {}
    figs["loglik"] = figures.plot_loglik(
        outcome.model.history,
        outcome.baseline.history,
        fig_dir / "loglik.png",
        model_label=method_label(outcome.method),
    )
    figs["n_clusters"] = figures.plot_n_clusters(
        outcome.model.history, outcome.n_demos, fig_dir / "n_clusters.png"
    )
    weights = outcome.model.reward_weights
    names = cluster_names(outcome)
    labels = list(names)
    if outcome.method != "maxent":
        weights = np.vstack([weights, outcome.baseline.reward_weights])
        labels.append("MaxEnt")
    figs["reward_weights"] = figures.plot_reward_weights(
        weights, outcome.feature_names, fig_dir / "reward_weights.png", labels
    )
    confusion = style_confusion(outcome)
    if confusion is not None:
        figs["confusion"] = figures.plot_confusion(
            confusion, fig_dir / "confusion.png", "True styles against clusters"
        )
    if run.road is not None:
        figs["road_grid"] = figures.plot_road_figure(
            run.road, fig_dir / "road_grid.png"
        )
    groupings = _groupings(outcome, names)
    if run.tracks is not None:
        figs["trajectories"] = figures.plot_trajectories(
            run.tracks, groupings, fig_dir / "trajectories.png"
        )
    gmm = outcome.gmm_baseline
    if gmm is not None and set(DISTRIBUTIONS) <= set(gmm.statistic_names):
        stats = pd.DataFrame(gmm.statistics, columns=list(gmm.statistic_names))
        figs["distributions"] = figures.plot_distributions(
            stats, groupings, DISTRIBUTIONS, fig_dir / "distributions.png"
        )
    captions = {}
    for caption, png in extra_figs.items():
        target = fig_dir / png.name
        write_atomic(target, png.read_bytes())  # a copy of one there already too
        key = f"extra:{caption}"
        figs[key] = target
        captions[key] = caption
    return figs, captions


def _groupings(outcome: FitOutcome, names: list[str]) -> dict[str, list[str]]:
    """The figures' groupings: by cluster (named), and by style where known."""
    groupings = {"by cluster": [names[j] for j in outcome.model.labels]}
    if any(s is not None for s in outcome.styles):
        groupings["by style"] = [s or UNKNOWN_STYLE for s in outcome.styles]
    return groupings


def _tables(
    run: Run, summary: dict[str, Any], extra: dict[str, pd.DataFrame]
) -> dict[str, tuple[str, pd.DataFrame, bool]]:
    """The report's tables by slug: ``(title, table, write the index)``."""
    outcome = run.outcome
    tables: dict[str, tuple[str, pd.DataFrame, bool]] = {
        "clusters": (
            "Clusters: sizes and style composition",
            cluster_table(outcome),
            True,
        ),
    }
    if summary["purity"] is not None:
        scores = score_table(outcome, summary)
        tables["scores"] = (
            "Clusters against the true styles (in-sample: the fitted demonstrations)",
            scores,
            False,
        )
    tables["reward_weights"] = (
        "Reward weights by feature",
        reward_table(outcome),
        True,
    )
    timing = "Seconds per iteration (wall clock"
    if outcome.heldout is not None:
        # the pipeline starts the folds first (analysis.pipeline.fit_dataset)
        timing += "; with more than one worker the held-out refits ran beside"
    timing += ")"
    tables["timing"] = (timing, timing_table(outcome), True)
    tables["demo_loglik"] = (
        "Per-demonstration log-likelihood [nats] under BCIRL (MAP cluster) and "
        "MaxEnt, in-sample",
        demo_loglik_table(outcome),
        False,
    )
    for title, table in extra.items():
        tables[_slug(title)] = (
            title,
            table,
            not isinstance(table.index, pd.RangeIndex),
        )
    return tables


def _slug(title: str) -> str:
    slug = "".join(c.lower() if c.isalnum() else "_" for c in title).strip("_")
    while "__" in slug:
        slug = slug.replace("__", "_")
    return slug or "table"


def _dataset_line(dataset: str | None) -> str:
    """How ``report.md`` names the run's dataset (recorded relative to the run)."""
    if dataset is None or Path(dataset).is_absolute():
        return f"`{dataset}`"
    return f"`{dataset}` (relative to the run folder)"


def _road_note(run: Run) -> str:
    """Why ``report.md`` has no road figure."""
    grid = (run.config.get("gridding_result") or {}).get("grid")
    return _NO_GRID if grid is None else _NO_ROAD_DATA


def _baseline_lines(method: str, summary: dict[str, Any]) -> list[str]:
    """What ``report.md`` says of the statistics baseline (none: nothing)."""
    if "baseline_n_clusters" not in summary:
        return []
    line = (
        f"The {BASELINE_LABEL}, a Gaussian mixture on per-demonstration "
        "driving statistics (speed and time-headway percentiles, lane changes "
        f"per km, RMS acceleration), chose {summary['baseline_n_clusters']} "
        "cluster(s) by BIC."
    )
    comparison = baseline_comparison(summary)
    if comparison is not None:
        line += (
            f" {method_label(method)}'s ARI ({summary['ari']:.3f}) is "
            f"{comparison} the baseline's ({summary['baseline_ari']:.3f})."
        )
    return [line, ""]


def _evidence_lines(
    method: str, summary: dict[str, Any], folds_asked: Any = None
) -> list[str]:
    """What ``report.md`` says of the likelihoods: in-sample, and held out.

    ``folds_asked``: the run's ``heldout_folds`` (``None``: not recorded), to
    say why there is no held-out evidence.
    """
    name = method_label(method)
    lines = [
        f"In-sample (each demonstration under its MAP cluster, fitted on it): "
        f"{name} {summary['mean_loglik_bcirl']:.3f}, MaxEnt IRL "
        f"{summary['mean_loglik_maxent']:.3f} nats per demonstration.",
    ]
    if "heldout_gain" not in summary:
        why = ""
        if folds_asked == 0:
            why = " (`--heldout-folds 0`)"
        elif isinstance(folds_asked, int) and summary.get("n_demos", 0) < folds_asked:
            why = (
                f" ({folds_asked} folds were asked for, and there are "
                f"{summary['n_demos']} demonstrations)"
            )
        lines += [f"No held-out evidence was computed for this run{why}.", ""]
        return lines
    gain, std = summary["heldout_gain"], summary["heldout_gain_std"]
    lines.append(
        f"Held out ({summary['heldout_folds']}-fold; both refitted without labels "
        f"on the other folds; mixture log-likelihood with the cluster weights): "
        f"{name} {summary['heldout_loglik_bcirl']:.3f}, MaxEnt IRL "
        f"{summary['heldout_loglik_maxent']:.3f} nats per demonstration; gain "
        f"{gain:.3f} +- {std:.3f} nats over the folds, a likelihood ratio of "
        f"{math.exp(gain):.3g} per demonstration ({math.exp(-gain):.3g} the "
        f"other way)."
    )
    if gain - std <= 0:
        lines.append(
            "On held-out demonstrations one reward explains the data as well as "
            "the clusters do."
        )
    return [*lines, ""]


def _markdown(
    run: Run,
    summary: dict[str, Any],
    tables: dict[str, tuple[str, pd.DataFrame, bool]],
    figs: dict[str, Path],
    extra_captions: Mapping[str, str] | None = None,
) -> str:
    outcome = run.outcome
    cfg = run.config
    lines = [
        f"# Run report: {method_label(outcome.method)}",
        "",
        f"- run folder: `{run.path}`",
        f"- dataset: {_dataset_line(cfg.get('dataset'))}",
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
    keys = [k for k in (*SUMMARY_KEYS, *SUMMARY_EXTRA_KEYS) if k in summary]
    summary_rows = pd.DataFrame(
        {
            "value": [summary[k] for k in keys],
            "measured on": [measured_on(k) for k in keys],
        },
        index=pd.Index(keys, name="key"),
    )
    lines += ["", "## Summary", "", to_markdown(summary_rows), ""]
    lines += _baseline_lines(outcome.method, summary)
    asked = (cfg.get("fit_config") or {}).get("heldout_folds")
    lines += _evidence_lines(outcome.method, summary, asked)
    for title, table, index in tables.values():
        lines += [f"## {title}", "", to_markdown(table, index=index), ""]
    lines += ["## Figures", ""]
    captions = {**CAPTIONS, **(extra_captions or {})}
    for key, p in figs.items():
        lines += [f"![{captions.get(key, key)}](figures/{p.name})", ""]
    if "road_grid" not in figs:
        lines += [_road_note(run), ""]
    return "\n".join(lines)
