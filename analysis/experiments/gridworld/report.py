"""The gridworld experiment's report: summary table, JSON, CSV tables and report.md.

:func:`summarise` reduces the per-trial table to one row per (setting,
method); :func:`write_results` writes, into a results folder,
``trials.csv``, ``iterations.csv``, ``summary_table.csv``, ``figures/``,
``summary.json``, ``report.md`` (Markdown tables via
:func:`analysis.markdown.to_markdown`) and ``report.html`` (the same,
figures embedded: :func:`analysis.markdown.to_html`). Every file is written
atomically.
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.config import PRIOR_SCALE_EVIDENCE, prior_scale_text
from analysis.experiments.gridworld.config import SETTINGS, GridworldConfig
from analysis.experiments.gridworld.figures import plot_iterations
from analysis.experiments.gridworld.methods import DAHL_RUN
from analysis.markdown import to_html, to_markdown
from bcirl.driving.atomic import write_atomic


def _median_or_none(values: pd.Series) -> float | None:
    """Median, or None when it is infinite (most trials never got there)."""
    med = float(values.median()) if len(values) else np.inf
    return med if np.isfinite(med) else None


def summarise(trials: pd.DataFrame) -> pd.DataFrame:
    """Median and spread of iterations to the true k, and scores, per setting/method.

    Args:
        trials: the per-trial table.

    Returns:
        One row per (setting, method), in order of first appearance.
    """
    rows = []
    for (setting, method), grp in trials.groupby(["setting", "method"], sort=False):
        its = grp["iterations_to_true_k"].dropna().astype(float)
        rows.append(
            {
                "setting": setting,
                "method": method,
                "trials": len(grp),
                "found_true_k": float(grp["iterations_to_true_k"].notna().mean()),
                "median_iterations_to_true_k": float(its.median())
                if len(its)
                else None,
                "median_iterations_all_trials": _median_or_none(
                    grp["iterations_to_true_k"].astype(float).fillna(np.inf)
                ),
                "q25_iterations": float(its.quantile(0.25)) if len(its) else None,
                "q75_iterations": float(its.quantile(0.75)) if len(its) else None,
                "mean_p_true_k": float(grp["p_true_k"].mean())
                if "p_true_k" in grp
                else None,
                "mean_ari": float(grp["ari"].mean()),
                "median_ari": float(grp["ari"].median()),
                "mean_oracle_ari": float(grp["oracle_ari"].mean()),
                "planted_supported": float((grp["planted_margin"] > 0).mean()),
                "mean_ari_supported": float(
                    grp.loc[grp["planted_margin"] > 0, "ari"].mean()
                )
                if (grp["planted_margin"] > 0).any()
                else None,
                "mean_purity": float(grp["purity"].mean()),
                "mean_sec_per_iter": float(grp["sec_per_iter"].mean()),
                "median_sec_to_true_k": float(grp["sec_to_true_k"].dropna().median())
                if grp["sec_to_true_k"].notna().any()
                else None,
                "median_passes_to_true_k": float(
                    grp["passes_to_true_k"].dropna().median()
                )
                if "passes_to_true_k" in grp and grp["passes_to_true_k"].notna().any()
                else None,
            }
        )
    return pd.DataFrame(rows)


def head_to_head(
    trials: pd.DataFrame, method: str = "dpm-birl", other: str = "bcirl"
) -> pd.DataFrame:
    """Where ``method`` wins against ``other``, trial by trial, per setting.

    Both ran on the same problems; a trial counts for a row's figure only if
    it has both methods' rows (and, for the time figures, both found K).

    Args:
        trials: the per-trial table.
        method, other: the two methods compared.

    Returns:
        One row per setting where both ran: ``trials``; ``higher_ari``,
        ``equal_ari``, ``lower_ari`` (``method``'s ARI against ``other``'s,
        equal within 1e-9); ``only_found_k`` (``method`` found K and
        ``other`` did not) and ``only_other_found_k``; ``both_found_k``
        and, over those, ``fewer_seconds`` and ``fewer_passes`` to K.
        Empty (with these columns) when the two never ran together.
    """
    columns = [
        "setting",
        "method",
        "against",
        "trials",
        "higher_ari",
        "equal_ari",
        "lower_ari",
        "only_found_k",
        "only_other_found_k",
        "both_found_k",
        "fewer_seconds",
        "fewer_passes",
    ]
    rows = []
    for setting, grp in trials.groupby("setting", sort=False):
        a = grp[grp["method"] == method].set_index("trial")
        b = grp[grp["method"] == other].set_index("trial")
        common = a.index.intersection(b.index)
        if common.empty:
            continue
        a, b = a.loc[common], b.loc[common]
        diff = a["ari"] - b["ari"]
        found_a = a["iterations_to_true_k"].notna()
        found_b = b["iterations_to_true_k"].notna()
        both = found_a & found_b
        rows.append(
            {
                "setting": setting,
                "method": method,
                "against": other,
                "trials": int(common.size),
                "higher_ari": int((diff > 1e-9).sum()),
                "equal_ari": int((diff.abs() <= 1e-9).sum()),
                "lower_ari": int((diff < -1e-9).sum()),
                "only_found_k": int((found_a & ~found_b).sum()),
                "only_other_found_k": int((found_b & ~found_a).sum()),
                "both_found_k": int(both.sum()),
                "fewer_seconds": int(
                    (a.loc[both, "sec_to_true_k"] < b.loc[both, "sec_to_true_k"]).sum()
                ),
                "fewer_passes": int(
                    (
                        a.loc[both, "passes_to_true_k"]
                        < b.loc[both, "passes_to_true_k"]
                    ).sum()
                ),
            }
        )
    return pd.DataFrame(rows, columns=columns)


def write_results(
    cfg: GridworldConfig, trials: pd.DataFrame, iters: pd.DataFrame, out: Path
) -> dict:
    """Write report.md, CSV tables, summary.json and figures into ``out``.

    Args:
        cfg: the experiment's configuration.
        trials: the per-trial table of
            :func:`analysis.experiments.gridworld.trials.run_trials`.
        iters: its per-iteration table.
        out: an existing folder.

    Returns:
        The content of ``summary.json``.
    """
    (out / "figures").mkdir(parents=True, exist_ok=True)
    table = summarise(trials)
    for name, frame in (
        ("trials", trials),
        ("iterations", iters),
        ("summary_table", table),
    ):
        write_atomic(out / f"{name}.csv", lambda p, f=frame: f.to_csv(p, index=False))
    figs = plot_iterations(iters, out / "figures", cfg.n_rewards)
    versus = head_to_head(trials)
    summary = {
        "experiment": "gridworld",
        "config": asdict(cfg),
        "results": {
            f"{r['setting']}/{r['method']}": {k: r[k] for k in table.columns}
            for r in table.to_dict("records")
        },
        "head_to_head": {
            f"{r['setting']}/{r['method']}-vs-{r['against']}": {
                k: r[k] for k in versus.columns[3:]
            }
            for r in versus.to_dict("records")
        },
    }
    write_atomic(out / "summary.json", json.dumps(summary, indent=2, default=float))
    text = report_markdown(cfg, table, trials, figs, versus)
    write_atomic(out / "report.md", text)
    write_atomic(out / "report.html", to_html(text, out, "Gridworld experiment"))
    return summary


def _prior_scale_text(cfg: GridworldConfig, trials: pd.DataFrame) -> str:
    """The setup's prior scale: fixed, or chosen per trial with its range."""
    if cfg.prior_scale != PRIOR_SCALE_EVIDENCE or "prior_scale" not in trials:
        return prior_scale_text(cfg.prior_scale)
    chosen = trials["prior_scale"].to_numpy(dtype=float)
    return (
        "chosen by evidence on each trial's demonstrations (median "
        f"{np.median(chosen):.3g}, {chosen.min():.3g} to {chosen.max():.3g}; "
        "every method of a trial uses it)"
    )


