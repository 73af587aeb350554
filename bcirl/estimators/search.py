"""The partition search on converged rewards: data-driven splits, merges, evidence.

The stochastic EM of Algorithm 1 moves through partitions with rewards a few
gradient steps from where they started, and it can only split a cluster when
a fresh draw from the prior happens to explain part of it. After it, this
search fits every cluster's reward to convergence and moves between
partitions by the quantity a Dirichlet-process mixture ranks them by: the
sum of the clusters' Laplace evidences (:func:`~bcirl.estimators.evidence.
laplace_evidence`, the base measure ``N(0, sigma^2 I)``) plus the CRP prior
of the partition (:func:`~bcirl.estimators.evidence.crp_term`).

* **Split** a cluster along its demonstrations' disagreement with its own
  converged reward: k-means (k = 2) on their standardised per-step
  log-likelihood gradients, then restricted hard EM between the two halves
  with converged rewards. A cluster that lumps two styles together gives
  gradients that point two ways (one style wants more of a feature, the
  other less).
* **Merge** the two clusters whose demonstrations lose the least
  log-likelihood under each other's reward.
* **Reseat** every demonstration in the cluster of its largest posterior,
  and refit.

The search merges first, while merges raise the score, then tries splits,
merges and reseats in that order. Each fit is warm-started from the rewards
of the groups it comes from and preconditioned by their Fisher information
(:meth:`SearchContext.curvature`).

A move is kept only if it raises the score, so the search ends (at a local
maximum) after finitely many moves. Every score is cached by membership.
Axis conventions: ``labels[i]``, ``thetas[j, k]``.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
from sklearn.cluster import KMeans

from bcirl.causal import causal_gradient, causal_gradient_hessian_terms
from bcirl.estimators.evidence import (
    SharedMean,
    at_maximum,
    crp_term,
    laplace_evidence,
    shared_mean_term,
)
from bcirl.estimators.mstep import RewardFit, fit_reward
from bcirl.mdp import Demonstrations, MDPBatch
from bcirl.softvi import demo_feature_counts, evaluate_pairs

log = logging.getLogger(__name__)

#: restricted hard-EM rounds of a split proposal
SPLIT_ROUNDS = 3
#: k-means restarts of a split proposal
KMEANS_INIT = 10
#: L-BFGS tolerance (per-step gradient) of the fits the search compares: a
#: score error far below a nat; the final rewards are then polished to
#: :func:`~bcirl.estimators.mstep.fit_reward`'s own tolerance
SEARCH_GTOL = 1e-4
#: a merge's union fit is given up once its log posterior plus this many
#: times the rise that its quadratic model predicts cannot make the merge
#: gain (:func:`_try_merge`). On the seed-0 3-style rule-based data the rise
#: from a warm start to the optimum was at most 3.8 times the predicted one
#: where it was over 10 nats (0.04 to 7 times where smaller)
MERGE_GIVE_UP = 4.0


@dataclass
class ClusterFit:
    """One group's converged MAP reward and, once asked for, its evidence.

    Attributes:
        theta: ``[d]`` the MAP reward under ``N(mu0, sigma^2 I)`` (``mu0``
            the context's anchor, zeros by default).
        loglik: ``[n_members]`` each member's log-likelihood under it [nats].
        score: Laplace evidence plus the CRP factor [nats]; ``None`` until
            :meth:`SearchContext.score` computes it.
        fisher: ``[d, d]`` the Fisher information at ``theta``, computed
            with the score.
        bare: the score without the Occam factor: the log-likelihood, the
            log prior density at ``theta`` and the CRP factor [nats].
    """

    theta: np.ndarray
    loglik: np.ndarray
    bare: float
    score: float | None = None
    fisher: np.ndarray | None = None

    @property
    def occam(self) -> float:
        """The Occam factor ``1/2 log det(I + sigma^2 F)`` (once scored)."""
        return self.bare - self.score


@dataclass
class SearchContext:
    """The data, the prior and the cache of the search.

    Attributes:
        batch, demos, phi_demo: the data and its feature counts.
        prior_scale: ``s``, the scale of a cluster's reward around the
            shared reward: ``theta_j ~ N(mu, s^2 I)``.
        alpha: CRP concentration.
        anchor: ``[d]`` ``mu0``, the shared reward's value every cluster's
            fit conditions on; ``None``: zeros.
        mean_scale: ``sigma0`` of the shared reward ``mu ~ N(0, sigma0^2
            I)``, integrated out (:func:`~bcirl.estimators.evidence.
            shared_mean_term`); ``None``: ``mu`` is fixed at the anchor (with
            no anchor, the flat base measure ``N(0, s^2 I)``).
        fits: converged fits by membership (sorted demonstration indices).
        refused: the memberships whose split proposal was refused (a cluster
            is not proposed for a split again until its members change).
        given_up: the pairs of memberships whose merge was given up
            (:func:`_try_merge`; not tried again until their members change).
    """

    batch: MDPBatch
    demos: Demonstrations
    phi_demo: np.ndarray
    prior_scale: float
    alpha: float
    anchor: np.ndarray | None = None
    mean_scale: float | None = None
    fits: dict[tuple[int, ...], ClusterFit] = field(default_factory=dict)
    refused: set[tuple[int, ...]] = field(default_factory=set)
    given_up: set[frozenset[tuple[int, ...]]] = field(default_factory=set)

    def fit(
        self,
        members: np.ndarray,
        theta0: np.ndarray,
        near: Sequence[tuple[ClusterFit, np.ndarray]] = (),
    ) -> ClusterFit:
        """The converged fit of ``members`` (cached), warm-started at ``theta0``.

        Args:
            members: the group.
            theta0: where L-BFGS starts.
            near: ``(fit, its members)`` of groups that overlap this one
                (the parent of a split, the two halves of a merge); their
                Fisher information, where known, preconditions L-BFGS
                (:meth:`curvature`).
        """
        hit = self.fit_unless(members, theta0, near)
        assert hit is not None
        return hit

    def fit_unless(
        self,
        members: np.ndarray,
        theta0: np.ndarray,
        near: Sequence[tuple[ClusterFit, np.ndarray]] = (),
        give_up: Callable[[float, float], bool] | None = None,
    ) -> ClusterFit | None:
        """:meth:`fit`, or ``None`` where ``give_up`` stopped it.

        ``give_up(value, rise)``: :func:`~bcirl.estimators.mstep.fit_reward`'s,
        asked only where ``near`` gives a preconditioner and the fit is not
        cached. An abandoned fit is not cached.
        """
        members = np.sort(np.asarray(members, dtype=np.int64))
        key = _key(members)
        hit = self.fits.get(key)
        if hit is None:
            curvature = self.curvature(members, near)
            rf = fit_reward(
                self.batch,
                self.demos,
                members,
                self.prior_scale,
                theta0,
                gtol=SEARCH_GTOL,
                curvature=curvature,
                prior_mean=self.anchor,
                give_up=give_up if curvature is not None else None,
            )
            if rf.abandoned:
                return None
            hit = ClusterFit(rf.theta, rf.demo_loglik, self._bare(members, rf))
            self.fits[key] = hit
        return hit

    def _bare(self, members: np.ndarray, rf: RewardFit) -> float:
        """:attr:`ClusterFit.bare` of the fit ``rf`` of ``members``."""
        dev = rf.theta if self.anchor is None else rf.theta - self.anchor
        return (
            float(rf.demo_loglik.sum())
            - dev @ dev / (2.0 * self.prior_scale**2)
            + crp_term(members.size, self.alpha)
        )

    def score(
        self,
        members: np.ndarray,
        theta0: np.ndarray,
        near: Sequence[tuple[ClusterFit, np.ndarray]] = (),
    ) -> float:
        """The evidence plus CRP factor of ``members`` (its fit and score cached).

        The Fisher information costs a few gradient evaluations, so it is
        computed only for the groups a decision compares.
        """
        hit = self.fit(members, theta0, near)
        if hit.score is None:
            members = np.sort(np.asarray(members, dtype=np.int64))
            rf, hit.fisher = at_maximum(
                self.batch,
                self.demos,
                members,
                RewardFit(hit.theta, float(hit.loglik.sum()), 0, True, hit.loglik),
                self.prior_scale,
                self.anchor,
                SEARCH_GTOL,
            )
            if rf.theta is not hit.theta:  # it was a saddle point: the maximum's
                hit.theta, hit.loglik = rf.theta, rf.demo_loglik
                hit.bare = self._bare(members, rf)
            hit.score = laplace_evidence(
                float(hit.loglik.sum()),
                hit.theta,
                hit.fisher,
                self.prior_scale,
                self.anchor,
            ) + crp_term(members.size, self.alpha)
        return hit.score

    def partition_score(
        self, groups: Sequence[np.ndarray], fits: Sequence[ClusterFit]
    ) -> float:
        """The log evidence plus CRP prior of a partition (fits and scores cached).

        The clusters' :meth:`score` plus, with a shared reward, what
        integrating it out adds (:func:`~bcirl.estimators.evidence.
        shared_mean_term`), which depends on all the clusters at once.
        """
        total = sum(self.score(g, f.theta) for g, f in zip(groups, fits, strict=True))
        if self.mean_scale is None:
            return total
        return total + self.shared(fits).term

    def shared(self, fits: Sequence[ClusterFit]) -> SharedMean:
        """The shared reward integrated out, given scored ``fits``."""
        assert self.anchor is not None and self.mean_scale is not None
        return shared_mean_term(
            [f.theta for f in fits],
            [f.fisher for f in fits],
            self.anchor,
            self.prior_scale,
            self.mean_scale,
        )

    def curvature(
        self, members: np.ndarray, near: Sequence[tuple[ClusterFit, np.ndarray]]
    ) -> np.ndarray | None:
        """A preconditioner for the fit of ``members``, or None.

        The known Fisher informations of the ``near`` groups, each scaled by
        the share of its decisions that ``members`` holds (information adds
        up over decisions), plus the prior precision: close to the negative
        Hessian of ``members``' log posterior when its styles are theirs.
        (Each member's own Fisher information at the near group's reward,
        which is exact there, measured no fewer iterations.)
        """
        steps = self.demos.steps
        total = np.zeros((self.phi_demo.shape[1],) * 2)
        known = False
        for fit, group in near:
            if fit.fisher is None:
                continue
            shared = np.intersect1d(group, members, assume_unique=True)
            share = steps[shared].sum() / steps[group].sum()
            total += share * fit.fisher
            known = True
        if not known:
            return None
        return total + np.eye(total.shape[0]) / self.prior_scale**2


def _key(members: np.ndarray) -> tuple[int, ...]:
    """A group's cache key: its sorted demonstration indices."""
    return tuple(int(i) for i in np.sort(members))


def split_sides(resid: np.ndarray, rng: np.random.Generator) -> np.ndarray | None:
    """Two groups of rows by k-means on standardised columns, or None.

    Args:
        resid: ``[n_rows, d]`` per-step gradients.
        rng: seeds k-means.

    Returns:
        A boolean side per row, or ``None`` when the rows do not split.
    """
    spread = resid.std(axis=0)
    keep = spread > 1e-12
    if resid.shape[0] < 2 or not keep.any():
        return None
    z = (resid[:, keep] - resid[:, keep].mean(axis=0)) / spread[keep]
    seed = int(rng.integers(2**31 - 1))
    side = KMeans(2, n_init=KMEANS_INIT, random_state=seed).fit_predict(z) == 1
    if side.all() or not side.any():
        return None
    return side


def propose_split(
    ctx: SearchContext,
    members: np.ndarray,
    parent: ClusterFit,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray] | None:
    """The two halves a cluster's split proposal ends with, or None.

    Args:
        ctx: the search's data and cache.
        members: the cluster's demonstrations.
        parent: its converged fit.
        rng: seeds k-means.
    """
    cg = causal_gradient(
        ctx.batch.subset(members),
        ctx.demos.subset(members),
        parent.theta[None],
        phi_demo=ctx.phi_demo[members],
    )
    side = split_sides(cg.grad / ctx.demos.steps[members, None], rng)
    if side is None:
        return None
    start_a = start_b = parent.theta
    near = [(parent, members)]
    for _ in range(SPLIT_ROUNDS):
        # each round starts from the last round's rewards: a few members moved
        fa = ctx.fit(members[side], start_a, near)
        fb = ctx.fit(members[~side], start_b, near)
        start_a, start_b = fa.theta, fb.theta
        both = evaluate_pairs(
            ctx.batch,
            np.vstack([fa.theta, fb.theta]),
            np.repeat(members, 2),
            np.tile([0, 1], members.size),
            demos=ctx.demos,
            want_features=False,
        ).loglik.reshape(-1, 2)
        new = both[:, 0] >= both[:, 1]
        if np.array_equal(new, side) or new.all() or not new.any():
            break
        side = new
    return members[side], members[~side]


def evidence_search(
    batch: MDPBatch,
    demos: Demonstrations,
    thetas: np.ndarray,
    labels: np.ndarray,
    prior_scale: float,
    alpha: float,
    rng: np.random.Generator,
    max_moves: int = 50,
) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
    """Split, merge and reseat on converged rewards while the evidence rises.

    Args:
        batch, demos: the data.
        thetas: ``[m, d]`` starting rewards.
        labels: ``[n]`` starting clusters (``0..m-1``).
        prior_scale: ``sigma`` of the base measure.
        alpha: CRP concentration.
        rng: seeds the split proposals.
        max_moves: most moves kept.

    Returns:
        ``(thetas [m', d], labels [n], moves)``, clusters by decreasing size.
    """
    ctx = SearchContext(
        batch, demos, demo_feature_counts(batch, demos), prior_scale, alpha
    )
    labels = np.asarray(labels, dtype=np.int64)
    groups = [np.flatnonzero(labels == j) for j in range(thetas.shape[0])]
    keep = [j for j, g in enumerate(groups) if g.size]
    groups = [groups[j] for j in keep]
    starts = [np.asarray(thetas[j], dtype=float) for j in keep]
    fits = [ctx.fit(g, t) for g, t in zip(groups, starts, strict=True)]
    moves: list[str] = []
    # merges first while they raise the score: a stochastic EM's partition
    # is often finer than the evidence supports, and splitting each of its
    # clusters before merging them would score proposals that go
    while len(moves) < max_moves:
        move = _try_merge(ctx, groups, fits)
        if move is None:
            break
        groups, fits, text = move
        moves.append(text)
        log.info("%s", text)
    while len(moves) < max_moves:
        move = (
            _try_splits(ctx, groups, fits, rng)
            or _try_merge(ctx, groups, fits)
            or _try_reseat(ctx, groups, fits)
        )
        if move is None:
            break
        groups, fits, text = move
        moves.append(text)
        log.info("%s", text)
    order = np.argsort([-g.size for g in groups], kind="stable")
    out_labels = np.empty(demos.n_demos, dtype=np.int64)
    for rank, j in enumerate(order):
        out_labels[groups[j]] = rank
    final = np.array(
        [
            fit_reward(
                batch,
                demos,
                groups[j],
                prior_scale,
                fits[j].theta,
                curvature=ctx.curvature(groups[j], [(fits[j], groups[j])]),
            ).theta
            for j in order
        ]
    )
    return final, out_labels, tuple(moves)


Move = tuple[list[np.ndarray], list[ClusterFit], str]


def _try_splits(
    ctx: SearchContext,
    groups: list[np.ndarray],
    fits: list[ClusterFit],
    rng: np.random.Generator,
) -> Move | None:
    """The first split (largest cluster first) that raises the score."""
    for j in np.argsort([-g.size for g in groups], kind="stable"):
        key = _key(groups[j])
        if groups[j].size < 2 or key in ctx.refused:
            continue
        # the parent's score first: its Fisher information preconditions the
        # halves' fits
        parent = ctx.score(groups[j], fits[j].theta)
        halves = propose_split(ctx, groups[j], fits[j], rng)
        if halves is None:
            ctx.refused.add(key)
            continue
        a, b = halves
        near = [(fits[j], groups[j])]
        fa, fb = ctx.fit(a, fits[j].theta, near), ctx.fit(b, fits[j].theta, near)
        # the halves' Occam factors add up to at least the parent's
        # (det(I + X + Y) <= det(I + X) det(I + Y) for PSD X, Y; exact for
        # Fisher informations taken at one reward, a screen for the halves'
        # own), so a split that does not gain without them does not gain
        bound = fa.bare + fb.bare - fits[j].bare
        if bound <= 0:
            log.debug("split %d -> %d + %d: bound %.2f", j, a.size, b.size, bound)
            ctx.refused.add(key)
            continue
        gain = ctx.score(a, fa.theta) + ctx.score(b, fb.theta) - parent
        text = f"{a.size} + {b.size}: gain {gain:.2f} (bound {bound:.2f})"
        log.debug("split %d -> %s", j, text)
        if gain <= 0:
            ctx.refused.add(key)
        else:
            rest = [i for i in range(len(groups)) if i != j]
            return (
                [groups[i] for i in rest] + [a, b],
                [fits[i] for i in rest] + [fa, fb],
                f"split {groups[j].size} -> {a.size} + {b.size} (+{gain:.1f} nats)",
            )
    return None


def _try_merge(
    ctx: SearchContext, groups: list[np.ndarray], fits: list[ClusterFit]
) -> Move | None:
    """Merges in the order of least lost log-likelihood; the first that raises."""
    m = len(groups)
    if m < 2:
        return None
    thetas = np.array([f.theta for f in fits])
    n = ctx.demos.n_demos
    ll = evaluate_pairs(
        ctx.batch, thetas, demos=ctx.demos, want_features=False
    ).loglik.reshape(n, m)
    loss = np.zeros((m, m))
    for j, g in enumerate(groups):
        loss[j] = (ll[g] - ll[g, j][:, None]).sum(axis=0)
    cross = loss + loss.T
    pairs = [(j, k) for j in range(m) for k in range(j + 1, m)]
    pairs.sort(key=lambda jk: -cross[jk])
    for j, k in pairs:
        pair = frozenset((_key(groups[j]), _key(groups[k])))
        if pair in ctx.given_up:
            continue
        union = np.concatenate([groups[j], groups[k]])
        start = (groups[j].size * fits[j].theta + groups[k].size * fits[k].theta) / (
            union.size
        )
        parts = ctx.score(groups[j], fits[j].theta) + ctx.score(
            groups[k], fits[k].theta
        )
        near = [(fits[j], groups[j]), (fits[k], groups[k])]
        # the union's Occam factor is at least either part's (its Fisher
        # information holds theirs, at one reward), so a merge gains at most
        # the bound below; its fit stops once even MERGE_GIVE_UP times the
        # rise its quadratic model predicts would leave the bound <= 0
        floor = fits[j].bare + fits[k].bare - min(fits[j].occam, fits[k].occam)
        floor -= crp_term(union.size, ctx.alpha)
        fu = ctx.fit_unless(
            union,
            start,
            near,
            lambda value, rise, floor=floor: value + MERGE_GIVE_UP * rise <= floor,
        )
        if fu is None:
            log.debug("merge %d + %d: given up", j, k)
            ctx.given_up.add(pair)
            continue
        bound = fu.bare - fits[j].bare - fits[k].bare
        bound += min(fits[j].occam, fits[k].occam)
        if bound <= 0:
            log.debug("merge %d + %d: bound %.2f", j, k, bound)
            continue
        gain = ctx.score(union, start) - parts
        log.debug("merge %d + %d: gain %.2f (bound %.2f)", j, k, gain, bound)
        if gain > 0:
            rest = [i for i in range(m) if i not in (j, k)]
            return (
                [groups[i] for i in rest] + [union],
                [fits[i] for i in rest] + [fu],
                f"merge {groups[j].size} + {groups[k].size} (+{gain:.1f} nats)",
            )
    return None


def _try_reseat(
    ctx: SearchContext, groups: list[np.ndarray], fits: list[ClusterFit]
) -> Move | None:
    """Every demonstration to its largest posterior, refitted, if that raises.

    Two proposals, in turn: the posterior under the clusters' rewards as
    fitted, and the same with each demonstration's own cluster at its
    leave-one-out reward (:func:`_left_out_loglik`). A demonstration
    pulls its own cluster's reward towards itself, so under the fitted
    rewards one that belongs elsewhere can look most likely where it sits.
    """
    m = len(groups)
    if m < 2:
        return None
    n = ctx.demos.n_demos
    thetas = np.array([f.theta for f in fits])
    ll = evaluate_pairs(
        ctx.batch, thetas, demos=ctx.demos, want_features=False
    ).loglik.reshape(n, m)
    sizes = np.array([g.size for g in groups], dtype=float)
    z = np.argmax(ll + np.log(sizes / n)[None, :], axis=1)
    move = _reseat_move(ctx, groups, fits, z, "reseat")
    if move is not None:
        return move
    own = np.empty(n, dtype=np.int64)
    for j, g in enumerate(groups):
        own[g] = j
    loo = ll.copy()
    loo[np.arange(n), own] = _left_out_loglik(ctx, groups, fits, ll[np.arange(n), own])
    # the CRP's leave-one-out counts; a singleton's cluster is a new one
    count = sizes[None, :] - (own[:, None] == np.arange(m)[None, :])
    post = loo + np.log(np.where(count > 0, count, ctx.alpha))
    z = np.argmax(post, axis=1)
    move = _reseat_move(ctx, groups, fits, z, "leave-one-out reseat")
    if move is not None or np.array_equal(z, own):
        return move
    # each demonstration's left-out posterior holds the others in place, so
    # moving all of them at once can overshoot: then the one that gains most
    gain = post[np.arange(n), z] - post[np.arange(n), own]
    one = own.copy()
    best = int(np.argmax(gain))
    one[best] = z[best]
    return _reseat_move(ctx, groups, fits, one, "leave-one-out reseat")


def _left_out_loglik(
    ctx: SearchContext,
    groups: list[np.ndarray],
    fits: list[ClusterFit],
    own_loglik: np.ndarray,
) -> np.ndarray:
    """Each demonstration's log-likelihood under its cluster's reward without it.

    One Newton step of the cluster's log posterior without demonstration
    ``i``, from the cluster's MAP reward ``theta`` (where the whole
    cluster's gradient vanishes, so the rest's is ``-g_i``): the reward
    moves by ``delta = -(H - H_i)^-1 g_i`` and ``i``'s log-likelihood
    becomes ``l_i + g_i' delta - delta' H_i delta / 2``. ``g_i`` and ``H_i =
    -d^2 l_i`` are ``i``'s gradient and negative Hessian at ``theta``
    (:func:`bcirl.causal.causal_hessian_terms`), ``H`` the cluster's sum of
    them plus the prior precision.

    Args:
        ctx: the search's data and prior.
        groups, fits: the clusters.
        own_loglik: ``[n]`` each demonstration's log-likelihood under its
            own cluster's reward.

    Returns:
        ``[n]`` the left-out log-likelihoods [nats].
    """
    out = np.array(own_loglik, dtype=np.float64)
    for g, f in zip(groups, fits, strict=True):
        grad, h_i = member_terms(ctx, g, f.theta)
        out[g] += left_out_gain(grad, h_i, 1.0 / ctx.prior_scale**2)
    return out


def member_terms(
    ctx: SearchContext, members: np.ndarray, theta: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Each member's log-likelihood gradient and negative Hessian at ``theta``.

    Returns:
        ``(g [n, d], H [n, d, d])``: ``g_i`` (:func:`bcirl.causal.
        causal_gradient`) and ``H_i = -d^2 l_i`` symmetrised
        (:func:`bcirl.causal.causal_hessian_terms`), in the order of
        ``members``.
    """
    sub_b, sub_d = ctx.batch.subset(members), ctx.demos.subset(members)
    grad, h_i = causal_gradient_hessian_terms(
        sub_b, sub_d, theta, phi_demo=ctx.phi_demo[members]
    )
    return grad, -0.5 * (h_i + h_i.transpose(0, 2, 1))


def left_out_gain(
    grad: np.ndarray, hess: np.ndarray, prior_precision: float
) -> np.ndarray:
    """Each member's log-likelihood gain under its cluster's reward refitted without it.

    ``g_i' delta - delta' H_i delta / 2`` with ``delta = -(H - H_i)^-1 g_i``
    (:func:`_left_out_loglik`), ``H`` the members' ``H_i`` summed plus
    ``prior_precision`` times the identity. Where the rest's ``H - H_i`` is
    not positive definite (a log-likelihood that is not concave there), a
    Newton step does not find a maximum: that member gains 0, its in-sample
    figure.

    Args:
        grad: ``[n, d]`` each member's gradient ``g_i`` at the cluster's MAP
            reward.
        hess: ``[n, d, d]`` each member's negative Hessian ``H_i`` there,
            symmetric.
        prior_precision: ``1 / sigma^2``.

    Returns:
        ``[n]`` the gains [nats] (negative: the reward without the member
        explains it less well).
    """
    rest = hess.sum(axis=0)[None] - hess
    rest += prior_precision * np.eye(grad.shape[1])[None]
    gain = np.zeros(grad.shape[0])
    for i in range(grad.shape[0]):
        try:
            low = np.linalg.cholesky(rest[i])
        except np.linalg.LinAlgError:
            continue
        delta = -scipy.linalg.cho_solve((low, True), grad[i])
        gain[i] = grad[i] @ delta - 0.5 * delta @ hess[i] @ delta
    return gain


def _reseat_move(
    ctx: SearchContext,
    groups: list[np.ndarray],
    fits: list[ClusterFit],
    z: np.ndarray,
    name: str,
) -> Move | None:
    """Partition ``z`` (each demonstration's cluster), if it scores higher."""
    m = len(groups)
    new = [np.flatnonzero(z == j) for j in range(m)]
    keep = [j for j in range(m) if new[j].size]
    new_groups = [new[j] for j in keep]
    if len(new_groups) == m and all(
        np.array_equal(a, b) for a, b in zip(new_groups, groups, strict=True)
    ):
        return None
    old = sum(ctx.score(g, f.theta) for g, f in zip(groups, fits, strict=True))
    near = list(zip(fits, groups, strict=True))
    gain = sum(ctx.score(new[j], fits[j].theta, near) for j in keep) - old
    new_fits = [ctx.fit(new[j], fits[j].theta) for j in keep]
    log.debug("%s: gain %.2f", name, gain)
    if gain <= 0:
        return None
    moved = int(sum(np.setdiff1d(new[j], groups[j]).size for j in keep))
    return new_groups, new_fits, f"{name} {moved} (+{gain:.1f} nats)"
