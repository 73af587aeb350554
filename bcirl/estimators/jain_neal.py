"""Jain–Neal split-merge moves of DPM-BIRL (``DPMBIRL(split_merge=True)``).

Jain & Neal, "Splitting and merging components of a nonconjugate Dirichlet
process mixture model" (Bayesian Analysis, 2007): a Metropolis-Hastings move
that splits one cluster in two or merges two into one, so that the chain
need not open a new cluster one demonstration at a time (Algorithm 8 alone
opens one only when a single demonstration prefers a reward drawn from the
prior, which on long demonstrations is rare).

One move (:func:`split_merge_step`):

1. Pick two demonstrations ``i != j`` uniformly. ``S`` is every other
   demonstration of their cluster(s).
2. The *launch state* of a split of ``S + {i, j}`` (built the same way
   whether the move splits or merges, and from ``i``, ``j`` and ``S`` alone,
   never from how the current state assigns ``S``): ``i`` on side A, ``j``
   on side B, each member of ``S`` on a side by a fair coin, then
   :data:`LAUNCH_SCANS` restricted Gibbs scans over ``S``, the sides'
   rewards being the MAP rewards of ``i`` alone and of ``j`` alone.
3. **Split** (``c_i == c_j``): one more restricted Gibbs scan from the
   launch state, whose probability is kept, then each side's reward drawn
   from its Laplace approximation ``N(theta_hat, H^-1)``
   (:class:`LaplaceProposal`). **Merge** (``c_i != c_j``): the merged
   reward drawn from the union's Laplace approximation.
4. Accept with the MH ratio: the posterior ratio (CRP, the reward prior
   ``N(0, prior_scale^2 I)``, the likelihoods) times the reverse proposal's
   probability over the forward one. The reverse of a split is a merge whose
   reward proposal density is evaluated at the current reward; the reverse
   of a merge is the split scan from a launch state built as in 2, evaluated
   at the current assignment and rewards.

Where this departs from Jain & Neal: their last update of the components'
parameters is a Gibbs draw from the full conditional, which exists for
their conjugate-in-parts models but not for a reward. Here it is an
independence proposal from the Laplace approximation of that conditional,
whose density is computed exactly, so the move is exact (only its acceptance
rate depends on how good the approximation is). Their intermediate scans
update the sides' parameters too; here the launch keeps the rewards of
``i`` and ``j`` alone, which needs no fit per scan. The MAP rewards and
their Hessians are cached by membership (:class:`LaplaceCache`).

Axis conventions are those of :mod:`bcirl.estimators.dpm_birl`:
``thetas[j, k]`` (cluster, feature), ``assign[i]`` the cluster of
demonstration ``i``, clusters ``0..m-1`` all occupied.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.special import gammaln

from bcirl.estimators._base import log_gaussian_prior
from bcirl.estimators.evidence import fisher_information
from bcirl.estimators.mstep import fit_reward
from bcirl.mdp import Demonstrations, MDPBatch
from bcirl.softvi import evaluate_pairs

#: restricted Gibbs scans that build the launch state (Jain & Neal's ``t``)
LAUNCH_SCANS = 3
#: tolerance of the MAP fits behind the proposals (per-step gradient); any
#: value keeps the move exact, a looser one only makes proposals worse
PROPOSAL_GTOL = 1e-5


@dataclass(frozen=True)
class LaplaceProposal:
    """``N(mean, H^-1)``: a cluster's reward posterior, Laplace-approximated.

    Attributes:
        mean: ``[n_features]`` the MAP reward.
        chol: ``[n_features, n_features]`` lower Cholesky factor ``L`` of the
            precision ``H = L L^T`` (the Fisher information at ``mean`` plus
            the prior precision, its eigenvalues floored at the prior
            precision).
    """

    mean: np.ndarray
    chol: np.ndarray

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        """One draw ``[n_features]``: ``mean + L^-T z`` with ``z ~ N(0, I)``."""
        z = rng.standard_normal(self.mean.size)
        return self.mean + np.linalg.solve(self.chol.T, z)

    def log_density(self, theta: np.ndarray) -> float:
        """``log N(theta; mean, H^-1)``."""
        u = self.chol.T @ (np.asarray(theta, float) - self.mean)
        d = self.mean.size
        return float(
            -0.5 * u @ u
            + np.sum(np.log(np.diag(self.chol)))
            - 0.5 * d * np.log(2 * np.pi)
        )


def laplace_proposal(
    batch: MDPBatch, demos: Demonstrations, members: np.ndarray, prior_scale: float
) -> LaplaceProposal:
    """The :class:`LaplaceProposal` of demonstrations ``members``.

    The MAP reward under ``N(0, prior_scale^2 I)`` by
    :func:`~bcirl.estimators.mstep.fit_reward`, and the exact Fisher
    information there (:func:`~bcirl.estimators.evidence.fisher_information`).
    """
    fit = fit_reward(batch, demos, members, prior_scale=prior_scale, gtol=PROPOSAL_GTOL)
    h = fisher_information(batch, demos, members, fit.theta)
    h = 0.5 * (h + h.T)
    lam, vec = np.linalg.eigh(h)
    lam = np.maximum(lam, 0.0) + 1.0 / prior_scale**2
    precision = (vec * lam) @ vec.T
    return LaplaceProposal(fit.theta, np.linalg.cholesky(precision))


@dataclass
class LaplaceCache:
    """:func:`laplace_proposal` by sorted membership, filled as the chain goes.

    A deterministic function of the membership, so the cache changes no
    draw: only the time a move takes.

    Attributes:
        batch, demos: the data.
        prior_scale: the reward prior's std.
        proposals: the cache, keyed by the sorted members.
    """

    batch: MDPBatch
    demos: Demonstrations
    prior_scale: float
    proposals: dict[tuple[int, ...], LaplaceProposal] = field(default_factory=dict)

    def get(self, members: np.ndarray) -> LaplaceProposal:
        """The proposal of ``members`` (computed once)."""
        key = tuple(sorted(int(x) for x in members))
        if key not in self.proposals:
            self.proposals[key] = laplace_proposal(
                self.batch, self.demos, np.array(key, dtype=np.int64), self.prior_scale
            )
        return self.proposals[key]


@dataclass(frozen=True)
class SplitMergeResult:
    """What one :func:`split_merge_step` did.

    Attributes:
        thetas: ``[m', n_features]`` the rewards after the move.
        assign: ``[n_demos]`` the assignment after it (clusters ``0..m'-1``).
        kind: ``"split"`` or ``"merge"`` (what was proposed).
        accepted: whether the move was taken.
        log_ratio: its log MH ratio [nats].
    """

    thetas: np.ndarray
    assign: np.ndarray
    kind: str
    accepted: bool
    log_ratio: float


def _loglik(
    batch: MDPBatch,
    demos: Demonstrations,
    thetas: np.ndarray,
    members: list[np.ndarray],
) -> np.ndarray:
    """``[len(thetas)]``: the log-likelihood of ``members[c]`` under ``thetas[c]``."""
    pair_i = np.concatenate(members).astype(np.int64)
    pair_c = np.concatenate(
        [np.full(len(m), c, dtype=np.int64) for c, m in enumerate(members)]
    )
    ll = evaluate_pairs(
        batch, thetas, pair_i, pair_c, demos, want_features=False
    ).loglik
    return np.bincount(pair_c, ll, minlength=len(members))


def _side_loglik(
    batch: MDPBatch,
    demos: Demonstrations,
    theta_a: np.ndarray,
    theta_b: np.ndarray,
    s: np.ndarray,
) -> np.ndarray:
    """``[len(s), 2]``: each member of ``s`` under side A's and side B's reward."""
    k = s.size
    ll = evaluate_pairs(
        batch,
        np.stack([theta_a, theta_b]),
        np.concatenate([s, s]),
        np.repeat(np.array([0, 1], dtype=np.int64), k),
        demos,
        want_features=False,
    ).loglik
    return ll.reshape(2, k).T


def restricted_scan(
    ll: np.ndarray,
    side: np.ndarray,
    rng: np.random.Generator | None,
    target: np.ndarray | None = None,
) -> tuple[np.ndarray, float]:
    """One restricted Gibbs scan of ``S`` between sides A and B.

    Member ``k`` (in order) leaves its side and goes to A with probability
    ``n_A ll_A / (n_A ll_A + n_B ll_B)`` in likelihood terms, ``n_A`` and
    ``n_B`` counting the side's other members (``i`` on A and ``j`` on B
    included), the sides' rewards held fixed.

    Args:
        ll: ``[|S|, 2]`` log-likelihoods under A's and B's reward.
        side: ``[|S|]`` bool, the sides the scan starts from (True: A).
        rng: draws the sides; ``None`` when ``target`` is given.
        target: ``[|S|]`` bool: evaluate the probability of the scan ending
            here instead of drawing.

    Returns:
        ``(side, log_prob)``: the sides after the scan and the log
        probability of the scan producing them.
    """
    side = side.copy()
    n_a = 1 + int(side.sum())
    n_b = 1 + side.size - int(side.sum())
    log_prob = 0.0
    for k in range(side.size):
        if side[k]:
            n_a -= 1
        else:
            n_b -= 1
        la = np.log(n_a) + ll[k, 0]
        lb = np.log(n_b) + ll[k, 1]
        top = max(la, lb)
        log_norm = top + np.log(np.exp(la - top) + np.exp(lb - top))
        to_a = (
            bool(target[k])
            if target is not None
            else rng.random() < np.exp(la - log_norm)
        )
        log_prob += (la if to_a else lb) - log_norm
        side[k] = to_a
        if to_a:
            n_a += 1
        else:
            n_b += 1
    return side, float(log_prob)


def launch_state(
    cache: LaplaceCache,
    i: int,
    j: int,
    s: np.ndarray,
    n_scans: int,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """The launch state of a split of ``S + {i, j}`` (step 2 of the module docstring).

    The launch rewards are those of ``i`` and ``j`` alone (their MAP rewards,
    cached: a fit per demonstration over the whole chain, where MAP rewards of
    each scan's sides would cost two fits per scan); ``S`` starts on sides
    drawn by fair coins and takes ``n_scans`` restricted Gibbs scans.

    Returns:
        ``(side, ll)``: the launch sides of ``S`` (True: with ``i``) and
        ``ll[|S|, 2]``, ``S`` under the launch rewards of sides A and B.
    """
    side = rng.random(s.size) < 0.5
    if s.size == 0:
        return side, np.zeros((0, 2))
    theta_a = cache.get(np.array([i])).mean
    theta_b = cache.get(np.array([j])).mean
    ll = _side_loglik(cache.batch, cache.demos, theta_a, theta_b, s)
    for _ in range(n_scans):
        side, _ = restricted_scan(ll, side, rng)
    return side, ll


def split_over_merge(
    alpha: float,
    n_a: int,
    n_b: int,
    theta_a: np.ndarray,
    theta_b: np.ndarray,
    theta_m: np.ndarray,
    ll_a: float,
    ll_b: float,
    ll_m: float,
    prior_scale: float,
) -> float:
    """``log pi(split) - log pi(merged)``: the posterior ratio of the two states.

    The states differ only in the clusters of ``S + {i, j}``: two clusters of
    ``n_a`` and ``n_b`` demonstrations with rewards ``theta_a``, ``theta_b``
    and log-likelihoods ``ll_a``, ``ll_b`` [nats], or one with ``theta_m`` and
    ``ll_m``. The CRP's ratio is ``alpha Gamma(n_a) Gamma(n_b) / Gamma(n_a +
    n_b)``, times the rewards' prior densities and the likelihoods.
    """
    return float(
        np.log(alpha)
        + gammaln(n_a)
        + gammaln(n_b)
        - gammaln(n_a + n_b)
        + log_gaussian_prior(theta_a[None], prior_scale)[0]
        + log_gaussian_prior(theta_b[None], prior_scale)[0]
        - log_gaussian_prior(theta_m[None], prior_scale)[0]
        + ll_a
        + ll_b
        - ll_m
    )


def split_merge_step(
    cache: LaplaceCache,
    thetas: np.ndarray,
    assign: np.ndarray,
    alpha: float,
    rng: np.random.Generator,
    n_scans: int = LAUNCH_SCANS,
) -> SplitMergeResult:
    """One Jain–Neal split or merge proposal and its MH decision.

    Args:
        cache: the data, the prior and the Laplace proposals.
        thetas: ``[m, n_features]`` the occupied clusters' rewards.
        assign: ``[n_demos]`` their demonstrations (every cluster occupied).
        alpha: CRP concentration.
        rng: picks ``i`` and ``j``, builds the launch state, draws the
            proposal and the acceptance coin.
        n_scans: restricted Gibbs scans of the launch state.

    Returns:
        The :class:`SplitMergeResult` (the input state when refused).
    """
    batch, demos, sigma = cache.batch, cache.demos, cache.prior_scale
    n = demos.n_demos
    i, j = (int(x) for x in rng.choice(n, size=2, replace=False))
    ci, cj = int(assign[i]), int(assign[j])
    pool = np.flatnonzero((assign == ci) | (assign == cj))
    s = pool[(pool != i) & (pool != j)]
    side_l, ll_l = launch_state(cache, i, j, s, n_scans, rng)
    if ci == cj:
        side, log_q_scan = restricted_scan(ll_l, side_l, rng)
        a = np.concatenate([[i], s[side]]).astype(np.int64)
        b = np.concatenate([[j], s[~side]]).astype(np.int64)
        prop_a, prop_b = cache.get(a), cache.get(b)
        theta_a, theta_b = prop_a.sample(rng), prop_b.sample(rng)
        theta_m = thetas[ci]
        log_q_split = (
            log_q_scan + prop_a.log_density(theta_a) + prop_b.log_density(theta_b)
        )
        log_q_merge = cache.get(pool).log_density(theta_m)
    else:
        a = np.flatnonzero(assign == ci)
        b = np.flatnonzero(assign == cj)
        theta_a, theta_b = thetas[ci], thetas[cj]
        prop_m = cache.get(pool)
        theta_m = prop_m.sample(rng)
        _, log_q_scan = restricted_scan(ll_l, side_l, None, target=assign[s] == ci)
        log_q_split = (
            log_q_scan
            + cache.get(a).log_density(theta_a)
            + cache.get(b).log_density(theta_b)
        )
        log_q_merge = prop_m.log_density(theta_m)
    ll = _loglik(batch, demos, np.stack([theta_a, theta_b, theta_m]), [a, b, pool])
    log_split_over_merge = split_over_merge(
        alpha, a.size, b.size, theta_a, theta_b, theta_m, ll[0], ll[1], ll[2], sigma
    )
    if ci == cj:
        kind = "split"
        log_ratio = float(log_split_over_merge + log_q_merge - log_q_split)
    else:
        kind = "merge"
        log_ratio = float(-log_split_over_merge + log_q_split - log_q_merge)
    if not np.log(rng.random()) < log_ratio:
        return SplitMergeResult(thetas, assign, kind, False, log_ratio)
    assign = assign.copy()
    if kind == "split":
        new = np.vstack([thetas, theta_b[None]])
        new[ci] = theta_a
        assign[b] = thetas.shape[0]
        return SplitMergeResult(new, assign, kind, True, log_ratio)
    assign[b] = ci
    keep = np.flatnonzero(np.arange(thetas.shape[0]) != cj)
    new = thetas[keep].copy()
    relabel = np.full(thetas.shape[0], -1, dtype=np.int64)
    relabel[keep] = np.arange(keep.size)
    new[relabel[ci]] = theta_m
    return SplitMergeResult(new, relabel[assign], kind, True, log_ratio)
