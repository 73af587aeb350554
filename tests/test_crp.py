"""The CRP E-step (:mod:`bcirl.estimators.crp`): fresh draws and reseating."""

from __future__ import annotations

import logging

import numpy as np

from bcirl import evaluate_pairs, softvi
from bcirl.estimators.crp import CRPRule, draw_fresh, e_step, reseat
from bcirl.softvi import stored_feature_expectations


def test_reseat_seats_every_demonstration_once_and_counts_the_seats(rng):
    n, m, n_fresh, boot = 12, 3, 2, 4
    loglik = rng.normal(0.0, 3.0, size=(n, m + n_fresh))
    seat = np.eye(m)[rng.integers(0, m, size=n)]
    new, counts = reseat(rng, loglik, seat, 3.0, boot, "sequential")
    assert new.shape == (n, m + n_fresh)
    np.testing.assert_allclose(new.sum(axis=1), 1.0)
    np.testing.assert_array_equal(new * boot, np.round(new * boot))  # bootstrap
    np.testing.assert_allclose(counts, new.sum(axis=0), atol=1e-12)


def test_reseat_follows_a_clear_likelihood():
    rng = np.random.default_rng(0)
    n = 10
    loglik = np.full((n, 3), -500.0)
    loglik[:5, 0] = loglik[5:, 1] = 0.0  # column 2 is the fresh cluster
    seat = np.tile([0.5, 0.5], (n, 1))
    for rule in ("paper", "sequential"):
        new, _ = reseat(rng, loglik, seat, 3.0, 1, rule)
        np.testing.assert_array_equal(np.argmax(new, axis=1), [0] * 5 + [1] * 5)


def test_reseat_rules_differ_on_a_singleton_cluster():
    # one demonstration alone in its cluster, equally likely under the fresh
    # one: "paper" counts it in its own cluster's prior (1 : alpha),
    # "sequential" leaves it out, so only the fresh cluster can take it;
    # "algorithm8" keeps its reward as the one auxiliary component in place
    # of the fresh draw, so it always stays
    alpha, draws = 3.0, 4000
    loglik, seat = np.zeros((1, 2)), np.ones((1, 1))
    rng = np.random.default_rng(1)
    stays = {
        rule: np.mean(
            [reseat(rng, loglik, seat, alpha, 1, rule)[0][0, 0] for _ in range(draws)]
        )
        for rule in ("paper", "sequential", "algorithm8")
    }
    assert stays["sequential"] == 0.0 and stays["algorithm8"] == 1.0
    assert abs(stays["paper"] - 1.0 / (1.0 + alpha)) < 0.03


def test_draw_fresh_draws_from_the_prior(rng):
    prior = draw_fresh(rng, 2000, 2, 2.0)
    assert prior.shape == (2000, 2)
    assert abs(prior.mean()) < 0.1 and abs(prior.std() - 2.0) < 0.1


def test_e_step_keeps_the_occupied_candidates_and_their_policies(rng, three_styles):
    batch, demos, _ = three_styles(rng, n_per=2, horizon=8)
    n = demos.n_demos
    thetas = rng.normal(size=(3, batch.n_features))
    seat = np.eye(3)[np.arange(n) % 3]
    rule = CRPRule(3.0, 2, 1.0, 1, "sequential")
    e = e_step(rng, batch, demos, thetas, seat, rule, 1.0)
    m = e.thetas.shape[0]
    assert e.seat.shape == e.loglik.shape == (n, m)
    assert np.all(e.seat.sum(axis=0) > 0)  # empty clusters removed
    direct = evaluate_pairs(batch, e.thetas, demos=demos)
    np.testing.assert_allclose(e.loglik, direct.loglik.reshape(n, m))
    # the stored policies of the kept candidates give their expectations
    policies, column, n_columns = e.stored
    pair_i, pair_j = np.repeat(np.arange(n), m), np.tile(np.arange(m), n)
    fe = stored_feature_expectations(
        batch, policies, pair_i * n_columns + column[pair_j]
    )
    np.testing.assert_allclose(fe, direct.feature_expectation, atol=1e-12)


