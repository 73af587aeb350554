"""Split and merge moves of nonparametric BCIRL (``split_merge=True``).

After each M-step one split and one merge are proposed (not in the paper's
Algorithm 1). The *split* picks a cluster with probability proportional to
the scatter of its demonstrations' per-step gradient terms, bisects them
(:func:`bisect`) and gives each half a few gradient steps from the cluster's
reward (:func:`propose_split`). The *merge* picks the pair of clusters whose
demonstrations lose least log-likelihood under each other's reward and steps
their size-weighted mean reward on the union (:func:`propose_merge`). A move
is kept if it raises the partition's score (:mod:`bcirl.estimators.evidence`);
with ``converged_moves`` it must also raise it at converged fits
(:func:`verify_moves`). After the last iteration merges are proposed until
one is refused (:func:`final_merges`). See ``docs/ARCHITECTURE.md``.

Axis conventions: ``seat[i, j]`` and ``loglik[i, j]`` (demonstration,
cluster) as in :mod:`bcirl.estimators.crp`; ``thetas[j, k]`` (cluster,
feature); ``z[i]`` the argmax cluster of demonstration ``i``; ``own[i]`` its
log-likelihood under its own cluster's reward.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from bcirl.estimators.evidence import cluster_evidence
from bcirl.estimators.mstep import RewardFit, StepRule, fit_reward, refine
from bcirl.mdp import Demonstrations, MDPBatch
from bcirl.softvi import evaluate_pairs

log = logging.getLogger(__name__)

#: restricted-EM rounds of a split proposal
SPLIT_ROUNDS = 3
#: converged_moves: L-BFGS iterations per refit
VERIFY_ITER = 100


@dataclass(frozen=True)
class MoveContext:
    """The data and settings a split or merge proposal works with.

    Attributes:
        batch, demos: the data.
        phi_demo: ``[n_demos, n_features]`` the demonstrations' feature counts.
        mean_h: mean horizon [decisions].
        rule: the M-step's step rule, also that of the proposals' rewards
            (and its prior that of the converged fits).
        alpha: CRP concentration.
        criterion: penalty of the score, ``"aic"`` or ``"bic"``.
        converged_moves: check the moves at converged fits.
        fits: converged fits (:func:`converged_fit`) by sorted membership,
            filled as the fit goes.
    """

    batch: MDPBatch
    demos: Demonstrations
    phi_demo: np.ndarray
    mean_h: float
    rule: StepRule
    alpha: float
    criterion: str
    converged_moves: bool
    fits: dict[tuple[int, ...], RewardFit] = field(default_factory=dict)


@dataclass(frozen=True)
class Split:
    """A split of cluster ``cluster`` into ``half_a`` (keeps the index) and ``half_b``.

    Attributes:
        cluster: the cluster split.
        half_a, half_b: the demonstrations of each half.
        rewards: ``[2, n_features]`` the halves' rewards.
    """

    cluster: int
    half_a: np.ndarray
    half_b: np.ndarray
    rewards: np.ndarray


@dataclass(frozen=True)
class Merge:
    """A merge of clusters ``j < k`` into ``j`` with reward ``reward``."""

    j: int
    k: int
    reward: np.ndarray


def evidence(ctx: MoveContext, ll_sum: float, members: np.ndarray) -> float:
    """Penalised log-likelihood of one cluster plus its CRP factor."""
    return cluster_evidence(
        ll_sum,
        members.size,
        float(ctx.demos.steps[members].sum()),
        ctx.batch.n_features,
        ctx.alpha,
        ctx.criterion,
    )


def _refine(
    ctx: MoveContext, theta0: np.ndarray, groups: list[np.ndarray]
) -> np.ndarray:
    """:func:`bcirl.estimators.mstep.refine` with the context's settings."""
    return refine(
        ctx.batch,
        ctx.demos,
        ctx.phi_demo,
        theta0,
        groups,
        ctx.rule.n_steps,
        ctx.rule.learning_rate,
        ctx.rule.prior_scale,
        ctx.mean_h,
    )


