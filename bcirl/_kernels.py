"""Compiled (numba) kernels behind :mod:`bcirl.softvi`.

Everything here works on the raw arrays of :class:`bcirl.mdp.MDPBatch`
(axis conventions in :mod:`bcirl.mdp`). The kernels loop over
(MDP, cluster) *pairs*, spread over threads by their reachable work
(:func:`balanced_buckets`); within a pair they only touch the states
that are reachable from the MDP's start state at each time step (the
"levels" computed by :func:`reachable_levels`).

Soft value iteration (finite horizon, time-indexed, log space; the causal
maximum-entropy backup of Ziebart 2010, which the paper cites)::

    V_H(s) = 0
    Q_t(s, a) = r_t(s, a) + sum_k P_k V_{t+1}(s'_k)
    V_t(s) = log sum_a exp(Q_t(s, a)),   pi_t(a|s) = exp(Q_t(s, a) - V_t(s))

``Q`` is a plain weighted sum, so the only transcendental functions are one
``exp`` per (state, action) and one ``log`` per state, with the usual
max-shift. Consecutive pairs of one MDP run as one backward pass with the
clusters as the innermost axis (:func:`_backward_group`). The ``exp`` of a
whole time level, and the ``log`` of its sums, each run in one branch-free
loop that the compiler vectorises (:func:`_exp_inplace`, :func:`_log_into`).
Hot indices are unsigned (``np.uint64``): numba wraps negative signed
indices with a select on every access, which the compiler cannot remove
for loaded or computed indices.
Arrays are copied element by element in loops, never by a slice assignment
from another array: for each such assignment numba compiles the builder of
its shape-mismatch message (f-strings, joins, integer formatting), which
cost about 3 s of a cache miss.
Values stay finite and policies normalised for any reward magnitude.
Log-likelihoods of demonstrated actions are formed as
``Q - V``, never from a rounded ``pi``.
"""

from __future__ import annotations

import numpy as np
from numba import njit, types
from numba.extending import intrinsic

from bcirl._threads import on_threads


