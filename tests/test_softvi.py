"""Soft value iteration, occupancy and likelihoods against brute force."""

from __future__ import annotations

import itertools
import os
import subprocess
import sys
from pathlib import Path

import numba
import numpy as np
import pytest
from scipy.special import logsumexp

from bcirl import (
    Demonstrations,
    Features,
    MDPBatch,
    Transitions,
    _kernels,
    demo_feature_counts,
    discounted_occupancy,
    discounted_soft_value_iteration,
    evaluate_pairs,
    occupancy,
    policy,
    softvi,
    trajectory_loglik,
)
from bcirl import reference as ref
from bcirl.softvi import sample_trajectory, stored_feature_expectations


def random_mdp(rng, n_states=5, n_actions=3, sparsity=3.0):
    p = rng.random((n_states, n_actions, n_states)) ** sparsity
    p[p < 0.05] = 0.0
    p[np.arange(n_states), :, np.arange(n_states)] += 0.1  # every row non-empty
    return p / p.sum(axis=2, keepdims=True)


def make_batch(rng, p, horizon, n_features=4, start=0, discount=1.0, time_varying=True):
    n_states, n_actions, _ = p.shape
    n_t = horizon if time_varying else 1
    phi = rng.normal(size=(1, n_t, n_states, n_actions, n_features))
    feats = Features.from_dense_array(phi)
    batch = MDPBatch(Transitions.from_dense(p), feats, [start], [horizon], discount)
    return batch, phi[0]


def all_trajectories(p, horizon, start):
    """Every (states, actions) path of non-zero probability from ``start``."""
    n_states, n_actions, _ = p.shape
    paths = [([start], [])]
    for _ in range(horizon):
        new = []
        for states, actions in paths:
            s = states[-1]
            for a in range(n_actions):
                for s2 in np.flatnonzero(p[s, a] > 0):
                    new.append((states + [int(s2)], actions + [a]))
        paths = new
    return paths


def deterministic_mdp(rng, n_states, n_actions):
    """``p[s, a, s']``: every action leads to one random successor."""
    succ = rng.integers(0, n_states, size=(n_states, n_actions))
    p = np.zeros((n_states, n_actions, n_states))
    p[np.arange(n_states)[:, None], np.arange(n_actions)[None, :], succ] = 1.0
    return p


