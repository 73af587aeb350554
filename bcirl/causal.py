"""The exact gradient of the causal log-likelihood ``log P(tau | theta)``.

Conventions are those of :mod:`bcirl.softvi`: (MDP ``b``, cluster ``c``)
pairs, ``thetas[c, k]``, discounted rewards ``r_t = gamma**t theta . phi_t``.

The estimators report ``log P(tau | theta) = sum_t log pi_t(a_t | s_t) + log
P(s_{t+1} | s_t, a_t)``. With ``log pi_t(a|s) = Q_t(s, a) - V_t(s)`` and
``Q_t(s, a) = r_t(s, a) + sum_s' P(s'|s, a) V_{t+1}(s')``, for a demonstration
of ``T`` steps::

    log P(tau) = sum_{t<T} r_t(s_t, a_t) - V_0(s_0)
                 + sum_{1<=t<=T} [ E_{s'~P(.|s_{t-1}, a_{t-1})} V_t(s') - V_t(s_t) ]

(the last ``-V_T(s_T)`` is left out: the likelihood has no term at ``T``).
Each soft value's gradient is the policy's expected future feature counts,
``dV_t(s)/dtheta = E_pi[sum_{t'>=t} gamma**t' phi_t' | s_t = s]``, so the
gradient of every ``V`` term at once is one *forward* pass of a signed
measure: ``-1`` injected at ``s_0``, and at each later step the predicted
successors ``+P(.|s_{t-1}, a_{t-1})`` and ``-1`` at the observed ``s_t``, all
propagated by the policy. Its expected features, added to ``phi(tau)``, are
the exact gradient, at the cost of the MaxEnt gradient's forward pass.

When every observed next state is the predicted one (deterministic moves),
the injections cancel and this is the MaxEnt gradient ``phi(tau) - E_pi[phi]``
(paper Eqs. 2-3). Gridded data that never show the moves the transition
model allows make the two differ systematically; the M-step then ascends what
the E-step and the reports measure only with this gradient
(``docs/ARCHITECTURE.md``, "The objective").
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from numba import njit

from bcirl import softvi
from bcirl._kernels import _propagate_level
from bcirl._threads import on_threads
from bcirl.mdp import Demonstrations, MDPBatch, RemoteBatch, segment_rows
from bcirl.softvi import (
    PolicyBuffer,
    StoredPolicies,
    _schedule,
    _threads_for,
    demo_feature_counts,
    evaluate_pairs,
)


@dataclass(frozen=True)
class CausalGradient:
    """Log-likelihoods and their exact gradients for (demonstration, cluster) pairs.

    Attributes:
        loglik: ``[n_pairs]`` ``log P(tau_b | theta_c)`` [nats].
        grad: ``[n_pairs, n_features]`` its gradient in ``theta_c``.
    """

    loglik: np.ndarray
    grad: np.ndarray


@njit(cache=True, nogil=True)
def _signed_forward_rows(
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
    demo_states,
    demo_actions,
    demo_len,
    pair_b,
    pi_store,
    pi_offsets,
    which,
    out,
    order,
    q_lo,
    q_hi,
    d_cur,
    d_next,
):
    """``sum_t sum_s,a D_t(s) pi_t(a|s) gamma**t phi_t(s, a)`` of the signed measure.

    ``D_0 = -delta(s_0)``; ``D_t = (D_{t-1} propagated by pi and P)
    + P(.|s_{t-1}, a_{t-1}) - delta(s_t)`` along the pair's demonstration
    (the ``-delta`` only for ``t < T``). Written to ``out[r]`` for stored pair
    ``which[r]``, for the rows ``r = order[q_lo:q_hi]``; ``d_cur`` and
    ``d_next`` are ``[n_states]`` zeros, and are left so.
    """
    n_states, n_actions, n_succ = successors.shape
    multi_t_i = ind.shape[1] > 1
    multi_t_d = dense.shape[1] > 1
    for q in range(q_lo, q_hi):
        r = order[q]
        p = which[r]
        b = pair_b[p]
        base = time_ptr[b]
        n_t = demo_len[b]
        bi = feat_rows[b, 0]
        bd = feat_rows[b, 1]
        fo = feat_rows[b, 2]
        pi = pi_store[pi_offsets[p] : pi_offsets[p + 1]]
        slot0 = level_ptr[base]
        fe = out[r]
        for k in range(fe.shape[0]):
            fe[k] = 0.0
        if n_t == 0:
            continue
        d_cur[start[b]] = -1.0
        for t in range(horizon[b]):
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
            if t < n_t:
                s_t = demo_states[b, t]
                a_t = demo_actions[b, t]
                for k in range(n_succ):
                    d_next[successors[s_t, a_t, k]] += prob[s_t, a_t, k]
                if t + 1 < n_t:
                    d_next[demo_states[b, t + 1]] -= 1.0
            d_cur, d_next = d_next, d_cur
        for j in range(level_ptr[base], level_ptr[base + horizon[b] + 1]):
            d_cur[reach[j]] = 0.0
            d_next[reach[j]] = 0.0


def _kernel_args(
    batch: MDPBatch, demos: Demonstrations, stored: StoredPolicies
) -> tuple:
    """The leading arguments of :func:`_signed_forward_rows` and the Hessian's rows."""
    time_ptr, level_ptr, reach = batch.reach
    tr, feats = batch.transitions, batch.features
    return (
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
        demos.states,
        demos.actions,
        demos.lengths,
        stored.pair_mdp,
        stored.pi,
        stored.offsets,
    )