def bisect(resid: np.ndarray, max_iter: int = 10) -> np.ndarray | None:
    """Two groups of rows: the sign along the principal direction, then 2-means.

    Args:
        resid: ``[n_rows, d]``.
        max_iter: 2-means iterations.

    Returns:
        A boolean side per row, or ``None`` when the rows do not split.
    """
    centred = resid - resid.mean(axis=0)
    if not np.any(centred):
        return None
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    side = centred @ vt[0] > 0
    for _ in range(max_iter):
        if side.all() or not side.any():
            return None
        a, b = resid[side].mean(axis=0), resid[~side].mean(axis=0)
        new = np.sum((resid - a) ** 2, axis=1) < np.sum((resid - b) ** 2, axis=1)
        if np.array_equal(new, side):
            break
        side = new
    if side.all() or not side.any():
        return None
    return side


def move_residuals(
    seat: np.ndarray,
    pair_i: np.ndarray,
    pair_j: np.ndarray,
    diff: np.ndarray,
    lengths: np.ndarray,
) -> np.ndarray:
    """Each demonstration's per-step gradient term under its argmax cluster.

    Args:
        seat: ``[n, m]`` the seats.
        pair_i, pair_j, diff: the M-step's pairs and their
            ``phi(tau_i) - E_pi_j[phi]`` (:class:`~bcirl.estimators.mstep.MStep`).
        lengths: ``[n]`` demonstration lengths.

    Returns:
        ``[n, d]`` ``(phi(tau_i) - E_pi[phi]) / T_i`` of each demonstration's
        pair with its argmax cluster.
    """
    own = np.argmax(seat, axis=1)
    mine = pair_j == own[pair_i]
    resid = np.zeros((seat.shape[0], diff.shape[1]))
    resid[pair_i[mine]] = diff[mine] / lengths[pair_i[mine], None]
    return resid


def propose_split(
    ctx: MoveContext,
    start: np.ndarray,
    z: np.ndarray,
    own: np.ndarray,
    resid: np.ndarray,
    rng: np.random.Generator,
) -> Split | None:
    """A split that raises the score, or None.

    Args:
        ctx: the data and settings.
        start: ``[m, d]`` rewards before the M-step.
        z: ``[n]`` argmax clusters.
        own: ``[n]`` log-likelihoods under the own cluster's M-step reward.
        resid: ``[n, d]`` per-step gradient terms (:func:`move_residuals`).
        rng: picks the cluster.
    """
    hard = np.bincount(z, minlength=start.shape[0])
    able = np.flatnonzero(hard >= 2)
    scatter = np.array(
        [np.sum((resid[z == c] - resid[z == c].mean(axis=0)) ** 2) for c in able]
    )
    if not able.size or not scatter.sum() > 0:
        return None
    c = int(rng.choice(able, p=scatter / scatter.sum()))
    members = np.flatnonzero(z == c)
    side = bisect(resid[members])
    if side is None:
        return None
    for _ in range(SPLIT_ROUNDS):
        # restricted EM: fit both halves from the cluster's reward, then
        # reseat the cluster's demonstrations between the two
        two = _refine(
            ctx, np.vstack([start[c], start[c]]), [members[side], members[~side]]
        )
        both = evaluate_pairs(
            ctx.batch,
            two,
            np.repeat(members, 2),
            np.tile([0, 1], members.size),
            demos=ctx.demos,
            want_features=False,
        ).loglik.reshape(-1, 2)
        new = both[:, 0] >= both[:, 1]
        if np.array_equal(new, side) or new.all() or not new.any():
            break
        side = new
    ll = np.where(side, both[:, 0], both[:, 1])
    ga, gb = members[side], members[~side]
    gain = (
        evidence(ctx, float(ll[side].sum()), ga)
        + evidence(ctx, float(ll[~side].sum()), gb)
        - evidence(ctx, float(own[members].sum()), members)
    )
    log.debug("split proposal %d -> %d + %d: gain %.1f", c, ga.size, gb.size, gain)
    return Split(c, ga, gb, two) if gain > 0 else None


