"""Kernel work in bounded spans: every item once, bitwise the same, stoppable.

A compiled call cannot be interrupted, so a large problem's work is cut into
spans of at most :data:`bcirl.softvi.SPAN_UPDATES` updates
(:func:`bcirl.softvi._schedule`), and a Ctrl-C in the middle of a kernel
leaves the calls not yet started undone (:func:`bcirl._threads.on_threads`).
"""

from __future__ import annotations

import threading
import time

import numba
import numpy as np
import pytest

from bcirl import _kernels, softvi
from bcirl._threads import on_threads
from bcirl.causal import causal_hessian_terms, stored_causal_terms
from bcirl.softvi import _schedule, evaluate_pairs, stored_feature_expectations
from tests.test_softvi import uneven_batch


@pytest.fixture
def kernel_threads():
    """Set numba's thread count for one test, and put it back."""
    before = numba.get_num_threads()
    yield numba.set_num_threads
    numba.set_num_threads(before)


def _groups(rng, n_groups):
    sizes = rng.integers(1, 5, size=n_groups)
    group_of = np.repeat(np.arange(n_groups), sizes)
    work = np.repeat(rng.integers(1, 50, size=n_groups), sizes)
    return work, group_of


@pytest.mark.parametrize("n_threads", [2, 3])
def test_spans_cut_each_threads_share_between_groups(
    rng, monkeypatch, kernel_threads, n_threads
):
    kernel_threads(1)  # the split must not depend on the threads there are
    for _ in range(50):
        work, group_of = _groups(rng, int(rng.integers(2, 30)))
        max_work = int(rng.integers(1, 200))
        monkeypatch.setattr(softvi, "SPAN_UPDATES", max_work * 3)
        order, ptr = _schedule(work, group_of, n_threads, row_cost=3)
        assert sorted(order) == list(range(work.size))  # every item once
        starts = np.concatenate([[0], np.flatnonzero(np.diff(group_of)) + 1])
        group_ptr = np.concatenate([starts, [work.size]])
        b_order, b_ptr = _kernels.balanced_buckets(
            work, group_ptr, min(n_threads, starts.size)
        )
        bucket_of = np.empty(work.size, dtype=np.int64)
        for t in range(b_ptr.size - 1):
            bucket_of[b_order[b_ptr[t] : b_ptr[t + 1]]] = t
        seen = {t: [] for t in range(b_ptr.size - 1)}
        for k in range(ptr.size - 1):
            span = order[ptr[k] : ptr[k + 1]]
            assert span.size > 0
            (bucket,) = set(bucket_of[span])  # one thread's share
            seen[bucket].extend(span)
            g = group_of[span]
            # a group is never cut, and a span passes max_work by its last
            # group at most
            last = g == g[-1]
            assert work[span[~last]].sum() < max_work or np.all(last)
            assert np.all(np.isin(np.flatnonzero(group_of == g[0]), span))
        # each share's spans, in the order they are listed, are the share
        for t, items in seen.items():
            np.testing.assert_array_equal(items, b_order[b_ptr[t] : b_ptr[t + 1]])


def test_one_kernel_thread_runs_spans_in_order_and_several_one_call(
    rng, monkeypatch, kernel_threads
):
    work, group_of = _groups(rng, 20)
    monkeypatch.setattr(softvi, "SPAN_UPDATES", 40)
    kernel_threads(1)
    order, ptr = _schedule(work, group_of, 1)
    np.testing.assert_array_equal(order, np.arange(work.size))
    assert ptr.size > 2
    assert np.all(np.isin(ptr[1:-1], np.flatnonzero(np.diff(group_of)) + 1))
    if numba.config.NUMBA_NUM_THREADS >= 2:
        # one thread asked for where there are two: the pool would run the
        # spans on both, so the work stays one call
        kernel_threads(2)
        _, ptr = _schedule(work, group_of, 1)
        np.testing.assert_array_equal(ptr, [0, work.size])


def _everything(batch, demos, thetas):
    """Every kernel that runs in spans, on one batch."""
    ev = evaluate_pairs(batch, thetas, demos=demos, keep_policies=True)
    which = np.arange(ev.policies.pair_mdp.size)[::-1]
    fe_ll = evaluate_pairs(batch, thetas, demos=demos)
    return {
        "loglik": ev.loglik,
        "log_z": ev.log_z,
        "pi": ev.policies.pi,
        "fe": fe_ll.feature_expectation,
        "stored_fe": stored_feature_expectations(batch, ev.policies, which),
        "causal": stored_causal_terms(batch, demos, ev.policies, which),
        "hessian": causal_hessian_terms(batch, demos, thetas[0]),
    }


@pytest.mark.parametrize("threads", [1, 2])
def test_spans_of_one_group_each_give_bitwise_the_same_figures(
    monkeypatch, kernel_threads, threads
):
    if threads > numba.config.NUMBA_NUM_THREADS:
        pytest.skip("numba has fewer threads (NUMBA_NUM_THREADS)")
    batch, demos, thetas = uneven_batch()
    kernel_threads(threads)
    monkeypatch.setattr(softvi, "PARALLEL_MIN_UPDATES", 0)  # threads at any size
    whole = _everything(batch, demos, thetas)
    calls = []
    real = softvi._bounded_spans

    def counted(*args):
        out = real(*args)
        calls.append(out[1].size - 1)
        return out

    monkeypatch.setattr(softvi, "_bounded_spans", counted)
    monkeypatch.setattr(softvi, "SPAN_UPDATES", 1)  # every group a span of its own
    spans = _everything(batch, demos, thetas)
    assert calls and max(calls) >= batch.n_mdps  # the work was cut
    for name, value in whole.items():
        assert np.abs(value).max() > 0, name
        np.testing.assert_array_equal(spans[name], value, err_msg=name)


def _interrupted(n_calls, delay_s, kernel_count):
    ran = []
    lock = threading.Lock()

    def call(k):
        if k == 0:
            raise KeyboardInterrupt
        time.sleep(delay_s)
        with lock:
            ran.append(k)

    with pytest.raises(KeyboardInterrupt):
        on_threads(call, [(k,) for k in range(n_calls)])
    time.sleep(kernel_count * delay_s * 2)  # the running calls end
    return ran


def test_an_interrupt_on_the_calling_thread_runs_no_later_call(kernel_threads):
    kernel_threads(1)
    assert _interrupted(5, 0.0, 1) == []


def test_an_interrupt_on_the_kernel_threads_starts_no_later_call(kernel_threads):
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("numba has one thread (NUMBA_NUM_THREADS)")
    kernel_threads(2)
    # call 0 fails at once; the other thread is in call 1, and the calls
    # still queued when the caller sees the failure never start
    ran = _interrupted(20, 0.2, 2)
    assert len(ran) <= 3
    # the pool still serves the next kernel
    out = np.zeros(4)
    on_threads(out.__setitem__, [(k, k + 1.0) for k in range(4)])
    np.testing.assert_array_equal(out, [1, 2, 3, 4])