def stored_causal_terms(
    batch: MDPBatch,
    demos: Demonstrations,
    stored: StoredPolicies,
    which: np.ndarray,
) -> np.ndarray:
    """The value terms' gradient of stored pairs ``which``, no new backward pass.

    Args:
        batch, demos: the data the policies were computed on.
        stored: the policies (``evaluate_pairs(..., keep_policies=True)``).
        which: ``[n_out]`` stored pairs.

    Returns:
        ``[n_out, n_features]``: added to the demonstrations' feature counts
        (:func:`bcirl.softvi.demo_feature_counts`), the exact gradient of
        their log-likelihoods.
    """
    if isinstance(batch, RemoteBatch):
        return batch.stored_causal_terms(demos, stored, which)
    which = np.ascontiguousarray(which, dtype=np.int64)
    if stored.pair_ptr is not None:
        if which.size == 0:
            return np.zeros((0, batch.n_features))
        rows, ptr = segment_rows(stored.pair_ptr, which)
        flat = StoredPolicies(stored.pair_mdp, stored.offsets, stored.pi)
        per_window = stored_causal_terms(batch.flat(), demos.flat(), flat, rows)
        return np.add.reduceat(per_window, ptr[:-1], axis=0)
    if which.size and (which.min() < 0 or which.max() >= stored.pair_mdp.shape[0]):
        raise ValueError("stored pair index out of range")
    out = np.zeros((which.shape[0], batch.n_features))
    work = batch.reachable_counts()[stored.pair_mdp[which]]
    args = (*_kernel_args(batch, demos, stored), which, out)
    # threads for a large problem, as for the backward pass
    n_threads = _threads_for(int(work.sum()) * batch.n_actions)
    order, bucket_ptr = _schedule(
        work, np.arange(which.shape[0]), n_threads, batch.n_actions
    )
    n_states = batch.n_states
    on_threads(
        _signed_forward_rows,
        [
            (*args, order, lo, hi, np.zeros(n_states), np.zeros(n_states))
            for lo, hi in zip(bucket_ptr[:-1], bucket_ptr[1:], strict=True)
        ],
    )
    return out


