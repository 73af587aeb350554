"""MaxEnt IRL, parametric and nonparametric BCIRL on problems with known answers."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.metrics import adjusted_rand_score

from bcirl import (
    Demonstrations,
    Features,
    MaxEntIRL,
    MDPBatch,
    NonparametricBCIRL,
    ParametricBCIRL,
    Transitions,
    evaluate_pairs,
    policy,
)
from bcirl.gridworld import gridworld_transitions, macro_cell_features
from bcirl.softvi import sample_trajectory


def sample_demos(rng, transitions, features, rewards, labels, horizon, starts=None):
    """Demonstrations of ``rewards[labels[i]]`` from random (or given) starts."""
    n = len(labels)
    if starts is None:
        starts = rng.integers(0, transitions.n_states, size=n)
    batch = MDPBatch(transitions, features, starts, np.full(n, horizon))
    states, actions = [], []
    for i, label in enumerate(labels):
        pi = policy(batch, i, rewards[label])
        s_seq, a_seq = sample_trajectory(rng, transitions, pi, int(starts[i]))
        states.append(s_seq)
        actions.append(a_seq)
    return batch, Demonstrations.from_lists(states, actions)


def deterministic_chain(n_states=6):
    """Left / stay / right on a line: a deterministic MDP."""
    p = np.zeros((n_states, 3, n_states))
    for s in range(n_states):
        for a, step in enumerate((-1, 0, 1)):
            p[s, a, min(max(s + step, 0), n_states - 1)] = 1.0
    return Transitions.from_dense(p)


def test_maxent_matches_expert_feature_expectations(rng):
    tr = gridworld_transitions(5, 0.2)
    feats = Features(
        macro_cell_features(5, 1).indicator, np.zeros((1, 1, 25, 4, 0)), 25
    )
    true = np.where(rng.random(25) < 0.7, 0.0, rng.uniform(-1, 1, 25))[None]
    horizon, n = 15, 300
    starts = rng.integers(0, 25, size=n)
    batch, demos = sample_demos(rng, tr, feats, true, np.zeros(n, int), horizon, starts)
    est = MaxEntIRL(learning_rate=2.0, max_iter=300, tol=1e-6).fit(batch, demos)
    learned = evaluate_pairs(batch, est.reward_weights_).feature_expectation.mean(0)
    expert = evaluate_pairs(batch, true).feature_expectation.mean(0)
    from bcirl.softvi import demo_feature_counts

    empirical = demo_feature_counts(batch, demos).mean(0)
    # MaxEnt optimality: the model matches the demonstrations' feature counts ...
    assert np.max(np.abs(learned - empirical)) / horizon < 2e-3
    # ... and so the expert's expectation, up to the sampling error of 300 demos.
    assert np.max(np.abs(learned - expert)) / horizon < 0.02
    assert est.history_[-1].loglik > est.history_[0].loglik


def test_parametric_loglik_does_not_decrease_with_small_steps(rng):
    tr = deterministic_chain(6)
    phi = rng.normal(size=(1, 1, 6, 3, 4))
    feats = Features.from_dense_array(phi)
    rewards = np.array([[2.0, 0, 0, -1], [-2.0, 1, 0, 0]])
    labels = np.repeat([0, 1], 8)
    batch, demos = sample_demos(rng, tr, feats, rewards, labels, horizon=8)
    est = ParametricBCIRL(n_clusters=2, learning_rate=0.05, max_iter=60, tol=0)
    est.fit(batch, demos, rng)
    ll = np.array([h.loglik for h in est.history_])
    assert np.all(np.diff(ll) >= -1e-9), np.diff(ll).min()
    assert ll[-1] > ll[0] + 0.1


def _three_styles(rng, n_per=8, horizon=30):
    """A 6 x 6 gridworld with three strong, clearly different rewards."""
    tr = gridworld_transitions(6, 0.1)
    feats = macro_cell_features(6, 2)  # 9 macro-cells
    rewards = np.zeros((3, 9))
    rewards[0, 0] = rewards[1, 8] = rewards[2, 2] = 2.0
    labels = np.repeat(np.arange(3), n_per)
    starts = np.full(labels.size, 6 * 3 + 3)  # all from the centre
    batch, demos = sample_demos(rng, tr, feats, rewards, labels, horizon, starts)
    return batch, demos, labels


def test_nonparametric_recovers_three_planted_clusters():
    rng = np.random.default_rng(7)
    batch, demos, labels = _three_styles(rng)
    est = NonparametricBCIRL(max_iter=40, min_iter=40, prior_scale=1.0).fit(
        batch, demos, np.random.default_rng(11)
    )
    sizes = np.bincount(est.labels_)
    assert np.sum(sizes >= 0.1 * labels.size) == 3
    assert adjusted_rand_score(labels, est.labels_) > 0.9
    proba = est.predict_proba(batch, demos)
    np.testing.assert_allclose(proba.sum(axis=1), 1.0)
    assert np.all(np.diff([h.iteration for h in est.history_]) == 1)


def test_nonparametric_is_reproducible():
    rng = np.random.default_rng(3)
    batch, demos, _ = _three_styles(rng, n_per=4, horizon=15)
    a = NonparametricBCIRL(max_iter=8, min_iter=8).fit(
        batch, demos, np.random.default_rng(5)
    )
    b = NonparametricBCIRL(max_iter=8, min_iter=8).fit(
        batch, demos, np.random.default_rng(5)
    )
    np.testing.assert_array_equal(a.labels_, b.labels_)
    np.testing.assert_array_equal(a.reward_weights_, b.reward_weights_)


def test_estimators_reject_bad_input(rng):
    batch, demos, _ = _three_styles(rng, n_per=2, horizon=5)
    with pytest.raises(ValueError, match="alpha"):
        NonparametricBCIRL(alpha=0).fit(batch, demos, rng)
    with pytest.raises(ValueError, match="n_clusters"):
        ParametricBCIRL(n_clusters=0).fit(batch, demos, rng)
    with pytest.raises(ValueError, match="demonstrations for"):
        MaxEntIRL().fit(batch, demos.subset(np.arange(3)))
    bad = Demonstrations(demos.states.copy(), demos.actions.copy(), demos.lengths)
    bad.states[0, 1] = (bad.states[0, 0] + 20) % batch.n_states  # impossible jump
    with pytest.raises(ValueError, match="probability 0"):
        MaxEntIRL().fit(batch, bad)


@pytest.mark.parametrize("prior_scale", [None, 0.5])
def test_fit_reward_reaches_the_m_step_fixed_point(prior_scale):
    from bcirl.estimators.core import fit_reward
    from bcirl.gridworld import make_problem
    from bcirl.softvi import demo_feature_counts, evaluate_pairs

    # without a prior the optimum is finite only if the demonstrations visit
    # every macro-cell: long ones
    problem = make_problem(np.random.default_rng(5), 2, 4, horizon=150)
    members = np.array([0, 1, 2, 3, 5])
    assert np.all(demo_feature_counts(problem.batch, problem.demos)[members].sum(0) > 0)
    fit = fit_reward(problem.batch, problem.demos, members, prior_scale)
    assert fit.converged
    sub_b, sub_d = problem.batch.subset(members), problem.demos.subset(members)
    ev = evaluate_pairs(sub_b, fit.theta[None], demos=sub_d)
    # stationary: the demonstrations' feature counts match the policy's (less
    # the prior's pull), i.e. where the M-step's gradient ascent stops
    grad = (demo_feature_counts(sub_b, sub_d) - ev.feature_expectation).sum(axis=0)
    if prior_scale is not None:
        grad -= fit.theta / prior_scale**2
    assert np.max(np.abs(grad)) / sub_d.lengths.sum() < 1e-4
    assert fit.loglik == pytest.approx(ev.loglik.sum())

    # the objective is concave: no nearby reward has a larger value
    def objective(theta):
        e = evaluate_pairs(sub_b, theta[None], want_features=False)
        value = theta @ demo_feature_counts(sub_b, sub_d).sum(axis=0) - e.log_z.sum()
        return value - (
            0 if prior_scale is None else theta @ theta / (2 * prior_scale**2)
        )

    best = objective(fit.theta)
    rng = np.random.default_rng(0)
    for _ in range(5):
        assert objective(fit.theta + 0.05 * rng.normal(size=fit.theta.size)) < best
