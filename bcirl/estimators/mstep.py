"""The M-step: gradient-ascent steps on each cluster's reward, and their limit.

Every gradient is that of the *per-step* log-likelihood: the seat-weighted
mean over a cluster's demonstrations of the exact gradient of
``log P(tau_i | theta)`` (:mod:`bcirl.causal`; ``phi(tau_i) - E_pi[phi]`` when
the observed moves are the predicted ones) divided by the mean horizon, so
that one ``learning_rate`` suits short and long demonstrations alike. The
M-step therefore raises the log-likelihood that the E-step, the split-merge
score and the reports use. The update is gradient *ascent* (erratum 1 of the
paper's Algorithm 1, see ``docs/ARCHITECTURE.md``). :func:`fit_reward` is the
point these steps converge to, found by L-BFGS.

Axis conventions: ``thetas[j, k]`` (cluster, feature); the (demonstration,
cluster) *pairs* a step works on are ``pair_i[p], pair_j[p]``; ``phi_demo[i]``
are demonstration ``i``'s feature counts.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import minimize

from bcirl.causal import causal_hessian, causal_terms, stored_causal_terms
from bcirl.mdp import Demonstrations, MDPBatch
from bcirl.softvi import StoredPolicies, demo_feature_counts, evaluate_pairs

#: :func:`fit_reward` without a curvature first stops at this per-step
#: gradient, then preconditions the rest by the exact Hessian there. Measured on
#: driving-sumo rule-based data (50 demonstrations, to 1e-6): 10 + 9 iterations
#: and one Hessian, 7.7 s, against 107 iterations and 21.4 s in one stage.
ROUGH_GTOL = 1e-2
#: :func:`fit_reward`'s ``give_up`` is first asked after this many L-BFGS
#: iterations: the quadratic model's predicted rise is least reliable at the
#: start (on the seed-0 3-style rule-based data the rise from a warm start to
#: the optimum was 0.04 to 7 times the one it predicted there)
GIVE_UP_AFTER = 2


@dataclass(frozen=True)
class StepRule:
    """How the M-step moves a reward.

    Attributes:
        n_steps: gradient steps per M-step.
        learning_rate: step size on the per-step gradient.
        prior_scale: MAP rewards under ``N(0, prior_scale^2 I)``; ``None``:
            maximum likelihood.
    """

    n_steps: int
    learning_rate: float
    prior_scale: float | None


@dataclass(frozen=True)
class MStep:
    """The result of one M-step (:func:`m_step`).

    Attributes:
        thetas: ``[n_clusters, n_features]`` rewards after the steps.
        grad_norm: largest ``||gradient||_inf`` (per step) of the first step,
            the stopping rule's measure.
        feature_error: ``sum_p seat_p ||phi_p - E_pi[phi]_p||^2 / n_demos`` of
            the first step (not yet per step squared).
        pair_i, pair_j: ``[n_pairs]`` the (demonstration, cluster) pairs with
            a seat.
        diff: ``[n_pairs, n_features]`` ``phi(tau_i) - E_pi_j[phi]`` of each
            pair under the rewards the M-step started from.
    """

    thetas: np.ndarray
    grad_norm: float
    feature_error: float
    pair_i: np.ndarray
    pair_j: np.ndarray
    diff: np.ndarray


def cluster_step(
    thetas: np.ndarray,
    pair_j: np.ndarray,
    weight: np.ndarray,
    phi: np.ndarray,
    fe: np.ndarray,
    sizes: np.ndarray,
    mean_h: float,
    prior_scale: float | None,
) -> np.ndarray:
    """Per-step gradient of each cluster's log-likelihood: the ascent direction.

    Args:
        thetas: ``[m, d]`` the clusters' rewards.
        pair_j, weight: cluster and seat weight of each (demo, cluster) pair.
        phi, fe: ``[n_pairs, d]`` the pair's demonstration feature counts and
            its policy's expected counts.
        sizes: ``[m]`` total seat weight of each cluster.
        mean_h: mean horizon (the gradient is per step).
        prior_scale: add the gradient of ``log N(theta; 0, prior_scale^2 I)``.

    Returns:
        ``[m, d]`` the gradient.
    """
    grad = np.zeros_like(thetas)
    np.add.at(grad, pair_j, weight[:, None] * (phi - fe))
    if prior_scale is not None:
        grad -= thetas / prior_scale**2
    grad /= sizes[:, None] * mean_h
    return grad


def policy_terms(
    batch: MDPBatch,
    demos: Demonstrations,
    thetas: np.ndarray,
    pair_i: np.ndarray,
    pair_j: np.ndarray,
    stored: tuple[StoredPolicies, np.ndarray, int] | None = None,
) -> np.ndarray:
    """The policy's side of each pair's log-likelihood gradient.

    ``phi(tau_i) - policy_terms`` is the exact gradient of
    ``log P(tau_i | theta_j)`` (:mod:`bcirl.causal`); it is ``E_pi_j[phi]``
    when every observed move is the predicted one.

    Args:
        batch, demos: the data.
        thetas: ``[m, d]`` the rewards.
        pair_i, pair_j: ``[n_pairs]`` demonstration and cluster of each pair.
        stored: ``(policies, column, n_columns)`` as in :func:`m_step`: use
            the stored policies of the pairs instead of a backward pass.

    Returns:
        ``[n_pairs, d]``.
    """
    if stored is None:
        return -causal_terms(batch, demos, thetas, pair_i, pair_j).grad
    policies, column, n_columns = stored
    which = pair_i * n_columns + column[pair_j]
    return -stored_causal_terms(batch, demos, policies, which)


def m_step(
    batch: MDPBatch,
    demos: Demonstrations,
    phi_demo: np.ndarray,
    mean_h: float,
    rule: StepRule,
    thetas: np.ndarray,
    seat: np.ndarray,
    sizes: np.ndarray,
    stored: tuple[StoredPolicies, np.ndarray, int] | None = None,
) -> MStep:
    """``rule.n_steps`` gradient-ascent steps on every cluster, from its pairs.

    Args:
        batch, demos, phi_demo: the data and its feature counts.
        mean_h: mean horizon (the gradient is per step).
        rule: the step rule.
        thetas: ``[m, d]`` the rewards the E-step seated the demonstrations by.
        seat: ``[n_demos, m]`` seat weights (every cluster holds some).
        sizes: ``[m]`` ``seat.sum(axis=0)``.
        stored: ``(policies, column, n_columns)``: the E-step's policies of
            every (demonstration, candidate) pair, pair ``i * n_columns + c``,
            and the candidate ``column[j]`` of each cluster; the first step
            then needs no second backward pass.

    Returns:
        The :class:`MStep`.
    """
    n = seat.shape[0]
    pair_i, pair_j = np.nonzero(seat > 0)
    weight = seat[pair_i, pair_j]
    for step in range(rule.n_steps):
        fe = policy_terms(
            batch,
            demos,
            thetas,
            pair_i,
            pair_j,
            stored if step == 0 else None,
        )
        diff = phi_demo[pair_i] - fe
        grad = cluster_step(
            thetas,
            pair_j,
            weight,
            phi_demo[pair_i],
            fe,
            sizes,
            mean_h,
            rule.prior_scale,
        )
        thetas = thetas + rule.learning_rate * grad  # erratum 1: ascent
        if step == 0:
            diff0 = diff
            gnorm = float(np.max(np.abs(grad)))
            fe_err = float(np.sum(weight * np.sum(diff**2, axis=1)) / n)
    return MStep(thetas, gnorm, fe_err, pair_i, pair_j, diff0)


def refine(
    batch: MDPBatch,
    demos: Demonstrations,
    phi_demo: np.ndarray,
    theta0: np.ndarray,
    groups: list[np.ndarray],
    n_steps: int,
    learning_rate: float,
    prior_scale: float | None,
    mean_h: float,
) -> np.ndarray:
    """Gradient-ascent steps of reward ``theta0[g]`` on demonstrations ``groups[g]``.

    The step is the M-step's (:func:`cluster_step`): per-step gradient, the
    prior's gradient when ``prior_scale`` is given, every demonstration with
    seat weight 1.

    Args:
        batch, demos, phi_demo: the data and its feature counts.
        theta0: ``[n_groups, d]`` starting rewards.
        groups: the demonstrations of each group.
        n_steps, learning_rate, prior_scale: as in :class:`StepRule`.
        mean_h: mean horizon (the gradient is per step).

    Returns:
        ``[n_groups, d]`` the rewards after ``n_steps`` steps.
    """
    pair_i = np.concatenate(groups)
    pair_j = np.repeat(np.arange(len(groups)), [g.size for g in groups])
    sizes = np.array([g.size for g in groups], dtype=float)
    thetas = np.array(theta0, dtype=float)
    for _ in range(n_steps):
        fe = policy_terms(batch, demos, thetas, pair_i, pair_j)
        grad = cluster_step(
            thetas,
            pair_j,
            np.ones(pair_i.size),
            phi_demo[pair_i],
            fe,
            sizes,
            mean_h,
            prior_scale,
        )
        thetas = thetas + learning_rate * grad
    return thetas


@dataclass(frozen=True)
class RewardFit:
    """A reward fitted to convergence to a group of demonstrations.

    Attributes:
        theta: ``[n_features]`` the weights.
        loglik: ``sum_i log P(tau_i | theta)`` over the group [nats].
        iterations: L-BFGS iterations.
        converged: whether L-BFGS met its tolerance.
        demo_loglik: ``[n_members]`` each member's ``log P(tau_i | theta)``
            (in the order of ``members``).
        abandoned: the fit stopped early because ``give_up`` said so
            (:func:`fit_reward`): ``theta`` is where it stopped, not the optimum.
    """

    theta: np.ndarray
    loglik: float
    iterations: int
    converged: bool
    demo_loglik: np.ndarray
    abandoned: bool = False


def fit_reward(
    batch: MDPBatch,
    demos: Demonstrations,
    members: np.ndarray,
    prior_scale: float | None = None,
    theta0: np.ndarray | None = None,
    gtol: float = 1e-6,
    max_iter: int = 500,
    callback: Callable[[np.ndarray, float, float], None] | None = None,
    curvature: np.ndarray | None = None,
    prior_mean: np.ndarray | None = None,
    give_up: Callable[[float, float], bool] | None = None,
) -> RewardFit:
    """The reward that the M-step's gradient ascent converges to, by L-BFGS.

    Maximises the log-likelihood ``sum_i log P(tau_i | theta)`` over demonstrations
    ``members`` (minus ``|theta - mu|^2 / (2 prior_scale^2)`` when ``prior_scale``
    is given, ``mu = prior_mean``), with its exact gradient (:mod:`bcirl.causal`),
    the M-step's. When every observed move is the predicted one this is the concave
    MaxEnt dual ``sum_i [theta . phi(tau_i) - V_0(s_0,i)]`` and the optimum is
    unique; otherwise L-BFGS finds a local optimum from ``theta0``. Without a prior
    the optimum is finite only if no feature's demonstrated count lies at the edge
    of what a policy can produce: a feature the group never touches drives its
    weight to minus infinity. Give small groups a prior.

    Args:
        batch, demos: the data.
        members: the demonstrations of the group.
        prior_scale: MAP under ``N(prior_mean, prior_scale^2 I)``; ``None``:
            none.
        theta0: starting weights (zeros by default).
        gtol: tolerance on the per-step gradient's largest component.
        max_iter: L-BFGS iteration budget.
        callback: called after each L-BFGS iteration with the weights, the
            per-step log-likelihood (prior included) and the largest
            component of its per-step gradient.
        curvature: ``[d, d]`` an approximation of the objective's negative
            Hessian near the optimum (for example a parent group's Fisher
            information, scaled to this group's size, plus the prior
            precision), symmetric (directions of negative curvature are floored, see
            :func:`_preconditioner`). L-BFGS then works in
            the coordinates ``u`` of ``theta = theta0 + L^-T u`` with
            ``curvature = L L^T``, where the objective is close to an
            isotropic quadratic: the same optimum and stopping rule in
            fewer iterations. ``None`` (with a prior and ``gtol <``
            :data:`ROUGH_GTOL`): L-BFGS first runs to :data:`ROUGH_GTOL`,
            and the exact Hessian there (:func:`bcirl.causal.causal_hessian`)
            plus the prior precision preconditions the rest of the way.
        prior_mean: ``[d]`` the prior's mean (zeros by default), for
            example a shared reward's anchor
            (:class:`bcirl.estimators.search.SearchContext`).
        give_up: with ``curvature`` only: called after each L-BFGS iteration
            from the :data:`GIVE_UP_AFTER`-th on with the log posterior
            ``value`` [nats] (log-likelihood plus log prior density, without
            its normalising constant) and the rise ``1/2 g' C^-1 g`` [nats]
            that the quadratic model of ``curvature = C`` predicts from there
            (``g`` the gradient; ``C`` with its eigenvalues floored as
            :func:`_preconditioner` does); ``True`` stops the fit, which then comes
            back ``abandoned``. A caller that only needs to know whether the
            optimum clears a bar can stop once even a multiple of the
            predicted rise would not reach it
            (:func:`bcirl.estimators.search._try_merge`).

    Returns:
        The :class:`RewardFit` (``iterations`` counts both stages).

    Raises:
        ValueError: an empty group, or ``give_up`` without ``curvature``.
    """
    members = np.asarray(members, dtype=np.int64)
    if members.size == 0:
        raise ValueError("fit_reward needs at least one demonstration")
    if give_up is not None and curvature is None:
        raise ValueError("give_up needs a curvature (its model's predicted rise)")
    sub_b, sub_d = batch.subset(members), demos.subset(members)
    phi = demo_feature_counts(sub_b, sub_d).sum(axis=0)
    scale = float(sub_d.steps.sum())  # per step, as the M-step's gradient
    start = np.zeros(batch.n_features) if theta0 is None else np.asarray(theta0, float)
    mean = None if prior_mean is None else np.asarray(prior_mean, dtype=float)
    stage = _Lbfgs(sub_b, sub_d, phi, scale, prior_scale, callback, mean)
    if curvature is None and prior_scale is not None and gtol < ROUGH_GTOL:
        theta, nit, converged = stage.run(start, None, ROUGH_GTOL, max_iter)
        if not converged or nit >= max_iter:
            return stage.result(theta, nit, False)
        curvature = -causal_hessian(sub_b, sub_d, theta)
        curvature += np.eye(theta.size) / prior_scale**2
        theta, more, converged = stage.run(theta, curvature, gtol, max_iter - nit)
        return stage.result(theta, nit + more, converged)
    theta, nit, converged = stage.run(start, curvature, gtol, max_iter, give_up)
    fit = stage.result(theta, nit, converged)
    if stage.abandoned:
        fit = replace(fit, converged=False, abandoned=True)
    return fit


def _preconditioner(curvature: np.ndarray, prior_scale: float | None) -> np.ndarray:
    """``L^-T`` of a positive definite ``L L^T`` close to ``curvature``.

    The negative Hessian of the causal log-likelihood need not be positive
    semi-definite where the observed next states do not follow ``P`` (and a
    Fisher information scaled from another group is an estimate), so
    ``curvature`` may have directions of negative curvature. Its
    eigenvalues are floored at the prior precision ``1 / sigma^2`` (without a
    prior, at ``1e-9`` of the largest): ``L = V diag(sqrt(lambda))``. Only
    the coordinates of L-BFGS change; its optimum and stopping rule do not.
    """
    sym = 0.5 * (curvature + curvature.T)
    lam, vec = np.linalg.eigh(np.asarray(sym, dtype=float))
    if prior_scale is not None:
        floor = 1.0 / prior_scale**2
    else:
        floor = 1e-9 * max(float(lam.max()), 1.0)
    return vec / np.sqrt(np.maximum(lam, floor))[None, :]


class _Lbfgs:
    """One group's L-BFGS runs on the per-step log posterior (:func:`fit_reward`)."""

    def __init__(
        self,
        sub_b: MDPBatch,
        sub_d: Demonstrations,
        phi: np.ndarray,
        scale: float,
        prior_scale: float | None,
        callback: Callable[[np.ndarray, float, float], None] | None,
        prior_mean: np.ndarray | None = None,
    ):
        self.sub_b, self.sub_d, self.phi, self.scale = sub_b, sub_d, phi, scale
        self.prior_scale, self.callback = prior_scale, callback
        self.prior_mean = prior_mean
        #: ``(theta, per-member log-likelihood)`` of the last evaluation
        self.last: tuple[np.ndarray, np.ndarray] | None = None
        #: whether the last run stopped because ``give_up`` said so
        self.abandoned = False

    def run(
        self,
        start: np.ndarray,
        curvature: np.ndarray | None,
        gtol: float,
        max_iter: int,
        give_up: Callable[[float, float], bool] | None = None,
    ) -> tuple[np.ndarray, int, bool]:
        """``(theta, iterations, converged)`` from ``start`` (``give_up``:
        :func:`fit_reward`)."""
        # theta = start + back @ u; back = L^-T for curvature = L L^T, else I
        if curvature is None:
            back = np.eye(start.size)
        else:
            back = _preconditioner(curvature, self.prior_scale)
        last: dict[str, tuple[np.ndarray, np.ndarray, float, np.ndarray]] = {}
        scale, prior_scale, mean = self.scale, self.prior_scale, self.prior_mean

        def negative(u: np.ndarray) -> tuple[float, np.ndarray]:
            theta = start + back @ u
            ct = causal_terms(self.sub_b, self.sub_d, theta[None])
            value = float(ct.loglik.sum())
            grad = self.phi + ct.grad.sum(axis=0)
            if prior_scale is not None:
                dev = theta if mean is None else theta - mean
                value -= dev @ dev / (2.0 * prior_scale**2)
                grad = grad - dev / prior_scale**2
            last["at"] = (u.copy(), theta, value, grad)
            self.last = (theta, ct.loglik)
            return -value / scale, -(back.T @ grad) / scale

        done = {"converged": False, "iterations": 0}
        self.abandoned = False

        def report(u: np.ndarray) -> None:
            done["iterations"] += 1
            at, theta, value, grad = last["at"]
            if not np.array_equal(at, u):
                return
            largest = float(np.max(np.abs(grad))) / scale
            if self.callback is not None:
                self.callback(theta.copy(), value / scale, largest)
            if largest <= gtol:  # the stopping rule is on theta's gradient
                done["converged"] = True
                raise StopIteration
            if give_up is not None and done["iterations"] >= GIVE_UP_AFTER:
                # in u the model's Hessian is the identity: the rise is |g_u|^2 / 2
                g_u = back.T @ grad
                if give_up(value, 0.5 * float(g_u @ g_u)):
                    self.abandoned = True
                    raise StopIteration

        res = minimize(
            negative,
            np.zeros(start.size),
            jac=True,
            method="L-BFGS-B",
            callback=report,
            options={"maxiter": max_iter, "gtol": 0.0, "ftol": 1e-14},
        )
        theta = start + back @ res.x
        return theta, int(res.nit), done["converged"] or bool(res.success)

    def result(self, theta: np.ndarray, nit: int, converged: bool) -> RewardFit:
        """The fit at ``theta``: its log-likelihoods are the last evaluation's
        when L-BFGS ended where it last evaluated (the usual case)."""
        if self.last is not None and np.array_equal(self.last[0], theta):
            ll = self.last[1]
        else:
            ll = evaluate_pairs(
                self.sub_b, theta[None], demos=self.sub_d, want_features=False
            ).loglik
        return RewardFit(theta, float(ll.sum()), nit, converged, ll)