def causal_terms(
    batch: MDPBatch,
    demos: Demonstrations,
    thetas: np.ndarray,
    pair_mdp: np.ndarray | None = None,
    pair_cluster: np.ndarray | None = None,
) -> CausalGradient:
    """``log P(tau_b | theta_c)`` and the value terms of its gradient.

    One backward pass (policies kept) and one signed forward pass per pair;
    :func:`causal_gradient` adds the demonstrations' feature counts.

    Args:
        batch, demos: the MDPs and their demonstrations.
        thetas: ``[n_clusters, n_features]``.
        pair_mdp, pair_cluster: ``[n_pairs]``; default: every MDP with every
            cluster, MDP-major.

    Returns:
        A :class:`CausalGradient` whose ``grad`` lacks ``phi(tau_b)``.
    """
    if isinstance(batch, RemoteBatch):
        loglik, grad = batch.causal_terms(demos, thetas, pair_mdp, pair_cluster)
        return CausalGradient(loglik, grad)
    thetas = np.atleast_2d(np.asarray(thetas, dtype=np.float64))
    if pair_mdp is None or pair_cluster is None:
        pair_mdp = np.repeat(np.arange(batch.n_mdps), thetas.shape[0])
        pair_cluster = np.tile(np.arange(thetas.shape[0]), batch.n_mdps)
    pair_mdp = np.asarray(pair_mdp, dtype=np.int64)
    pair_cluster = np.asarray(pair_cluster, dtype=np.int64)
    loglik = np.zeros(pair_mdp.size)
    terms = np.zeros((pair_mdp.size, batch.n_features))
    # pairs are independent: chunks whose policies fit in POLICY_BYTES give
    # each pair's figures bit for bit; every chunk's policies go into the
    # memory of the largest (held here), not a new array each
    chunks = policy_chunks(batch, pair_mdp)
    rows = batch.reachable_counts()[pair_mdp]
    buffer = PolicyBuffer()
    held = buffer.take(  # noqa: F841 (keeps the buffer's memory alive)
        (max((int(rows[lo:hi].sum()) for lo, hi in chunks), default=0), batch.n_actions)
    )
    for lo, hi in chunks:
        ev = evaluate_pairs(
            batch,
            thetas,
            pair_mdp[lo:hi],
            pair_cluster[lo:hi],
            demos=demos,
            want_features=False,
            keep_policies=True,
            policy_buffer=buffer,
        )
        loglik[lo:hi] = ev.loglik
        terms[lo:hi] = stored_causal_terms(
            batch, demos, ev.policies, np.arange(hi - lo)
        )
    return CausalGradient(loglik, terms)


def policy_chunks(batch: MDPBatch, pair_mdp: np.ndarray) -> list[tuple[int, int]]:
    """Runs ``[lo, hi)`` of pairs whose policies fit in ``POLICY_BYTES`` together.

    Consecutive, in order, each of at least one pair (a pair larger than the
    budget runs alone); one run when everything fits
    (:data:`bcirl.softvi.POLICY_BYTES`).
    """
    size = batch.reachable_counts()[pair_mdp] * (batch.n_actions * 8)
    ends = np.cumsum(size)
    out, lo = [], 0
    while lo < size.size:
        spent = ends[lo - 1] if lo else 0
        hi = int(np.searchsorted(ends, spent + softvi.POLICY_BYTES, side="right"))
        hi = max(hi, lo + 1)
        out.append((lo, hi))
        lo = hi
    return out


