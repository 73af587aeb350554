"""Shared pytest fixtures."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pandas as pd
import pytest

from bcirl.driving.road import N_LANES, VEHICLE_LENGTH_M, VEHICLE_WIDTH_M


@pytest.fixture
def rng() -> np.random.Generator:
    """A freshly seeded generator, the same in every test."""
    return np.random.default_rng(20261213)


# ---------------------------------------------------------------------------
# The road domain's data (tests of bcirl.driving, demo_gen's importers and FCD)


def _dataset_tables(
    rng: np.random.Generator, n_episodes: int = 3, n_steps: int = 4, n_traffic: int = 2
) -> tuple[pd.DataFrame, pd.DataFrame]:
    rows = []
    episodes = []
    for e in range(n_episodes):
        episode_id = f"ep{e:03d}"
        for k in range(n_steps):
            t = 0.1 * k
            for v in range(n_traffic + 1):
                rows.append(
                    {
                        "episode_id": episode_id,
                        "t": t,
                        "vehicle_id": "ego" if v == 0 else f"car{v}",
                        "is_ego": v == 0,
                        "x": float(rng.uniform(0, 500)),
                        "y": float(rng.uniform(-16, 0)),
                        "lane": int(rng.integers(0, N_LANES)),
                        "speed": float(rng.uniform(10, 30)),
                        "heading": float(rng.normal(0, 0.05)),
                        "length": VEHICLE_LENGTH_M,
                        "width": VEHICLE_WIDTH_M,
                    }
                )
        episodes.append(
            {
                "episode_id": episode_id,
                "style": ["aggressive", "evasive"][e % 2],
                "controller": "rule",
                "simulator": "sumo",
                "seed": 100 + e,
                "status": "ok",
                "failure_reason": None,
                "n_steps": n_steps,
                "n_collisions": 0,
            }
        )
    return pd.DataFrame(rows), pd.DataFrame(episodes)


@pytest.fixture
def dataset_tables() -> Callable[..., tuple[pd.DataFrame, pd.DataFrame]]:
    """``make(rng, n_episodes=3, n_steps=4, n_traffic=2) -> (trajectories,
    episodes)``: small valid dataset tables, one ego and ``n_traffic`` cars per
    step, episodes ``ep000, ep001, ...``."""
    return _dataset_tables


@pytest.fixture
def dataset_manifest() -> dict:
    """A small manifest for :func:`bcirl.driving.dataset.write_dataset`."""
    return {
        "scenario": {"n_lanes": N_LANES, "length_m": 500.0},
        "generator": {"seed": 1},
    }
