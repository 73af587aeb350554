"""The exact causal gradient against finite differences of the reported likelihood."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from bcirl import (
    Demonstrations,
    MDPBatch,
    evaluate_pairs,
    softvi,
    trajectory_loglik,
)
from bcirl.causal import (
    causal_gradient,
    causal_gradient_hessian_terms,
    causal_hessian,
    causal_hessian_terms,
    causal_terms,
    compile_kernels,
    policy_chunks,
    stored_causal_terms,
)
from bcirl.mdp import Features, Transitions
from bcirl.softvi import demo_feature_counts
from tests.test_softvi import make_batch, random_mdp


def _fd(batch, demos, theta, eps=1e-6):
    out = np.zeros((demos.n_demos, theta.size))
    for k in range(theta.size):
        step = np.zeros(theta.size)
        step[k] = eps
        up = trajectory_loglik(batch, demos, theta + step)[:, 0]
        down = trajectory_loglik(batch, demos, theta - step)[:, 0]
        out[:, k] = (up - down) / (2 * eps)
    return out


def _unlikely_path(rng, p, start, n_steps):
    """A path whose next states are the *least* likely successors (never P's)."""
    states, actions = [start], []
    for _ in range(n_steps):
        s = states[-1]
        a = int(rng.integers(p.shape[1]))
        nz = np.flatnonzero(p[s, a] > 0)
        actions.append(a)
        states.append(int(nz[np.argmin(p[s, a, nz])]))
    return np.array(states), np.array(actions)


@pytest.mark.parametrize("discount", [1.0, 0.9])
@pytest.mark.parametrize("short", [False, True])
def test_causal_gradient_matches_finite_differences(rng, discount, short):
    """Observed next states that do not follow P: the MaxEnt gradient is off,
    the causal gradient is the derivative of the reported log-likelihood.
    ``short``: the demonstration ends before the horizon."""
    p = random_mdp(rng, n_states=6, n_actions=3)
    horizon = 6
    batch, _ = make_batch(rng, p, horizon, discount=discount, start=0)
    theta = rng.normal(size=4)
    states, actions = _unlikely_path(rng, p, 0, horizon - 2 if short else horizon)
    demos = Demonstrations.from_lists([states], [actions])
    cg = causal_gradient(batch, demos, theta[None])
    fd = _fd(batch, demos, theta)
    np.testing.assert_allclose(cg.grad, fd, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(cg.loglik, trajectory_loglik(batch, demos, theta)[:, 0])
    fe = evaluate_pairs(batch, theta).feature_expectation
    maxent = demo_feature_counts(batch, demos) - fe
    assert np.max(np.abs(maxent - fd)) > 1e-3  # the test can tell the two apart


def test_deterministic_dynamics_give_the_maxent_gradient(rng):
    """Every observed next state the predicted one: the injections cancel."""
    n_states, n_actions, horizon = 7, 3, 5
    succ = rng.integers(0, n_states, size=(n_states, n_actions))
    p = np.zeros((n_states, n_actions, n_states))
    p[np.arange(n_states)[:, None], np.arange(n_actions)[None, :], succ] = 1.0
    batch, _ = make_batch(rng, p, horizon, discount=0.95)
    states, actions = [0], []
    for _ in range(horizon):
        actions.append(int(rng.integers(n_actions)))
        states.append(int(succ[states[-1], actions[-1]]))
    demos = Demonstrations.from_lists([np.array(states)], [np.array(actions)])
    theta = rng.normal(size=(2, 4))
    cg = causal_gradient(batch, demos, theta)
    ev = evaluate_pairs(batch, theta)
    maxent = demo_feature_counts(batch, demos)[0] - ev.feature_expectation
    np.testing.assert_allclose(cg.grad, maxent, rtol=1e-12, atol=1e-12)


def test_batches_of_pairs_and_windows_match_one_at_a_time(rng):
    """Several MDPs and clusters at once, and a windowed batch (log-likelihoods
    and gradients summed over each demonstration's windows)."""
    p = random_mdp(rng, n_states=6, n_actions=2)
    n_mdps, horizon = 4, 5
    phi = rng.normal(size=(n_mdps, 1, 6, 2, 3))
    starts = rng.integers(0, 6, size=n_mdps)
    batch = MDPBatch(
        Transitions.from_dense(p),
        Features.from_dense_array(phi),
        starts,
        [horizon] * n_mdps,
        1.0,
    )
    paths = [_unlikely_path(rng, p, int(s), horizon) for s in starts]
    demos = Demonstrations.from_lists([s for s, _ in paths], [a for _, a in paths])
    thetas = rng.normal(size=(3, 3))
    cg = causal_gradient(batch, demos, thetas)
    for b in range(n_mdps):
        one_b = batch.subset(np.array([b]))
        one_d = demos.subset(np.array([b]))
        for c in range(3):
            np.testing.assert_allclose(
                cg.grad[b * 3 + c],
                _fd(one_b, one_d, thetas[c])[0],
                rtol=1e-6,
                atol=1e-7,
            )
    # windows: MDPs 0-1 are the windows of demonstration 0, 2-3 of demonstration 1
    segments = np.array([0, 2, 4])
    w_batch = MDPBatch(
        batch.transitions,
        batch.features,
        starts,
        [horizon] * n_mdps,
        1.0,
        segments=segments,
    )
    w_demos = Demonstrations(demos.states, demos.actions, demos.lengths, segments)
    w = causal_gradient(w_batch, w_demos, thetas)
    per = cg.grad.reshape(2, 2, 3, 3).sum(axis=1).reshape(6, 3)
    np.testing.assert_allclose(w.grad, per, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(w.loglik, cg.loglik.reshape(2, 2, 3).sum(axis=1).ravel())
    ev = evaluate_pairs(w_batch, thetas, demos=w_demos, keep_policies=True)
    terms = stored_causal_terms(w_batch, w_demos, ev.policies, np.arange(6))
    np.testing.assert_allclose(
        demo_feature_counts(w_batch, w_demos)[np.repeat(np.arange(2), 3)] + terms,
        w.grad,
        rtol=1e-12,
        atol=1e-12,
    )


@pytest.mark.parametrize("discount", [1.0, 0.9])
@pytest.mark.parametrize("short", [False, True])
def test_causal_hessian_matches_second_differences_of_the_likelihood(
    rng, discount, short
):
    """The exact Hessian against second differences of the reported
    log-likelihood, on paths whose next states never follow P."""
    p = random_mdp(rng, n_states=6, n_actions=3)
    horizon = 6
    batch, _ = make_batch(rng, p, horizon, discount=discount, start=0)
    theta = rng.normal(size=4)
    paths = [_unlikely_path(rng, p, 0, horizon - 2 if short else horizon)]
    paths.append(_unlikely_path(rng, p, 0, horizon))
    demos = Demonstrations.from_lists([s for s, _ in paths], [a for _, a in paths])
    batch = batch.subset(np.array([0, 0]))

    def f(t):
        return trajectory_loglik(batch, demos, t)[:, 0].sum()

    eps, d = 1e-3, theta.size
    fd = np.zeros((d, d))
    for k in range(d):
        for m in range(d):
            ek, em = eps * np.eye(d)[k], eps * np.eye(d)[m]
            fd[k, m] = (
                f(theta + ek + em)
                - f(theta + ek - em)
                - f(theta - ek + em)
                + f(theta - ek - em)
            ) / (4 * eps**2)
    hess = causal_hessian(batch, demos, theta)
    np.testing.assert_allclose(hess, fd, rtol=1e-4, atol=1e-5)
    assert np.abs(hess).max() > 1e-2  # not trivially zero


def test_causal_hessian_of_windows_sums_to_the_whole(rng):
    """A windowed batch's Hessian is the sum of its windows' (the flat path)."""
    p = random_mdp(rng, n_states=6, n_actions=2)
    n_mdps, horizon = 4, 5
    phi = rng.normal(size=(n_mdps, 1, 6, 2, 3))
    starts = rng.integers(0, 6, size=n_mdps)
    args = (Transitions.from_dense(p), Features.from_dense_array(phi), starts)
    batch = MDPBatch(*args, [horizon] * n_mdps, 0.9)
    paths = [_unlikely_path(rng, p, int(s), horizon) for s in starts]
    demos = Demonstrations.from_lists([s for s, _ in paths], [a for _, a in paths])
    segments = np.array([0, 2, 4])
    w_batch = MDPBatch(*args, [horizon] * n_mdps, 0.9, segments=segments)
    w_demos = Demonstrations(demos.states, demos.actions, demos.lengths, segments)
    theta = rng.normal(size=3)
    whole = causal_hessian(batch, demos, theta)
    np.testing.assert_allclose(
        causal_hessian(w_batch, w_demos, theta), whole, rtol=1e-12, atol=1e-12
    )
    parts = [
        causal_hessian(batch.subset(np.array([b])), demos.subset(np.array([b])), theta)
        for b in range(n_mdps)
    ]
    np.testing.assert_allclose(sum(parts), whole, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("windowed", [False, True])
def test_policies_kept_in_chunks_give_the_same_figures(rng, monkeypatch, windowed):
    """Above POLICY_BYTES the gradient and Hessian run in chunks, bit for bit."""
    p = random_mdp(rng, n_states=8, n_actions=3)
    n_mdps, horizon = 6, 5
    phi = rng.normal(size=(n_mdps, 1, 8, 3, 4))
    starts = rng.integers(0, 8, size=n_mdps)
    segments = np.array([0, 2, 3, 6]) if windowed else None
    batch = MDPBatch(
        Transitions.from_dense(p),
        Features.from_dense_array(phi),
        starts,
        [horizon] * n_mdps,
        0.9,
        segments=segments,
    )
    paths = [_unlikely_path(rng, p, int(s), horizon) for s in starts]
    demos = Demonstrations.from_lists([s for s, _ in paths], [a for _, a in paths])
    demos = Demonstrations(demos.states, demos.actions, demos.lengths, segments)
    thetas = rng.normal(size=(3, 4))
    pairs = (np.array([0, 0, 1, 2, 2, 1, 0]), np.array([0, 2, 1, 0, 1, 2, 1]))
    pairs = tuple(q[: 2 * batch.n_mdps] for q in pairs)
    whole = causal_terms(batch, demos, thetas, *pairs)
    whole_h = causal_hessian_terms(batch, demos, thetas[1])
    whole_g = causal_gradient(batch, demos, thetas[1][None]).grad

    def both_at_once_is_the_two_calls():
        # one backward pass for both: bit for bit the two calls' figures
        g, h = causal_gradient_hessian_terms(batch, demos, thetas[1])
        assert g.shape == (demos.n_demos, 4) and np.abs(g).max() > 0
        np.testing.assert_array_equal(g, whole_g)
        np.testing.assert_array_equal(h, whole_h)

    both_at_once_is_the_two_calls()
    size = batch.reachable_counts()[pairs[0]] * batch.n_actions * 8
    # a budget of about two pairs, then of less than one pair
    for budget in (int(size[:2].sum()), int(size.min()) - 1):
        monkeypatch.setattr(softvi, "POLICY_BYTES", budget)
        chunks = policy_chunks(batch, pairs[0])
        assert len(chunks) > 1 and chunks[0][0] == 0
        assert chunks[-1][1] == pairs[0].size
        assert all(a[1] == b[0] for a, b in zip(chunks, chunks[1:], strict=False))
        for lo, hi in chunks:
            assert hi - lo == 1 or size[lo:hi].sum() <= budget
        got = causal_terms(batch, demos, thetas, *pairs)
        np.testing.assert_array_equal(got.loglik, whole.loglik)
        np.testing.assert_array_equal(got.grad, whole.grad)
        np.testing.assert_array_equal(
            causal_hessian_terms(batch, demos, thetas[1]), whole_h
        )
        both_at_once_is_the_two_calls()


def test_threaded_and_serial_causal_terms_agree(rng, monkeypatch):
    # the signed forward pass runs rows on threads, balanced by their work:
    # every row's figures must be bitwise those of the serial build
    p = random_mdp(rng, n_states=9, n_actions=3)
    phi = rng.normal(size=(6, 7, 9, 3, 4))
    batch = MDPBatch(
        Transitions.from_dense(p), Features.from_dense_array(phi), np.arange(6), [7] * 6
    )
    states, actions = [], []
    for b in range(6):
        s_seq, a_seq = _unlikely_path(rng, p, b, 4 + b % 3)
        states.append(s_seq)
        actions.append(a_seq)
    demos = Demonstrations.from_lists(states, actions)
    ev = evaluate_pairs(batch, rng.normal(size=(3, 4)), demos=demos, keep_policies=True)
    which = np.array([17, 2, 9, 0, 11, 5, 14])
    monkeypatch.setattr(softvi, "PARALLEL_MIN_UPDATES", 10**12)
    serial = stored_causal_terms(batch, demos, ev.policies, which)
    monkeypatch.setattr(softvi, "PARALLEL_MIN_UPDATES", 0)
    threads = numba.get_num_threads()
    numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
    try:
        threaded = stored_causal_terms(batch, demos, ev.policies, which)
    finally:
        numba.set_num_threads(threads)
    assert np.abs(serial).max() > 0
    np.testing.assert_array_equal(serial, threaded)
    one_by_one = [stored_causal_terms(batch, demos, ev.policies, [w]) for w in which]
    np.testing.assert_array_equal(serial, np.concatenate(one_by_one))


def test_the_hessian_is_the_same_on_one_and_two_threads(rng):
    """The Hessian's rows run on the kernel threads, split by work: every
    demonstration's figures bitwise those of one thread, and of its own."""
    p = random_mdp(rng, n_states=9, n_actions=3)
    horizons = [7, 2, 7, 5, 1, 6]
    phi = rng.normal(size=(6, 7, 9, 3, 4))
    feats = Features.from_dense_array(phi)
    batch = MDPBatch(Transitions.from_dense(p), feats, np.arange(6), horizons)
    paths = [_unlikely_path(rng, p, b, h) for b, h in enumerate(horizons)]
    demos = Demonstrations.from_lists([s for s, _ in paths], [a for _, a in paths])
    theta = rng.normal(size=4)
    threads = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = causal_hessian_terms(batch, demos, theta)
        numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
        two = causal_hessian_terms(batch, demos, theta)
    finally:
        numba.set_num_threads(threads)
    assert np.abs(one).max() > 0
    np.testing.assert_array_equal(one, two)
    alone = []
    for b in range(6):
        idx = np.array([b])
        alone.append(causal_hessian_terms(batch.subset(idx), demos.subset(idx), theta))
    np.testing.assert_array_equal(one, np.concatenate(alone))


def test_compile_kernels_runs_the_signed_passes_and_changes_nothing(rng):
    p = random_mdp(rng, n_states=6, n_actions=3)
    batch, _ = make_batch(rng, p, horizon=4)
    s_seq, a_seq = _unlikely_path(rng, p, 0, 3)
    demos = Demonstrations.from_lists([s_seq], [a_seq])
    theta = rng.normal(size=(1, batch.n_features))
    before = causal_gradient(batch, demos, theta)
    compile_kernels(batch, demos)
    after = causal_gradient(batch, demos, theta)
    np.testing.assert_array_equal(before.grad, after.grad)
    assert np.abs(after.grad).max() > 0
