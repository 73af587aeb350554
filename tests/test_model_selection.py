"""benchmarks/model_selection.py: its candidate partitions and its verdicts."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.model_selection import (
    SCORES,
    candidates,
    left_out_score,
    main,
    score_problem,
    seat_term,
)


def test_candidates_are_the_true_partition_its_merges_and_splits(rng):
    labels = np.repeat(np.arange(3), 4)
    phi = rng.normal(size=(labels.size, 5))
    out = candidates(labels, phi)
    assert set(out) == {
        "true",
        "merge 0+1",
        "merge 0+2",
        "merge 1+2",
        "one",
        "split 0",
        "split 1",
        "split 2",
    }
    for name, groups in out.items():
        # every candidate partitions all demonstrations into non-empty groups
        assert all(g.size for g in groups), name
        np.testing.assert_array_equal(np.sort(np.concatenate(groups)), np.arange(12))
    true = [[0, 1, 2, 3], [4, 5, 6, 7], [8, 9, 10, 11]]
    assert [g.tolist() for g in out["true"]] == true
    assert len(out["one"]) == 1 and len(out["merge 0+2"]) == 2
    # a split halves one true cluster and keeps the others
    halves = out["split 1"][:2]
    assert sorted(np.concatenate(halves).tolist()) == [4, 5, 6, 7]
    assert [g.tolist() for g in out["split 1"][2:]] == [[0, 1, 2, 3], [8, 9, 10, 11]]


def test_candidates_without_splits_for_clusters_of_one():
    out = candidates(np.array([0, 1]), np.eye(2))
    assert set(out) == {"true", "merge 0+1"}


def test_three_strong_planted_styles_beat_their_merges(rng, three_styles):
    """The rows agree with themselves, and the Laplace score ranks three
    clearly different styles above every merge of them (a split of one of
    them can come close: it is not asserted)."""
    batch, demos, labels = three_styles(rng, n_per=6, horizon=25)
    rows = score_problem(batch, demos, labels, 1.0, 3.0)
    assert [r["score"] for r in rows] == list(SCORES)
    for row in rows:
        # the verdict and the margin agree
        assert row["true_best"] == (row["margin"] > 0)
        assert row["true_best"] == (row["choice"] == "true")
    assert rows[0]["beats_merges"]


@pytest.mark.parametrize("n_styles", [2, 3])
def test_one_style_is_not_split_by_the_laplace_score(rng, sample_demos, n_styles):
    """Demonstrations of one reward, labelled as if they were several styles:
    the Laplace score prefers merging the made-up styles."""
    from bcirl.gridworld import gridworld_transitions, macro_cell_features

    tr = gridworld_transitions(6, 0.1)
    reward = np.zeros((1, 9))
    reward[0, 4] = 1.5
    batch, demos = sample_demos(
        rng, tr, macro_cell_features(6, 2), reward, np.zeros(12, dtype=int), 25
    )
    labels = np.arange(12) % n_styles
    laplace = score_problem(batch, demos, labels, 1.0, 3.0)[0]
    assert not laplace["true_best"] and not laplace["beats_merges"]


def _crp_log_prob(labels: np.ndarray, alpha: float) -> float:
    """``log P(z)`` of the CRP up to a constant of ``N``, from the counts."""
    from bcirl.estimators.evidence import crp_term

    return sum(crp_term(int(n), alpha) for n in np.bincount(labels) if n)


def test_left_out_score_is_the_pseudo_likelihood_of_the_refits(
    rng, three_styles, left_out_refits
):
    """Each group's left-out score against its definition computed the long
    way: every member's log-likelihood under the group's reward refitted to
    convergence without it, plus ``log P(z_i | z_-i)`` enumerated from the
    CRP's partition probabilities (``i`` at each other table and at a new
    one). The seating is exact; the Newton refits are far closer to the
    refits than the in-sample figure is. A singleton's score is its seating
    plus its Laplace evidence."""
    from bcirl.estimators.evidence import laplace_evidence
    from bcirl.estimators.search import SearchContext
    from bcirl.softvi import demo_feature_counts

    batch, demos, labels = three_styles(rng, n_per=5, horizon=25)
    labels = labels.copy()
    labels[0] = 3  # a singleton
    alpha, sigma = 3.0, 1.0
    ctx = SearchContext(batch, demos, demo_feature_counts(batch, demos), sigma, alpha)
    d, n = batch.n_features, labels.size
    for k in range(4):
        g = np.flatnonzero(labels == k)
        ctx.score(g, np.zeros(d))  # the Fisher information
        fit = ctx.fit(g, np.zeros(d))
        score = left_out_score(ctx, g, fit)
        seating = 0.0
        for i in g:
            logp = {}
            for j in [j for j in range(4) if j != k or g.size > 1] + [4]:
                z = labels.copy()
                z[i] = j
                logp[j] = _crp_log_prob(np.unique(z, return_inverse=True)[1], alpha)
            own = k if g.size > 1 else 4
            seating += logp[own] - np.logaddexp.reduce(list(logp.values()))
        assert seat_term(g.size, n, alpha) == pytest.approx(seating, abs=1e-9)
        if g.size == 1:
            evidence = laplace_evidence(
                float(fit.loglik.sum()), fit.theta, fit.fisher, sigma
            )
            assert score == pytest.approx(seating + evidence, abs=1e-9)
            continue
        refitted = left_out_refits(batch, demos, g, sigma, fit.theta).sum()
        exact = refitted + seating
        in_sample = float(fit.loglik.sum()) + seating
        assert in_sample > exact  # a demonstration pulls its reward towards itself
        assert abs(score - exact) <= 0.25 * (in_sample - exact)


def test_main_scores_gridworld_trials_at_the_default_prior(capsys):
    """The script end to end at the gridworld's default prior scale, which is
    chosen by evidence on each trial (a name, not a number, in the config):
    one row per score in the summary; with ``--with-fit``, the experiment's
    bcirl fit of the trial is scored too."""
    main(["--trials", "1", "--settings", "paper", "-q"])
    out = capsys.readouterr().out
    for score in SCORES:
        assert f" {score} " in out
    main(["--trial-ids", "0", "--settings", "paper", "--with-fit", "-q"])
    out = capsys.readouterr().out
    assert "fit_above_true" in out and "median_fit_margin" in out


def test_a_fitted_partition_is_scored_beside_the_candidates(rng, three_styles):
    """``fitted``: the true partition under other names scores as the true
    one (margin 0, ``fit_is_true``); a merge of two styles gets the Laplace
    margin of the true groups' scores over its own, computed apart here; and
    the verdicts among the candidates are the same as without it."""
    from bcirl.estimators.search import SearchContext
    from bcirl.softvi import demo_feature_counts

    batch, demos, labels = three_styles(rng, n_per=5, horizon=25)
    sigma, alpha = 1.0, 3.0
    plain = score_problem(batch, demos, labels, sigma, alpha)
    renamed = score_problem(batch, demos, labels, sigma, alpha, (labels + 1) % 3)
    assert all(r["fit_is_true"] and r["fit_margin"] == 0.0 for r in renamed)
    merged = np.where(labels == 1, 0, labels)
    rows = score_problem(batch, demos, labels, sigma, alpha, merged)
    assert not any(r["fit_is_true"] for r in rows)
    ctx = SearchContext(batch, demos, demo_feature_counts(batch, demos), sigma, alpha)
    d = batch.n_features

    def laplace(z):
        return sum(ctx.score(np.flatnonzero(z == c), np.zeros(d)) for c in set(z))

    want = laplace(labels) - laplace(merged)
    assert rows[0]["score"] == "laplace"
    assert rows[0]["fit_margin"] == pytest.approx(want, abs=1e-6)
    assert all(np.isnan(r["fit_margin"]) and r["fit_is_true"] is None for r in plain)
    drop = ("fit_margin", "fit_is_true")
    for a, b, c in zip(plain, renamed, rows, strict=True):
        for key in set(a) - set(drop):
            assert a[key] == b[key] == c[key], key
