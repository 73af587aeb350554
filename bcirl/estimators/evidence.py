"""The score of a partition of the demonstrations, cluster by cluster.

A partition scores ``sum_j log p(D_j) + log CRP(z)``: each cluster's
evidence plus the Chinese restaurant process's log prior of the partition,
``K log alpha + sum_j log Gamma(n_j)`` (up to a constant).

* :func:`laplace_evidence`: the Laplace approximation of the marginal
  likelihood ``log int P(D_j | theta) N(theta; 0, sigma^2 I) dtheta`` around
  the MAP reward, with the Fisher information of :func:`fisher_information`
  (the principled score; the base measure ``N(0, sigma^2 I)`` is the one the
  fresh clusters are drawn from).
* :func:`cluster_evidence`: the log-likelihood less an AIC or BIC penalty
  (the split-merge moves' score during the stochastic EM).
* :func:`evidence_prior_scale`: the base measure's scale ``sigma`` chosen by
  the same evidence (empirical Bayes, type-II maximum likelihood), on the
  model of one reward for every demonstration.
* :func:`shared_mean_term`: what a hierarchical base measure adds, each
  cluster's reward ``N(mu, s^2 I)`` around a shared reward ``mu`` that is
  integrated out (measured against the flat one, not the search's score:
  ``docs/ARCHITECTURE.md``).

See ``docs/ARCHITECTURE.md``.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.special import gammaln, logsumexp
from scipy.stats import multivariate_t

from bcirl.causal import causal_hessian
from bcirl.estimators.mstep import RewardFit, fit_reward
from bcirl.mdp import Demonstrations, MDPBatch
from bcirl.softvi import evaluate_pairs, trajectory_loglik

log = logging.getLogger(__name__)

CRITERIA = ("aic", "bic")
#: the prior scales :func:`evidence_prior_scale` chooses from: a factor of
#: sqrt(2) apart, 1/32 to 16
PRIOR_SCALE_GRID: tuple[float, ...] = tuple(2.0 ** (k / 2) for k in range(-10, 9))
#: where its walk over the grid starts: the toolkit's former fixed scale,
#: which the driving data choose or a neighbour of it (where the evidence is
#: unimodal in sigma, only the number of fits depends on it, not the choice)
PRIOR_SCALE_START = 2.0
#: L-BFGS tolerance (per-step gradient) of its fits: evidence errors far
#: below the differences between neighbouring scales
PRIOR_SCALE_GTOL = 1e-4
#: how many saddle points :func:`at_maximum` steps off before it gives up
MAX_ESCAPES = 8
#: the steps it tries along the direction of ascending curvature, in units of
#: ``1 / sqrt(|c|)`` (``c`` that direction's curvature, where the quadratic
#: model predicts a rise of half a nat at ``1``; at most the prior's scale):
#: far enough to leave the saddle behind, and short ones where the quadratic
#: model fails early
ESCAPE_STEPS = tuple(2.0**k for k in range(-6, 2))


def cluster_evidence(
    loglik: float,
    n_members: int,
    n_decisions: float,
    n_features: int,
    alpha: float,
    criterion: str = "aic",
) -> float:
    """One cluster's term of the split-merge score of a partition.

    ``loglik - penalty + log alpha + log Gamma(n_members)``: the cluster's
    log-likelihood, less ``n_features`` (``"aic"``) or
    ``n_features / 2 * log(n_decisions)`` (``"bic"``), plus its factor of the
    CRP prior of the partition. Summed over the clusters, this is what
    :class:`~bcirl.estimators.NonparametricBCIRL`'s split-merge moves raise.

    Args:
        loglik: ``sum_i log P(tau_i | theta_j)`` over the cluster [nats].
        n_members: demonstrations in the cluster.
        n_decisions: their total length (decisions).
        n_features: reward features ``d``.
        alpha: CRP concentration.
        criterion: ``"aic"`` or ``"bic"``.

    Returns:
        The cluster's term [nats].

    Raises:
        ValueError: an unknown criterion.
    """
    if criterion == "aic":
        penalty = float(n_features)
    elif criterion == "bic":
        penalty = 0.5 * n_features * float(np.log(n_decisions))
    else:
        raise ValueError("criterion must be 'aic' or 'bic'")
    crp = float(gammaln(n_members)) + float(np.log(alpha))
    return loglik - penalty + crp


#: degrees of freedom of :func:`importance_evidence`'s multivariate-t proposal
IMPORTANCE_DF = 5.0
#: rewards :func:`importance_evidence` evaluates per backward pass
IMPORTANCE_CHUNK = 100


@dataclass(frozen=True)
class ImportanceEvidence:
    """A cluster's log marginal likelihood by importance sampling.

    Attributes:
        log_evidence: ``log int P(D | theta) N(theta; mu, sigma^2 I) dtheta``
            estimated [nats].
        ess: effective sample size of the importance weights
            (``(sum w)^2 / sum w^2``), at most ``n_samples``.
        n_samples: rewards drawn.
    """

    log_evidence: float
    ess: float
    n_samples: int


def importance_evidence(
    batch: MDPBatch,
    demos: Demonstrations,
    members: np.ndarray,
    theta: np.ndarray,
    fisher: np.ndarray,
    prior_scale: float,
    n_samples: int,
    rng: np.random.Generator,
    prior_mean: np.ndarray | None = None,
) -> ImportanceEvidence:
    """The log evidence :func:`laplace_evidence` approximates, by importance sampling.

    A check of the Laplace approximation, not used by the fits: rewards are
    drawn from a multivariate t (:data:`IMPORTANCE_DF` degrees of freedom,
    heavier-tailed than the posterior's Laplace approximation, so that the
    weights stay bounded) centred at the MAP reward ``theta`` with the
    Laplace covariance ``(F + I / sigma^2)^-1``, and the evidence is the
    mean of ``P(D | theta_s) N(theta_s; mu, sigma^2 I) / q(theta_s)``, in
    logs. Each draw costs one backward pass over ``members``.

    Args:
        batch, demos: the data.
        members: the cluster's demonstrations.
        theta: ``[d]`` its MAP reward.
        fisher: ``[d, d]`` :func:`fisher_information` at ``theta``.
        prior_scale: ``sigma``.
        n_samples: rewards to draw (>= 1).
        rng: draws them.
        prior_mean: ``[d]`` ``mu`` (zeros by default).

    Returns:
        The :class:`ImportanceEvidence`.
    """
    if n_samples < 1:
        raise ValueError(f"n_samples must be >= 1, got {n_samples}")
    members = np.asarray(members, dtype=np.int64)
    d = theta.shape[0]
    mu = np.zeros(d) if prior_mean is None else np.asarray(prior_mean, dtype=float)
    cov = np.linalg.inv(fisher + np.eye(d) / prior_scale**2)
    cov = 0.5 * (cov + cov.T)
    proposal = multivariate_t(loc=theta, shape=cov, df=IMPORTANCE_DF)
    draws = np.atleast_2d(proposal.rvs(size=n_samples, random_state=rng))
    sub_b, sub_d = batch.subset(members), demos.subset(members)
    loglik = np.empty(n_samples)
    for lo in range(0, n_samples, IMPORTANCE_CHUNK):
        part = draws[lo : lo + IMPORTANCE_CHUNK]
        loglik[lo : lo + part.shape[0]] = trajectory_loglik(sub_b, sub_d, part).sum(0)
    dev = draws - mu
    log_prior = -0.5 * np.einsum("sd,sd->s", dev, dev) / prior_scale**2
    log_prior -= 0.5 * d * np.log(2.0 * np.pi * prior_scale**2)
    w = loglik + log_prior - proposal.logpdf(draws)
    total = logsumexp(w)
    return ImportanceEvidence(
        float(total - np.log(n_samples)),
        float(np.exp(2.0 * total - logsumexp(2.0 * w))),
        int(n_samples),
    )


def crp_term(n_members: int, alpha: float) -> float:
    """One cluster's CRP factor of a partition: ``log alpha + log Gamma(n)``."""
    return float(np.log(alpha)) + float(gammaln(n_members))