def causal_gradient(
    batch: MDPBatch,
    demos: Demonstrations,
    thetas: np.ndarray,
    pair_mdp: np.ndarray | None = None,
    pair_cluster: np.ndarray | None = None,
    phi_demo: np.ndarray | None = None,
) -> CausalGradient:
    """``log P(tau_b | theta_c)`` and its exact gradient for (MDP, cluster) pairs.

    Args:
        batch, demos: the MDPs and their demonstrations.
        thetas: ``[n_clusters, n_features]``.
        pair_mdp, pair_cluster: ``[n_pairs]``; default: every MDP with every
            cluster, MDP-major.
        phi_demo: ``[n_demos, n_features]`` the demonstrations' feature
            counts, if already computed.

    Returns:
        The :class:`CausalGradient`.
    """
    thetas = np.atleast_2d(np.asarray(thetas, dtype=np.float64))
    if pair_mdp is None or pair_cluster is None:
        pair_mdp = np.repeat(np.arange(batch.n_mdps), thetas.shape[0])
        pair_cluster = np.tile(np.arange(thetas.shape[0]), batch.n_mdps)
    ct = causal_terms(batch, demos, thetas, pair_mdp, pair_cluster)
    if phi_demo is None:
        phi_demo = demo_feature_counts(batch, demos)
    return CausalGradient(ct.loglik, phi_demo[np.asarray(pair_mdp)] + ct.grad)


@njit(cache=True, inline="always")
def _dq(dq, ind_sa, dense_sa, n_ind, scale, succ_sa, prob_sa, dv_next):
    """``dq = scale * phi(s, a) + sum_s' P(s'|s, a) dV_{t+1}(s')``, every feature."""
    n_f = dq.shape[0]
    for k in range(n_f):
        dq[k] = 0.0
    for g in range(ind_sa.shape[0]):
        k = ind_sa[g]
        if k >= 0:
            dq[k] += scale
    for e in range(dense_sa.shape[0]):
        dq[n_ind + e] += scale * dense_sa[e]
    for m in range(succ_sa.shape[0]):
        pm = prob_sa[m]
        if pm != 0.0:
            sp = succ_sa[m]
            for k in range(n_f):
                dq[k] += pm * dv_next[sp, k]