def report_markdown(
    cfg: GridworldConfig,
    table: pd.DataFrame,
    trials: pd.DataFrame,
    figs: list[str],
    versus: pd.DataFrame | None = None,
) -> str:
    """The text of ``report.md``.

    Args:
        cfg: the experiment's configuration.
        table: :func:`summarise` of ``trials``.
        trials: the per-trial table.
        figs: file names in ``figures/``.
        versus: :func:`head_to_head` of ``trials`` (a section when it has rows).

    Returns:
        Markdown: setup, summary table, figures, per-trial table.
    """
    lines = [
        "# Gridworld: Nonparametric BCIRL on the paper's Simple Gridworld Task",
        "",
        f"8 x 8 grid, N/S/E/W failing w.p. 0.2, 2 x 2 macro-cell features, "
        f"{cfg.n_rewards} planted rewards, horizon {cfg.horizon}, {cfg.trials} trials "
        f"per setting, seed {cfg.seed}. Settings: "
        + ", ".join(f"`{s}` = {SETTINGS[s]} demo(s) per reward" for s in cfg.settings)
        + ".",
        "",
        f"BCIRL: alpha {cfg.alpha}, learning rate {cfg.learning_rate}, prior scale "
        f"{_prior_scale_text(cfg, trials)}, {cfg.n_steps} gradient step(s) per "
        "iteration, MAP prior "
        f"{'on' if cfg.map_prior else 'off'}, {cfg.max_iter} iterations, "
        f"{cfg.n_fresh} fresh draw(s) per iteration. `bcirl`: {cfg.reseat} "
        "reseating"
        + (
            f", with a split and a merge proposal per iteration ({cfg.split_criterion} "
            "+ CRP criterion"
            + (
                "; accepted moves checked at converged fits"
                if cfg.converged_moves
                else ""
            )
            + ")"
            if cfg.split_merge
            else ""
        )
        + ". `bcirl-paper`: Algorithm 1's literal CRP prior, no split-merge, no "
        "search, the other settings as `bcirl`. `algorithm-1`: the paper's "
        "Algorithm 1 literally (one fresh draw, one gradient step, the "
        "maximum-likelihood M-step, the literal CRP prior, no moves); its "
        "rewards are fitted to convergence after the last iteration.",
        "",
        *(
            [
                f"DPM-BIRL (Choi & Kim 2012): alpha {cfg.alpha}, Gaussian reward prior "
                "std "
                + (
                    f"{cfg.dpm_prior_scale:g}"
                    if cfg.dpm_prior_scale is not None
                    else "BCIRL's"
                )
                + ", "
                f"{cfg.dpm_mh_steps} Langevin MH step(s) per cluster and sweep, "
                f"proposal scale {cfg.dpm_proposal_scale}, "
                f"{cfg.dpm_iterations or cfg.max_iter} sweeps "
                "(one iteration = one sweep: Algorithm 8 reassignment"
                + (
                    ", one Jain-Neal split-merge proposal"
                    if cfg.dpm_split_merge
                    else ""
                )
                + " + MH).",
                "",
            ]
            if "dpm-birl" in cfg.methods
            else []
        ),
        "## Summary",
        "",
        to_markdown(table, index=False),
        "",
        "`mean_ari`, `median_ari`: the clusters of the demonstrations each "
        "method was fitted to (in-sample) against the planted rewards. "
        "`iterations_to_true_k`: for BCIRL, the first iteration from which the "
        "number of clusters holding at least 10% of the demonstrations equals the "
        "number of planted rewards and stays so. DPM-BIRL's sampled state is a "
        "draw, not an estimate: its estimate after sweep s is the Dahl "
        "least-squares partition of sweeps s//2+1..s, and it has found K at the "
        f"first sweep from which that estimate has K for {DAHL_RUN} sweeps "
        "running. `p_true_k`: the share of the second half of the iterations in "
        "which the current state has K main clusters (for DPM-BIRL, the "
        "posterior P(K) after burn-in). `passes_to_true_k`: the soft value "
        "iteration passes (one per demonstration and cluster) until then, a "
        "cost that does not depend on the machine. `median_iterations_to_true_k` "
        "is over the trials that got there, `median_iterations_all_trials` counts "
        "the others as never "
        "(empty when most never did). The paper reports 7 (BCIRL) against 13 "
        "(DPM-BIRL). `mean_oracle_ari`: the ARI of labelling each demonstration "
        "by its most likely planted reward, which needs the planted rewards. "
        "`planted_margin` (per trial): how many nats the planted partition beats "
        "its best merge of two groups by, with every group's reward fitted to "
        f"convergence, on the score the split-merge moves raise "
        f"({cfg.split_criterion} penalty + CRP prior, alpha {cfg.alpha}); "
        "`planted_supported`: the share of trials where it is positive, and "
        "`mean_ari_supported` the mean ARI over them. Where it is negative the "
        "data themselves favour fewer clusters than were planted (two planted "
        "rewards nearly alike), and no fit that follows that score can be "
        "expected to separate them.",
        "",
        *(
            [
                "## Where DPM-BIRL wins",
                "",
                to_markdown(versus, index=False),
                "",
                "Trial by trial on the same problems: in how many DPM-BIRL's ARI is "
                "higher, equal or lower than BCIRL's; in how many only one of them "
                "found K; and, where both did, in how many DPM-BIRL got there in "
                "fewer seconds and in fewer soft-VI passes.",
                "",
            ]
            if versus is not None and len(versus)
            else []
        ),
        "## Figures",
        "",
    ]
    lines += [f"![{f}](figures/{f})" for f in figs]
    lines += ["", "## Trials", "", to_markdown(trials, index=False), ""]
    return "\n".join(lines)
