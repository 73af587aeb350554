"""Plain reference implementations: dense numpy, one MDP and one reward at a time.

They are the yardstick of ``bcirl bench`` and the cross-check of the compiled
kernels in the tests. Axes: ``P[s, a, s']``, ``r[t, s, a]``, ``pi[t, s, a]``,
``phi[t, s, a, k]`` (a ``t`` axis of size 1 means time-invariant).
"""

from __future__ import annotations

import numpy as np
from scipy.special import logsumexp


def soft_value_iteration(
    p_sas: np.ndarray, reward: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Finite-horizon (causal) soft value iteration with dense arrays.

    ``Q_t = r_t + P V_{t+1}``, ``V_t = logsumexp_a Q_t``.

    Args:
        p_sas: ``[S, A, S]`` transition probabilities.
        reward: ``[H, S, A]`` time-indexed reward.

    Returns:
        ``(value[H + 1, S], log_pi[H, S, A])``.
    """
    horizon, n_states, n_actions = reward.shape
    value = np.zeros((horizon + 1, n_states))
    log_pi = np.empty((horizon, n_states, n_actions))
    for t in range(horizon - 1, -1, -1):
        q = reward[t] + p_sas @ value[t + 1]
        value[t] = logsumexp(q, axis=1)
        log_pi[t] = q - value[t][:, None]
    return value, log_pi


def occupancy(p_sas: np.ndarray, log_pi: np.ndarray, start: int) -> np.ndarray:
    """State-action visitation ``D[t, s, a]`` from ``start`` (dense forward pass)."""
    horizon, n_states, _ = log_pi.shape
    pi = np.exp(log_pi)
    d_s = np.zeros(n_states)
    d_s[start] = 1.0
    out = np.empty_like(pi)
    for t in range(horizon):
        out[t] = d_s[:, None] * pi[t]
        d_s = np.einsum("sa,sap->p", out[t], p_sas)
    return out


def feature_expectation(
    d_tsa: np.ndarray, phi: np.ndarray, discount: float
) -> np.ndarray:
    """``sum_t gamma^t sum_{s,a} D[t, s, a] phi[t, s, a, :]``."""
    horizon = d_tsa.shape[0]
    phi = np.broadcast_to(phi, (horizon,) + phi.shape[1:])
    scale = discount ** np.arange(horizon)
    return np.einsum("t,tsa,tsak->k", scale, d_tsa, phi)


def trajectory_loglik(
    p_sas: np.ndarray, log_pi: np.ndarray, states: np.ndarray, actions: np.ndarray
) -> float:
    """``sum_t log pi_t(a_t|s_t) + log P(s_{t+1}|s_t, a_t)``."""
    total = 0.0
    for t, a in enumerate(actions):
        s, s_next = states[t], states[t + 1]
        total += log_pi[t, s, a] + np.log(p_sas[s, a, s_next])
    return float(total)