@njit(cache=True, nogil=True)
def _signed_hessian_rows(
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
    demo_states,
    demo_actions,
    demo_len,
    pair_b,
    pi_store,
    pi_offsets,
    which,
    out,
    order,
    q_lo,
    q_hi,
):
    """``out[r, k, l] = d grad_l / d theta_k`` of stored pair ``which[r]``.

    For the rows ``r = order[q_lo:q_hi]`` (a thread's, :func:`_signed_hessian`).
    The derivative of :func:`_signed_forward_rows`'s sum along every feature at
    once (forward over reverse): a backward pass of the directional
    derivatives ``dV_t(s) = sum_a pi (dQ_t(s, a))`` with ``dQ_t(s, a) =
    gamma**t phi_t(s, a) + sum_s' P(s'|s, a) dV_{t+1}(s')``, then a forward
    pass of the signed measure ``D`` and its derivative ``dD``, with ``d pi =
    pi (dQ - dV)``. Only multiplications and additions: the stored policies
    are the backward pass's, and so are the ``dQ`` the forward pass reads.
    Those are kept for the pair a thread works on, ``rows x actions x
    features`` floats: 27 MB for the largest window of 50 rule-based SUMO
    demonstrations (9,791 rows, 12 actions, 29 features), more for the
    paper grid's unwindowed MDPs of long courses. The buffers are the
    thread's, sized for its largest pair and reused: a fresh array per pair
    cost a page fault per 4 KiB written (4 GB of them for the windows of 24
    demonstrations on a 1.5 km road).
    """
    n_states, n_actions, n_succ = successors.shape
    d = out.shape[2]
    multi_t_i = ind.shape[1] > 1
    multi_t_d = dense.shape[1] > 1
    most = 0
    for q in range(q_lo, q_hi):
        b = pair_b[which[order[q]]]
        base = time_ptr[b]
        most = max(most, level_ptr[base + horizon[b] + 1] - level_ptr[base])
    # whole buffers, not reshaped slices: numba types those as of any layout
    # and does not vectorise their loops
    dqs = np.empty((most, n_actions, d))
    dv = np.empty((most, d))
    nxt = np.empty((n_states, d))
    d_a = np.empty(n_states)
    d_b = np.empty(n_states)
    dd_a = np.empty((n_states, d))
    dd_b = np.empty((n_states, d))
    # accumulated transposed (one feature's column is a contiguous row)
    hess_t = np.empty((d, d))
    x = np.zeros(d)
    for q in range(q_lo, q_hi):
        r = order[q]
        p = which[r]
        b = pair_b[p]
        base = time_ptr[b]
        n_t = demo_len[b]
        h = horizon[b]
        bi = feat_rows[b, 0]
        bd = feat_rows[b, 1]
        fo = feat_rows[b, 2]
        pi = pi_store[pi_offsets[p] : pi_offsets[p + 1]]
        slot0 = level_ptr[base]
        hess = out[r]
        hess[:, :] = 0.0
        if n_t == 0:
            continue
        hess_t[:, :] = 0.0
        # dv of the pair's rows, and (dqs) the dQ of every (row, action) the
        # policy takes, from the backward pass to the forward one
        dv[: level_ptr[base + h + 1] - slot0] = 0.0
        nxt[:, :] = 0.0
        for t in range(h - 1, -1, -1):
            lo = level_ptr[base + t]
            hi = level_ptr[base + t + 1]
            for j in range(hi, level_ptr[base + t + 2]):
                to, fro = nxt[reach[j]], dv[j - slot0]
                for k in range(d):  # no slice copy (bcirl._kernels' docstring)
                    to[k] = fro[k]
            scale = gamma**t
            ti = t if multi_t_i else 0
            td = t if multi_t_d else 0
            for j in range(lo, hi):
                s = reach[j]
                slot = j - slot0
                fs = s if fo < 0 else fo + slot
                for a in range(n_actions):
                    pa = pi[slot, a]
                    if pa == 0.0:
                        continue
                    dq = dqs[slot, a]
                    _dq(
                        dq,
                        ind[bi, ti, fs, a],
                        dense[bd, td, s, a],
                        n_ind,
                        scale,
                        successors[s, a],
                        prob[s, a],
                        nxt,
                    )
                    for k in range(d):
                        dv[slot, k] += pa * dq[k]
        d_cur, d_next, dd_cur, dd_next = d_a, d_b, dd_a, dd_b
        d_cur[:] = 0.0
        d_next[:] = 0.0
        dd_cur[:, :] = 0.0
        dd_next[:, :] = 0.0
        d_cur[start[b]] = -1.0
        for t in range(h):
            lo = level_ptr[base + t]
            hi = level_ptr[base + t + 1]
            nhi = level_ptr[base + t + 2]
            for j in range(hi, nhi):
                sn = reach[j]
                d_next[sn] = 0.0
                dd_next[sn, :] = 0.0
            scale = gamma**t
            ti = t if multi_t_i else 0
            td = t if multi_t_d else 0
            for j in range(lo, hi):
                s = reach[j]
                ps = d_cur[s]
                live = ps != 0.0
                if not live:
                    for k in range(d):
                        if dd_cur[s, k] != 0.0:
                            live = True
                            break
                if not live:
                    continue
                slot = j - slot0
                fs = s if fo < 0 else fo + slot
                for a in range(n_actions):
                    pa = pi[slot, a]
                    if pa == 0.0:
                        continue
                    dq = dqs[slot, a]
                    for k in range(d):
                        x[k] = pa * (dd_cur[s, k] + ps * (dq[k] - dv[slot, k]))
                    for g in range(ind.shape[4]):
                        col = ind[bi, ti, fs, a, g]
                        if col >= 0:
                            row_t = hess_t[np.uint64(col)]
                            for k in range(d):
                                row_t[k] += scale * x[k]
                    for e in range(dense.shape[4]):
                        f = scale * dense[bd, td, s, a, e]
                        if f != 0.0:
                            row_t = hess_t[n_ind + e]
                            for k in range(d):
                                row_t[k] += f * x[k]
                    xp = ps * pa
                    for m in range(n_succ):
                        pm = prob[s, a, m]
                        if pm != 0.0:
                            sp = successors[s, a, m]
                            d_next[sp] += xp * pm
                            for k in range(d):
                                dd_next[sp, k] += x[k] * pm
            if t < n_t:
                s_t = demo_states[b, t]
                a_t = demo_actions[b, t]
                for m in range(n_succ):
                    d_next[successors[s_t, a_t, m]] += prob[s_t, a_t, m]
                if t + 1 < n_t:
                    d_next[demo_states[b, t + 1]] -= 1.0
            d_cur, d_next = d_next, d_cur
            dd_cur, dd_next = dd_next, dd_cur
        for k in range(d):
            row = hess[k]
            for m in range(d):
                row[m] = hess_t[m, k]


