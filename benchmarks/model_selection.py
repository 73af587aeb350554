"""Which partition score picks the true styles: Laplace evidence, AIC / BIC or left-out.

Issue 12 asks that the Laplace-approximated marginal likelihood plus the CRP
prior (:func:`bcirl.estimators.evidence.laplace_evidence`, the score of the
final partition search) be compared with the AIC + CRP score that the
split-merge moves use during the EM
(:func:`bcirl.estimators.evidence.cluster_evidence`, also with its BIC
penalty). This script does it with an oracle: on each problem it fits the
MAP reward (:func:`bcirl.estimators.mstep.fit_reward` to the search's
tolerance, prior ``N(0, sigma^2 I)``) of every group of a set of candidate
partitions built around the true one, and asks each score which candidate is
best:

* ``true``: the true styles (the planted rewards);
* ``merge A+B``: two true clusters merged, for every pair;
* ``one``: every demonstration in one cluster (three or more styles);
* ``split A``: true cluster ``A`` split in two by k-means (2 means,
  ``n_init`` 10, seed 0) on its demonstrations' standardised feature counts
  (clusters of two or more demonstrations).

With ``--with-fit``, each gridworld trial also gets the candidate
``fit``: the partition that the experiment's ``bcirl`` method ends with on
that trial (the same fit, seed and prior scale as ``bcirl reproduce
gridworld``). Its rows then give ``fit_margin``, the true partition's score
less the fit's (``fit_is_true`` where they are the same partition): where
``fit_margin`` is negative and the fit is not the true partition, the score
itself ranks the fit's partition above the true one, and the fit's miss is
the score's, not the search's.

Every score uses the same fits, so the comparison is between the scores
alone: ``laplace`` is ``l(theta) + log N(theta; 0, sigma^2 I) -
1/2 log det(I + sigma^2 F) + CRP``; ``aic`` is ``l(theta) - d + CRP``;
``bic`` is ``l(theta) - d/2 log(decisions) + CRP`` (``d`` features per
cluster, ``theta`` the MAP reward for all three); ``left-out`` is the log
pseudo-likelihood of the demonstrations and their labels, each judged by
the others (:func:`left_out_score`). Per problem and score: the candidate it
prefers, whether that is the true partition, and the true partition's
margin over the best other candidate [nats].

Problems: the gridworld trials of ``bcirl reproduce gridworld`` (the same
generator, horizon and seeds: trial ``k`` of setting ``s`` is drawn from
``[seed, s, k]``), and any driving dataset folders given with ``--dataset``
(gridded into the fit's default MDP, the styles from the dataset's labels).
Each is scored with its own experiment's prior: the gridworld's ``sigma`` and
``alpha`` (:class:`analysis.experiments.gridworld.config.GridworldConfig`)
for its trials, the toolkit's (:class:`analysis.config.FitConfig`) for the
datasets; a ``sigma`` of ``"evidence"`` (both defaults) is chosen on each
problem's demonstrations without their labels
(:func:`analysis.pipeline.resolve_prior_scale`), as the fits choose it.

    python benchmarks/model_selection.py --trials 100 --settings ten
    python benchmarks/model_selection.py --trial-ids 2,13,24 --with-fit
    python benchmarks/model_selection.py --trials 0 \\
        --dataset results/driving-sumo/dataset
"""

from __future__ import annotations

import argparse
import itertools
import sys

import numpy as np
import pandas as pd
from sklearn.cluster import KMeans
from tqdm import tqdm

from analysis.config import FitConfig
from analysis.experiments.gridworld.config import GridworldConfig
from analysis.experiments.gridworld.methods import METHODS, with_prior_scale
from analysis.experiments.gridworld.trials import method_rng, trial_problem
from analysis.pipeline import resolve_prior_scale
from bcirl.driving.dataset import read_dataset
from bcirl.driving.mdps import grid_any
from bcirl.estimators._base import prepare
from bcirl.estimators.evidence import cluster_evidence, laplace_evidence
from bcirl.estimators.search import (
    ClusterFit,
    SearchContext,
    left_out_gain,
    member_terms,
)

SCORES = ("laplace", "aic", "bic", "left-out")


