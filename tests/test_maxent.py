"""MaxEnt IRL (:mod:`bcirl.estimators.maxent`) on a problem with a known answer."""

from __future__ import annotations

import numpy as np
import pytest

from bcirl import Demonstrations, Features, MaxEntIRL, evaluate_pairs
from bcirl.causal import causal_gradient
from bcirl.gridworld import gridworld_transitions, macro_cell_features
from bcirl.softvi import demo_feature_counts


def test_maxent_matches_expert_feature_expectations(rng, sample_demos):
    tr = gridworld_transitions(5, 0.2)
    feats = Features(
        macro_cell_features(5, 1).indicator, np.zeros((1, 1, 25, 4, 0)), 25
    )
    true = np.where(rng.random(25) < 0.7, 0.0, rng.uniform(-1, 1, 25))[None]
    horizon, n = 15, 300
    starts = rng.integers(0, 25, size=n)
    batch, demos = sample_demos(rng, tr, feats, true, np.zeros(n, int), horizon, starts)
    est = MaxEntIRL(tol=1e-7).fit(batch, demos)
    assert est.converged_
    # optimality: the exact gradient of the log-likelihood vanishes ...
    grad = causal_gradient(batch, demos, est.reward_weights_).grad.mean(0)
    assert np.max(np.abs(grad)) / horizon < 1e-5
    # ... which matches the demonstrations' feature counts up to the slips'
    # zero-mean noise, and so the expert's expectation up to sampling error
    learned = evaluate_pairs(batch, est.reward_weights_).feature_expectation.mean(0)
    expert = evaluate_pairs(batch, true).feature_expectation.mean(0)
    empirical = demo_feature_counts(batch, demos).mean(0)
    assert np.max(np.abs(learned - empirical)) / horizon < 0.01
    assert np.max(np.abs(learned - expert)) / horizon < 0.02
    assert est.history_[-1].loglik > est.history_[0].loglik


def test_maxent_rejects_demonstrations_that_do_not_fit(rng, three_styles):
    batch, demos, _ = three_styles(rng, n_per=2, horizon=5)
    with pytest.raises(ValueError, match="demonstrations for"):
        MaxEntIRL().fit(batch, demos.subset(np.arange(3)))
    bad = Demonstrations(demos.states.copy(), demos.actions.copy(), demos.lengths)
    bad.states[0, 1] = (bad.states[0, 0] + 20) % batch.n_states  # impossible jump
    with pytest.raises(ValueError, match="probability 0"):
        MaxEntIRL().fit(batch, bad)
