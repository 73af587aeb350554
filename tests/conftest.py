"""Shared pytest fixtures."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest

from bcirl.mdp import Demonstrations, Features, MDPBatch, Transitions
from bcirl.softvi import policy


@pytest.fixture
def rng() -> np.random.Generator:
    """A freshly seeded generator, the same in every test."""
    return np.random.default_rng(20261213)


# --------------------------------------------------------------------------
# A toy gridded dataset: two planted styles on a small road (analysis tests).

TOY_LANES = 3
TOY_COLS = 8
TOY_HORIZON = 8
#: planted rewards on the action indicators: "left" steers left, "right" right
TOY_STYLE_THETA = {
    "left": np.array([2.0, 0.0, -2.0]),
    "right": np.array([-2.0, 0.0, 2.0]),
}


@dataclass(frozen=True)
class ToyGridded:
    """Stand-in for bcirl.driving.gridding.GriddedDataset (the duck-typed fields).

    Attributes:
        batch: one MDP per demonstration.
        demos: the demonstrations (``N = 2 * n_per_style``).
        episode_ids: ``N`` ids ``ep000``, ``ep001``, ...
        styles: ``N`` planted styles (``left`` then ``right``), or ``None``s.
        feature_names: the three action indicators.
        feature_set: ``toy``.
    """

    batch: MDPBatch
    demos: Demonstrations
    episode_ids: tuple[str, ...]
    styles: tuple[str | None, ...]
    feature_names: tuple[str, ...]
    feature_set: str = "toy"


def _toy_batch(n_mdps: int) -> MDPBatch:
    """A 3-lane road of 8 columns: actions left/forward/right move one column on.

    Each action succeeds w.p. 0.95, else the car stays put (at the road's edge
    a turn towards it goes straight on). Features: one indicator per action
    (shared by every MDP).
    """
    n_states = TOY_LANES * TOY_COLS
    p = np.zeros((n_states, 3, n_states))
    for lane in range(TOY_LANES):
        for col in range(TOY_COLS):
            s = col * TOY_LANES + lane
            for a, d_lane in enumerate((1, 0, -1)):
                new_lane = min(max(lane + d_lane, 0), TOY_LANES - 1)
                new_col = min(col + 1, TOY_COLS - 1)
                p[s, a, new_col * TOY_LANES + new_lane] += 0.95
                p[s, a, s] += 0.05
    ind = np.zeros((1, 1, n_states, 3, 1), dtype=np.int32)
    ind[0, 0, :, :, 0] = np.arange(3)[None, :]
    feats = Features(
        ind,
        np.zeros((1, 1, n_states, 3, 0)),
        3,
        ("steer_left", "forward", "steer_right"),
    )
    start = np.full(n_mdps, 1, dtype=np.int64)  # column 0, middle lane
    return MDPBatch(
        Transitions.from_dense(p), feats, start, np.full(n_mdps, TOY_HORIZON)
    )


def _toy_gridded(
    rng: np.random.Generator, n_per_style: int = 8, known: bool = True
) -> ToyGridded:
    """Demonstrations sampled from the planted soft-optimal policies."""
    styles = [s for s in TOY_STYLE_THETA for _ in range(n_per_style)]
    batch = _toy_batch(len(styles))
    succ, prob = batch.transitions.successors, batch.transitions.prob
    state_seqs, action_seqs = [], []
    for b, style in enumerate(styles):
        pi = policy(batch, b, TOY_STYLE_THETA[style])
        s = int(batch.start_state[b])
        states, actions = [s], []
        for t in range(TOY_HORIZON):
            a = int(rng.choice(3, p=pi[t, s]))
            s = int(rng.choice(succ[s, a], p=prob[s, a]))
            states.append(s)
            actions.append(a)
        state_seqs.append(np.array(states))
        action_seqs.append(np.array(actions))
    demos = Demonstrations.from_lists(state_seqs, action_seqs)
    return ToyGridded(
        batch,
        demos,
        tuple(f"ep{b:03d}" for b in range(len(styles))),
        tuple(styles) if known else tuple(None for _ in styles),
        batch.features.names,
    )


@pytest.fixture(scope="session")
def make_toy_gridded() -> Callable[..., ToyGridded]:
    """Factory ``(rng, n_per_style=8, known=True) -> ToyGridded``: 2 planted styles.

    Styles ``left`` (reward ``[2, 0, -2]`` on steer left/forward/right) and
    ``right`` (``[-2, 0, 2]``), ``n_per_style`` demonstrations each, sampled
    from their soft-optimal policies; ``known=False`` hides the styles.
    """
    return _toy_gridded


@pytest.fixture
def toy(rng: np.random.Generator, make_toy_gridded) -> ToyGridded:
    """The toy dataset of the shared ``rng``: 8 demonstrations per style."""
    return make_toy_gridded(rng)
