"""How separable are a dataset's true styles at all? Supervised ceilings, held out.

A clustering can only recover styles that the data tell apart. This script
measures, with the labels, how well the true styles of driving datasets can
be told apart on demonstrations held out of the training, so that a
clustering's purity can be read against what the data allow:

* ``irl``: one MAP reward per true style (:func:`bcirl.estimators.mstep.
  fit_reward`, the fit's prior ``N(0, sigma^2 I)``, whose default scale is
  chosen by evidence on all the demonstrations without their labels),
  fitted on the training folds; a held-out demonstration goes to the style
  whose reward gives it the largest log-likelihood plus the log share of
  that style in the training folds. This is the best a mixture of the
  fit's MDP and features can do when it is handed the true partition: a
  clustering that reaches a higher purity would be lucky.
* ``true-partition gain``: on the same folds, the held-out log-likelihood
  per demonstration of the styles' rewards as a mixture (weighted by the
  styles' training shares) minus that of one reward fitted to every training
  demonstration [nats], mean and standard deviation over the folds: whether
  the true styles, each reward fitted to convergence, explain new
  demonstrations better than one reward does (issue 11's held-out
  evidence; the fit's own held-out gain, in every report, is the same
  figure for the partition it found without labels).
* ``true-partition margin``: the score the fit's partition search ranks
  partitions by (:mod:`bcirl.estimators.search`: each cluster's Laplace
  evidence plus its CRP factor, rewards fitted to convergence, at the
  toolkit's ``alpha``) of the true partition less that of one reward for
  every demonstration, and less that of its best merge of two styles
  (``over merge``; the same with two styles) [nats], **in-sample**: every
  demonstration, with its label. Negative: the fit's own criterion prefers
  fewer clusters than styles, so no search can be expected to find them.
  Beside it, its parts over one reward: the in-sample log-likelihood gain
  of the styles' MAP rewards, the CRP factors' change and the rest (the
  prior densities and Occam factors).
* ``shared margin``, ``shared over merge``: the same two margins under a
  hierarchical prior instead (not the search's): each style's reward
  ``N(mu, s^2 I)`` around a shared reward ``mu ~ N(0, sigma0^2 I)``
  integrated out (:func:`bcirl.estimators.evidence.shared_mean_term`), with
  ``s = sigma0 = sigma / sqrt 2`` so that one reward's prior stays ``N(0,
  sigma^2 I)``. Under the flat prior each style pays an Occam factor for
  all its weights from zero, including those every style shares; here it
  pays for how the styles differ. **In-sample**, as the margins above.
* ``logistic-stats``: a logistic regression (standardised inputs, scikit-
  learn defaults) on the statistics of the reports' baseline
  (:func:`analysis.baseline.demo_statistics`).
* ``logistic-features``: the same on the fit's per-decision feature counts
  (each demonstration's feature counts over its decisions): what a linear
  classifier reads from the reward's features.

Each is the accuracy over ``--folds`` stratified folds (shuffled, seeded).
Beside them, the reports' unsupervised statistics baseline (its ARI and
purity against the styles), for reference. Every dataset is gridded into the
fit's default MDP (:class:`analysis.config.FitConfig`), or at
``--cell-length M --dt S``.

    python benchmarks/separability.py results/driving-sumo/dataset \\
        results/sumo-drivers/dataset
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy.special import logsumexp
from sklearn.linear_model import LogisticRegression
from sklearn.metrics import adjusted_rand_score
from sklearn.model_selection import StratifiedKFold, cross_val_predict
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler
from tqdm import tqdm

from analysis.baseline import demo_statistics, fit_baseline
from analysis.config import FitConfig
from analysis.metrics import purity
from analysis.pipeline import resolve_prior_scale
from bcirl.driving.dataset import read_dataset
from bcirl.driving.mdps import grid_any
from bcirl.estimators._base import prepare
from bcirl.estimators.evidence import crp_term
from bcirl.estimators.mstep import fit_reward
from bcirl.estimators.search import ClusterFit, SearchContext
from bcirl.softvi import demo_feature_counts, evaluate_pairs


@dataclass(frozen=True)
class HeldOutStyles:
    """The true styles' rewards, judged on demonstrations they were not fitted to.

    Attributes:
        predicted: int64 ``[N]`` each demonstration's style of largest
            log-likelihood plus log training share (``irl``).
        mixture: float ``[N]`` its log-likelihood under the mixture of the
            styles' rewards, weighted by their training shares:
            ``log sum_c w_c P(tau | theta_c)`` [nats].
        one: float ``[N]`` its log-likelihood under one reward fitted to every
            training demonstration [nats].
    """

    predicted: np.ndarray
    mixture: np.ndarray
    one: np.ndarray

    def gain(self, folds: list) -> np.ndarray:
        """``[F]`` mixture minus one reward, per demonstration of each fold [nats]."""
        return np.array([np.mean(self.mixture[t] - self.one[t]) for _, t in folds])


def heldout_styles(
    batch, demos, labels: np.ndarray, folds: list, prior_scale: float
) -> HeldOutStyles:
    """The ``irl`` ceiling and the true partition's held-out likelihood gain.

    On each fold: one MAP reward per true style and one for all the training
    demonstrations (:func:`~bcirl.estimators.mstep.fit_reward`, to its
    default tolerance, prior ``N(0, sigma^2 I)``), then the left-out
    demonstrations' log-likelihoods under each.
    """
    n_styles = int(labels.max()) + 1
    n = labels.shape[0]
    predicted = np.full(n, -1, dtype=np.int64)
    mixture, one = np.full(n, np.nan), np.full(n, np.nan)
    for train, test in folds:
        thetas = np.stack(
            [
                fit_reward(batch, demos, train[labels[train] == c], prior_scale).theta
                for c in range(n_styles)
            ]
            + [fit_reward(batch, demos, train, prior_scale).theta]
        )
        share = np.bincount(labels[train], minlength=n_styles) / train.size
        ev = evaluate_pairs(
            batch.subset(test), thetas, demos=demos.subset(test), want_features=False
        )
        ll = ev.loglik.reshape(test.size, n_styles + 1)
        score = ll[:, :n_styles] + np.log(share)
        predicted[test] = np.argmax(score, axis=1)
        mixture[test] = logsumexp(score, axis=1)
        one[test] = ll[:, n_styles]
    return HeldOutStyles(predicted, mixture, one)


@dataclass(frozen=True)
class PartitionMargin:
    """The true partition under the partition search's own score, in-sample.

    Attributes:
        over_one: its score less that of one reward for every demonstration
            [nats].
        over_merge: its score less that of its best merge of two styles
            (``over_one`` with two styles, NaN with one) [nats].
        loglik_gain: the log-likelihood of every demonstration under its
            style's MAP reward less that under the one reward [nats].
        crp: the CRP factors' part of ``over_one`` [nats].
        occam: the rest of ``over_one``: the prior densities and the Occam
            factors [nats].
    """

    over_one: float
    over_merge: float
    loglik_gain: float
    crp: float
    occam: float


def partition_margin(
    batch,
    demos,
    labels: np.ndarray,
    prior_scale: float,
    alpha: float,
    shared: bool = False,
) -> PartitionMargin:
    """Score the partition ``labels`` as the fit's search would, against fewer clusters.

    Every group's reward is fitted to convergence and scored by
    :class:`bcirl.estimators.search.SearchContext` (Laplace evidence under
    ``N(0, prior_scale^2 I)`` plus the CRP factor at ``alpha``); a union
    starts from its groups' rewards weighted by their sizes. With
    ``shared``, under the hierarchical prior of the module docstring
    instead: the groups are fitted around the one reward of every
    demonstration and the shared reward's term is added to each
    partition's score (``crp`` and ``occam`` are then NaN: they split the
    flat prior's margin).
    """
    phi = demo_feature_counts(batch, demos)
    groups = [np.flatnonzero(labels == c) for c in range(int(labels.max()) + 1)]
    start = np.zeros(batch.n_features)
    if shared:
        scale = prior_scale / np.sqrt(2.0)
        everyone = np.arange(demos.n_demos)
        start = fit_reward(batch, demos, everyone, prior_scale, gtol=1e-4).theta
        ctx = SearchContext(batch, demos, phi, scale, alpha, start, scale)
    else:
        ctx = SearchContext(batch, demos, phi, prior_scale, alpha)
    fits = [ctx.fit(g, start) for g in groups]

    def union(parts: list[int]) -> tuple[np.ndarray, ClusterFit]:
        members = np.concatenate([groups[j] for j in parts])
        start = sum(groups[j].size * fits[j].theta for j in parts) / members.size
        return members, ctx.fit(members, start)

    true = ctx.partition_score(groups, fits)
    everyone, one = union(list(range(len(groups))))
    merges = []
    for j in range(len(groups)):
        for k in range(j + 1, len(groups)):
            members, fit = union([j, k])
            rest = [i for i in range(len(groups)) if i not in (j, k)]
            merges.append(
                ctx.partition_score(
                    [groups[i] for i in rest] + [members],
                    [fits[i] for i in rest] + [fit],
                )
            )
    over_one = float(true - ctx.partition_score([everyone], [one]))
    loglik_gain = float(sum(f.loglik.sum() for f in fits) - one.loglik.sum())
    crp = occam = float("nan")
    if not shared:
        crp = float(
            sum(crp_term(g.size, alpha) for g in groups)
            - crp_term(everyone.size, alpha)
        )
        occam = over_one - loglik_gain - crp
    return PartitionMargin(
        over_one=over_one,
        over_merge=float(true - max(merges)) if merges else float("nan"),
        loglik_gain=loglik_gain,
        crp=crp,
        occam=occam,
    )


def logistic_predictions(x: np.ndarray, labels: np.ndarray, folds: list) -> np.ndarray:
    """``[N]`` held-out predictions of a standardised logistic regression."""
    model = make_pipeline(StandardScaler(), LogisticRegression(max_iter=5000))
    return cross_val_predict(model, x, labels, cv=folds)


def separability(path: str, args: argparse.Namespace, fit: FitConfig) -> dict:
    """One row of the table for the dataset folder ``path``."""
    dataset = read_dataset(path)
    gridded = grid_any(
        dataset,
        fit.mdp,
        fit.feature_set,
        cell_length_m=args.cell_length,
        dt_s=args.dt,
    )
    batch, demos = gridded.batch, gridded.demos
    names, labels = np.unique(np.asarray(gridded.styles), return_inverse=True)
    folds = list(
        StratifiedKFold(args.folds, shuffle=True, random_state=args.seed).split(
            np.zeros(labels.shape[0]), labels
        )
    )
    stats = demo_statistics(dataset.trajectories, list(gridded.episode_ids))
    phi_demo, _ = prepare(batch, demos)
    per_step = phi_demo / demos.steps[:, None]
    baseline = fit_baseline(stats.to_numpy(), args.seed)
    row = {
        "dataset": path,
        "demos": int(labels.shape[0]),
        "styles": ",".join(str(n) for n in names),
        "features": int(phi_demo.shape[1]),
    }
    # chosen on all of them, without labels, where it is "evidence"
    params = resolve_prior_scale({"prior_scale": fit.prior_scale}, batch, demos)
    prior_scale = params["prior_scale"]
    row["prior scale"] = float(prior_scale)
    held = heldout_styles(batch, demos, labels, folds, prior_scale)
    for name, predicted in (
        ("irl", held.predicted),
        ("logistic-stats", logistic_predictions(stats.to_numpy(), labels, folds)),
        ("logistic-features", logistic_predictions(per_step, labels, folds)),
    ):
        row[f"{name} accuracy"] = float(np.mean(predicted == labels))
    gain = held.gain(folds)
    row["true-partition gain"] = float(gain.mean())
    row["gain std"] = float(gain.std(ddof=1)) if gain.size > 1 else float("nan")
    margin = partition_margin(batch, demos, labels, prior_scale, fit.alpha)
    row["true-partition margin"] = margin.over_one
    row["over merge"] = margin.over_merge
    row["loglik gain"] = margin.loglik_gain
    row["crp"] = margin.crp
    row["occam"] = margin.occam
    margin = partition_margin(batch, demos, labels, prior_scale, fit.alpha, True)
    row["shared margin"] = margin.over_one
    row["shared over merge"] = margin.over_merge
    row["baseline K"] = baseline.n_components
    row["baseline purity"] = purity(labels, baseline.labels)
    row["baseline ARI"] = adjusted_rand_score(labels, baseline.labels)
    return row


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("datasets", nargs="+", help="dataset folders")
    parser.add_argument("--folds", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cell-length", type=float, default=None)
    parser.add_argument("--dt", type=float, default=None)
    parser.add_argument("--csv", help="also write the table here")
    parser.add_argument("-q", "--quiet", action="store_true")
    args = parser.parse_args(argv)
    fit = FitConfig()
    rows = [
        separability(path, args, fit)
        for path in tqdm(args.datasets, disable=args.quiet, file=sys.stderr)
    ]
    table = pd.DataFrame(rows)
    if args.csv:
        table.to_csv(args.csv, index=False)
    with pd.option_context("display.width", 250, "display.max_columns", 30):
        print(table.round(3).to_string(index=False))


if __name__ == "__main__":
    main()
