"""The M-step (:mod:`bcirl.estimators.mstep`): gradient steps and their limit."""

from __future__ import annotations

import numpy as np
import pytest

from bcirl.causal import causal_gradient
from bcirl.estimators.mstep import StepRule, fit_reward, m_step
from bcirl.gridworld import make_problem
from bcirl.softvi import demo_feature_counts, evaluate_pairs, trajectory_loglik


@pytest.mark.parametrize("prior_scale", [None, 0.5])
def test_fit_reward_reaches_the_m_step_fixed_point(prior_scale):
    # without a prior the optimum is finite only if the demonstrations visit
    # every macro-cell: long ones
    problem = make_problem(np.random.default_rng(5), 2, 4, horizon=150)
    members = np.array([0, 1, 2, 3, 5])
    assert np.all(demo_feature_counts(problem.batch, problem.demos)[members].sum(0) > 0)
    fit = fit_reward(problem.batch, problem.demos, members, prior_scale)
    assert fit.converged
    sub_b, sub_d = problem.batch.subset(members), problem.demos.subset(members)
    cg = causal_gradient(sub_b, sub_d, fit.theta[None])
    # stationary: the exact gradient of the log-likelihood (less the prior's
    # pull) vanishes, i.e. where the M-step's gradient ascent stops
    grad = cg.grad.sum(axis=0)
    if prior_scale is not None:
        grad -= fit.theta / prior_scale**2
    assert np.max(np.abs(grad)) / sub_d.lengths.sum() < 1e-4
    assert fit.loglik == pytest.approx(cg.loglik.sum())
    # the gridworld's moves fail at random: the MaxEnt dual's gradient differs
    ev = evaluate_pairs(sub_b, fit.theta[None])
    dual = (demo_feature_counts(sub_b, sub_d) - ev.feature_expectation).sum(axis=0)
    assert np.max(np.abs(dual - cg.grad.sum(axis=0))) > 1e-2

    # a maximum of the log-likelihood: no nearby reward has a larger value
    def objective(theta):
        ll = trajectory_loglik(sub_b, sub_d, theta[None]).sum()
        return ll - (0 if prior_scale is None else theta @ theta / (2 * prior_scale**2))

    best = objective(fit.theta)
    rng = np.random.default_rng(0)
    for _ in range(5):
        assert objective(fit.theta + 0.05 * rng.normal(size=fit.theta.size)) < best


def test_fit_reward_needs_a_demonstration():
    problem = make_problem(np.random.default_rng(1), 1, 2, horizon=10)
    with pytest.raises(ValueError, match="at least one"):
        fit_reward(problem.batch, problem.demos, np.array([], dtype=np.int64))


def test_m_step_with_the_e_step_policies_is_the_m_step_without():
    problem = make_problem(np.random.default_rng(2), 2, 3, horizon=30)
    batch, demos = problem.batch, problem.demos
    n = demos.n_demos
    phi = demo_feature_counts(batch, demos)
    rng = np.random.default_rng(3)
    cand = rng.normal(size=(4, batch.n_features))  # columns of the E-step
    column = np.array([0, 2, 3])  # the candidates that kept a seat
    seat = np.zeros((n, 3))
    seat[np.arange(n), np.arange(n) % 3] = 1.0
    sizes = seat.sum(axis=0)
    ev = evaluate_pairs(batch, cand, demos=demos, keep_policies=True)
    rule = StepRule(2, 0.5, 0.3)
    mean_h = float(np.mean(demos.lengths))
    args = (batch, demos, phi, mean_h, rule, cand[column], seat, sizes)
    stored = m_step(*args, (ev.policies, column, cand.shape[0]))
    fresh = m_step(*args)
    np.testing.assert_allclose(stored.thetas, fresh.thetas, rtol=1e-12)
    np.testing.assert_allclose(stored.diff, fresh.diff, rtol=1e-12, atol=1e-12)
    assert stored.grad_norm == pytest.approx(fresh.grad_norm, rel=1e-12)
    np.testing.assert_array_equal(stored.pair_i, np.arange(n))
    np.testing.assert_array_equal(stored.pair_j, np.arange(n) % 3)


