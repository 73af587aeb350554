"""The paper's "Simple Gridworld Task": many seeded trials, two settings.

Each trial draws 3 planted rewards on the 8 x 8 gridworld
(:mod:`bcirl.gridworld`), samples demonstrations from their MaxEnt policies
and fits every requested method. Two settings: the paper's (one
demonstration per reward) and ten per reward. Per method and setting the
report gives the iterations needed to find the correct number of clusters
(median and spread), the feature-expectation error against iteration (the
paper's Fig. 1), the number of clusters against iteration, purity and ARI
against the planted reward of each demonstration, and wall seconds.

Methods are registered in :data:`METHODS`: a function
``(problem, rng, config) -> Trace``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.metrics import cluster_scores, iterations_to_true_k
from bcirl.estimators import (
    DPMBIRL,
    IterationStats,
    NonparametricBCIRL,
    cluster_evidence,
    fit_reward,
)
from bcirl.gridworld import GridworldProblem, expert_feature_error, make_problem
from bcirl.softvi import evaluate_pairs

#: setting name -> demonstrations per planted reward
SETTINGS: dict[str, int] = {"paper": 1, "ten": 10}


@dataclass(frozen=True)
class GridworldConfig:
    """Resolved configuration of ``bcirl reproduce gridworld``.

    Attributes:
        out: results folder.
        seed: master seed; trial ``k`` of setting ``s`` uses ``[seed, s, k]``,
            ``s`` the setting's index in :data:`SETTINGS` (paper 0, ten 1).
        trials: trials per setting.
        settings: names from :data:`SETTINGS`.
        methods: names from :data:`METHODS`.
        n_rewards: planted rewards.
        horizon: decisions per demonstration.
        max_iter: iteration budget per fit.
        alpha: CRP concentration.
        learning_rate: BCIRL step on the per-step gradient.
        prior_scale: std of a fresh cluster's reward weights.
        n_steps: BCIRL gradient steps per cluster and iteration.
        map_prior: BCIRL uses the reward prior in its M-step.
        reseat: BCIRL's CRP prior when reseating (``paper`` or ``sequential``).
        n_fresh: BCIRL fresh clusters drawn from the prior per iteration.
        fresh_from: where BCIRL's fresh draws are centred (``prior``/``cluster``).
        split_merge: method ``bcirl`` proposes a split and a merge per
            iteration (``bcirl-paper`` never does: it is Algorithm 1).
        split_criterion: ``aic`` or ``bic`` penalty of those moves.
        precondition: BCIRL's diagonal natural-gradient step
            (:class:`bcirl.estimators.NonparametricBCIRL`).
        converged_moves: method ``bcirl`` checks each accepted split or merge
            with converged fits (``NonparametricBCIRL(converged_moves=True)``).
        dpm_iterations: DPM-BIRL sweeps; ``None``: ``max_iter``.
        dpm_proposal_scale: DPM-BIRL Langevin proposal scale per decision.
        dpm_mh_steps: DPM-BIRL MH steps per cluster and sweep.
        dpm_prior_scale: std of DPM-BIRL's Gaussian reward prior; ``None``:
            ``prior_scale`` (BCIRL's fresh-cluster prior).
    """

    out: str = "results/gridworld"
    seed: int = 0
    trials: int = 20
    settings: tuple[str, ...] = ("paper", "ten")
    methods: tuple[str, ...] = ("bcirl", "bcirl-paper")
    n_rewards: int = 3
    horizon: int = 200
    max_iter: int = 30
    alpha: float = 3.0
    learning_rate: float = 1.0
    prior_scale: float = 0.3
    n_steps: int = 3
    map_prior: bool = True
    reseat: str = "sequential"
    n_fresh: int = 4
    fresh_from: str = "prior"
    split_merge: bool = True
    split_criterion: str = "aic"
    precondition: bool = False
    converged_moves: bool = True
    dpm_iterations: int | None = None
    dpm_proposal_scale: float = 1.0
    dpm_mh_steps: int = 3
    dpm_prior_scale: float | None = None


@dataclass(frozen=True)
class Trace:
    """What one method did on one trial.

    Attributes:
        main_clusters: clusters holding >= 10% of the demos, per iteration.
        n_clusters: all clusters, per iteration.
        feature_error: ``||E_learned[phi] - E_expert[phi]||^2`` per iteration.
        seconds: wall seconds per iteration.
        labels: final cluster of each demonstration.
    """

    main_clusters: tuple[int, ...]
    n_clusters: tuple[int, ...]
    feature_error: tuple[float, ...]
    seconds: tuple[float, ...]
    labels: np.ndarray


def trace_of(
    problem: GridworldProblem, history: list[IterationStats], labels: np.ndarray
) -> Trace:
    """A fit's :class:`Trace` from its per-iteration history."""
    n = problem.demos.n_demos
    mains, counts, errors, secs = [], [], [], []
    for h in history:
        sizes = np.asarray(h.cluster_sizes)
        mains.append(int(np.sum(sizes >= 0.1 * n)))
        counts.append(h.n_clusters)
        errors.append(
            expert_feature_error(problem, h.reward_weights, np.asarray(h.assignments))
        )
        secs.append(h.seconds)
    return Trace(tuple(mains), tuple(counts), tuple(errors), tuple(secs), labels)


def run_bcirl(
    problem: GridworldProblem, rng: np.random.Generator, cfg: GridworldConfig
) -> Trace:
    """Nonparametric BCIRL on one trial."""
    est = NonparametricBCIRL(
        alpha=cfg.alpha,
        learning_rate=cfg.learning_rate,
        prior_scale=cfg.prior_scale,
        n_steps=cfg.n_steps,
        map_prior=cfg.map_prior,
        reseat=cfg.reseat,
        n_fresh=cfg.n_fresh,
        fresh_from=cfg.fresh_from,
        split_merge=cfg.split_merge,
        split_criterion=cfg.split_criterion,
        precondition=cfg.precondition,
        converged_moves=cfg.converged_moves and cfg.split_merge,
        max_iter=cfg.max_iter,
        min_iter=cfg.max_iter,
    ).fit(problem.batch, problem.demos, rng)
    return trace_of(problem, est.history_, est.labels_)


def run_dpm_birl(
    problem: GridworldProblem, rng: np.random.Generator, cfg: GridworldConfig
) -> Trace:
    """DPM-BIRL (Choi & Kim 2012) on one trial; one iteration is one sweep."""
    prior = cfg.prior_scale if cfg.dpm_prior_scale is None else cfg.dpm_prior_scale
    est = DPMBIRL(
        alpha=cfg.alpha,
        n_iter=cfg.max_iter if cfg.dpm_iterations is None else cfg.dpm_iterations,
        n_mh_steps=cfg.dpm_mh_steps,
        proposal_scale=cfg.dpm_proposal_scale,
        prior_scale=prior,
    ).fit(problem.batch, problem.demos, rng)
    return trace_of(problem, est.history_, est.labels_)


def run_bcirl_paper_reseat(
    problem: GridworldProblem, rng: np.random.Generator, cfg: GridworldConfig
) -> Trace:
    """Nonparametric BCIRL as Algorithm 1 has it: its literal CRP prior, no split-merge.

    With leave-one-out counts (``sequential``) a cluster that holds a single
    demonstration cannot persist, which is the right answer when every reward
    has one demonstration (the paper's setting); the literal prior
    (``reseat="paper"``) keeps it.
    """
    return run_bcirl(problem, rng, replace(cfg, reseat="paper", split_merge=False))


#: method name -> trial runner
METHODS: dict[
    str, Callable[[GridworldProblem, np.random.Generator, GridworldConfig], Trace]
] = {
    "bcirl": run_bcirl,
    "bcirl-paper": run_bcirl_paper_reseat,
    "dpm-birl": run_dpm_birl,
}


def run_trials(cfg: GridworldConfig) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Run every (setting, method, trial); return per-trial and per-iteration tables."""
    trial_rows, iter_rows = [], []
    for setting in cfg.settings:
        # the setting's place in SETTINGS, not in cfg.settings: a trial's
        # problem does not depend on which other settings run with it
        s_idx = list(SETTINGS).index(setting)
        for trial in range(cfg.trials):
            problem = make_problem(
                np.random.default_rng([cfg.seed, s_idx, trial]),
                n_rewards=cfg.n_rewards,
                n_per_reward=SETTINGS[setting],
                horizon=cfg.horizon,
            )
            oracle = cluster_scores(problem.true_labels, oracle_labels(problem))["ari"]
            margin = planted_margin(problem, cfg)
            for method in cfg.methods:
                m_idx = list(METHODS).index(method)
                rng = np.random.default_rng([cfg.seed, s_idx, trial, 1000 + m_idx])
                t0 = time.perf_counter()
                trace = METHODS[method](problem, rng, cfg)
                wall = time.perf_counter() - t0
                scores = cluster_scores(problem.true_labels, trace.labels)
                to_k = iterations_to_true_k(trace.main_clusters, cfg.n_rewards)
                converge_iter = to_k if to_k is not None else len(trace.seconds)
                trial_rows.append(
                    {
                        "setting": setting,
                        "method": method,
                        "trial": trial,
                        "n_demos": problem.demos.n_demos,
                        "iterations": len(trace.seconds),
                        "iterations_to_true_k": to_k,
                        "final_main_clusters": trace.main_clusters[-1],
                        "purity": scores["purity"],
                        "ari": scores["ari"],
                        "oracle_ari": oracle,
                        "planted_margin": margin,
                        "nmi": scores["nmi"],
                        "sec_per_iter": float(np.mean(trace.seconds)),
                        "sec_to_true_k": float(np.sum(trace.seconds[:converge_iter]))
                        if to_k is not None
                        else None,
                        "wall_seconds": wall,
                        "final_feature_error": trace.feature_error[-1],
                    }
                )
                for it, (mc, nc, fe, sec) in enumerate(
                    zip(
                        trace.main_clusters,
                        trace.n_clusters,
                        trace.feature_error,
                        trace.seconds,
                        strict=True,
                    ),
                    start=1,
                ):
                    iter_rows.append(
                        {
                            "setting": setting,
                            "method": method,
                            "trial": trial,
                            "iteration": it,
                            "main_clusters": mc,
                            "n_clusters": nc,
                            "feature_error": fe,
                            "seconds": sec,
                        }
                    )
    return pd.DataFrame(trial_rows), pd.DataFrame(iter_rows)


def oracle_labels(problem: GridworldProblem) -> np.ndarray:
    """Each demonstration's most likely planted reward: what knowing them gives.

    Two planted rewards that are nearly alike keep the ARI of these labels
    below 1. It is not a bound a method can be expected to reach: it uses the
    planted rewards, which a fit must estimate (see :func:`planted_margin`).
    """
    n, k = problem.demos.n_demos, problem.true_rewards.shape[0]
    loglik = evaluate_pairs(
        problem.batch, problem.true_rewards, demos=problem.demos, want_features=False
    ).loglik.reshape(n, k)
    return np.argmax(loglik, axis=1)


def planted_margin(problem: GridworldProblem, cfg: GridworldConfig) -> float:
    """How far the data prefer the planted partition to its best merge [nats].

    Each planted group's reward, and that of each union of two groups, is
    fitted to convergence (:func:`bcirl.estimators.fit_reward`, MAP when
    ``cfg.map_prior``). The margin is the split-merge score
    (:func:`bcirl.estimators.cluster_evidence`: log-likelihood, less the
    ``cfg.split_criterion`` penalty, plus the CRP prior) of the planted
    partition less that of the best partition with two groups merged.
    Negative: by the score that BCIRL's moves raise, the demonstrations are
    better explained by fewer clusters than were planted, so no fit that
    follows that score can be expected to find them. NaN with one reward.
    """
    labels = problem.true_labels
    groups = [np.flatnonzero(labels == k) for k in np.unique(labels)]
    if len(groups) < 2:
        return float("nan")
    prior = cfg.prior_scale if cfg.map_prior else None
    lengths = problem.demos.lengths
    n_feat = problem.batch.n_features

    def score(fit, members) -> float:
        return cluster_evidence(
            fit.loglik,
            members.size,
            float(lengths[members].sum()),
            n_feat,
            cfg.alpha,
            cfg.split_criterion,
        )

    fits = [fit_reward(problem.batch, problem.demos, g, prior) for g in groups]
    own = [score(f, g) for f, g in zip(fits, groups, strict=True)]
    best_merge = -np.inf
    for j in range(len(groups)):
        for k in range(j + 1, len(groups)):
            union = np.concatenate([groups[j], groups[k]])
            start = (
                groups[j].size * fits[j].theta + groups[k].size * fits[k].theta
            ) / union.size
            merged = fit_reward(problem.batch, problem.demos, union, prior, start)
            rest = sum(own) - own[j] - own[k]
            best_merge = max(best_merge, rest + score(merged, union))
    return float(sum(own) - best_merge)


def _median_or_none(values: pd.Series) -> float | None:
    """Median, or None when it is infinite (most trials never got there)."""
    med = float(values.median()) if len(values) else np.inf
    return med if np.isfinite(med) else None


def summarise(trials: pd.DataFrame) -> pd.DataFrame:
    """Median and spread of iterations to the true k, and scores, per setting/method."""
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
            }
        )
    return pd.DataFrame(rows)


def _markdown(df: pd.DataFrame) -> str:
    cols = list(df.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for _, row in df.iterrows():
        cells = []
        for c in cols:
            v = row[c]
            if isinstance(v, float):
                cells.append("" if np.isnan(v) else f"{v:.4g}")
            else:
                cells.append(str(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _figures(iters: pd.DataFrame, out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = []
    for value, ylabel, fname in (
        ("feature_error", "mean squared feature-expectation error", "feature_error"),
        ("main_clusters", "clusters holding >= 10% of demos", "n_clusters"),
    ):
        settings = list(dict.fromkeys(iters["setting"]))
        fig, axes = plt.subplots(
            1, len(settings), figsize=(5 * len(settings), 3.6), squeeze=False
        )
        for ax, setting in zip(axes[0], settings, strict=True):
            sub = iters[iters["setting"] == setting]
            for method, grp in sub.groupby("method", sort=False):
                mean = grp.groupby("iteration")[value].mean()
                ax.plot(mean.index, mean.to_numpy(), label=method)
            if value == "main_clusters":
                ax.axhline(3, color="grey", lw=0.8, ls="--", label="true")
            else:
                ax.set_yscale("log")
            ax.set_title(f"setting: {setting}")
            ax.set_xlabel("iteration")
            ax.set_ylabel(ylabel)
            ax.legend()
        fig.tight_layout()
        fig.savefig(out / f"{fname}.png", dpi=110)
        plt.close(fig)
        names.append(f"{fname}.png")
    return names


def write_results(
    cfg: GridworldConfig, trials: pd.DataFrame, iters: pd.DataFrame, out: Path
) -> dict:
    """Write report.md, CSV tables, summary.json and figures into ``out``."""
    (out / "figures").mkdir(parents=True, exist_ok=True)
    table = summarise(trials)
    trials.to_csv(out / "trials.csv", index=False)
    iters.to_csv(out / "iterations.csv", index=False)
    table.to_csv(out / "summary_table.csv", index=False)
    figs = _figures(iters, out / "figures")
    summary = {
        "experiment": "gridworld",
        "config": asdict(cfg),
        "results": {
            f"{r['setting']}/{r['method']}": {k: r[k] for k in table.columns}
            for r in table.to_dict("records")
        },
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=float))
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
        f"{cfg.prior_scale}, {cfg.n_steps} gradient step(s) per iteration, MAP prior "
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
        + ". `bcirl-paper`: Algorithm 1's literal CRP prior, no split-merge.",
        "",
        *(
            [
                f"DPM-BIRL (Choi & Kim 2012): alpha {cfg.alpha}, Gaussian reward prior "
                f"std {cfg.dpm_prior_scale or cfg.prior_scale}, "
                f"{cfg.dpm_mh_steps} Langevin MH step(s) per cluster and sweep, "
                f"proposal scale {cfg.dpm_proposal_scale}, "
                f"{cfg.dpm_iterations or cfg.max_iter} sweeps "
                "(one iteration = one sweep: Algorithm 8 reassignment + MH).",
                "",
            ]
            if "dpm-birl" in cfg.methods
            else []
        ),
        "## Summary",
        "",
        _markdown(table),
        "",
        "`iterations_to_true_k`: first iteration from which the number of clusters "
        "holding at least 10% of the demonstrations equals the number of planted "
        "rewards and stays so; `median_iterations_to_true_k` is over the trials "
        "that got there, `median_iterations_all_trials` counts the others as never "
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
        "## Figures",
        "",
    ]
    lines += [f"![{f}](figures/{f})" for f in figs]
    lines += ["", "## Trials", "", _markdown(trials), ""]
    (out / "report.md").write_text("\n".join(lines))
    return summary


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``bcirl reproduce gridworld``."""
    d = GridworldConfig()
    parser.add_argument("--out", default=d.out, help="results folder (must not exist)")
    parser.add_argument("--seed", type=int, default=d.seed)
    parser.add_argument("--trials", type=int, default=d.trials)
    parser.add_argument(
        "--settings",
        default=",".join(d.settings),
        help=f"comma list of {sorted(SETTINGS)}",
    )
    parser.add_argument(
        "--methods",
        default=",".join(d.methods),
        help=f"comma list of {sorted(METHODS)}",
    )
    parser.add_argument("--horizon", type=int, default=d.horizon)
    parser.add_argument("--max-iter", type=int, default=d.max_iter)
    parser.add_argument("--alpha", type=float, default=d.alpha)
    parser.add_argument("--lr", type=float, default=d.learning_rate)
    parser.add_argument("--prior-scale", type=float, default=d.prior_scale)
    parser.add_argument("--n-steps", type=int, default=d.n_steps)
    parser.add_argument(
        "--reseat",
        choices=("paper", "sequential"),
        default=d.reseat,
        help="CRP prior when reseating a demonstration",
    )
    parser.add_argument("--n-fresh", type=int, default=d.n_fresh)
    parser.add_argument(
        "--fresh-from", choices=("prior", "cluster"), default=d.fresh_from
    )
    parser.add_argument(
        "--no-split-merge",
        action="store_true",
        help="method bcirl without its split and merge moves",
    )
    parser.add_argument(
        "--split-criterion",
        choices=("aic", "bic"),
        default=d.split_criterion,
        help="penalty that a split or merge must beat",
    )
    parser.add_argument(
        "--precondition",
        action="store_true",
        help="BCIRL: diagonal natural-gradient steps (by feature occupancy)",
    )
    parser.add_argument(
        "--no-converged-moves",
        action="store_true",
        help="BCIRL: judge splits and merges on the proposals' few-step fits only",
    )
    parser.add_argument(
        "--no-map-prior",
        action="store_true",
        help="the paper's maximum-likelihood M-step",
    )
    parser.add_argument(
        "--dpm-iterations",
        type=int,
        default=d.dpm_iterations,
        help="DPM-BIRL sweeps (default: --max-iter)",
    )
    parser.add_argument(
        "--dpm-proposal-scale",
        type=float,
        default=d.dpm_proposal_scale,
        help="DPM-BIRL Langevin proposal scale per decision",
    )
    parser.add_argument(
        "--dpm-mh-steps",
        type=int,
        default=d.dpm_mh_steps,
        help="DPM-BIRL MH steps per cluster and sweep",
    )
    parser.add_argument(
        "--dpm-prior-scale",
        type=float,
        default=d.dpm_prior_scale,
        help="std of DPM-BIRL's reward prior (default: --prior-scale)",
    )


def config_from_args(args: argparse.Namespace) -> GridworldConfig:
    """Validate the options into a :class:`GridworldConfig` (ValueError if bad)."""
    settings = tuple(s for s in args.settings.split(",") if s)
    methods = tuple(m for m in args.methods.split(",") if m)
    for s in settings:
        if s not in SETTINGS:
            raise ValueError(f"unknown setting {s!r}; choose from {sorted(SETTINGS)}")
    for m in methods:
        if m not in METHODS:
            raise ValueError(f"unknown method {m!r}; choose from {sorted(METHODS)}")
    if not settings or not methods:
        raise ValueError("at least one setting and one method are needed")
    for name in ("trials", "horizon", "max_iter", "n_steps", "n_fresh"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 1")
    if args.alpha <= 0 or args.lr <= 0 or args.prior_scale <= 0:
        raise ValueError("--alpha, --lr and --prior-scale must be > 0")
    if args.dpm_iterations is not None and args.dpm_iterations < 1:
        raise ValueError("--dpm-iterations must be >= 1")
    if args.dpm_mh_steps < 0 or args.dpm_proposal_scale <= 0:
        raise ValueError("--dpm-mh-steps must be >= 0, --dpm-proposal-scale > 0")
    if args.dpm_prior_scale is not None and args.dpm_prior_scale <= 0:
        raise ValueError("--dpm-prior-scale must be > 0")
    return GridworldConfig(
        out=args.out,
        seed=args.seed,
        trials=args.trials,
        settings=settings,
        methods=methods,
        horizon=args.horizon,
        max_iter=args.max_iter,
        alpha=args.alpha,
        learning_rate=args.lr,
        prior_scale=args.prior_scale,
        n_steps=args.n_steps,
        map_prior=not args.no_map_prior,
        reseat=args.reseat,
        n_fresh=args.n_fresh,
        fresh_from=args.fresh_from,
        split_merge=not args.no_split_merge,
        split_criterion=args.split_criterion,
        precondition=args.precondition,
        converged_moves=not args.no_converged_moves,
        dpm_iterations=args.dpm_iterations,
        dpm_proposal_scale=args.dpm_proposal_scale,
        dpm_mh_steps=args.dpm_mh_steps,
        dpm_prior_scale=args.dpm_prior_scale,
    )


def run(args: argparse.Namespace) -> int:
    """``bcirl reproduce gridworld``: run, then move the finished folder into place."""
    cfg = config_from_args(args)
    out = Path(cfg.out)
    if out.exists() and any(out.iterdir()):
        raise ValueError(f"output folder {out} already exists and is not empty")
    out.parent.mkdir(parents=True, exist_ok=True)
    trials, iters = run_trials(cfg)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        (tmp / "config.json").write_text(json.dumps(asdict(cfg), indent=2))
        summary = write_results(cfg, trials, iters, tmp)
        if out.exists():
            out.rmdir()
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    for key, res in summary["results"].items():
        print(
            f"{key}: median iterations to true k "
            f"{res['median_iterations_to_true_k']}, found in "
            f"{res['found_true_k']:.0%} of trials, mean ARI {res['mean_ari']:.3f}, "
            f"{res['mean_sec_per_iter'] * 1e3:.1f} ms/iteration"
        )
    print(f"report: {out / 'report.md'}")
    return 0