def causal_hessian(
    batch: MDPBatch, demos: Demonstrations, theta: np.ndarray
) -> np.ndarray:
    """``d^2/dtheta^2 sum_b log P(tau_b | theta)`` over every demonstration.

    Exact (no difference step): one backward pass with its policies kept,
    then :func:`_signed_hessian_rows`' derivative passes, about the cost of a
    few gradient evaluations whatever the number of features. The sum of
    :func:`causal_hessian_terms` in demonstration order, symmetrised.

    Args:
        batch, demos: the MDPs and their demonstrations.
        theta: ``[n_features]``.

    Returns:
        ``[n_features, n_features]`` symmetric.
    """
    hess = causal_hessian_terms(batch, demos, theta).sum(axis=0)
    return 0.5 * (hess + hess.T)


def causal_hessian_terms(
    batch: MDPBatch, demos: Demonstrations, theta: np.ndarray
) -> np.ndarray:
    """Each demonstration's ``d^2/dtheta^2 log P(tau_b | theta)`` (not symmetrised).

    Args:
        batch, demos: the MDPs and their demonstrations.
        theta: ``[n_features]``.

    Returns:
        ``[n_mdps, n_features, n_features]``; a windowed demonstration's is
        the sum over its windows.
    """
    theta = np.asarray(theta, dtype=np.float64)
    if isinstance(batch, RemoteBatch):
        return batch.causal_hessian_terms(demos, theta)
    return _chunked_hessian_terms(batch, demos, theta, None)