def test_fit_reward_preconditioned_by_the_fisher_information_meets_the_same_optimum():
    from bcirl.estimators.evidence import fisher_information

    problem = make_problem(np.random.default_rng(5), 2, 4, horizon=60)
    members = np.arange(problem.demos.n_demos)
    prior, d = 0.5, problem.batch.n_features
    args = (problem.batch, problem.demos, members, prior)
    # curvature = I: plain L-BFGS in theta's own coordinates
    plain = fit_reward(*args, gtol=1e-9, curvature=np.eye(d))
    assert plain.converged
    curvature = fisher_information(problem.batch, problem.demos, members, plain.theta)
    curvature += np.eye(d) / prior**2
    start = np.full(d, 0.3)
    pre = fit_reward(*args, start, 1e-7, curvature=curvature)
    cold = fit_reward(*args, start, 1e-7, curvature=np.eye(d))
    two_stage = fit_reward(*args, start, 1e-7)  # the default: Hessian on the way
    sub_b, sub_d = problem.batch.subset(members), problem.demos.subset(members)
    for fit in (pre, cold, two_stage):
        assert fit.converged
        # the stopping rule is on theta's own per-step gradient, whatever
        # the coordinates L-BFGS works in
        grad = causal_gradient(sub_b, sub_d, fit.theta[None]).grad.sum(axis=0)
        grad -= fit.theta / prior**2
        assert np.max(np.abs(grad)) / sub_d.steps.sum() <= 1e-7
        np.testing.assert_allclose(fit.theta, plain.theta, atol=1e-4)
    # the exact curvature makes the objective an isotropic quadratic near
    # the optimum: far fewer iterations
    assert pre.iterations < cold.iterations
    # a curvature with a direction of negative curvature (as the causal
    # Hessian can have) is floored, not refused: the same optimum
    lam, vec = np.linalg.eigh(curvature)
    lam[0] = -lam[-1]
    indefinite = fit_reward(*args, start, 1e-7, curvature=(vec * lam) @ vec.T)
    assert indefinite.converged
    np.testing.assert_allclose(indefinite.theta, plain.theta, atol=1e-4)


def test_fit_reward_gives_up_when_asked_and_reports_the_models_rise():
    """``give_up`` sees the log posterior and the rise ``g' C^-1 g / 2`` of
    the curvature's quadratic model where it is asked; never giving up is
    the plain fit bit for bit, giving up stops after GIVE_UP_AFTER
    iterations, and a fit without a curvature refuses it."""
    from bcirl.estimators.evidence import fisher_information
    from bcirl.estimators.mstep import GIVE_UP_AFTER

    problem = make_problem(np.random.default_rng(5), 2, 4, horizon=60)
    members = np.arange(problem.demos.n_demos)
    prior, d = 0.5, problem.batch.n_features
    args = (problem.batch, problem.demos, members, prior)
    start = np.full(d, 0.3)
    curvature = fisher_information(problem.batch, problem.demos, members, start)
    curvature += np.eye(d) / prior**2
    plain = fit_reward(*args, start, 1e-7, curvature=curvature)
    asked: list[tuple[float, float]] = []

    def never(value: float, rise: float) -> bool:
        asked.append((value, rise))
        return False

    kept = fit_reward(*args, start, 1e-7, curvature=curvature, give_up=never)
    np.testing.assert_array_equal(kept.theta, plain.theta)
    assert not kept.abandoned and kept.converged
    assert len(asked) == kept.iterations - GIVE_UP_AFTER  # not at convergence
    stopped = fit_reward(
        *args, start, 1e-7, curvature=curvature, give_up=lambda v, r: True
    )
    assert stopped.abandoned and not stopped.converged
    assert stopped.iterations == GIVE_UP_AFTER
    # the value and the rise it was given, recomputed at the theta it stopped at
    sub_b, sub_d = problem.batch.subset(members), problem.demos.subset(members)
    grad = causal_gradient(sub_b, sub_d, stopped.theta[None]).grad.sum(axis=0)
    grad -= stopped.theta / prior**2
    value = stopped.loglik - stopped.theta @ stopped.theta / (2 * prior**2)
    seen: list[tuple[float, float]] = []

    def at_once(value: float, rise: float) -> bool:
        seen.append((value, rise))
        return True

    fit_reward(*args, start, 1e-7, curvature=curvature, give_up=at_once)
    assert seen[0][0] == pytest.approx(value, abs=1e-9)
    assert seen[0][1] == pytest.approx(
        0.5 * grad @ np.linalg.solve(curvature, grad), rel=1e-6
    )
    with pytest.raises(ValueError, match="curvature"):
        fit_reward(*args, start, 1e-7, give_up=never)