def converge_clusters(
    batch: MDPBatch,
    demos: Demonstrations,
    thetas: np.ndarray,
    labels: np.ndarray,
    prior_scale: float | None,
    max_rounds: int = 5,
) -> tuple[np.ndarray, np.ndarray]:
    """Fit every cluster's reward to convergence, reseating until stable.

    Each round fits each cluster's reward to its members by
    :func:`fit_reward` (warm-started from its current reward), then seats
    every demonstration in the cluster of its largest posterior
    (log-likelihood plus log cluster share); clusters left empty go. Stops
    when no seat changes (or after ``max_rounds``), so that the reported
    rewards are each at their optimum for the reported partition.

    Args:
        batch, demos: the data.
        thetas: ``[m, d]`` starting rewards.
        labels: ``[n]`` cluster of each demonstration (``0..m-1``).
        prior_scale: the M-step's prior (``None``: maximum likelihood).
        max_rounds: most fit-and-reseat rounds.

    Returns:
        ``(thetas [m', d], labels [n])``: converged rewards and seats.
    """
    labels = np.asarray(labels, dtype=np.int64)
    thetas = np.asarray(thetas, dtype=float)
    fitted: dict[tuple[int, ...], np.ndarray] = {}
    for _ in range(max_rounds):
        used = np.unique(labels)
        labels = np.searchsorted(used, labels)
        thetas = thetas[used]
        new = np.empty_like(thetas)
        for j in range(thetas.shape[0]):
            members = np.flatnonzero(labels == j)
            key = tuple(int(i) for i in members)
            if key not in fitted:
                fitted[key] = fit_reward(
                    batch, demos, members, prior_scale, thetas[j]
                ).theta
            new[j] = fitted[key]
        thetas = new
        ll = evaluate_pairs(batch, thetas, demos=demos, want_features=False).loglik
        share = np.bincount(labels, minlength=thetas.shape[0]) / labels.size
        score = ll.reshape(labels.size, -1) + np.log(share)[None, :]
        seats = np.argmax(score, axis=1)
        if np.array_equal(seats, labels):
            break
        labels = seats
    used = np.unique(labels)
    return thetas[used], np.searchsorted(used, labels)