def seat_term(n_members: int, n_total: int, alpha: float) -> float:
    """The CRP's left-out seating of a group: ``sum_i log P(z_i | z_-i)`` [nats].

    ``n log((n - 1) / (N - 1 + alpha))`` for a group of ``n`` of ``N``
    demonstrations, and ``log(alpha / (N - 1 + alpha))`` for a singleton,
    which sits at a new table.
    """
    rest = n_total - 1 + alpha
    if n_members == 1:
        return float(np.log(alpha / rest))
    return float(n_members * np.log((n_members - 1) / rest))


def left_out_score(ctx: SearchContext, members: np.ndarray, fit: ClusterFit) -> float:
    """A group's part of the log pseudo-likelihood of the data and labels [nats].

    ``sum_i log P(tau_i | theta_-i) + log P(z_i | z_-i)`` over the members
    (Geisser's conditional predictive ordinates, with labels): each one's
    log-likelihood under the group's MAP reward refitted without it, by one
    Newton step (:func:`bcirl.estimators.search.left_out_gain`; the exact
    refit never explains it better than the fit with it, so the step's gain
    is capped at 0), and the CRP's left-out seating (:func:`seat_term`). A
    singleton's reward without it is the prior's: its Laplace evidence.
    ``fit`` is the group's (scored, so that its Fisher information is set).
    """
    members = np.sort(np.asarray(members, dtype=np.int64))
    n_total, alpha = ctx.demos.n_demos, ctx.alpha
    loglik = fit.loglik
    if members.size == 1:
        return seat_term(1, n_total, alpha) + laplace_evidence(
            float(loglik.sum()), fit.theta, fit.fisher, ctx.prior_scale
        )
    grad, hess = member_terms(ctx, members, fit.theta)
    gain = np.minimum(left_out_gain(grad, hess, 1.0 / ctx.prior_scale**2), 0.0)
    return float((loglik + gain).sum()) + seat_term(members.size, n_total, alpha)


def candidates(labels: np.ndarray, phi_demo: np.ndarray) -> dict[str, list]:
    """The candidate partitions around the true ``labels`` (module docstring)."""
    names = sorted(set(labels.tolist()))
    groups = {c: np.flatnonzero(labels == c) for c in names}
    out: dict[str, list] = {"true": [groups[c] for c in names]}
    for a, b in itertools.combinations(names, 2):
        rest = [groups[c] for c in names if c not in (a, b)]
        out[f"merge {a}+{b}"] = [np.concatenate([groups[a], groups[b]]), *rest]
    if len(names) > 2:
        out["one"] = [np.arange(labels.shape[0])]
    for c in names:
        members = groups[c]
        if members.size < 2:
            continue
        x = phi_demo[members]
        x = (x - x.mean(axis=0)) / np.where(x.std(axis=0) > 0, x.std(axis=0), 1.0)
        side = KMeans(2, n_init=10, random_state=0).fit_predict(x)
        if side.min() == side.max():
            continue
        rest = [groups[o] for o in names if o != c]
        out[f"split {c}"] = [members[side == 0], members[side == 1], *rest]
    return out


