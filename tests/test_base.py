"""The estimators' shared conventions (:mod:`bcirl.estimators._base`).

scikit-learn's estimator API (``get_params``/``set_params``, ``clone``,
``NotFittedError``), ``random_state``, and the posterior of Eq. 5.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import logsumexp
from sklearn.base import clone
from sklearn.exceptions import NotFittedError

from bcirl.estimators import DPMBIRL, MaxEntIRL, NonparametricBCIRL, ParametricBCIRL
from bcirl.estimators._base import as_generator, mixture_loglik, posterior

#: every estimator with non-default parameters, and a short fit's settings
ESTIMATORS = [
    (MaxEntIRL, dict(prior_scale=0.5, max_iter=4)),
    (ParametricBCIRL, dict(n_clusters=3, max_iter=4, init_scale=0.5)),
    (NonparametricBCIRL, dict(alpha=2.0, n_fresh=2, max_iter=4, min_iter=4)),
    (DPMBIRL, dict(alpha=2.0, n_iter=4, n_mh_steps=1)),
]
RANDOM = [(cls, kw) for cls, kw in ESTIMATORS if cls is not MaxEntIRL]


@pytest.mark.parametrize(("cls", "params"), ESTIMATORS)
def test_get_params_set_params_and_clone_round_trip(cls, params):
    est = cls(**params)
    got = est.get_params()
    assert set(got) == set(cls().get_params())
    assert {k: got[k] for k in params} == params
    copy = clone(est)
    assert copy is not est and copy.get_params() == got
    other = cls().set_params(**params)
    assert other.get_params() == got
    assert not hasattr(copy, "labels_")


@pytest.mark.parametrize(("cls", "params"), ESTIMATORS)
def test_predict_before_fit_raises_not_fitted(cls, params, three_styles):
    batch, demos, _ = three_styles(np.random.default_rng(0), n_per=1, horizon=5)
    est = cls(**params)
    for method in (est.predict, est.predict_proba, est.predict_log_likelihood):
        with pytest.raises(NotFittedError):
            method(batch, demos)


@pytest.mark.parametrize(("cls", "params"), RANDOM)
def test_random_state_int_and_generator_give_the_same_fit(cls, params, three_styles):
    batch, demos, _ = three_styles(np.random.default_rng(1), n_per=2, horizon=8)
    by_int = cls(random_state=7, **params).fit(batch, demos)
    gen = np.random.default_rng(7)
    by_gen = cls(random_state=gen, **params).fit(batch, demos)
    np.testing.assert_array_equal(by_int.labels_, by_gen.labels_)
    np.testing.assert_array_equal(by_int.reward_weights_, by_gen.reward_weights_)
    np.testing.assert_array_equal(by_int.demo_loglik_, by_gen.demo_loglik_)
    assert [h.loglik for h in by_int.history_] == [h.loglik for h in by_gen.history_]
    # the generator itself was used, and advanced
    assert gen.bit_generator.state != np.random.default_rng(7).bit_generator.state
    # an int fit is reproducible; clones fit the same
    again = clone(by_int).fit(batch, demos)
    np.testing.assert_array_equal(again.reward_weights_, by_int.reward_weights_)
    proba = by_int.predict_proba(batch, demos)
    np.testing.assert_allclose(proba.sum(axis=1), 1.0)
    np.testing.assert_array_equal(
        by_int.predict(batch, demos), np.argmax(proba, axis=1)
    )


def test_as_generator_seeds_or_passes_a_generator_through():
    gen = np.random.default_rng(3)
    assert as_generator(gen) is gen
    assert as_generator(3).random() == np.random.default_rng(3).random()
    assert isinstance(as_generator(None), np.random.Generator)


def test_posterior_and_mixture_loglik_follow_eq_5():
    rng = np.random.default_rng(4)
    loglik = rng.normal(-50.0, 10.0, size=(6, 3))
    weights = np.array([0.5, 0.5, 0.0])  # an empty cluster gets no mass
    beta = posterior(loglik, weights)
    joint = loglik[:, :2] + np.log(weights[:2])
    expect = np.exp(joint - logsumexp(joint, axis=1, keepdims=True))
    np.testing.assert_allclose(beta[:, :2], expect)
    np.testing.assert_array_equal(beta[:, 2], 0.0)
    assert mixture_loglik(loglik, weights) == pytest.approx(
        np.mean(logsumexp(joint, axis=1))
    )


@pytest.mark.parametrize("value", [0.0, -1.0, float("inf"), float("nan")])
@pytest.mark.parametrize("cls", [NonparametricBCIRL, DPMBIRL])
def test_alpha_must_be_a_finite_positive_number(cls, value, three_styles):
    batch, demos, _ = three_styles(np.random.default_rng(0), n_per=1, horizon=5)
    with pytest.raises(ValueError, match="alpha must be a finite number > 0"):
        cls(alpha=value).fit(batch, demos)


@pytest.mark.parametrize(("cls", "params"), ESTIMATORS)
def test_callback_sees_every_iteration_and_changes_nothing(cls, params, three_styles):
    batch, demos, _ = three_styles(np.random.default_rng(2), n_per=2, horizon=8)
    seed = {} if cls is MaxEntIRL else {"random_state": 5}
    plain = cls(**params, **seed).fit(batch, demos)
    seen = []
    watched = cls(**params, **seed).fit(batch, demos, callback=seen.append)
    # one call per iteration, in order, with the iteration's own record
    assert [s.iteration for s in seen] == list(range(1, len(plain.history_) + 1))
    assert seen == watched.history_[: len(seen)]
    # the fit is the same with and without it, and it is no parameter
    np.testing.assert_array_equal(watched.reward_weights_, plain.reward_weights_)
    np.testing.assert_array_equal(watched.labels_, plain.labels_)
    assert "callback" not in watched.get_params()