def causal_gradient_hessian_terms(
    batch: MDPBatch,
    demos: Demonstrations,
    theta: np.ndarray,
    phi_demo: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Each demonstration's gradient and Hessian of ``log P(tau_b | theta)``.

    :func:`causal_gradient`'s ``grad`` and :func:`causal_hessian_terms` of
    one reward, from one backward pass (the Hessian's policies also give the
    signed forward pass of the gradient), bit for bit those of the two calls.

    Args:
        batch, demos: the MDPs and their demonstrations.
        theta: ``[n_features]``.
        phi_demo: ``[n_demos, n_features]`` the demonstrations' feature
            counts, if already computed.

    Returns:
        ``(grad [n_mdps, n_features], hess [n_mdps, n_features, n_features])``,
        the Hessians not symmetrised.
    """
    theta = np.asarray(theta, dtype=np.float64)
    if phi_demo is None:
        phi_demo = demo_feature_counts(batch, demos)
    if isinstance(batch, RemoteBatch):
        grad = causal_gradient(batch, demos, theta[None], phi_demo=phi_demo).grad
        return grad, batch.causal_hessian_terms(demos, theta)
    terms = np.zeros((batch.n_mdps, batch.n_features))
    hess = _chunked_hessian_terms(batch, demos, theta, terms)
    return phi_demo + terms, hess


def _chunked_hessian_terms(
    batch: MDPBatch,
    demos: Demonstrations,
    theta: np.ndarray,
    terms: np.ndarray | None,
) -> np.ndarray:
    """:func:`_hessian_terms` over runs of demonstrations whose policies fit."""
    chunks = policy_chunks(batch, np.arange(batch.n_mdps))
    if len(chunks) == 1:
        return _hessian_terms(batch, demos, theta, terms)
    # demonstrations are independent: chunks give each one's figures bit for bit
    out = np.zeros((batch.n_mdps, batch.n_features, batch.n_features))
    for lo, hi in chunks:
        idx = np.arange(lo, hi)
        part = None if terms is None else terms[lo:hi]
        out[lo:hi] = _hessian_terms(batch.subset(idx), demos.subset(idx), theta, part)
    return out


def _hessian_terms(
    batch: MDPBatch,
    demos: Demonstrations,
    theta: np.ndarray,
    terms: np.ndarray | None = None,
) -> np.ndarray:
    """:func:`causal_hessian_terms` with every policy kept at once.

    ``terms``, if given (``[n_mdps, n_features]``), gets the value terms of
    the gradient (:func:`stored_causal_terms`) from the same policies.
    """
    ev = evaluate_pairs(
        batch,
        theta[None],
        demos=demos,
        want_features=False,
        keep_policies=True,
    )
    stored = ev.policies
    if terms is not None:
        terms[:] = stored_causal_terms(batch, demos, stored, np.arange(batch.n_mdps))
    flat_b, flat_d = (
        (batch.flat(), demos.flat()) if stored.pair_ptr is not None else (batch, demos)
    )
    which = np.arange(stored.pair_mdp.shape[0], dtype=np.int64)
    out = np.zeros((which.size, batch.n_features, batch.n_features))
    _signed_hessian(flat_b, flat_d, stored, which, out)
    if stored.pair_ptr is not None and which.size:
        out = np.add.reduceat(out, stored.pair_ptr[:-1], axis=0)
    return out


def _signed_hessian(
    batch: MDPBatch,
    demos: Demonstrations,
    stored: StoredPolicies,
    which: np.ndarray,
    out: np.ndarray,
) -> None:
    """:func:`_signed_hessian_rows` of every row, on the kernel threads.

    The rows are split by their reachable work (:func:`bcirl.softvi._schedule`);
    a row's figures do not depend on its thread.
    """
    work = batch.reachable_counts()[stored.pair_mdp[which]]
    order, bucket_ptr = _schedule(
        work,
        np.arange(which.size),
        numba.get_num_threads(),
        batch.n_actions * batch.n_features,
    )
    args = (*_kernel_args(batch, demos, stored), which, out, order)
    spans = zip(bucket_ptr[:-1], bucket_ptr[1:], strict=True)
    on_threads(_signed_hessian_rows, [(*args, lo, hi) for lo, hi in spans])


def compile_kernels(batch: MDPBatch, demos: Demonstrations) -> None:
    """Compile (or load from numba's cache) the signed passes for ``batch``'s types.

    Runs the signed forward pass and the Hessian's rows once on one (window,
    cluster) pair, so that no timed fit iteration pays for their compilation
    (:func:`bcirl.softvi.compile_kernels` does the same for the backward and
    forward passes). They run on a uniform policy of the pair's reachable
    rows, not on a backward pass's: these kernels compile without the
    backward pass's, so that another process can compile those meanwhile
    (:func:`bcirl.precompile.warm_up`). Both run on threads without a
    threaded build of their own (:func:`bcirl.softvi.on_threads`).
    """
    if isinstance(batch, RemoteBatch):  # its shards compiled theirs
        return
    one = np.zeros(1, dtype=np.int64)
    flat, flat_demos = batch.flat(), demos.flat()
    rows = int(flat.reachable_counts()[0])
    pi = np.full((rows, flat.n_actions), 1.0 / flat.n_actions)
    stored = StoredPolicies(one, np.array([0, rows], dtype=np.int64), pi)
    out = np.zeros((1, flat.n_features))
    args = (*_kernel_args(flat, flat_demos, stored), one, out, one)
    _signed_forward_rows(*args, 0, 1, np.zeros(flat.n_states), np.zeros(flat.n_states))
    hess = np.zeros((1, flat.n_features, flat.n_features))
    _signed_hessian(flat, flat_demos, stored, one, hess)