def score_problem(
    batch,
    demos,
    labels: np.ndarray,
    prior_scale: float,
    alpha: float,
    fitted: np.ndarray | None = None,
) -> list[dict]:
    """One row per score: its choice among the candidates and the true margin.

    Args:
        batch, demos: the problem.
        labels: ``[n]`` the true styles.
        prior_scale, alpha: the score's prior.
        fitted: ``[n]`` a fit's clusters, scored as the candidate ``fit``
            (``fit_margin``, ``fit_is_true``; module docstring); it takes no
            part in ``choice``, ``margin`` and the rest, which compare the
            partitions around the true one. ``None``: NaN and ``None``.
    """
    phi_demo, _ = prepare(batch, demos)
    ctx = SearchContext(batch, demos, phi_demo, prior_scale, alpha)
    d = phi_demo.shape[1]
    steps = demos.steps
    table: dict[str, dict[str, float]] = {s: {} for s in SCORES}
    partitions = candidates(labels, phi_demo)
    fit_is_true = None
    if fitted is not None:
        fitted = np.asarray(fitted)
        partitions["fit"] = [np.flatnonzero(fitted == c) for c in np.unique(fitted)]
        fit_is_true = {tuple(g) for g in partitions["fit"]} == {
            tuple(g) for g in partitions["true"]
        }
    for name, groups in partitions.items():
        total = dict.fromkeys(SCORES, 0.0)
        for members in groups:
            total["laplace"] += ctx.score(members, np.zeros(d))
            fit = ctx.fit(members, np.zeros(d))
            total["left-out"] += left_out_score(ctx, members, fit)
            ll = float(fit.loglik.sum())
            n_dec = float(steps[members].sum())
            for crit in ("aic", "bic"):
                total[crit] += cluster_evidence(ll, members.size, n_dec, d, alpha, crit)
        for s in SCORES:
            table[s][name] = total[s]
    rows = []
    for s in SCORES:
        scores = pd.Series(table[s])
        fit_margin = (
            scores["true"] - scores.pop("fit") if fitted is not None else np.nan
        )
        others = scores.drop("true")
        rows.append(
            {
                "score": s,
                "fit_margin": float(fit_margin),
                "fit_is_true": fit_is_true,
                "choice": str(scores.idxmax()),
                "true_best": bool(scores["true"] > others.max()),
                "margin": float(scores["true"] - others.max()),
                "beats_merges": bool(
                    scores["true"] > others[~others.index.str.startswith("split")].max()
                ),
                "beats_splits": bool(
                    not others.index.str.startswith("split").any()
                    or scores["true"]
                    > others[others.index.str.startswith("split")].max()
                ),
            }
        )
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=100, help="per setting")
    parser.add_argument(
        "--trial-ids", help="comma list of gridworld trials, instead of --trials"
    )
    parser.add_argument("--settings", default="ten", help="of the gridworld")
    parser.add_argument(
        "--with-fit",
        action="store_true",
        help="score the gridworld bcirl method's partition too (fit_margin)",
    )
    parser.add_argument("--dataset", action="append", default=[], help="folder")
    parser.add_argument("--csv", help="write the per-problem rows here")
    parser.add_argument("-q", "--quiet", action="store_true")
    args = parser.parse_args(argv)
    fit, grid_cfg = FitConfig(), GridworldConfig()
    trials = (
        [int(k) for k in args.trial_ids.split(",")]
        if args.trial_ids
        else list(range(args.trials))
    )
    problems = [
        (f"gridworld-{s}", k) for s in args.settings.split(",") if s for k in trials
    ] + [(path, None) for path in args.dataset]
    rows = []
    for name, trial in tqdm(problems, disable=args.quiet, file=sys.stderr):
        fitted = None
        if trial is not None:
            setting = name.removeprefix("gridworld-")
            problem = trial_problem(grid_cfg, setting, trial)
            batch, demos, labels = problem.batch, problem.demos, problem.true_labels
            alpha = grid_cfg.alpha
            # the trial's prior scale, as the experiment resolves it
            trial_cfg = with_prior_scale(problem, grid_cfg)
            scale = trial_cfg.prior_scale
            if args.with_fit:
                rng = method_rng(grid_cfg, setting, trial, "bcirl")
                fitted = METHODS["bcirl"](problem, rng, trial_cfg).labels
        else:
            gridded = grid_any(read_dataset(name), fit.mdp, fit.feature_set)
            batch, demos = gridded.batch, gridded.demos
            labels = np.unique(np.asarray(gridded.styles), return_inverse=True)[1]
            alpha = fit.alpha
            # chosen on the demonstrations without their labels, where "evidence"
            params = {"prior_scale": fit.prior_scale}
            scale = resolve_prior_scale(params, batch, demos)["prior_scale"]
        for row in score_problem(batch, demos, labels, float(scale), alpha, fitted):
            rows.append({"problem": name, "trial": trial, **row})
    table = pd.DataFrame(rows)
    if args.csv:
        table.to_csv(args.csv, index=False)
    summary = table.groupby(["problem", "score"]).agg(
        n=("true_best", "size"),
        true_best=("true_best", "mean"),
        beats_merges=("beats_merges", "mean"),
        beats_splits=("beats_splits", "mean"),
        median_margin=("margin", "median"),
    )
    if args.with_fit:
        missed = table[table.fit_is_true.eq(False)]  # None for datasets
        summary = summary.join(
            missed.groupby(["problem", "score"]).agg(
                fit_missed=("fit_margin", "size"),
                fit_above_true=("fit_margin", lambda m: int((m < 0).sum())),
                median_fit_margin=("fit_margin", "median"),
            )
        )
    print(summary.to_string())


if __name__ == "__main__":
    main()