def propose_merge(
    ctx: MoveContext,
    start: np.ndarray,
    z: np.ndarray,
    own: np.ndarray,
    loglik: np.ndarray,
) -> Merge | None:
    """A merge that raises the score, or None.

    Args:
        ctx: the data and settings.
        start: ``[m, d]`` rewards the merged reward starts from.
        z: ``[n]`` argmax clusters.
        own: ``[n]`` log-likelihoods under the own cluster's reward.
        loglik: ``[n, m]`` log-likelihoods under every ``start`` reward.
    """
    n, m = loglik.shape
    alive = np.flatnonzero(np.bincount(z, minlength=m) >= 1)
    if alive.size < 2:
        return None
    # log-likelihood each cluster's demonstrations lose under another's reward
    loss = np.zeros((m, m))
    np.add.at(loss, z, loglik - loglik[np.arange(n), z][:, None])
    cross = np.full((m, m), -np.inf)
    sub = np.ix_(alive, alive)
    cross[sub] = (loss + loss.T)[sub]
    np.fill_diagonal(cross, -np.inf)
    j, k = sorted(int(x) for x in np.unravel_index(np.argmax(cross), cross.shape))
    gj, gk = np.flatnonzero(z == j), np.flatnonzero(z == k)
    union = np.concatenate([gj, gk])
    theta0 = (gj.size * start[j] + gk.size * start[k]) / union.size
    one = _refine(ctx, theta0[None, :], [union])
    ll = evaluate_pairs(
        ctx.batch,
        one,
        union,
        np.zeros(union.size, dtype=np.int64),
        demos=ctx.demos,
        want_features=False,
    ).loglik
    gain = (
        evidence(ctx, float(ll.sum()), union)
        - evidence(ctx, float(own[gj].sum()), gj)
        - evidence(ctx, float(own[gk].sum()), gk)
    )
    log.debug("merge proposal %d + %d: gain %.1f", j, k, gain)
    return Merge(j, k, one[0]) if gain > 0 else None


def converged_fit(
    ctx: MoveContext, members: np.ndarray, theta0: np.ndarray
) -> RewardFit:
    """:func:`~bcirl.estimators.mstep.fit_reward` of a group, cached in ``ctx``."""
    key = tuple(int(i) for i in np.sort(members))
    hit = ctx.fits.get(key)
    if hit is None:
        hit = fit_reward(
            ctx.batch,
            ctx.demos,
            members,
            ctx.rule.prior_scale,
            theta0,
            max_iter=VERIFY_ITER,
        )
        ctx.fits[key] = hit
    return hit


def verify_moves(
    ctx: MoveContext,
    thetas: np.ndarray,
    z: np.ndarray,
    split: Split | None,
    merge: Merge | None,
) -> tuple[Split | None, Merge | None]:
    """Keep a proposed move only if it also raises the score at converged fits.

    The proposals compare rewards a few gradient steps from where they
    started, which are far from converged on an ill-conditioned problem;
    their gains can then mislead either way. Every group the accepted
    proposals touch is refitted by L-BFGS (warm-started, and cached by
    membership), and the move must raise the score again; a kept move's
    clusters take the converged rewards.

    Args:
        ctx: the data and settings.
        thetas: ``[m, d]`` the clusters' rewards after the M-step.
        z: ``[n]`` argmax clusters.
        split, merge: the proposals (or None).

    Returns:
        The moves kept (or None).
    """
    if split is not None:
        members = np.flatnonzero(z == split.cluster)
        fa = converged_fit(ctx, split.half_a, split.rewards[0])
        fb = converged_fit(ctx, split.half_b, split.rewards[1])
        fc = converged_fit(ctx, members, thetas[split.cluster])
        gain = (
            evidence(ctx, fa.loglik, split.half_a)
            + evidence(ctx, fb.loglik, split.half_b)
            - evidence(ctx, fc.loglik, members)
        )
        log.debug("converged split gain %.1f", gain)
        split = (
            Split(
                split.cluster,
                split.half_a,
                split.half_b,
                np.vstack([fa.theta, fb.theta]),
            )
            if gain > 0
            else None
        )
    if merge is not None:
        j, k = merge.j, merge.k
        gj, gk = np.flatnonzero(z == j), np.flatnonzero(z == k)
        union = np.concatenate([gj, gk])
        fu = converged_fit(ctx, union, merge.reward)
        fj = converged_fit(ctx, gj, thetas[j])
        fk = converged_fit(ctx, gk, thetas[k])
        gain = (
            evidence(ctx, fu.loglik, union)
            - evidence(ctx, fj.loglik, gj)
            - evidence(ctx, fk.loglik, gk)
        )
        log.debug("converged merge gain %.1f", gain)
        merge = Merge(j, k, fu.theta) if gain > 0 else None
    return split, merge