def test_crp_prior_is_neals_algorithm_8():
    from bcirl.estimators.crp import crp_prior

    alpha = 2.0
    # clusters 0, 1 existing (counts without i: 3 and 0), two fresh draws
    counts = np.array([3.0, 0.0, 0.0, 0.0])
    # i held cluster 1 alone: its reward is the first auxiliary (alpha / 2),
    # one fresh draw keeps alpha / 2, the other gives up its place
    own = np.array([0.0, 1.0, 0.0, 0.0])
    np.testing.assert_allclose(crp_prior(counts, own, 2, alpha), [3.0, 1.0, 1.0, 0.0])
    # i sat in cluster 0: cluster 1, emptied earlier in the sweep, is gone
    own = np.array([1.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(crp_prior(counts, own, 2, alpha), [3.0, 0.0, 1.0, 1.0])
    # a fresh draw taken earlier in the sweep keeps its count
    counts = np.array([3.0, 0.0, 2.0, 0.0])
    own = np.array([0.0, 1.0, 0.0, 0.0])
    np.testing.assert_allclose(crp_prior(counts, own, 2, alpha), [3.0, 1.0, 2.0, 0.0])
    # one fresh draw (the default): a singleton keeps its reward, mass alpha
    counts = np.array([4.0, 0.0, 0.0])
    own = np.array([0.0, 1.0, 0.0])
    np.testing.assert_allclose(crp_prior(counts, own, 2, alpha), [4.0, 2.0, 0.0])


def test_sequential_sweep_draws_from_the_enumerated_conditional():
    """One demonstration's seat frequencies match the CRP conditional."""
    from bcirl.estimators.crp import reseat

    alpha = 1.5
    # demo 0 alone in cluster 1; demos 1-3 in cluster 0; one fresh candidate
    seat = np.array([[0.0, 1.0], [1.0, 0.0], [1.0, 0.0], [1.0, 0.0]])
    loglik = np.log(np.array([[0.2, 0.5, 0.3]] + [[1.0, 1e-300, 1e-300]] * 3))
    # others always stay in cluster 0 (their other options have ~0 likelihood)
    want = np.array([3 * 0.2, alpha * 0.5, 0.0])
    want /= want.sum()
    rng = np.random.default_rng(0)
    n = 4000
    hits = np.zeros(3)
    for _ in range(n):
        new, _ = reseat(rng, loglik, seat, alpha, 1, "algorithm8")
        hits += new[0]
    freq = hits / n
    # binomial standard errors, 5 sigma
    se = np.sqrt(want * (1 - want) / n)
    assert np.all(np.abs(freq - want) <= 5 * se + 1e-12)


def test_e_step_above_the_policy_cap_keeps_none_and_says_so(
    rng, three_styles, monkeypatch, caplog
):
    batch, demos, _ = three_styles(rng, n_per=2, horizon=8)
    n = demos.n_demos
    thetas = rng.normal(size=(3, batch.n_features))
    seat = np.eye(3)[np.arange(n) % 3]
    rule = CRPRule(3.0, 2, 1.0, 1, "sequential")
    span = float(batch.reachable_counts().mean())
    need = n * 5 * span * batch.n_actions * 8  # 3 clusters + 2 fresh
    monkeypatch.setattr(softvi, "POLICY_BYTES", int(need))  # just fits
    kept = e_step(np.random.default_rng(1), batch, demos, thetas, seat, rule, span)
    assert kept.stored is not None
    monkeypatch.setattr(softvi, "POLICY_BYTES", int(need) - 1)
    with caplog.at_level(logging.INFO, logger="bcirl.estimators.crp"):
        e = e_step(np.random.default_rng(1), batch, demos, thetas, seat, rule, span)
    assert e.stored is None
    np.testing.assert_array_equal(e.loglik, kept.loglik)  # the same E-step
    (record,) = caplog.records
    assert "POLICY_BYTES" in record.getMessage() and "not kept" in record.getMessage()
