"""Soft value iteration, occupancy, feature counts and trajectory likelihoods.

Conventions are those of :mod:`bcirl.mdp`: ``thetas[c, k]`` holds one reward
weight vector per cluster, an MDP batch holds one MDP per demonstration, and
work is done on (MDP ``b``, cluster ``c``) *pairs*.

Finite horizon (the estimators' model, paper Sec. 2):
``P(tau | theta) = prod_t pi_t(a_t | s_t) P(s_{t+1} | s_t, a_t)`` with the
soft-optimal (MaxEnt) time-indexed policy ``pi_t`` of the reward
``r_t = gamma**t theta . phi_t``. The estimators use the MaxEnt gradient
``phi(tau) - E_pi[phi]`` with the discounted feature counts
``phi(tau) = sum_t gamma**t phi_t(s_t, a_t)`` (paper Eqs. 2-3). It is the exact
gradient of ``log P(tau|theta)`` for deterministic dynamics; for stochastic
dynamics the exact per-trajectory gradient has the extra term
``sum_t (E_{s'|s_t,a_t} dV_{t+1}(s') - dV_{t+1}(s_{t+1}))``, which has zero
mean whenever the observed next states follow ``P``, so the MaxEnt gradient
is the exact gradient of the expected log-likelihood (both are tested).

Discounted infinite horizon: :func:`discounted_soft_value_iteration` and
:func:`discounted_occupancy` for a single stationary MDP.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numba
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.special import logsumexp

from bcirl import _kernels
from bcirl.mdp import Demonstrations, MDPBatch, RemoteBatch, Transitions, segment_rows

#: soft value iteration passes run in this process, one per (MDP, cluster)
#: pair (a windowed pair: one per window); read it with
#: :func:`soft_vi_passes`
_PASSES = [0]


def soft_vi_passes() -> int:
    """Backward passes (soft value iteration) of this process so far.

    One per (MDP, cluster) pair that :func:`evaluate_pairs` evaluates (per
    window in a windowed batch) and one per :func:`policy`. A cost measure that
    does not depend on the machine: the gridworld experiment reports the
    passes each method takes to find the true number of clusters.
    """
    return _PASSES[0]


def count_passes(n: int) -> None:
    """Count ``n`` backward passes run elsewhere for this process's fit.

    (:mod:`bcirl.sharded`: its workers' passes.)
    """
    _PASSES[0] += int(n)


@dataclass(frozen=True)
class PairEvaluation:
    """Results for (MDP, cluster) pairs.

    Attributes:
        loglik: ``[n_pairs]`` natural-log likelihood of MDP ``b``'s
            demonstration under cluster ``c`` (policy and transition terms).
        log_z: ``[n_pairs]`` soft value ``V_0(start_b)`` (the log partition
            function for deterministic dynamics).
        feature_expectation: ``[n_pairs, n_features]`` expected discounted
            feature counts of the policy from the start state, or ``None``.
        actual_updates: state-action updates really made (reachable states).
        effective_updates: ``sum_pairs H_b * n_states * n_actions``.
    """

    loglik: np.ndarray
    log_z: np.ndarray
    feature_expectation: np.ndarray | None
    actual_updates: int
    effective_updates: int
    policies: StoredPolicies | None = None


@dataclass(frozen=True)
class StoredPolicies:
    """The policies of evaluated pairs, kept for a later forward pass.

    Attributes:
        pair_mdp: ``[n_window_pairs]`` window MDP of each stored pair.
        offsets: ``[n_window_pairs + 1]`` row offsets into ``pi``.
        pi: ``[sum of reachable (t, s), n_actions]`` policy rows of each pair,
            in the order of its reachable levels.
        pair_ptr: ``None`` (one stored pair per evaluated pair) or
            ``[n_pairs + 1]``: the stored (window) pairs of each evaluated
            pair of a windowed batch.
    """

    pair_mdp: np.ndarray
    offsets: np.ndarray
    pi: np.ndarray
    pair_ptr: np.ndarray | None = None


class PolicyBuffer:
    """Memory for kept policies that one call after another reuses.

    A new array of hundreds of MB costs its page faults on every call; the
    E-step keeps its policies each iteration and drops the last iteration's,
    so it hands the same buffer to every call. Each :meth:`take` overwrites
    what the previous one handed out. The memory is held only while a taken
    array (or the policies stored in it) is alive.
    """

    def __init__(self) -> None:
        self._flat: weakref.ref[np.ndarray] | None = None

    def take(self, shape: tuple[int, int]) -> np.ndarray:
        """A C-contiguous float64 array of ``shape``, in reused memory if it fits."""
        size = shape[0] * shape[1]
        flat = None if self._flat is None else self._flat()
        if flat is None or flat.shape[0] < size:
            flat = np.empty(size)
            self._flat = weakref.ref(flat)
        return flat[:size].reshape(shape)


def _check_thetas(batch: MDPBatch, thetas: np.ndarray) -> np.ndarray:
    thetas = np.ascontiguousarray(thetas, dtype=np.float64)
    if thetas.ndim == 1:
        thetas = thetas[None, :]
    if thetas.ndim != 2 or thetas.shape[1] != batch.n_features:
        raise ValueError(
            f"thetas must be [n_clusters, {batch.n_features}], got {thetas.shape}"
        )
    if not np.all(np.isfinite(thetas)):
        raise ValueError("reward weights must be finite")
    return thetas


def check_pairs(
    batch: MDPBatch | RemoteBatch,
    thetas: np.ndarray,
    pair_mdp: np.ndarray | None,
    pair_cluster: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray]:
    """``(pair_mdp, pair_cluster)`` as int64, checked; default every pair.

    The default is every MDP with every cluster of ``thetas``
    (``[n_clusters, n_features]``), MDP-major.
    """
    n_clusters = thetas.shape[0]
    if pair_mdp is None or pair_cluster is None:
        pair_mdp = np.repeat(np.arange(batch.n_mdps), n_clusters)
        pair_cluster = np.tile(np.arange(n_clusters), batch.n_mdps)
    pair_mdp = np.ascontiguousarray(pair_mdp, dtype=np.int64)
    pair_cluster = np.ascontiguousarray(pair_cluster, dtype=np.int64)
    if pair_mdp.shape != pair_cluster.shape or pair_mdp.ndim != 1:
        raise ValueError("pair_mdp and pair_cluster must be equal 1-D arrays")
    if pair_mdp.size and (pair_mdp.min() < 0 or pair_mdp.max() >= batch.n_mdps):
        raise ValueError("pair_mdp outside [0, n_mdps)")
    if pair_cluster.size and (
        pair_cluster.min() < 0 or pair_cluster.max() >= n_clusters
    ):
        raise ValueError("pair_cluster outside [0, n_clusters)")
    return pair_mdp, pair_cluster


def _no_demos(batch: MDPBatch) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Empty demonstration arrays (length 0) for pairs without a likelihood."""
    n = batch.n_mdps
    states = np.full((n, 2), -1, dtype=np.int64)
    states[:, 0] = batch.start_state
    states[:, 1] = batch.start_state
    actions = np.zeros((n, 1), dtype=np.int64)
    return states, actions, np.zeros(n, dtype=np.int64)


#: policies that one computation keeps at once, in bytes (1 GiB): the
#: E-step keeps its policies for the M-step up to it
#: (:mod:`bcirl.estimators.crp`), and the causal gradient and Hessian
#: (:mod:`bcirl.causal`) run their pairs in chunks whose policies fit in it
POLICY_BYTES = 1 << 30

#: state-action updates below which the kernels run on one thread
PARALLEL_MIN_UPDATES = 2_000_000


#: set by the benchmarks: ``"serial"`` runs every kernel on the calling
#: thread, ``"parallel"`` on every kernel thread (None: by size)
_FORCE: list[str | None] = [None]


def _threads_for(updates: int) -> int:
    """The threads a kernel runs ``updates`` state-action updates on.

    One (the calling thread) below :data:`PARALLEL_MIN_UPDATES`: handing work
    to threads and waiting for them costs more than small work gains.
    """
    threads = numba.get_num_threads()
    if _FORCE[0] == "parallel":
        return max(threads, 1)
    if _FORCE[0] == "serial":
        return 1
    if threads > 1 and updates >= PARALLEL_MIN_UPDATES:
        return threads
    return 1


#: set by the benchmark only: True splits pairs into contiguous, equally long
#: chunks (the split before the one by work), to measure what balancing gains
_CONTIGUOUS: list[bool] = [False]


#: most state-action updates (reachable rows times their cost) of one kernel
#: call, about 0.25 s of the backward pass: a thread checks for Ctrl-C and
#: SIGTERM between calls (a compiled call cannot be stopped), so a large
#: problem's work goes in spans of this size, taken by the threads in turn
SPAN_UPDATES = 50_000_000


def _schedule(
    work: np.ndarray, group_of: np.ndarray, n_threads: int, row_cost: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """Which call runs which items: ``(order, span_ptr)`` for the kernels.

    One thread runs every item in order. Several get the runs of equal
    ``group_of`` (the pairs of one MDP, evaluated together) split by their
    reachable work, heaviest first to the least-loaded thread
    (:func:`bcirl._kernels.balanced_buckets`). Each thread's share is then
    cut, between groups, into spans of at most :data:`SPAN_UPDATES` updates
    (``work * row_cost``; a group larger than that is one span), listed in
    turn across the threads, so that the pool's threads take them in about
    the split's proportions and no call outlasts a span
    (:func:`bcirl._threads.on_threads`). On one thread the items are cut
    into spans only where the calls run on the calling thread (one kernel
    thread): elsewhere one thread was asked for, and the pool would run the
    spans on all. No item's figures depend on the split, so results are
    bitwise the same for any number of threads.

    Args:
        work: ``[n_items]`` reachable ``(t, s)`` rows of each item.
        group_of: ``[n_items]`` the group (MDP) of each item.
        n_threads: threads the kernel runs on.
        row_cost: updates per reachable row (the actions; times the features
            for the Hessian).

    Returns:
        Call ``k`` runs items ``order[span_ptr[k]:span_ptr[k + 1]]``.
    """
    n_items = work.shape[0]
    work = np.ascontiguousarray(work, dtype=np.int64)
    group_of = np.asarray(group_of)
    if n_threads <= 1 or n_items <= 1:
        order = np.arange(n_items, dtype=np.int64)
        ptr = np.array([0, n_items], dtype=np.int64)
        if numba.get_num_threads() > 1:
            return order, ptr
    elif _CONTIGUOUS[0]:
        n_chunks = min(n_threads, n_items)
        ptr = np.arange(n_chunks + 1, dtype=np.int64) * n_items // n_chunks
        return np.arange(n_items, dtype=np.int64), ptr
    else:
        starts = np.flatnonzero(np.diff(group_of)) + 1
        group_ptr = np.concatenate([[0], starts, [n_items]]).astype(np.int64)
        order, ptr = _kernels.balanced_buckets(
            work, group_ptr, min(n_threads, group_ptr.shape[0] - 1)
        )
    max_work = max(SPAN_UPDATES // max(row_cost, 1), 1)
    return _bounded_spans(order, ptr, work, group_of, max_work)


def _bounded_spans(
    order: np.ndarray,
    ptr: np.ndarray,
    work: np.ndarray,
    group_of: np.ndarray,
    max_work: int,
) -> tuple[np.ndarray, np.ndarray]:
    """The buckets ``order[ptr[t]:ptr[t + 1]]`` cut into spans of ``max_work``.

    Cuts fall only where the group changes, the first group that takes a
    span past a multiple of ``max_work`` starting the next span. The spans
    are listed in turn across the buckets (the first of each bucket, then
    the second, ...), and ``order`` is rearranged to match.
    """
    n_buckets = ptr.shape[0] - 1
    if n_buckets == 0 or int(work.sum()) <= max_work:
        return order, ptr
    per_bucket = []
    for t in range(n_buckets):
        items = order[ptr[t] : ptr[t + 1]]
        if items.size == 0:
            per_bucket.append([])
            continue
        g = group_of[items]
        heads = np.concatenate([[0], np.flatnonzero(g[1:] != g[:-1]) + 1])
        before = np.concatenate([[0], np.cumsum(work[items])])[heads]
        # a new span where the work before a group passes a multiple of max_work
        level = before // max_work
        cuts = heads[np.concatenate([[True], level[1:] != level[:-1]])]
        bounds = np.concatenate([cuts, [items.size]])
        per_bucket.append(
            [items[a:b] for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
        )
    spans = [
        bucket[k]
        for k in range(max(len(b) for b in per_bucket))
        for bucket in per_bucket
        if k < len(bucket)
    ]
    new_ptr = np.zeros(len(spans) + 1, dtype=np.int64)
    np.cumsum([s.size for s in spans], out=new_ptr[1:])
    return np.concatenate(spans).astype(np.int64), new_ptr


def compile_kernels(batch: MDPBatch, demos: Demonstrations | None = None) -> None:
    """Compile (or load from numba's cache) every kernel for ``batch``'s types.

    Runs the backward/forward pass, with its policies kept, and the
    stored-policy forward pass once on one (window, cluster) pair, so that no
    timed fit iteration pays for compilation (:func:`policy` takes the
    backward pass's). Small and large problems run the same compiled
    functions, large ones on threads (:func:`bcirl._threads.on_threads`).
    """
    if isinstance(batch, RemoteBatch):  # its shards compiled theirs
        return
    flat = batch.flat()
    flat_demos = None if demos is None else demos.flat()
    one = np.zeros(1, dtype=np.int64)
    zero = np.zeros((1, flat.n_features))
    ev = evaluate_pairs(flat, zero, one, one, demos=flat_demos, keep_policies=True)
    stored_feature_expectations(flat, ev.policies, one)
    _kernels.balanced_buckets(one, np.array([0, 1]), 2)
    _kernels.subset_levels(*flat.reach, one)  # MDPBatch.subset's


def evaluate_pairs(
    batch: MDPBatch,
    thetas: np.ndarray,
    pair_mdp: np.ndarray | None = None,
    pair_cluster: np.ndarray | None = None,
    demos: Demonstrations | None = None,
    want_features: bool = True,
    keep_policies: bool = False,
    policy_buffer: PolicyBuffer | None = None,
) -> PairEvaluation:
    """Batched soft value iteration (and forward pass) over (MDP, cluster) pairs.

    Args:
        batch: the MDPs.
        thetas: ``[n_clusters, n_features]`` reward weights.
        pair_mdp, pair_cluster: ``[n_pairs]``; default: every MDP with every
            cluster, MDP-major (pair ``b * n_clusters + c``).
        demos: the demonstration of each MDP, for the log-likelihoods
            (``loglik`` is 0 without them).
        want_features: also compute the expected feature counts.
        keep_policies: keep every pair's policy (``PairEvaluation.policies``)
            for :func:`stored_feature_expectations`; memory is
            ``sum_pairs reachable (t, s) * n_actions`` floats.
        policy_buffer: where to keep them (:class:`PolicyBuffer`: the memory
            of an earlier call is reused, and that call's policies are
            overwritten); ``None``: new memory.

    Returns:
        A :class:`PairEvaluation`.
    """
    if isinstance(batch, RemoteBatch):
        return batch.evaluate_pairs(
            thetas,
            pair_mdp,
            pair_cluster,
            demos,
            want_features,
            keep_policies,
            policy_buffer,
        )
    thetas = _check_thetas(batch, thetas)
    pair_mdp, pair_cluster = check_pairs(batch, thetas, pair_mdp, pair_cluster)
    if demos is not None and demos.n_demos != batch.n_mdps:
        raise ValueError("one demonstration per MDP is needed")
    if batch.segments is not None:
        return _evaluate_windowed(
            batch,
            thetas,
            pair_mdp,
            pair_cluster,
            demos,
            want_features,
            keep_policies,
            policy_buffer,
        )
    if demos is None:
        d_states, d_actions, d_len = _no_demos(batch)
    else:
        d_states, d_actions, d_len = demos.states, demos.actions, demos.lengths
    n_pairs = pair_mdp.shape[0]
    fe = np.zeros((n_pairs, batch.n_features)) if want_features else np.zeros((1, 1))
    loglik = np.zeros(n_pairs)
    log_z = np.zeros(n_pairs)
    time_ptr, level_ptr, reach = batch.reach
    tr, feats = batch.transitions, batch.features
    counts = batch.reachable_counts()
    if keep_policies:
        offsets = np.zeros(n_pairs + 1, dtype=np.int64)
        np.cumsum(counts[pair_mdp], out=offsets[1:])
        shape = (int(offsets[-1]), batch.n_actions)
        pi_store = (
            np.empty(shape) if policy_buffer is None else policy_buffer.take(shape)
        )
    else:
        offsets = np.zeros(1, dtype=np.int64)
        pi_store = np.empty((0, batch.n_actions))
    n_threads = _threads_for(int(counts[pair_mdp].sum()) * batch.n_actions)
    order, bucket_ptr = _schedule(
        counts[pair_mdp], pair_mdp, n_threads, batch.n_actions
    )
    _kernels.evaluate_pairs(
        tr.successors,
        tr.prob,
        tr.log_prob,
        feats.indicator,
        feats.dense,
        batch.feature_rows,
        feats.n_indicator,
        batch.discount,
        batch.start_state,
        batch.horizon,
        time_ptr,
        level_ptr,
        reach,
        d_states,
        d_actions,
        d_len,
        thetas,
        pair_mdp,
        pair_cluster,
        bool(want_features),
        fe,
        loglik,
        log_z,
        order,
        bucket_ptr,
        pi_store,
        offsets,
    )
    _PASSES[0] += n_pairs
    actual = int(counts[pair_mdp].sum()) * batch.n_actions
    effective = int(batch.horizon[pair_mdp].sum()) * batch.n_states * batch.n_actions
    stored = StoredPolicies(pair_mdp, offsets, pi_store) if keep_policies else None
    return PairEvaluation(
        loglik, log_z, fe if want_features else None, actual, effective, stored
    )


def _window_pairs(
    segments: np.ndarray, pair_mdp: np.ndarray, pair_cluster: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Expand (demonstration, cluster) pairs to (window, cluster) pairs.

    Returns:
        ``(window [n_wp], cluster [n_wp], pair_ptr [n_pairs + 1])``: the
        window pairs of pair ``p`` are ``pair_ptr[p]:pair_ptr[p + 1]``.
    """
    rows, ptr = segment_rows(segments, pair_mdp)
    return rows, np.repeat(pair_cluster, np.diff(ptr)), ptr


def _evaluate_windowed(
    batch: MDPBatch,
    thetas: np.ndarray,
    pair_mdp: np.ndarray,
    pair_cluster: np.ndarray,
    demos: Demonstrations | None,
    want_features: bool,
    keep_policies: bool,
    policy_buffer: PolicyBuffer | None,
) -> PairEvaluation:
    """:func:`evaluate_pairs` of a windowed batch: sums over each pair's windows."""
    if demos is not None and not np.array_equal(demos.segments, batch.segments):
        raise ValueError("the demonstrations and the MDPs disagree on the windows")
    if pair_mdp.size == 0:
        fe = np.zeros((0, batch.n_features)) if want_features else None
        return PairEvaluation(np.zeros(0), np.zeros(0), fe, 0, 0, None)
    w_mdp, w_cluster, ptr = _window_pairs(batch.segments, pair_mdp, pair_cluster)
    ev = evaluate_pairs(
        batch.flat(),
        thetas,
        w_mdp,
        w_cluster,
        None if demos is None else demos.flat(),
        want_features,
        keep_policies,
        policy_buffer,
    )
    starts = ptr[:-1]
    fe = None
    if want_features:
        fe = np.add.reduceat(ev.feature_expectation, starts, axis=0)
    stored = None
    if keep_policies:
        p = ev.policies
        stored = StoredPolicies(p.pair_mdp, p.offsets, p.pi, ptr)
    return PairEvaluation(
        np.add.reduceat(ev.loglik, starts),
        np.add.reduceat(ev.log_z, starts),
        fe,
        ev.actual_updates,
        ev.effective_updates,
        stored,
    )


def stored_feature_expectations(
    batch: MDPBatch, stored: StoredPolicies, which: np.ndarray
) -> np.ndarray:
    """Expected feature counts of stored pairs ``which``, without a new backward pass.

    Returns:
        ``[len(which), n_features]``, equal to what :func:`evaluate_pairs` with
        ``want_features=True`` gives for those pairs.
    """
    if isinstance(batch, RemoteBatch):
        return batch.stored_feature_expectations(stored, which)
    which = np.ascontiguousarray(which, dtype=np.int64)
    if stored.pair_ptr is not None:
        n_pairs = stored.pair_ptr.shape[0] - 1
        if which.size and (which.min() < 0 or which.max() >= n_pairs):
            raise ValueError("stored pair index out of range")
        if which.size == 0:
            return np.zeros((0, batch.n_features))
        rows, ptr = segment_rows(stored.pair_ptr, which)
        flat = StoredPolicies(stored.pair_mdp, stored.offsets, stored.pi)
        fe_w = stored_feature_expectations(batch.flat(), flat, rows)
        return np.add.reduceat(fe_w, ptr[:-1], axis=0)
    n_pairs = stored.pair_mdp.shape[0]
    if which.size and (which.min() < 0 or which.max() >= n_pairs):
        raise ValueError("stored pair index out of range")
    fe = np.zeros((which.shape[0], batch.n_features))
    time_ptr, level_ptr, reach = batch.reach
    tr, feats = batch.transitions, batch.features
    counts = batch.reachable_counts()
    work = counts[stored.pair_mdp[which]]
    n_threads = _threads_for(int(work.sum()) * batch.n_actions)
    order, bucket_ptr = _schedule(
        work, np.arange(which.shape[0]), n_threads, batch.n_actions
    )
    _kernels.forward_stored(
        tr.successors,
        tr.prob,
        feats.indicator,
        feats.dense,
        batch.feature_rows,
        feats.n_indicator,
        batch.discount,
        batch.start_state,
        batch.horizon,
        time_ptr,
        level_ptr,
        reach,
        stored.pair_mdp,
        stored.pi,
        stored.offsets,
        which,
        fe,
        order,
        bucket_ptr,
    )
    return fe


def policy(batch: MDPBatch, b: int, theta: np.ndarray) -> np.ndarray:
    """Dense soft-optimal policy ``pi[t, s, a]`` of MDP ``b`` under ``theta``.

    Unreachable ``(t, s)`` rows are uniform. Meant for sampling, rollouts and
    small problems (it is ``H * S * A`` floats). A windowed batch has one
    policy per window: pass ``batch.flat()`` and a window index.
    """
    if batch.segments is not None:
        raise ValueError("policy() needs one window MDP: use batch.flat()")
    theta = _check_thetas(batch, theta)[0]
    if not 0 <= b < batch.n_mdps:
        raise ValueError("MDP index out of range")
    time_ptr, level_ptr, reach = batch.reach
    base = int(time_ptr[b])
    horizon = int(batch.horizon[b])
    # the pair's policy as the E-step keeps it (no kernel of its own to compile)
    one = np.array([b], dtype=np.int64)
    kept = evaluate_pairs(
        batch,
        theta[None],
        one,
        np.zeros(1, dtype=np.int64),
        want_features=False,
        keep_policies=True,
    ).policies
    pi_slots = kept.pi[kept.offsets[0] : kept.offsets[1]]
    pi = np.full((horizon, batch.n_states, batch.n_actions), 1.0 / batch.n_actions)
    slot0 = level_ptr[base]
    for t in range(horizon):
        lo, hi = level_ptr[base + t], level_ptr[base + t + 1]
        pi[t, reach[lo:hi]] = pi_slots[lo - slot0 : hi - slot0]
    return pi


def demo_feature_counts(batch: MDPBatch, demos: Demonstrations) -> np.ndarray:
    """Discounted feature counts ``phi(tau_i) = sum_t gamma**t phi_t(s_t, a_t)``.

    Returns:
        ``[n_demos, n_features]``.
    """
    if isinstance(batch, RemoteBatch):
        return batch.demo_feature_counts(demos)
    if demos.n_demos != batch.n_mdps:
        raise ValueError("one demonstration per MDP is needed")
    if batch.segments is not None or demos.segments is not None:
        if not np.array_equal(demos.segments, batch.segments):
            raise ValueError("the demonstrations and the MDPs disagree on the windows")
        per_window = demo_feature_counts(batch.flat(), demos.flat())
        return np.add.reduceat(per_window, demos.segments[:-1], axis=0)
    feats = batch.features
    n = demos.n_demos
    valid = np.arange(demos.actions.shape[1])[None, :] < demos.lengths[:, None]
    i_idx, t_idx = np.nonzero(valid)
    s = demos.states[i_idx, t_idx]
    a = demos.actions[i_idx, t_idx]
    scale = batch.discount ** t_idx.astype(np.float64)
    out = np.zeros((n, feats.n_features))
    ind, dense = feats.indicator, feats.dense
    bi = batch.feature_rows[i_idx, 0]
    ti = t_idx if ind.shape[1] > 1 else np.zeros_like(t_idx)
    fs = s if feats.slots is None else _demo_slots(batch, i_idx, t_idx, s)
    for g in range(ind.shape[4]):
        k = ind[bi, ti, fs, a, g].astype(np.int64)
        ok = k >= 0
        np.add.at(out, (i_idx[ok], k[ok]), scale[ok])
    bd = batch.feature_rows[i_idx, 1]
    td = t_idx if dense.shape[1] > 1 else np.zeros_like(t_idx)
    if dense.shape[4]:
        vals = dense[bd, td, s, a, :] * scale[:, None]
        np.add.at(out[:, feats.n_indicator :], i_idx, vals)
    return out


def _demo_slots(
    batch: MDPBatch, window: np.ndarray, t: np.ndarray, s: np.ndarray
) -> np.ndarray:
    """The slot of the indicators of state ``s`` at time ``t`` of each window.

    Raises:
        ValueError: a state that is not reachable there (the demonstrations
            were not checked against the batch, :func:`check_demonstrations`).
    """
    time_ptr, level_ptr, reach = batch.reach
    level = time_ptr[window] + t
    # binary search of every step at once in its level (states sorted there)
    lo, hi = level_ptr[level].copy(), level_ptr[level + 1].copy()
    end = hi.copy()
    while np.any(lo < hi):
        active = lo < hi
        mid = (lo + hi) // 2
        less = active & (reach[np.minimum(mid, reach.size - 1)] < s)
        lo = np.where(less, mid + 1, lo)
        hi = np.where(active & ~less, mid, hi)
    if np.any(lo >= end) or np.any(reach[np.minimum(lo, reach.size - 1)] != s):
        raise ValueError("a demonstration visits a state its MDP cannot reach")
    return batch.feature_rows[window, 2] + lo - level_ptr[time_ptr[window]]


def trajectory_loglik(
    batch: MDPBatch, demos: Demonstrations, thetas: np.ndarray
) -> np.ndarray:
    """``log P(tau_i | theta_c)`` for every demonstration and cluster.

    Returns:
        ``[n_demos, n_clusters]`` natural-log likelihoods (policy and
        transition terms).
    """
    thetas = _check_thetas(batch, thetas)
    ev = evaluate_pairs(batch, thetas, demos=demos, want_features=False)
    return ev.loglik.reshape(batch.n_mdps, thetas.shape[0])


def occupancy(batch: MDPBatch, b: int, pi: np.ndarray) -> np.ndarray:
    """State-action occupancy ``D[t, s, a]`` of policy ``pi[t, s, a]`` in MDP ``b``.

    ``D[t]`` sums to 1 for every ``t`` (undiscounted visitation probabilities);
    weight by ``gamma**t`` for discounted counts.
    """
    horizon = int(batch.horizon[b])
    if pi.shape != (horizon, batch.n_states, batch.n_actions):
        raise ValueError(f"pi must be [{horizon}, S, A], got {pi.shape}")
    p_sas = batch.transitions.to_sparse()
    d_s = np.zeros(batch.n_states)
    d_s[batch.start_state[b]] = 1.0
    out = np.zeros_like(pi)
    for t in range(horizon):
        out[t] = d_s[:, None] * pi[t]
        d_s = p_sas.T @ out[t].ravel()
    return out


def sample_trajectory(
    rng: np.random.Generator, transitions: Transitions, pi: np.ndarray, start: int
) -> tuple[np.ndarray, np.ndarray]:
    """Roll out a time-indexed policy ``pi[t, s, a]`` from ``start``.

    Returns:
        ``(states[H + 1], actions[H])``.
    """
    horizon = pi.shape[0]
    states = np.empty(horizon + 1, dtype=np.int64)
    actions = np.empty(horizon, dtype=np.int64)
    states[0] = start
    prob = transitions.prob
    for t in range(horizon):
        s = states[t]
        a = rng.choice(pi.shape[2], p=pi[t, s])
        k = rng.choice(prob.shape[2], p=prob[s, a])
        actions[t] = a
        states[t + 1] = transitions.successors[s, a, k]
    return states, actions


# --------------------------------------------------------------------------
# Discounted infinite horizon (stationary policy, one MDP).


@dataclass(frozen=True)
class DiscountedSolution:
    """Stationary soft-optimal solution.

    Attributes:
        value: ``[n_states]`` soft value ``V(s)``.
        q_value: ``[n_states, n_actions]``.
        log_policy: ``[n_states, n_actions]`` ``log pi(a|s)``.
        iterations: sweeps until the tolerance was met.
    """

    value: np.ndarray
    q_value: np.ndarray
    log_policy: np.ndarray
    iterations: int


def discounted_soft_value_iteration(
    transitions: Transitions,
    reward: np.ndarray,
    discount: float,
    tol: float = 1e-10,
    max_iter: int = 100_000,
) -> DiscountedSolution:
    """Soft value iteration ``V = log sum_a exp(r + gamma P V)`` in log space.

    Args:
        transitions: the MDP's transitions.
        reward: ``[n_states, n_actions]``.
        discount: ``gamma`` in ``(0, 1)``.
        tol: stop when ``max |V_new - V| < tol``.
        max_iter: raise if not converged by then.

    Raises:
        ValueError: bad shapes, ``discount`` outside ``(0, 1)``.
        RuntimeError: no convergence within ``max_iter`` sweeps.
    """
    reward = np.asarray(reward, dtype=np.float64)
    if reward.shape != (transitions.n_states, transitions.n_actions):
        raise ValueError("reward must be [n_states, n_actions]")
    if not 0.0 < discount < 1.0:
        raise ValueError("an infinite horizon needs a discount in (0, 1)")
    succ, logp = transitions.successors, transitions.log_prob
    value = np.zeros(transitions.n_states)
    for it in range(1, max_iter + 1):
        q = reward + discount * _expected_next(succ, logp, value)
        new = logsumexp(q, axis=1)
        delta = np.max(np.abs(new - value))
        value = new
        if delta < tol:
            q = reward + discount * _expected_next(succ, logp, value)
            value = logsumexp(q, axis=1)
            return DiscountedSolution(value, q, q - value[:, None], it)
    raise RuntimeError(f"soft value iteration did not converge in {max_iter} sweeps")


def _expected_next(succ: np.ndarray, logp: np.ndarray, value: np.ndarray) -> np.ndarray:
    """``sum_s' P(s'|s,a) V(s')`` for the stationary (expected-value) backup."""
    return np.sum(np.exp(logp) * value[succ], axis=2)


def discounted_occupancy(
    transitions: Transitions, log_policy: np.ndarray, start: np.ndarray, discount: float
) -> np.ndarray:
    """Discounted state-action occupancy ``D(s, a) = sum_t gamma^t P(s_t=s, a_t=a)``.

    Solves ``(I - gamma P_pi^T) d = rho_0`` with a sparse solver; ``D`` sums
    to ``1 / (1 - gamma)``.

    Args:
        transitions: the MDP's transitions.
        log_policy: ``[n_states, n_actions]``.
        start: ``[n_states]`` initial distribution.
        discount: ``gamma`` in ``(0, 1)``.
    """
    pi = np.exp(log_policy)
    n_states = transitions.n_states
    p_sa_s = transitions.to_sparse()
    p_pi = sp.csr_matrix(p_sa_s.multiply(pi.reshape(-1, 1)))
    pick = sp.kron(sp.eye(n_states), np.ones((1, transitions.n_actions)), format="csr")
    p_ss = pick @ p_pi  # [s, s'] = sum_a pi(a|s) P(s'|s,a)
    lhs = sp.eye(n_states, format="csc") - discount * p_ss.T.tocsc()
    d_s = spla.spsolve(lhs, np.asarray(start, dtype=np.float64))
    return d_s[:, None] * pi
