"""The paper's "Simple Gridworld Task" (Sec. 5.1): problems and demonstrations.

An ``size x size`` grid (8 x 8 in the paper); state ``s = row * size + col``.
Actions N, S, E, W (0..3). An action fails with probability ``fail_prob``
(0.2) and then moves in a uniformly random direction (possibly the intended
one); moves into a wall stay put. Features are the indicators of the
``macro x macro`` macro-cells (16 for 8 x 8 with 2 x 2), independent of the
action. A true reward sets each macro-cell to 0 with probability 0.8 and to
``U(-1, 1)`` otherwise.

Demonstrations are sampled from the true rewards' finite-horizon MaxEnt
policies (:func:`bcirl.softvi.policy`) from uniformly random start states.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bcirl.mdp import Demonstrations, Features, MDPBatch, Transitions
from bcirl.softvi import evaluate_pairs, policy, sample_trajectory

#: (d_row, d_col) of N, S, E, W
MOVES = np.array([[-1, 0], [1, 0], [0, 1], [0, -1]])


@dataclass(frozen=True)
class GridworldProblem:
    """One seeded gridworld problem with its demonstrations.

    Attributes:
        batch: one MDP per demonstration (shared features, own start state).
        demos: the demonstrations.
        true_rewards: ``[n_rewards, n_features]`` the planted reward weights.
        true_labels: ``[n_demos]`` index of the reward that made each demo.
        size: grid side length [cells].
        macro: macro-cell side length [cells].
    """

    batch: MDPBatch
    demos: Demonstrations
    true_rewards: np.ndarray
    true_labels: np.ndarray
    size: int
    macro: int


def gridworld_transitions(size: int = 8, fail_prob: float = 0.2) -> Transitions:
    """N/S/E/W moves that fail into a random direction with ``fail_prob``."""
    if size < 2:
        raise ValueError("the grid needs at least 2 x 2 cells")
    if not 0.0 <= fail_prob <= 1.0:
        raise ValueError("fail_prob must be in [0, 1]")
    n_states = size * size
    rows, cols = np.divmod(np.arange(n_states), size)
    dest = np.empty((n_states, 4), dtype=np.int64)
    for d, (dr, dc) in enumerate(MOVES):
        r2 = np.clip(rows + dr, 0, size - 1)
        c2 = np.clip(cols + dc, 0, size - 1)
        dest[:, d] = r2 * size + c2
    p_sas = np.zeros((n_states, 4, n_states))
    s_idx = np.arange(n_states)
    for a in range(4):
        np.add.at(p_sas, (s_idx, a, dest[:, a]), 1.0 - fail_prob)
        for d in range(4):
            np.add.at(p_sas, (s_idx, a, dest[:, d]), fail_prob / 4)
    return Transitions.from_dense(p_sas)


def macro_cell_features(size: int = 8, macro: int = 2) -> Features:
    """Indicator of each state's macro-cell, for every action."""
    if size % macro:
        raise ValueError("macro must divide size")
    n_states = size * size
    rows, cols = np.divmod(np.arange(n_states), size)
    per_row = size // macro
    cell = (rows // macro) * per_row + cols // macro
    ind = np.repeat(cell[:, None], 4, axis=1).astype(np.int16)
    names = tuple(f"macro_{r}_{c}" for r in range(per_row) for c in range(per_row))
    return Features(
        ind[None, None, :, :, None], np.zeros((1, 1, n_states, 4, 0)), per_row**2, names
    )


def sample_rewards(
    rng: np.random.Generator, n_rewards: int, n_features: int, zero_prob: float = 0.8
) -> np.ndarray:
    """Planted rewards: each weight 0 w.p. ``zero_prob``, else ``U(-1, 1)``.

    A draw that is all zero, or equal to an earlier one, is redrawn, so that
    the planted clusters are distinct.
    """
    out = np.zeros((n_rewards, n_features))
    for j in range(n_rewards):
        while True:
            theta = np.where(
                rng.random(n_features) < zero_prob, 0.0, rng.uniform(-1, 1, n_features)
            )
            if np.any(theta != 0) and not any(
                np.array_equal(theta, o) for o in out[:j]
            ):
                out[j] = theta
                break
    return out


def make_problem(
    rng: np.random.Generator,
    n_rewards: int = 3,
    n_per_reward: int = 1,
    horizon: int = 40,
    size: int = 8,
    macro: int = 2,
    fail_prob: float = 0.2,
    rewards: np.ndarray | None = None,
) -> GridworldProblem:
    """Draw planted rewards and sample ``n_per_reward`` demonstrations of each.

    ``rewards`` (``[n_rewards, n_macro_cells]``) plants given rewards instead
    of drawing them with :func:`sample_rewards`.
    """
    if n_rewards < 1 or n_per_reward < 1 or horizon < 1:
        raise ValueError("n_rewards, n_per_reward and horizon must be >= 1")
    transitions = gridworld_transitions(size, fail_prob)
    features = macro_cell_features(size, macro)
    if rewards is None:
        rewards = sample_rewards(rng, n_rewards, features.n_features)
    else:
        rewards = np.array(rewards, dtype=float)
        if rewards.shape != (n_rewards, features.n_features):
            raise ValueError(
                f"rewards must be [{n_rewards}, {features.n_features}], "
                f"got {list(rewards.shape)}"
            )
    labels = np.repeat(np.arange(n_rewards), n_per_reward)
    starts = rng.integers(0, size * size, size=labels.size)
    full = MDPBatch(transitions, features, starts, np.full(labels.size, horizon))
    states, actions = [], []
    for i, (label, start) in enumerate(zip(labels, starts, strict=True)):
        pi = policy(full, i, rewards[label])
        s_seq, a_seq = sample_trajectory(rng, transitions, pi, int(start))
        states.append(s_seq)
        actions.append(a_seq)
    demos = Demonstrations.from_lists(states, actions)
    return GridworldProblem(full, demos, rewards, labels, size, macro)


def expert_feature_error(
    problem: GridworldProblem, thetas: np.ndarray, assignments: np.ndarray
) -> float:
    """Paper Fig. 1 metric: mean over demos of ``||E_learned[phi] - E_expert[phi]||^2``.

    Both expectations are exact, from each demonstration's start state: the
    expert's under its true reward, the learned one under the reward of the
    cluster the demonstration is assigned to.
    """
    n = problem.demos.n_demos
    idx = np.arange(n)
    expert = evaluate_pairs(
        problem.batch, problem.true_rewards, idx, problem.true_labels
    ).feature_expectation
    learned = evaluate_pairs(
        problem.batch, thetas, idx, np.asarray(assignments)
    ).feature_expectation
    return float(np.mean(np.sum((learned - expert) ** 2, axis=1)))