def fisher_information(
    batch: MDPBatch,
    demos: Demonstrations,
    members: np.ndarray,
    theta: np.ndarray,
) -> np.ndarray:
    """``-d^2/dtheta^2 sum_i log P(tau_i | theta)`` over demonstrations ``members``.

    The exact Hessian of :func:`bcirl.causal.causal_hessian` (one backward
    pass and its derivative passes, no difference step). For deterministic
    moves this is the covariance of the trajectory feature counts under the
    policy, summed over the demonstrations (and their windows).

    Args:
        batch, demos: the data.
        members: the demonstrations.
        theta: ``[d]`` where.

    Returns:
        ``[d, d]`` symmetric.
    """
    members = np.asarray(members, dtype=np.int64)
    return -causal_hessian(batch.subset(members), demos.subset(members), theta)


class NoMaximum(ArithmeticError):
    """:func:`at_maximum` found no point where the log posterior is concave."""


def at_maximum(
    batch: MDPBatch,
    demos: Demonstrations,
    members: np.ndarray,
    fit: RewardFit,
    prior_scale: float,
    prior_mean: np.ndarray | None = None,
    gtol: float = PRIOR_SCALE_GTOL,
) -> tuple[RewardFit, np.ndarray]:
    """A converged MAP fit moved, if need be, from a saddle point to a maximum.

    Where the observed next states do not follow ``P`` the causal
    log-likelihood need not be concave, and L-BFGS can stop at a stationary
    point of the log posterior that is not a maximum (for example the
    symmetric point between two modes, from a start on it): there the
    posterior's curvature ``F + I / sigma^2`` has a negative eigenvalue and
    the Laplace approximation does not apply. This steps off such a point
    along that eigenvector (both signs, the steps of :data:`ESCAPE_STEPS`,
    the largest posterior kept) and refits from there, until the curvature
    is positive definite. Each escape raises the log posterior, so the fit
    never returns to a saddle it left.

    Args:
        batch, demos: the data.
        members: the group's demonstrations.
        fit: its :func:`~bcirl.estimators.mstep.fit_reward` under
            ``N(prior_mean, prior_scale^2 I)``.
        prior_scale, prior_mean: that prior (``prior_mean`` zeros by default).
        gtol: the refits' tolerance.

    Returns:
        ``(fit, fisher)``: the fit (``fit`` itself where it was a maximum)
        and its :func:`fisher_information`.

    Raises:
        NoMaximum: still a saddle after :data:`MAX_ESCAPES` escapes, or no
            step rises (the model's curvature is wrong).
    """
    members = np.asarray(members, dtype=np.int64)
    mean = np.zeros_like(fit.theta) if prior_mean is None else prior_mean
    precision = np.eye(fit.theta.size) / prior_scale**2

    def log_prior(thetas: np.ndarray) -> np.ndarray:
        dev = np.atleast_2d(thetas) - mean[None, :]
        return -np.einsum("jk,jk->j", dev, dev) / (2.0 * prior_scale**2)

    for escapes in range(MAX_ESCAPES + 1):
        fisher = fisher_information(batch, demos, members, fit.theta)
        curvature = fisher + precision
        lam, vec = np.linalg.eigh(0.5 * (curvature + curvature.T))
        if lam[0] > 0:
            return fit, fisher
        if escapes == MAX_ESCAPES:
            break
        # a direction that is nearly flat: steps on the prior's scale
        unit = min(1.0 / np.sqrt(max(-lam[0], 1e-300)), prior_scale)
        steps = np.concatenate([ESCAPE_STEPS, -np.asarray(ESCAPE_STEPS)]) * unit
        trials = fit.theta[None, :] + steps[:, None] * vec[None, :, 0]
        ll = evaluate_pairs(
            batch.subset(members),
            trials,
            demos=demos.subset(members),
            want_features=False,
        ).loglik
        values = ll.reshape(members.size, steps.size).sum(axis=0) + log_prior(trials)
        here = fit.loglik + log_prior(fit.theta)[0]
        best = int(np.argmax(values))
        if not values[best] > here:
            raise NoMaximum(
                "no step off the saddle point of the log posterior rises "
                f"(curvature {lam[0]:.3g} along it)"
            )
        log.info(
            "a fit stopped at a saddle point (curvature %.3g): stepping off it, "
            "+%.3g nats",
            lam[0],
            values[best] - here,
        )
        fit = fit_reward(
            batch,
            demos,
            members,
            prior_scale,
            trials[best],
            gtol=gtol,
            curvature=curvature,
            prior_mean=prior_mean,
        )
    raise NoMaximum(
        f"the log posterior is not concave at its fit after {MAX_ESCAPES} escapes"
    )