def merge_columns(
    thetas: np.ndarray, seat: np.ndarray, merge: Merge
) -> tuple[np.ndarray, np.ndarray]:
    """Cluster ``j`` takes ``k``'s seats and the merged reward; ``k`` goes."""
    thetas = thetas.copy()
    seat = seat.copy()
    thetas[merge.j] = merge.reward
    seat[:, merge.j] += seat[:, merge.k]
    return np.delete(thetas, merge.k, axis=0), np.delete(seat, merge.k, axis=1)


def split_merge_step(
    ctx: MoveContext,
    start: np.ndarray,
    thetas: np.ndarray,
    seat: np.ndarray,
    loglik: np.ndarray,
    resid: np.ndarray,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
    """One split and one merge proposal, after an M-step.

    The merged alternative of either move is the M-step's own result, so both
    sides took the same number of steps from the same start. Demonstrations
    move with their whole seat (the argmax cluster).

    Args:
        ctx: the data and settings.
        start: ``[m, d]`` rewards before the M-step.
        thetas: ``[m, d]`` rewards after it.
        seat: ``[n, m]`` seats after the E-step.
        loglik: ``[n, m]`` E-step log-likelihoods (under ``start``).
        resid: ``[n, d]`` per-step gradient terms (:func:`move_residuals`).
        rng: picks the cluster to split.

    Returns:
        The rewards, the seats and a description of each move kept.
    """
    n = seat.shape[0]
    z = np.argmax(seat, axis=1)
    hard = np.bincount(z, minlength=seat.shape[1])
    # each demonstration under its own cluster's M-step reward
    own = evaluate_pairs(
        ctx.batch, thetas, np.arange(n), z, demos=ctx.demos, want_features=False
    ).loglik
    split = propose_split(ctx, start, z, own, resid, rng)
    merge = propose_merge(ctx, start, z, own, loglik)
    if ctx.converged_moves:
        split, merge = verify_moves(ctx, thetas, z, split, merge)
    if merge is not None and split is not None and split.cluster in (merge.j, merge.k):
        merge = None
    moves = []
    if split is not None:
        c, ga, gb = split.cluster, split.half_a, split.half_b
        thetas = np.vstack([thetas, split.rewards[1]])
        thetas[c] = split.rewards[0]
        seat = np.hstack([seat, np.zeros((n, 1))])
        seat[gb] = 0.0
        seat[gb, -1] = 1.0
        moves.append(f"split {c} -> {ga.size} + {gb.size}")
    if merge is not None:
        thetas, seat = merge_columns(thetas, seat, merge)
        moves.append(
            f"merge {merge.j} + {merge.k} -> {int(hard[merge.j] + hard[merge.k])}"
        )
    for mv in moves:
        log.info("%s", mv)
    return thetas, seat, tuple(moves)


def final_merges(
    ctx: MoveContext, thetas: np.ndarray, seat: np.ndarray
) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
    """Merge proposals on the fitted clusters until one is refused.

    The last E-step may have seated a demonstration in a fresh cluster that
    no later iteration could merge back; these merges use the same
    criterion as the moves during the fit.

    Args:
        ctx: the data and settings.
        thetas: ``[m, d]`` the fitted rewards.
        seat: ``[n, m]`` the seats.

    Returns:
        The rewards, the seats and a description of each merge.
    """
    moves = []
    n = seat.shape[0]
    while seat.shape[1] >= 2:
        z = np.argmax(seat, axis=1)
        loglik = evaluate_pairs(
            ctx.batch, thetas, demos=ctx.demos, want_features=False
        ).loglik.reshape(n, -1)
        merge = propose_merge(ctx, thetas, z, loglik[np.arange(n), z], loglik)
        if merge is not None and ctx.converged_moves:
            _, merge = verify_moves(ctx, thetas, z, None, merge)
        if merge is None:
            break
        size = int(np.sum((z == merge.j) | (z == merge.k)))
        thetas, seat = merge_columns(thetas, seat, merge)
        moves.append(f"final merge {merge.j} + {merge.k} -> {size}")
        log.info("%s", moves[-1])
    return thetas, seat, tuple(moves)