def test_deterministic_log_partition_is_brute_force(rng):
    """With deterministic transitions V_0(start) = log sum_tau exp(R(tau))."""
    n_states, n_actions, horizon = 4, 2, 4
    p = deterministic_mdp(rng, n_states, n_actions)
    batch, phi = make_batch(rng, p, horizon, start=1, discount=0.8)
    theta = rng.normal(size=4) * 2
    returns = []
    for states, actions in all_trajectories(p, horizon, 1):
        returns.append(
            sum(
                0.8**t * phi[t, s, a] @ theta
                for t, (s, a) in enumerate(zip(states, actions, strict=False))
            )
        )
    ev = evaluate_pairs(batch, theta)
    assert ev.log_z[0] == pytest.approx(logsumexp(returns), rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("discount", [1.0, 0.9, 0.5])
def test_occupancy_loglik_and_features_match_enumeration(rng, discount):
    p = random_mdp(rng)
    horizon = 3
    batch, phi = make_batch(rng, p, horizon, start=2, discount=discount)
    theta = rng.normal(size=4)
    pi = policy(batch, 0, theta)
    fe_enum = np.zeros(4)
    visit = np.zeros((horizon, 5, 3))
    total = 0.0
    for states, actions in all_trajectories(p, horizon, 2):
        prob = np.prod(
            [
                pi[t, s, a] * p[s, a, states[t + 1]]
                for t, (s, a) in enumerate(zip(states, actions, strict=False))
            ]
        )
        total += prob
        for t, (s, a) in enumerate(zip(states, actions, strict=False)):
            visit[t, s, a] += prob
            fe_enum += prob * discount**t * phi[t, s, a]
        demos = Demonstrations.from_lists([np.array(states)], [np.array(actions)])
        if prob > 1e-3:
            ll = trajectory_loglik(batch, demos, theta)[0, 0]
            assert ll == pytest.approx(np.log(prob), rel=1e-10)
    assert total == pytest.approx(1.0, abs=1e-12)
    ev = evaluate_pairs(batch, theta)
    np.testing.assert_allclose(ev.feature_expectation[0], fe_enum, atol=1e-12)
    np.testing.assert_allclose(occupancy(batch, 0, pi), visit, atol=1e-12)


@pytest.mark.parametrize("discount", [1.0, 0.95, 0.7, 0.3])
def test_kernels_match_dense_reference(rng, discount):
    p = random_mdp(rng, n_states=9, n_actions=4)
    horizon = 12
    batch, phi = make_batch(rng, p, horizon, start=3, discount=discount)
    theta = rng.normal(size=4) * 3
    reward = (discount ** np.arange(horizon))[:, None, None] * (phi @ theta)
    value, log_pi = ref.soft_value_iteration(p, reward)
    d_tsa = ref.occupancy(p, log_pi, 3)
    pi = policy(batch, 0, theta)
    reach = d_tsa.sum(axis=2) > 0
    np.testing.assert_allclose(pi[reach], np.exp(log_pi)[reach], atol=1e-12)
    ev = evaluate_pairs(batch, theta)
    np.testing.assert_allclose(
        ev.feature_expectation[0],
        ref.feature_expectation(d_tsa, phi, discount),
        atol=1e-10,
    )
    assert ev.log_z[0] == pytest.approx(value[0, 3], rel=1e-12)


@pytest.mark.parametrize("discount", [1.0, 0.9, 0.6])
def test_occupancy_sums_to_horizon_and_policy_normalised(rng, discount):
    p = random_mdp(rng, n_states=8, n_actions=3)
    horizon = 10
    batch, _ = make_batch(rng, p, horizon, discount=discount)
    pi = policy(batch, 0, rng.normal(size=4) * 5)
    np.testing.assert_allclose(pi.sum(axis=2), 1.0, atol=1e-12)
    d_tsa = occupancy(batch, 0, pi)
    np.testing.assert_allclose(d_tsa.sum(axis=(1, 2)), 1.0, atol=1e-12)
    assert d_tsa.sum() == pytest.approx(horizon)
    discounted = (discount ** np.arange(horizon)) @ d_tsa.sum(axis=(1, 2))
    assert discounted == pytest.approx(
        (1 - discount**horizon) / (1 - discount) if discount < 1 else horizon
    )


def _fd_gradient(batch, demos, theta, eps=1e-6):
    numeric = np.zeros(theta.shape[0])
    for k in range(theta.shape[0]):
        step = np.zeros(theta.shape[0])
        step[k] = eps
        up = trajectory_loglik(batch, demos, theta + step)[0, 0]
        down = trajectory_loglik(batch, demos, theta - step)[0, 0]
        numeric[k] = (up - down) / (2 * eps)
    return numeric


def test_gradient_matches_finite_differences_deterministic(rng):
    """With deterministic dynamics phi(tau) - E_pi[phi] is the exact gradient."""
    n_states, n_actions, horizon = 6, 3, 5
    p = deterministic_mdp(rng, n_states, n_actions)
    batch, _ = make_batch(rng, p, horizon, discount=0.9, start=0)
    theta = rng.normal(size=4)
    states, actions = [0], []
    for _ in range(horizon):
        a = int(rng.integers(n_actions))
        actions.append(a)
        states.append(int(np.argmax(p[states[-1], a])))
    demos = Demonstrations.from_lists([np.array(states)], [np.array(actions)])
    ev = evaluate_pairs(batch, theta, demos=demos)
    grad = demo_feature_counts(batch, demos)[0] - ev.feature_expectation[0]
    np.testing.assert_allclose(
        grad, _fd_gradient(batch, demos, theta), rtol=1e-6, atol=1e-8
    )


def test_gradient_is_exact_in_expectation_over_true_dynamics(rng):
    """Stochastic dynamics: for data whose next states follow P (any policy),
    E_data[phi(tau)] - E_pi[phi] equals the expected finite-difference gradient
    of log P(tau | theta); per trajectory they differ by a zero-mean term."""
    p = random_mdp(rng, n_states=4, n_actions=2)
    horizon = 3
    batch, _ = make_batch(rng, p, horizon, discount=0.9, start=0)
    theta = rng.normal(size=4)
    data_policy = rng.dirichlet(np.ones(2), size=(horizon, 4))
    ev = evaluate_pairs(batch, theta)
    expected_fd = np.zeros(4)
    expected_mce = np.zeros(4)
    for states, actions in all_trajectories(p, horizon, 0):
        weight = np.prod(
            [
                data_policy[t, s, a] * p[s, a, states[t + 1]]
                for t, (s, a) in enumerate(zip(states, actions, strict=False))
            ]
        )
        demos = Demonstrations.from_lists([np.array(states)], [np.array(actions)])
        expected_fd += weight * _fd_gradient(batch, demos, theta)
        expected_mce += weight * (
            demo_feature_counts(batch, demos)[0] - ev.feature_expectation[0]
        )
    np.testing.assert_allclose(expected_mce, expected_fd, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("scale", [1e2, 1e3])
def test_large_rewards_stay_finite_and_normalised(rng, scale):
    p = random_mdp(rng, n_states=10, n_actions=4)
    horizon = 20
    batch, _ = make_batch(rng, p, horizon)
    theta = rng.normal(size=4)
    theta *= scale / np.abs(theta).max()
    pi = policy(batch, 0, theta)
    assert np.all(np.isfinite(pi))
    np.testing.assert_allclose(pi.sum(axis=2), 1.0, atol=1e-12)
    states, actions = [0], []
    for t in range(horizon):
        a = int(np.argmax(pi[t, states[-1]]))
        actions.append(a)
        states.append(int(np.flatnonzero(p[states[-1], a] > 0)[0]))
    demos = Demonstrations.from_lists([np.array(states)], [np.array(actions)])
    ev = evaluate_pairs(batch, theta, demos=demos)
    assert np.all(np.isfinite(ev.feature_expectation))
    assert np.isfinite(ev.loglik[0]) and np.isfinite(ev.log_z[0])
    # the reward-scaled reference agrees (dense logsumexp is exact here too)
    phi = batch.features.to_dense_array()
    value, log_pi = ref.soft_value_iteration(p, phi @ theta)
    assert ev.log_z[0] == pytest.approx(value[0, 0], rel=1e-10)
    assert ev.loglik[0] == pytest.approx(
        ref.trajectory_loglik(p, log_pi, np.array(states), np.array(actions)), abs=1e-6
    )


def test_batched_pairs_equal_one_at_a_time(rng):
    p = random_mdp(rng, n_states=7, n_actions=3)
    n_mdps, horizon = 4, 6
    phi = rng.normal(size=(n_mdps, horizon, 7, 3, 4))
    ind = rng.integers(-1, 3, size=(n_mdps, horizon, 7, 3, 2)).astype(np.int16)
    feats = Features(ind, phi, 3)
    starts = rng.integers(0, 7, size=n_mdps)
    horizons = np.array([6, 3, 5, 1])
    batch = MDPBatch(Transitions.from_dense(p), feats, starts, horizons, 0.95)
    thetas = rng.normal(size=(3, 7))
    ev = evaluate_pairs(batch, thetas)
    for b in range(n_mdps):
        for c in range(3):
            one = evaluate_pairs(batch.subset(np.array([b])), thetas[c])
            np.testing.assert_allclose(
                ev.feature_expectation[b * 3 + c],
                one.feature_expectation[0],
                atol=1e-12,
            )
            dense = feats.to_dense_array(b)
            reward = (0.95 ** np.arange(horizons[b]))[:, None, None] * (
                dense[: horizons[b]] @ thetas[c]
            )
            value, log_pi = ref.soft_value_iteration(p, reward)
            d_tsa = ref.occupancy(p, log_pi, starts[b])
            fe = ref.feature_expectation(d_tsa, dense[: horizons[b]], 0.95)
            np.testing.assert_allclose(
                ev.feature_expectation[b * 3 + c], fe, atol=1e-10
            )
    assert ev.actual_updates <= ev.effective_updates


def test_discounted_infinite_horizon(rng):
    p = random_mdp(rng, n_states=6, n_actions=3)
    tr = Transitions.from_dense(p)
    reward = rng.normal(size=(6, 3))
    for gamma in (0.5, 0.9, 0.99):
        sol = discounted_soft_value_iteration(tr, reward, gamma, tol=1e-12)
        np.testing.assert_allclose(np.exp(sol.log_policy).sum(axis=1), 1.0, atol=1e-12)
        # fixed point of the soft Bellman equation
        q = reward + gamma * np.einsum("sap,p->sa", p, sol.value)
        np.testing.assert_allclose(logsumexp(q, axis=1), sol.value, atol=1e-9)
        start = np.full(6, 1 / 6)
        d_sa = discounted_occupancy(tr, sol.log_policy, start, gamma)
        assert d_sa.sum() == pytest.approx(1 / (1 - gamma), rel=1e-9)
        # long finite-horizon sum of discounted visitation converges to it
        pi = np.exp(sol.log_policy)
        d_s, acc = start.copy(), np.zeros((6, 3))
        for t in range(3000):
            acc += gamma**t * d_s[:, None] * pi
            d_s = np.einsum("sa,sap->p", d_s[:, None] * pi, p)
        np.testing.assert_allclose(d_sa, acc, atol=1e-8)


def test_bad_inputs_raise_value_errors(rng):
    p = random_mdp(rng)
    batch, _ = make_batch(rng, p, 3)
    with pytest.raises(ValueError, match="thetas"):
        evaluate_pairs(batch, np.zeros((2, 5)))
    with pytest.raises(ValueError, match="finite"):
        evaluate_pairs(batch, np.full(4, np.nan))
    with pytest.raises(ValueError, match="sum to 1"):
        Transitions(np.zeros((2, 1, 1), dtype=np.int32), np.full((2, 1, 1), -1.0))
    with pytest.raises(ValueError, match="horizon"):
        MDPBatch(batch.transitions, batch.features, [0], [0])


def test_enumeration_helper_is_complete(rng):
    p = random_mdp(rng, n_states=3, n_actions=2)
    n_paths = len(all_trajectories(p, 2, 0))
    expected = sum(
        1
        for a0, a1 in itertools.product(range(2), repeat=2)
        for s1 in np.flatnonzero(p[0, a0] > 0)
        for _ in np.flatnonzero(p[s1, a1] > 0)
    )
    assert n_paths == expected


def test_stored_policies_give_the_same_feature_expectations(rng):
    p = random_mdp(rng, n_states=7, n_actions=3)
    phi = rng.normal(size=(3, 5, 7, 3, 4))
    batch = MDPBatch(
        Transitions.from_dense(p), Features.from_dense_array(phi), [0, 3, 5], [5, 4, 2]
    )
    thetas = rng.normal(size=(2, 4))
    full = evaluate_pairs(batch, thetas)
    kept = evaluate_pairs(batch, thetas, want_features=False, keep_policies=True)
    which = np.array([5, 0, 3])
    fe = stored_feature_expectations(batch, kept.policies, which)
    np.testing.assert_array_equal(fe, full.feature_expectation[which])
    np.testing.assert_array_equal(kept.loglik, full.loglik)


def _two_successor_mdp(rng, n_states, n_actions):
    """Every move leads to one of two states (the driving MDPs' case)."""
    p = np.zeros((n_states, n_actions, n_states))
    for s in range(n_states):
        for a in range(n_actions):
            two = rng.choice(n_states, size=2, replace=False)
            p[s, a, two] = [0.7, 0.3]
    return p


@pytest.mark.parametrize("successors", ["many", "two"])
def test_clusters_of_one_mdp_together_equal_one_pair_at_a_time(rng, successors):
    # Consecutive pairs of one MDP share one backward pass (the clusters are
    # the kernel's innermost axis; _CLUSTER_BLOCK of them at a time have their
    # rewards formed side by side, the rest one by one); every figure must be
    # bitwise that of one pair at a time, in any pair order.
    if successors == "two":
        p = _two_successor_mdp(rng, n_states=8, n_actions=3)
        assert Transitions.from_dense(p).successors.shape[2] == 2
    else:
        p = random_mdp(rng, n_states=8, n_actions=3)
        assert Transitions.from_dense(p).successors.shape[2] > 2
    n_mdps, horizon = 3, 6
    phi = rng.normal(size=(n_mdps, horizon, 8, 3, 2))
    ind = rng.integers(-1, 4, size=(n_mdps, horizon, 8, 3, 2)).astype(np.int16)
    batch = MDPBatch(
        Transitions.from_dense(p), Features(ind, phi, 4), [0, 4, 6], [6, 4, 5], 0.9
    )
    states, actions = [], []
    for b in range(n_mdps):
        pi = policy(batch, b, rng.normal(size=6))
        s_seq, a_seq = sample_trajectory(
            rng, batch.transitions, pi, batch.start_state[b]
        )
        states.append(s_seq)
        actions.append(a_seq)
    demos = Demonstrations.from_lists(states, actions)
    thetas = rng.normal(size=(5, 6)) * 3.0
    pair_b = np.array([0, 0, 0, 0, 0, 1, 2, 2, 1, 1, 1, 2])
    pair_c = np.array([0, 1, 2, 3, 4, 2, 4, 0, 0, 1, 1, 3])
    # MDP 0's five pairs take both paths (a block and one left over), MDP 2's
    # two the one-by-one path
    assert 2 < _kernels._CLUSTER_BLOCK <= 5
    together = evaluate_pairs(
        batch, thetas, pair_b, pair_c, demos=demos, keep_policies=True
    )
    assert np.all(np.isfinite(together.loglik)) and np.all(together.loglik < 0)
    for q, (b, c) in enumerate(zip(pair_b, pair_c, strict=True)):
        one = evaluate_pairs(
            batch,
            thetas,
            pair_b[q : q + 1],
            pair_c[q : q + 1],
            demos=demos,
            keep_policies=True,
        )
        assert one.loglik[0] == together.loglik[q]
        assert one.log_z[0] == together.log_z[q]
        np.testing.assert_array_equal(
            one.feature_expectation[0], together.feature_expectation[q]
        )
        lo, hi = together.policies.offsets[q : q + 2]
        np.testing.assert_array_equal(one.policies.pi, together.policies.pi[lo:hi])
        assert trajectory_loglik(batch, demos, thetas[c])[b, 0] == pytest.approx(
            together.loglik[q], abs=1e-9
        )


def test_threaded_and_serial_kernels_agree(rng, monkeypatch):
    p = random_mdp(rng, n_states=9, n_actions=3)
    phi = rng.normal(size=(6, 7, 9, 3, 4))
    batch = MDPBatch(
        Transitions.from_dense(p), Features.from_dense_array(phi), np.arange(6), [7] * 6
    )
    thetas = rng.normal(size=(3, 4))
    monkeypatch.setattr(softvi, "PARALLEL_MIN_UPDATES", 10**12)
    serial = evaluate_pairs(batch, thetas, keep_policies=True)
    which = np.array([17, 2, 9])
    fe_serial = softvi.stored_feature_expectations(batch, serial.policies, which)
    monkeypatch.setattr(softvi, "PARALLEL_MIN_UPDATES", 0)
    threads = numba.get_num_threads()
    numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
    try:
        threaded = evaluate_pairs(batch, thetas, keep_policies=True)
        fe_threaded = softvi.stored_feature_expectations(
            batch, threaded.policies, which
        )
    finally:
        numba.set_num_threads(threads)
    np.testing.assert_array_equal(serial.loglik, threaded.loglik)
    np.testing.assert_array_equal(
        serial.feature_expectation, threaded.feature_expectation
    )
    np.testing.assert_array_equal(serial.policies.pi, threaded.policies.pi)
    np.testing.assert_array_equal(fe_serial, fe_threaded)


def test_compile_kernels_runs_every_build_and_leaves_the_choice_by_size(rng):
    p = random_mdp(rng, n_states=6, n_actions=3)
    batch, _ = make_batch(rng, p, horizon=4)
    theta = rng.normal(size=(2, batch.n_features))
    before = evaluate_pairs(batch, theta)
    softvi.compile_kernels(batch)
    assert softvi._FORCE[0] is None
    after = evaluate_pairs(batch, theta)
    np.testing.assert_array_equal(before.log_z, after.log_z)
    np.testing.assert_array_equal(before.feature_expectation, after.feature_expectation)


#: a child process that evaluates :func:`uneven_batch` on two real threads
_TWO_THREADS = """
import sys
import numba
import numpy as np
sys.path.insert(0, sys.argv[2])
from test_softvi import uneven_batch
from bcirl import softvi
numba.set_num_threads(2)
softvi._FORCE[0] = "parallel"
batch, demos, thetas = uneven_batch()
ev = softvi.evaluate_pairs(batch, thetas, demos=demos, keep_policies=True)
fe = softvi.stored_feature_expectations(batch, ev.policies, np.arange(24)[::-1])
np.savez(sys.argv[1], ll=ev.loglik, lz=ev.log_z, fe=ev.feature_expectation,
         pi=ev.policies.pi, sfe=fe)
"""


def uneven_batch():
    """MDPs of very different reachable sizes (horizons 1 to 40), 3 clusters."""
    rng = np.random.default_rng(7)
    p = random_mdp(rng, n_states=30, n_actions=3, sparsity=6.0)
    horizons = np.array([40, 1, 2, 35, 3, 1, 30, 2])
    phi = rng.normal(size=(8, 40, 30, 3, 3))
    ind = rng.integers(-1, 4, size=(8, 40, 30, 3, 1)).astype(np.int8)
    batch = MDPBatch(
        Transitions.from_dense(p),
        Features(ind, phi, 4),
        rng.integers(0, 30, size=8),
        horizons,
        0.97,
    )
    states, actions = [], []
    for b in range(8):
        pi = policy(batch, b, rng.normal(size=7))
        s_seq, a_seq = sample_trajectory(
            rng, batch.transitions, pi, batch.start_state[b]
        )
        states.append(s_seq)
        actions.append(a_seq)
    return batch, Demonstrations.from_lists(states, actions), rng.normal(size=(3, 7))


def test_balanced_buckets_split_by_work_and_keep_groups_whole():
    # 6 light MDPs then 6 heavy ones, 2 pairs each: a contiguous split puts
    # all the heavy work on one thread; the split by work does not
    work = np.repeat(np.array([1] * 6 + [10] * 6), 2)
    group_ptr = np.arange(0, 25, 2)
    order, ptr = _kernels.balanced_buckets(work, group_ptr, 2)
    assert sorted(order) == list(range(24))
    loads = [work[order[ptr[t] : ptr[t + 1]]].sum() for t in range(2)]
    assert loads == [66, 66]
    for t in range(2):
        mine = order[ptr[t] : ptr[t + 1]]
        assert np.all(np.diff(mine) > 0)  # in the original order
        assert np.all(mine[::2] % 2 == 0) and np.all(mine[1::2] == mine[::2] + 1)
    # more threads than groups: the spare ones get nothing
    order, ptr = _kernels.balanced_buckets(work[:4], group_ptr[:3], 4)
    assert list(ptr) == [0, 2, 4, 4, 4] and sorted(order) == [0, 1, 2, 3]


def _lpt_by_hand(work, group_ptr, n_buckets):
    """The longest-processing-time split, written out plainly (the oracle)."""
    bounds = zip(group_ptr[:-1], group_ptr[1:], strict=True)
    sizes = [int(work[a:b].sum()) for a, b in bounds]
    heaviest_first = sorted(range(len(sizes)), key=lambda g: (-sizes[g], g))
    load, bucket = [0] * n_buckets, {}
    for g in heaviest_first:
        best = min(range(n_buckets), key=lambda t: (load[t], t))
        bucket[g] = best
        load[best] += sizes[g]
    order, ptr = [], [0]
    for t in range(n_buckets):
        for g in range(len(sizes)):
            if bucket[g] == t:
                order.extend(range(group_ptr[g], group_ptr[g + 1]))
        ptr.append(len(order))
    return order, ptr


def test_balanced_buckets_equal_the_split_written_out_by_hand():
    rng = np.random.default_rng(7)
    for _ in range(200):
        sizes = rng.integers(0, 4, size=int(rng.integers(0, 30)))
        group_ptr = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        work = rng.integers(0, 6, size=int(group_ptr[-1])).astype(np.int64)
        n_buckets = int(rng.integers(1, 6))
        order, ptr = _kernels.balanced_buckets(work, group_ptr, n_buckets)
        want_order, want_ptr = _lpt_by_hand(work, group_ptr, n_buckets)
        assert list(order) == want_order and list(ptr) == want_ptr


def test_results_are_bitwise_the_same_on_one_and_two_threads(tmp_path):
    batch, demos, thetas = uneven_batch()
    counts = batch.reachable_counts()
    assert counts.max() > 20 * counts.min()  # very different sizes
    serial = evaluate_pairs(batch, thetas, demos=demos, keep_policies=True)
    fe_serial = stored_feature_expectations(batch, serial.policies, np.arange(24)[::-1])
    # the threaded build, in one process per thread count (numba's pool has
    # NUMBA_NUM_THREADS threads at most: the test suite may run with 1)
    env = dict(os.environ, NUMBA_NUM_THREADS="2")
    out = tmp_path / "two.npz"
    here = str(Path(__file__).parent)
    subprocess.run(
        [sys.executable, "-c", _TWO_THREADS, str(out), here], env=env, check=True
    )
    two = np.load(out)
    np.testing.assert_array_equal(two["ll"], serial.loglik)
    np.testing.assert_array_equal(two["lz"], serial.log_z)
    np.testing.assert_array_equal(two["fe"], serial.feature_expectation)
    np.testing.assert_array_equal(two["pi"], serial.policies.pi)
    np.testing.assert_array_equal(two["sfe"], fe_serial)
    assert np.all(np.isfinite(serial.loglik)) and np.all(serial.loglik < 0)


def test_a_policy_buffer_reuses_its_memory_and_gives_the_same_policies(rng):
    p = random_mdp(rng, n_states=7, n_actions=3)
    phi = rng.normal(size=(3, 5, 7, 3, 4))
    batch = MDPBatch(
        Transitions.from_dense(p), Features.from_dense_array(phi), [0, 3, 5], [5, 4, 2]
    )
    thetas = rng.normal(size=(2, 4))
    new = evaluate_pairs(batch, thetas, want_features=False, keep_policies=True)
    buffer = softvi.PolicyBuffer()
    first = evaluate_pairs(
        batch, thetas, want_features=False, keep_policies=True, policy_buffer=buffer
    )
    np.testing.assert_array_equal(first.policies.pi, new.policies.pi)
    # a smaller call reuses the memory (overwriting the first call's policies)
    second = evaluate_pairs(
        batch.subset(np.array([2])),
        thetas,
        want_features=False,
        keep_policies=True,
        policy_buffer=buffer,
    )
    assert np.shares_memory(first.policies.pi, second.policies.pi)
    lo, hi = new.policies.offsets[4], new.policies.offsets[6]  # MDP 2's pairs
    np.testing.assert_array_equal(second.policies.pi, new.policies.pi[lo:hi])
    fe = stored_feature_expectations(batch.subset(np.array([2])), second.policies, [1])
    np.testing.assert_array_equal(
        fe, evaluate_pairs(batch, thetas).feature_expectation[[5]]
    )
    # once no policies taken from it are alive, its memory is freed
    assert buffer._flat() is not None
    del first, second, fe
    assert buffer._flat() is None


def test_a_subset_copies_its_reachable_levels_from_the_batch(rng):
    # reachability is each MDP's own: a subset's levels (copied, not searched
    # again) are those a search on its own starts and horizons finds
    p = random_mdp(rng, n_states=9, n_actions=2, sparsity=6.0)
    n_windows = 7
    horizons = rng.integers(1, 6, size=n_windows)
    phi = rng.normal(size=(n_windows, 6, 9, 2, 2))
    batch = MDPBatch(
        Transitions.from_dense(p),
        Features.from_dense_array(phi),
        rng.integers(0, 9, size=n_windows),
        horizons,
        segments=np.array([0, 2, 3, 7]),  # demonstrations of 2, 1 and 4 windows
    )
    for idx in ([2, 0], [1], [0, 1, 2], [2, 2, 1]):
        sub = batch.subset(np.array(idx))
        searched = _kernels.reachable_levels(
            batch.transitions.successors,
            batch.transitions.log_prob,
            sub.start_state,
            sub.horizon,
        )
        for got, want in zip(sub.reach, searched, strict=True):
            np.testing.assert_array_equal(got, want)
        assert sub.reachable_counts().sum() > 0


def test_soft_vi_passes_count_one_per_pair_window_and_policy():
    from bcirl.precompile import tiny_problem
    from bcirl.softvi import soft_vi_passes

    batch, demos = tiny_problem(np.int8)
    thetas = np.zeros((3, batch.n_features))
    before = soft_vi_passes()
    evaluate_pairs(batch, thetas, demos=demos)  # 2 MDPs x 3 clusters
    assert soft_vi_passes() - before == 6
    evaluate_pairs(batch, thetas, np.array([1]), np.array([2]))
    assert soft_vi_passes() - before == 7
    policy(batch, 0, thetas[0])
    assert soft_vi_passes() - before == 8
    # one demonstration of two windows: two passes per cluster
    windowed = MDPBatch(
        batch.transitions,
        batch.features,
        batch.start_state,
        batch.horizon,
        segments=np.array([0, 2]),
    )
    evaluate_pairs(windowed, thetas)
    assert soft_vi_passes() - before == 14