def laplace_evidence(
    loglik: float,
    theta: np.ndarray,
    fisher: np.ndarray,
    prior_scale: float,
    prior_mean: np.ndarray | None = None,
) -> float:
    """Laplace approximation of one cluster's log marginal likelihood.

    ``log p(D) ~ l(theta) + log N(theta; mu, sigma^2 I) + d/2 log 2 pi
    - 1/2 log det H`` with ``H = F + I / sigma^2`` at the MAP reward
    ``theta``, which simplifies to ``l(theta) - |theta - mu|^2 / (2 sigma^2)
    - 1/2 log det(I + sigma^2 F)``. A feature the cluster never visits has no
    Fisher information and costs nothing (unlike an AIC penalty).

    Args:
        loglik: ``sum_i log P(tau_i | theta)`` over the cluster [nats].
        theta: ``[d]`` the MAP reward under ``N(mu, sigma^2 I)``.
        fisher: ``[d, d]`` :func:`fisher_information` at ``theta``.
        prior_scale: ``sigma``.
        prior_mean: ``[d]`` ``mu`` (zeros by default).

    Returns:
        The cluster's log evidence [nats].
    """
    d = theta.shape[0]
    sign, logdet = np.linalg.slogdet(np.eye(d) + prior_scale**2 * fisher)
    if sign <= 0:
        raise ValueError("the Fisher information is not positive semi-definite")
    dev = theta if prior_mean is None else theta - prior_mean
    return float(loglik - dev @ dev / (2.0 * prior_scale**2) - 0.5 * logdet)