@njit(cache=True)
def _heapsort(a):
    """Sort ``a`` in place (ascending).

    Hand-written because numba's ``np.sort`` compiles a quicksort of its own
    on every cache miss: :func:`reachable_levels` compiled in 6.5 s with it,
    4.8 s with this.
    """
    n = a.shape[0]
    for root in range(n // 2 - 1, -1, -1):
        _sift_down(a, root, n)
    for end in range(n - 1, 0, -1):
        top = a[0]
        a[0] = a[end]
        a[end] = top
        _sift_down(a, 0, end)


@njit(cache=True)
def _sift_down(a, root, n):
    """Restore the max-heap property of ``a[:n]`` below ``root``."""
    value = a[root]
    while True:
        child = 2 * root + 1
        if child >= n:
            break
        if child + 1 < n and a[child + 1] > a[child]:
            child += 1
        if a[child] <= value:
            break
        a[root] = a[child]
        root = child
    a[root] = value


@njit(cache=True)
def reachable_levels(successors, log_prob, start, horizon):
    """States reachable from each start at each time ``t = 0..H_b``.

    Returns:
        ``(time_ptr, level_ptr, states)``: level ``l = time_ptr[b] + t`` of MDP
        ``b`` holds ``states[level_ptr[l]:level_ptr[l + 1]]`` (sorted).
    """
    n_states, n_actions, n_succ = successors.shape
    n_mdps = start.shape[0]
    time_ptr = np.zeros(n_mdps + 1, dtype=np.int64)
    for b in range(n_mdps):
        time_ptr[b + 1] = time_ptr[b] + horizon[b] + 1
    n_levels = time_ptr[n_mdps]
    level_ptr = np.zeros(n_levels + 1, dtype=np.int64)
    cap = max(16, n_levels * 4)
    states = np.empty(cap, dtype=np.int64)
    mark = np.zeros(n_states, dtype=np.bool_)
    cur = np.empty(n_states, dtype=np.int64)
    nxt = np.empty(n_states, dtype=np.int64)
    pos = 0
    for b in range(n_mdps):
        n_cur = 1
        cur[0] = start[b]
        for t in range(horizon[b] + 1):
            level = time_ptr[b] + t
            level_ptr[level] = pos
            if pos + n_cur > cap:
                while pos + n_cur > cap:
                    cap *= 2
                grown = np.empty(cap, dtype=np.int64)
                for q in range(pos):  # no slice copy (module docstring)
                    grown[q] = states[q]
                states = grown
            for j in range(n_cur):
                states[pos + j] = cur[j]
            _heapsort(states[pos : pos + n_cur])
            pos += n_cur
            if t == horizon[b]:
                break
            n_nxt = 0
            for j in range(n_cur):
                s = cur[j]
                for a in range(n_actions):
                    for k in range(n_succ):
                        if log_prob[s, a, k] > -np.inf:
                            s2 = successors[s, a, k]
                            if not mark[s2]:
                                mark[s2] = True
                                nxt[n_nxt] = s2
                                n_nxt += 1
            for j in range(n_nxt):
                mark[nxt[j]] = False
                cur[j] = nxt[j]
            n_cur = n_nxt
        level_ptr[time_ptr[b] + horizon[b] + 1] = pos
    return time_ptr, level_ptr, states[:pos].copy()


@njit(cache=True)
def subset_levels(time_ptr, level_ptr, states, rows):
    """:func:`reachable_levels`' result for the MDPs ``rows`` of a batch.

    Reachability is each MDP's own, so the subset's levels are copies of the
    batch's: the same arrays as :func:`reachable_levels` on the subset's
    starts and horizons (tested), without the search.
    """
    n = rows.shape[0]
    new_time = np.zeros(n + 1, dtype=np.int64)
    total = 0
    for i in range(n):
        b = rows[i]
        new_time[i + 1] = new_time[i] + time_ptr[b + 1] - time_ptr[b]
        total += level_ptr[time_ptr[b + 1]] - level_ptr[time_ptr[b]]
    new_level = np.zeros(new_time[n] + 1, dtype=np.int64)
    new_states = np.empty(total, dtype=np.int64)
    pos = 0
    level = 0
    for i in range(n):
        b = rows[i]
        for old in range(time_ptr[b], time_ptr[b + 1]):
            new_level[level] = pos
            for j in range(level_ptr[old], level_ptr[old + 1]):
                new_states[pos] = states[j]
                pos += 1
            level += 1
    new_level[level] = pos
    return new_time, new_level, new_states


def _bitcast(source, target):
    """An intrinsic that reinterprets a ``source`` value's bits as ``target``."""

    @intrinsic
    def cast(typingctx, value):
        def codegen(context, builder, signature, args):
            return builder.bitcast(args[0], context.get_value_type(target))

        return target(source), codegen

    return cast


_i64_as_f64 = _bitcast(types.int64, types.float64)
_f64_as_i64 = _bitcast(types.float64, types.int64)


#: ``1.5 * 2**52``: adding it to ``|y| < 2**51`` rounds ``y`` to an integer
#: ``k`` and leaves ``k`` in the low bits of the sum (read without a
#: float-to-int conversion, which AVX2 lacks for 64-bit lanes)
_SHIFTER = 6755399441055744.0
_SHIFTER_BITS = 0x4338000000000000

# The transcendental helpers below run without numba's division check
# (``error_model="numpy"``) and with multiply-add contraction (``contract``)
# only: no reassociation, which would fold ``(y + _SHIFTER) - _SHIFTER``.
# Every element takes the same operations whether the compiler's vector body
# or its scalar remainder handles it, so a value does not depend on its
# position in the array (tested).


@njit(cache=True, error_model="numpy", fastmath={"contract"})
def _exp_inplace(x, lo, hi):
    """``x[lo:hi] = exp(x[lo:hi])`` for ``x <= 0``, vectorised (no libm call).

    Cody-Waite reduction ``x = k ln2 + r``, ``|r| <= ln2 / 2``, a degree-11
    Taylor polynomial for ``e^r`` (Estrin's scheme) and ``2^k`` from the
    exponent bits: relative error below 5e-14 (tested against ``np.exp``;
    9e-15 measured). Arguments below -708 give
    ``exp(-708)`` (about 3e-308) instead of a smaller number or 0; callers
    only use it for ``Q - max Q``, where such terms are negligible next to 1.
    The llvmlite wheels have no vector math library, and ``np.exp`` in a loop
    is a scalar libm call.
    """
    y = x[lo:hi]  # a loop from 0: unit-stride indexing the compiler vectorises
    for i in range(y.shape[0]):
        xi = max(y[i], -708.0)
        t = xi * 1.4426950408889634 + _SHIFTER
        kf = t - _SHIFTER
        r = (xi - kf * 0.6931471803691238) - kf * 1.9082149292705877e-10
        # the Taylor polynomial by Estrin's scheme: a short dependency chain
        r2 = r * r
        r4 = r2 * r2
        q_0 = (1.0 + r) + (0.5 + r * (1.0 / 6.0)) * r2
        q_1 = (1.0 / 24.0 + r * (1.0 / 120.0)) + (1.0 / 720.0 + r * (1.0 / 5040.0)) * r2
        q_2 = (1.0 / 40320.0 + r * (1.0 / 362880.0)) + (
            1.0 / 3628800.0 + r * (1.0 / 39916800.0)
        ) * r2
        p = (q_0 + q_1 * r4) + q_2 * (r4 * r4)
        # 2^k: the low 12 bits of t's bits are k's, shifted into the exponent
        y[i] = p * _i64_as_f64((_f64_as_i64(t) + 1023) << 52)


@njit(cache=True, error_model="numpy", fastmath={"contract"})
def _log_into(x, out, n):
    """``out[:n] = log(x[:n])`` for positive normal ``x``, vectorised.

    ``x = m 2^e`` with ``m`` in ``[sqrt(1/2), sqrt(2))`` (from the bits),
    ``log m = 2 atanh(f)``, ``f = (m - 1) / (m + 1)``, ``|f| <= 0.172``, by
    its odd series to ``f^21`` (truncation below 3e-17 of ``log m``), and
    ``e ln 2`` in two parts: within 2 ulp of ``np.log`` (tested).
    """
    for i in range(n):
        bits = _f64_as_i64(x[i])
        # e: the exponent once m is rounded past sqrt(2) (0x95F6... is
        # 2**52 * (2 - sqrt(2)), the mantissa distance from sqrt(2) to 2)
        e_bits = (bits + 0x00095F619980C433) & 0x7FF0000000000000
        m = _i64_as_f64(bits - e_bits + 0x3FF0000000000000)
        ef = _i64_as_f64((e_bits >> 52) + _SHIFTER_BITS) - (_SHIFTER + 1023.0)
        f = (m - 1.0) / (m + 1.0)
        s = f * f
        q = s * (
            1.0 / 3.0
            + s
            * (
                1.0 / 5.0
                + s
                * (
                    1.0 / 7.0
                    + s
                    * (
                        1.0 / 9.0
                        + s
                        * (
                            1.0 / 11.0
                            + s
                            * (
                                1.0 / 13.0
                                + s
                                * (
                                    1.0 / 15.0
                                    + s
                                    * (1.0 / 17.0 + s * (1.0 / 19.0 + s * (1.0 / 21.0)))
                                )
                            )
                        )
                    )
                )
            )
        )
        out[i] = ef * 0.6931471803691238 + (
            ef * 1.9082149292705877e-10 + (2.0 * f + 2.0 * f * q)
        )


def balanced_buckets(work, group_ptr, n_buckets):
    """Spread groups of items over ``n_buckets`` threads by their work (LPT).

    Greedy longest-processing-time split: the groups, heaviest first, each go
    to the bucket with the least work so far (ties: the lowest bucket). The
    split depends only on ``work``, ``group_ptr`` and ``n_buckets``; what each
    item computes does not depend on its bucket.

    The sort by work is numpy's (stable: equal work keeps the groups' order,
    as numba's mergesort did); compiling numba's took 3.4-3.8 s of every
    cache miss, the split alone takes 0.8 s.

    Args:
        work: ``[n_items]`` cost of each item (reachable rows).
        group_ptr: ``[n_groups + 1]`` items ``group_ptr[g]:group_ptr[g + 1]``
            stay together (the pairs of one MDP share a backward pass).
        n_buckets: threads.

    Returns:
        ``(order [n_items], bucket_ptr [n_buckets + 1])``: bucket ``t`` runs
        items ``order[bucket_ptr[t]:bucket_ptr[t + 1]]``, its groups in their
        original order.
    """
    work = np.asarray(work, dtype=np.int64)
    group_ptr = np.asarray(group_ptr, dtype=np.int64)
    cum = np.concatenate([[0], np.cumsum(work)])
    g_work = cum[group_ptr[1:]] - cum[group_ptr[:-1]]
    heavy = np.argsort(-g_work, kind="stable")
    return _lpt_buckets(g_work, heavy, group_ptr, work.shape[0], int(n_buckets))


@njit(cache=True)
def _lpt_buckets(g_work, heavy, group_ptr, n_items, n_buckets):
    """:func:`balanced_buckets` once its groups are sorted (``heavy``)."""
    n_groups = g_work.shape[0]
    load = np.zeros(n_buckets, dtype=np.int64)
    bucket = np.empty(n_groups, dtype=np.int64)
    for r in range(n_groups):
        g = heavy[r]
        best = 0
        for t in range(1, n_buckets):
            if load[t] < load[best]:
                best = t
        bucket[g] = best
        load[best] += g_work[g]
    # bucket by bucket, each one's groups in their original order
    bucket_ptr = np.zeros(n_buckets + 1, dtype=np.int64)
    for g in range(n_groups):
        bucket_ptr[bucket[g] + 1] += group_ptr[g + 1] - group_ptr[g]
    for t in range(1, n_buckets + 1):
        bucket_ptr[t] += bucket_ptr[t - 1]
    fill = bucket_ptr[:n_buckets].copy()
    order = np.empty(n_items, dtype=np.int64)
    for g in range(n_groups):
        pos = fill[bucket[g]]
        for i in range(group_ptr[g], group_ptr[g + 1]):
            order[pos] = i
            pos += 1
        fill[bucket[g]] = pos
    return order, bucket_ptr


@njit(cache=True)
def _widest_level(level_ptr, base, horizon):
    """Most states in one of an MDP's levels ``t = 0..horizon - 1``."""
    width = 0
    for t in range(horizon):
        width = max(width, level_ptr[base + t + 1] - level_ptr[base + t])
    return width


@njit(cache=True)
def _widest_span(time_ptr, level_ptr, horizon):
    """Most reachable ``(t, s)`` rows ``t < H_b`` of one MDP of the batch (>= 1)."""
    widest = 1
    for b in range(horizon.shape[0]):
        span = level_ptr[time_ptr[b] + horizon[b]] - level_ptr[time_ptr[b]]
        if span > widest:
            widest = span
    return widest


#: :func:`_backward_group` forms the rewards and ``Q`` of this many clusters
#: together, in registers (its loop body is written out for four); the
#: clusters left over go one at a time
_CLUSTER_BLOCK = 4
#: the unsigned offsets of a block's clusters 1 to 3 (the module docstring
#: says why indices are unsigned)
_U1 = np.uint64(1)
_U2 = np.uint64(2)
_U3 = np.uint64(3)


@njit(cache=True)
def _backward_group(
    successors,
    prob,
    log_prob,
    ind,
    dense,
    n_ind,
    gamma,
    level_ptr,
    reach,
    base,
    horizon,
    demo_states,
    demo_actions,
    demo_len,
    theta_t,
    bi,
    bd,
    fo,
    pi_rows,
    pi_first,
    write_pi,
    v_next,
    v_cur,
    qf,
    demo_dq,
    sums,
    logs,
    loglik,
    v_start,
):
    """Soft value iteration of one MDP under ``C`` rewards at once.

    The clusters are the innermost axis: the MDP's successors and
    demonstration are read once for all ``C`` rewards, and each cluster's
    values sit next to the others'. Clusters go four at a time, their
    rewards, ``Q`` and ``max Q`` in registers, each feature, successor and
    probability read once for the four; the rest one at a time. Each
    cluster's arithmetic runs in the same order either way and whatever
    ``C`` is, so a pair's results are bitwise the same alone or in a group
    (tested). The ``exp`` of a level's ``Q - max Q`` and the ``log`` of its
    sums each run in one vectorised loop (:func:`_exp_inplace`,
    :func:`_log_into`).

    Args:
        successors, prob, log_prob, ind, dense, n_ind, gamma: the batch.
        level_ptr, reach: reachable states per level (:func:`reachable_levels`).
        base, horizon: the MDP's first level and horizon.
        demo_states, demo_actions, demo_len: its demonstration (``demo_len``
            0: none).
        theta_t: ``[n_features, C]`` the rewards, cluster-minor.
        bi, bd: the MDP's rows of the indicator / dense features.
        fo: the MDP's first slot of indicators by slot, ``-1``: by state
            (:meth:`bcirl.mdp.Features.row_map`).
        pi_rows: ``[rows, n_actions]``; cluster ``c``'s policy goes to rows
            ``pi_first[c] + slot`` when ``write_pi``.
        v_next, v_cur: ``[n_states, >= C]`` scratch.
        qf: scratch of at least (widest level) * ``n_actions * C`` floats.
        demo_dq: scratch of at least ``C`` floats (each cluster's
            ``Q - max Q`` of the demonstrated action at the current level).
        sums, logs: scratch of at least (widest level) * ``C`` floats (each
            state and cluster's ``sum_a exp(Q - max Q)``, and its log).
        loglik, v_start: ``[C]`` outputs: the demonstration's log-likelihood
            (policy and transition terms) and ``V_0(start)``.
    """
    n_c = theta_t.shape[1]
    n_actions = successors.shape[1]
    n_succ = successors.shape[2]
    n_groups = ind.shape[4]
    n_dense = dense.shape[4]
    multi_t_i = ind.shape[1] > 1
    multi_t_d = dense.shape[1] > 1
    slot0 = level_ptr[base]
    for c in range(n_c):
        loglik[c] = 0.0
        v_start[c] = 0.0
    for j in range(level_ptr[base + horizon], level_ptr[base + horizon + 1]):
        for c in range(n_c):
            v_next[reach[j], c] = 0.0
    for t in range(horizon - 1, -1, -1):
        lo = level_ptr[base + t]
        hi = level_ptr[base + t + 1]
        scale = gamma**t
        # this level's features (C-contiguous views: cheaper indexing)
        ind_t = ind[bi, t if multi_t_i else 0]
        dense_t = dense[bd, t if multi_t_d else 0]
        if t < demo_len:
            ds = demo_states[t]
            da = demo_actions[t]
        else:
            ds = -1
            da = -1
        for j in range(lo, hi):
            s = reach[j]
            fs = s if fo < 0 else fo + j - slot0  # the row of its indicators
            row = (j - lo) * n_actions
            c = 0
            while c + _CLUSTER_BLOCK <= n_c:
                cu = np.uint64(c)
                # four clusters side by side, in registers: each feature,
                # successor and probability read once for the four
                m_0 = -np.inf
                m_1 = -np.inf
                m_2 = -np.inf
                m_3 = -np.inf
                for a in range(n_actions):
                    r_0 = 0.0
                    r_1 = 0.0
                    r_2 = 0.0
                    r_3 = 0.0
                    for g in range(n_groups):
                        k = ind_t[fs, a, g]
                        if k >= 0:
                            r_0 += theta_t[k, cu]
                            r_1 += theta_t[k, cu + _U1]
                            r_2 += theta_t[k, cu + _U2]
                            r_3 += theta_t[k, cu + _U3]
                    for d in range(n_dense):
                        f = dense_t[s, a, d]
                        r_0 += theta_t[n_ind + d, cu] * f
                        r_1 += theta_t[n_ind + d, cu + _U1] * f
                        r_2 += theta_t[n_ind + d, cu + _U2] * f
                        r_3 += theta_t[n_ind + d, cu + _U3] * f
                    q_0 = r_0 * scale
                    q_1 = r_1 * scale
                    q_2 = r_2 * scale
                    q_3 = r_3 * scale
                    for k in range(n_succ):
                        s_k = np.uint64(successors[s, a, k])
                        p_k = prob[s, a, k]
                        q_0 += p_k * v_next[s_k, cu]
                        q_1 += p_k * v_next[s_k, cu + _U1]
                        q_2 += p_k * v_next[s_k, cu + _U2]
                        q_3 += p_k * v_next[s_k, cu + _U3]
                    off = np.uint64((row + a) * n_c + c)
                    qf[off] = q_0
                    qf[off + _U1] = q_1
                    qf[off + _U2] = q_2
                    qf[off + _U3] = q_3
                    m_0 = max(m_0, q_0)
                    m_1 = max(m_1, q_1)
                    m_2 = max(m_2, q_2)
                    m_3 = max(m_3, q_3)
                # the max-shift found while Q was formed
                v_cur[s, cu] = m_0
                v_cur[s, cu + _U1] = m_1
                v_cur[s, cu + _U2] = m_2
                v_cur[s, cu + _U3] = m_3
                for a in range(n_actions):
                    off = np.uint64((row + a) * n_c + c)
                    qf[off] -= m_0
                    qf[off + _U1] -= m_1
                    qf[off + _U2] -= m_2
                    qf[off + _U3] -= m_3
                c += 4
            while c < n_c:
                # one cluster's reward and Q in registers
                cu = np.uint64(c)
                m_0 = -np.inf
                for a in range(n_actions):
                    r_0 = 0.0
                    for g in range(n_groups):
                        k = ind_t[fs, a, g]
                        if k >= 0:
                            r_0 += theta_t[k, cu]
                    for d in range(n_dense):
                        r_0 += theta_t[n_ind + d, cu] * dense_t[s, a, d]
                    q_0 = r_0 * scale
                    for k in range(n_succ):
                        q_0 += prob[s, a, k] * v_next[successors[s, a, k], cu]
                    qf[np.uint64((row + a) * n_c + c)] = q_0
                    m_0 = max(m_0, q_0)
                v_cur[s, cu] = m_0
                for a in range(n_actions):
                    qf[np.uint64((row + a) * n_c + c)] -= m_0
                c += 1
            if s == ds:
                dq_off = (row + da) * n_c
                s_next = demo_states[t + 1]
                found = False
                for k in range(n_succ):
                    if successors[s, da, k] == s_next and log_prob[s, da, k] > -np.inf:
                        for c in range(n_c):
                            loglik[c] += log_prob[s, da, k]
                        found = True
                        break
                if not found:
                    for c in range(n_c):
                        loglik[c] = -np.inf
                for c in range(n_c):
                    demo_dq[c] = qf[dq_off + c]
        # exp(Q - max Q) of the whole level in one branch-free, vectorisable loop
        _exp_inplace(qf, 0, (hi - lo) * n_actions * n_c)
        # each (state, cluster)'s sum of exp(Q - max Q) over the actions
        for j in range(lo, hi):
            row = (j - lo) * n_actions
            c = 0
            while c + _CLUSTER_BLOCK <= n_c:
                acc_0 = 0.0
                acc_1 = 0.0
                acc_2 = 0.0
                acc_3 = 0.0
                for a in range(n_actions):
                    off = np.uint64((row + a) * n_c + c)
                    acc_0 += qf[off]
                    acc_1 += qf[off + _U1]
                    acc_2 += qf[off + _U2]
                    acc_3 += qf[off + _U3]
                off = np.uint64((j - lo) * n_c + c)
                sums[off] = acc_0
                sums[off + _U1] = acc_1
                sums[off + _U2] = acc_2
                sums[off + _U3] = acc_3
                c += 4
            while c < n_c:
                acc_0 = 0.0
                for a in range(n_actions):
                    acc_0 += qf[np.uint64((row + a) * n_c + c)]
                sums[np.uint64((j - lo) * n_c + c)] = acc_0
                c += 1
        # and their logs, in one vectorised loop
        _log_into(sums, logs, (hi - lo) * n_c)
        for j in range(lo, hi):
            s = reach[j]
            row = (j - lo) * n_actions
            slot = j - slot0
            for c in range(n_c):
                at = np.uint64((j - lo) * n_c + c)
                log_acc = logs[at]
                if write_pi:
                    inv = 1.0 / sums[at]
                    r_pi = pi_first[c] + slot
                    for a in range(n_actions):
                        pi_rows[r_pi, a] = qf[np.uint64((row + a) * n_c + c)] * inv
                v_cur[s, np.uint64(c)] += log_acc
                if s == ds:
                    loglik[c] += demo_dq[c] - log_acc
        if t == 0:
            for c in range(n_c):
                v_start[c] = v_cur[reach[lo], c]
        # level t + 1's values are no longer read: v_cur becomes v_next
        v_next, v_cur = v_cur, v_next


@njit(cache=True)
def _propagate_level(
    successors,
    prob,
    ind_t,
    dense_t,
    n_ind,
    scale,
    level_ptr,
    level,
    reach,
    slot0,
    fo,
    pi,
    d_cur,
    d_next,
    fe,
):
    """One step of a forward pass: level ``level``'s ``d_cur`` by ``pi``.

    Sets the next level's ``d_next`` to each row's measure, spread over the
    actions by ``pi[slot, a]``, through the transitions, and adds the rows'
    discounted (``scale``) feature counts to ``fe``; ``ind_t`` and
    ``dense_t`` are the level's features (by slot from ``fo``, or by state
    when ``fo < 0``). The measure may be signed (:mod:`bcirl.causal`).
    """
    n_actions = successors.shape[1]
    n_succ = successors.shape[2]
    n_groups = ind_t.shape[2]
    n_dense = dense_t.shape[2]
    lo = level_ptr[level]
    hi = level_ptr[level + 1]
    for j in range(hi, level_ptr[level + 2]):
        d_next[reach[j]] = 0.0
    for j in range(lo, hi):
        s = reach[j]
        ps = d_cur[s]
        if ps == 0.0:
            continue
        slot = j - slot0
        fs = s if fo < 0 else fo + slot
        # the measure that stays in s, and each dense feature's count, are
        # summed in registers: adding each action's share to memory would
        # chain every update through a store and a load
        stay = 0.0
        for a in range(n_actions):
            x = ps * pi[slot, a]
            if x == 0.0:
                continue
            gx = scale * x
            for g in range(n_groups):
                k = ind_t[fs, a, g]
                if k >= 0:
                    fe[np.uint64(k)] += gx
            for k in range(n_succ):
                s_k = successors[s, a, k]
                if s_k == s:
                    stay += x * prob[s, a, k]
                else:
                    d_next[np.uint64(s_k)] += x * prob[s, a, k]
        if stay != 0.0:
            d_next[s] += stay
        for d in range(n_dense):
            count = 0.0
            for a in range(n_actions):
                count += (scale * (ps * pi[slot, a])) * dense_t[s, a, d]
            fe[n_ind + d] += count


@njit(cache=True)
def _forward_pair(
    successors,
    prob,
    ind,
    dense,
    n_ind,
    gamma,
    level_ptr,
    reach,
    base,
    horizon,
    start,
    bi,
    bd,
    fo,
    pi,
    d_cur,
    d_next,
    fe,
):
    """Expected discounted feature counts of one pair, from ``pi[slot, a]``."""
    multi_t_i = ind.shape[1] > 1
    multi_t_d = dense.shape[1] > 1
    slot0 = level_ptr[base]
    for k in range(fe.shape[0]):
        fe[k] = 0.0
    d_cur[start] = 1.0
    for t in range(horizon):
        _propagate_level(
            successors,
            prob,
            ind[bi, t if multi_t_i else 0],
            dense[bd, t if multi_t_d else 0],
            n_ind,
            gamma**t,
            level_ptr,
            base + t,
            reach,
            slot0,
            fo,
            pi,
            d_cur,
            d_next,
            fe,
        )
        tmp = d_cur
        d_cur = d_next
        d_next = tmp


def evaluate_pairs(
    successors,
    prob,
    log_prob,
    ind,
    dense,
    feat_rows,
    n_ind,
    gamma,
    start,
    horizon,
    time_ptr,
    level_ptr,
    reach,
    demo_states,
    demo_actions,
    demo_len,
    thetas,
    pair_b,
    pair_c,
    want_fe,
    fe_out,
    loglik_out,
    log_z_out,
    order,
    bucket_ptr,
    pi_store,
    pi_offsets,
):
    """Log-likelihood (and optionally feature expectations) of many pairs, on threads.

    Each bucket is one call of the compiled :func:`_evaluate_chunk` on a
    thread of :func:`bcirl._threads.on_threads`.

    Args (beyond the batch arrays):
        demo_states, demo_actions, demo_len: the demonstration of each MDP.
        thetas: ``[n_clusters, n_features]``.
        pair_b, pair_c: ``[n_pairs]`` MDP and cluster of each pair.
        want_fe: also run the forward pass and fill ``fe_out``.
        fe_out: ``[n_pairs, n_features]`` expected discounted feature counts.
        loglik_out: ``[n_pairs]`` log P(demo_b | theta_c).
        log_z_out: ``[n_pairs]`` soft value ``V_0(start_b)``.
        order, bucket_ptr: call ``k`` evaluates pairs
            ``order[bucket_ptr[k]:bucket_ptr[k + 1]]``
            (:func:`bcirl.softvi._schedule`).
        pi_store: ``[sum of spans, n_actions]`` where pair ``p``'s policy is
            kept, rows ``pi_offsets[p]:pi_offsets[p + 1]`` (shape ``(0, A)``:
            keep nothing).
        pi_offsets: ``[n_pairs + 1]`` row offsets into ``pi_store``.
    """
    max_slots = _widest_span(time_ptr, level_ptr, horizon)
    # Pairs are independent: each bucket of pairs runs on its own thread with
    # its own scratch, and every pair writes only its own output rows, so the
    # result does not depend on the number of threads or the buckets.
    head = (
        successors,
        prob,
        log_prob,
        ind,
        dense,
        feat_rows,
        n_ind,
        gamma,
        start,
        horizon,
        time_ptr,
        level_ptr,
        reach,
        demo_states,
        demo_actions,
        demo_len,
        thetas,
        pair_b,
        pair_c,
        want_fe,
        fe_out,
        loglik_out,
        log_z_out,
        order,
    )
    tail = (max_slots, pi_store, pi_offsets)
    spans = zip(bucket_ptr[:-1], bucket_ptr[1:], strict=True)
    on_threads(_evaluate_chunk, [(*head, lo, hi, *tail) for lo, hi in spans])


#: most clusters of one MDP that :func:`_evaluate_chunk` evaluates at once
_GROUP_MAX = 16


@njit(cache=True, nogil=True)
def _evaluate_chunk(
    successors,
    prob,
    log_prob,
    ind,
    dense,
    feat_rows,
    n_ind,
    gamma,
    start,
    horizon,
    time_ptr,
    level_ptr,
    reach,
    demo_states,
    demo_actions,
    demo_len,
    thetas,
    pair_b,
    pair_c,
    want_fe,
    fe_out,
    loglik_out,
    log_z_out,
    order,
    q_lo,
    q_hi,
    max_slots,
    pi_store,
    pi_offsets,
):
    """Pairs ``order[q_lo:q_hi]`` of :func:`evaluate_pairs`, with one scratch set.

    Consecutive pairs of one MDP (up to :data:`_GROUP_MAX`) run their backward
    passes together (:func:`_backward_group`); the results are bitwise those
    of one pair at a time, so they do not depend on how pairs are chunked.
    """
    n_states, n_actions, _ = successors.shape
    n_feat = thetas.shape[1]
    keep = pi_store.shape[0] > 0
    # the longest run of one MDP's pairs, and the widest level
    g_max = 1
    run = 1
    for q in range(q_lo + 1, q_hi):
        run = run + 1 if pair_b[order[q]] == pair_b[order[q - 1]] else 1
        if run > g_max:
            g_max = run
    g_max = min(g_max, _GROUP_MAX)
    width = 1
    for b in range(start.shape[0]):
        width = max(width, _widest_level(level_ptr, time_ptr[b], horizon[b]))
    n_scratch = 1 if keep else (max_slots * g_max if want_fe else 1)
    scratch = np.empty((n_scratch, n_actions))
    # flat buffers, viewed as C-contiguous [rows, n_c] for each group
    v_next_buf = np.zeros(n_states * g_max)
    v_cur_buf = np.zeros(n_states * g_max)
    qf = np.empty(width * n_actions * g_max)
    demo_dq = np.empty(g_max)
    sums = np.empty(width * g_max)
    logs = np.empty(width * g_max)
    ll_g = np.empty(g_max)
    vz_g = np.empty(g_max)
    pi_first = np.zeros(g_max, dtype=np.int64)
    theta_buf = np.empty(n_feat * g_max)
    d_cur = np.zeros(n_states)
    d_next = np.zeros(n_states)
    q = q_lo
    while q < q_hi:
        b = pair_b[order[q]]
        e = q + 1
        while e < q_hi and e - q < g_max and pair_b[order[e]] == b:
            e += 1
        n_c = e - q
        base = time_ptr[b]
        span = level_ptr[base + horizon[b]] - level_ptr[base]
        bi = feat_rows[b, 0]
        bd = feat_rows[b, 1]
        fo = feat_rows[b, 2]
        theta_t = theta_buf[: n_feat * n_c].reshape(n_feat, n_c)
        for c in range(n_c):
            p = order[q + c]
            for k in range(n_feat):
                theta_t[k, c] = thetas[pair_c[p], k]
            pi_first[c] = pi_offsets[p] if keep else c * span
        pi_rows = pi_store if keep else scratch
        write_pi = keep or want_fe
        _backward_group(
            successors,
            prob,
            log_prob,
            ind,
            dense,
            n_ind,
            gamma,
            level_ptr,
            reach,
            base,
            horizon[b],
            demo_states[b],
            demo_actions[b],
            demo_len[b],
            theta_t,
            bi,
            bd,
            fo,
            pi_rows,
            pi_first[:n_c],
            write_pi,
            v_next_buf[: n_states * n_c].reshape(n_states, n_c),
            v_cur_buf[: n_states * n_c].reshape(n_states, n_c),
            qf,
            demo_dq,
            sums,
            logs,
            ll_g[:n_c],
            vz_g[:n_c],
        )
        for c in range(n_c):
            p = order[q + c]
            loglik_out[p] = ll_g[c]
            log_z_out[p] = vz_g[c]
            if want_fe:
                _forward_pair(
                    successors,
                    prob,
                    ind,
                    dense,
                    n_ind,
                    gamma,
                    level_ptr,
                    reach,
                    base,
                    horizon[b],
                    start[b],
                    bi,
                    bd,
                    fo,
                    pi_rows[pi_first[c] : pi_first[c] + span],
                    d_cur,
                    d_next,
                    fe_out[p],
                )
        q = e


def forward_stored(
    successors,
    prob,
    ind,
    dense,
    feat_rows,
    n_ind,
    gamma,
    start,
    horizon,
    time_ptr,
    level_ptr,
    reach,
    pair_b,
    pi_store,
    pi_offsets,
    which,
    fe_out,
    order,
    bucket_ptr,
):
    """Feature expectations of stored pairs ``which`` (rows of ``fe_out``), on threads.

    Call ``k`` runs rows ``order[bucket_ptr[k]:bucket_ptr[k + 1]]``
    (:func:`bcirl.softvi._schedule`), one call of the compiled
    :func:`_forward_stored_rows` (:func:`bcirl._threads.on_threads`); each
    row's figures do not depend on its thread.
    """
    head = (
        successors,
        prob,
        ind,
        dense,
        feat_rows,
        n_ind,
        gamma,
        start,
        horizon,
        time_ptr,
        level_ptr,
        reach,
        pair_b,
        pi_store,
        pi_offsets,
        which,
        fe_out,
        order,
    )
    spans = zip(bucket_ptr[:-1], bucket_ptr[1:], strict=True)
    on_threads(_forward_stored_rows, [(*head, lo, hi) for lo, hi in spans])


@njit(cache=True, nogil=True)
def _forward_stored_rows(
    successors,
    prob,
    ind,
    dense,
    feat_rows,
    n_ind,
    gamma,
    start,
    horizon,
    time_ptr,
    level_ptr,
    reach,
    pair_b,
    pi_store,
    pi_offsets,
    which,
    fe_out,
    order,
    lo,
    hi,
):
    """:func:`forward_stored`'s rows ``order[lo:hi]``, on the calling thread."""
    n_states = successors.shape[0]
    d_cur = np.zeros(n_states)
    d_next = np.zeros(n_states)
    for q in range(lo, hi):
        r = order[q]
        p = which[r]
        b = pair_b[p]
        _forward_pair(
            successors,
            prob,
            ind,
            dense,
            n_ind,
            gamma,
            level_ptr,
            reach,
            time_ptr[b],
            horizon[b],
            start[b],
            feat_rows[b, 0],
            feat_rows[b, 1],
            feat_rows[b, 2],
            pi_store[pi_offsets[p] : pi_offsets[p + 1]],
            d_cur,
            d_next,
            fe_out[r],
        )