@dataclass(frozen=True)
class SharedMean:
    """The shared reward of a hierarchical base measure, integrated out.

    Attributes:
        term: the partition's log evidence less the sum of its clusters'
            :func:`laplace_evidence` at the anchor [nats].
        mean: ``[d]`` the shared reward's mode ``mu*`` (one Newton step
            from the anchor; exact when the log-likelihoods are quadratic).
    """

    term: float
    mean: np.ndarray


def seen_precision(fisher: np.ndarray, cluster_scale: float) -> np.ndarray:
    """``F (I + s^2 F)^-1``: how precisely a cluster's data locate the shared reward.

    The cluster's reward is ``N(mu, s^2 I)`` and its data locate that reward
    with precision ``F``, so they see ``mu`` with covariance ``F^-1 + s^2 I``
    (this matrix's inverse, defined for a singular ``F`` too).
    """
    d = fisher.shape[0]
    seen = np.linalg.solve(np.eye(d) + cluster_scale**2 * fisher, fisher)
    return 0.5 * (seen + seen.T)


def shared_mean_term(
    thetas: Sequence[np.ndarray],
    fishers: Sequence[np.ndarray],
    anchor: np.ndarray,
    cluster_scale: float,
    mean_scale: float,
) -> SharedMean:
    """What integrating the base measure's shared reward adds to a partition.

    The base measure is hierarchical: each cluster's reward ``theta_j ~
    N(mu, s^2 I)`` around a shared reward ``mu ~ N(0, sigma0^2 I)``, so the
    styles pay for how far they are from each other rather than from zero.
    Given ``mu`` the clusters are independent: each contributes
    :func:`laplace_evidence` ``e_j(mu)`` with ``theta_j`` its MAP under
    ``N(mu, s^2 I)``. The Laplace approximation of the integral over ``mu``
    is ``sum_j e_j(mu*) - |mu*|^2 / (2 sigma0^2) - 1/2 log det(sigma0^2 S)``
    with ``S = I / sigma0^2 + sum_j F_j (I + s^2 F_j)^-1`` (minus the second
    derivative of ``sum_j e_j(mu) + log N(mu; 0, sigma0^2 I)``; each
    cluster's reward is ``N(mu, F_j^-1 + s^2 I)`` seen from ``mu``).

    The clusters are fitted once at a fixed ``anchor`` ``mu0``, shared by
    every partition compared (so that their fits can be cached by
    membership), and the value at ``mu*`` is reached by one Newton step from
    it: ``sum_j e_j(mu*) - |mu*|^2 / (2 sigma0^2) ~ sum_j e_j(mu0) -
    |mu0|^2 / (2 sigma0^2) + 1/2 g^T S^-1 g`` with ``g = sum_j (theta_j -
    mu0) / s^2 - mu0 / sigma0^2`` (the derivative, by the envelope theorem).
    For quadratic log-likelihoods this is exact, whatever the anchor (checked
    in the tests against the Gaussian integral).

    Args:
        thetas: each cluster's ``[d]`` MAP reward under ``N(anchor, s^2 I)``.
        fishers: each cluster's ``[d, d]`` Fisher information there.
        anchor: ``[d]`` ``mu0``.
        cluster_scale: ``s``.
        mean_scale: ``sigma0``.

    Returns:
        The :class:`SharedMean`.
    """
    d = anchor.shape[0]
    eye = np.eye(d)
    s2, v0 = cluster_scale**2, mean_scale**2
    precision = eye / v0
    grad = -anchor / v0
    for theta, fisher in zip(thetas, fishers, strict=True):
        precision += seen_precision(fisher, cluster_scale)
        grad += (theta - anchor) / s2
    step = np.linalg.solve(precision, grad)
    sign, logdet = np.linalg.slogdet(v0 * precision)
    if sign <= 0:
        raise ValueError("the Fisher information is not positive semi-definite")
    term = -anchor @ anchor / (2.0 * v0) + 0.5 * grad @ step - 0.5 * logdet
    return SharedMean(float(term), anchor + step)


@dataclass(frozen=True)
class PriorScaleChoice:
    """The prior scale of :func:`evidence_prior_scale` and what it measured.

    Attributes:
        prior_scale: the chosen ``sigma``.
        evidence: ``{sigma: log evidence [nats]}`` of every scale tried, in
            the order tried.
        theta: ``[d]`` the one reward's MAP weights at the chosen scale
            (to :data:`PRIOR_SCALE_GTOL`): a warm start for MaxEnt IRL,
            which fits the same model.
    """

    prior_scale: float
    evidence: dict[float, float]
    theta: np.ndarray


def evidence_prior_scale(
    batch: MDPBatch,
    demos: Demonstrations,
    grid: tuple[float, ...] = PRIOR_SCALE_GRID,
    start: float = PRIOR_SCALE_START,
    callback: Callable[[int], None] | None = None,
) -> PriorScaleChoice:
    """The reward prior's scale ``sigma`` of largest evidence (empirical Bayes).

    The model is one reward for every demonstration with the prior
    ``N(0, sigma^2 I)``; its :func:`laplace_evidence` at the MAP reward is a
    smooth function of ``sigma`` that the data choose: too small a scale
    cannot reach the rewards the demonstrations need, too large a one pays
    an Occam factor for weights the data do not ask for. The scale is the
    same for every cluster of a mixture (it is the base measure's), and
    this one-reward model needs no partition, so it can be chosen before
    the clusters are.

    The scales are those of ``grid``. The first fit is at the one nearest
    ``start``; from it, MacKay's re-estimate ``sigma^2 = |theta|^2 / gamma``
    (``gamma = sum_i lambda_i sigma^2 / (1 + lambda_i sigma^2)`` over the
    eigenvalues ``lambda_i`` of the Fisher information: the number of
    weights the data determine) says where to look next. From the better of
    the two, the walk looks at both neighbours and moves towards the larger
    evidence while it rises. Each fit is warm-started from the reward of the
    nearest scale fitted and preconditioned by its Fisher information. It
    finds the grid's largest evidence whenever the evidence is unimodal in
    ``sigma`` (checked against the whole grid in the tests).

    Args:
        batch, demos: the data (every demonstration).
        grid: the candidate scales, increasing.
        start: the first scale fitted (the nearest grid point).
        callback: called with the number of scales fitted so far, after
            each fit (a progress report; the walk's length is not known in
            advance).

    Returns:
        The :class:`PriorScaleChoice`.

    Raises:
        ValueError: an empty or non-increasing grid, a scale that is not
            positive, no demonstrations.
    """
    scales = np.asarray(grid, dtype=np.float64)
    if scales.ndim != 1 or scales.size == 0 or np.any(scales <= 0):
        raise ValueError("the prior-scale grid must be positive numbers")
    if np.any(np.diff(scales) <= 0):
        raise ValueError("the prior-scale grid must be increasing")
    members = np.arange(demos.n_demos)
    if members.size == 0:
        raise ValueError("choosing a prior scale needs demonstrations")
    tried: dict[int, float] = {}
    fits: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # theta, Fisher

    def nearest(sigma: float) -> int:
        return int(np.argmin(np.abs(np.log(scales) - np.log(sigma))))

    def evidence(i: int) -> float:
        if i not in tried:
            sigma = float(scales[i])
            near = min(fits, key=lambda j: abs(j - i), default=None)
            theta0 = curvature = None
            if near is not None:
                theta0, f_near = fits[near]
                curvature = f_near + np.eye(f_near.shape[0]) / sigma**2
            fit = fit_reward(
                batch,
                demos,
                members,
                sigma,
                theta0,
                gtol=PRIOR_SCALE_GTOL,
                curvature=curvature,
            )
            fit, f = at_maximum(batch, demos, members, fit, sigma)
            tried[i] = laplace_evidence(
                float(fit.demo_loglik.sum()), fit.theta, f, sigma
            )
            fits[i] = (fit.theta, f)
            if callback is not None:
                callback(len(tried))
        return tried[i]

    first = nearest(float(start))
    evidence(first)
    theta, f = fits[first]
    lam = np.clip(np.linalg.eigvalsh(f), 0.0, None) * scales[first] ** 2
    gamma = float(np.sum(lam / (1.0 + lam)))
    best = first
    if gamma > 0 and theta @ theta > 0:
        jump = nearest(float(np.sqrt(theta @ theta / gamma)))
        best = max((first, jump), key=evidence)
    while True:
        around = [j for j in (best - 1, best + 1) if 0 <= j < scales.size]
        step = max(around, key=evidence, default=best)
        if step == best or evidence(step) <= evidence(best):
            break
        best = step
    sigma = float(scales[best])
    log.info(
        "reward prior scale %.3g (largest one-reward evidence, %d fits)",
        sigma,
        len(tried),
    )
    return PriorScaleChoice(
        sigma,
        {float(scales[i]): value for i, value in tried.items()},
        fits[best][0],
    )
