"""Shared pytest fixtures."""

from __future__ import annotations

import subprocess
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import sumo  # the eclipse-sumo wheel: netconvert for build_net

from bcirl.driving.grid import DrivingGrid
from bcirl.driving.road import (
    LANE_WIDTH_M,
    N_LANES,
    VEHICLE_LENGTH_M,
    VEHICLE_WIDTH_M,
    lane_centre_y,
)


@pytest.fixture
def rng() -> np.random.Generator:
    """A freshly seeded generator, the same in every test."""
    return np.random.default_rng(20261213)


# ---------------------------------------------------------------------------
# The road domain's data (tests of bcirl.driving, demo_gen's importers and FCD)


def _ok_episode(episode_id: str, e: int, seed: int, n_steps: int) -> dict:
    """The episode row of the ``e``-th test episode (aggressive, evasive, ...)."""
    return {
        "episode_id": episode_id,
        "style": ["aggressive", "evasive"][e % 2],
        "controller": "rule",
        "simulator": "sumo",
        "seed": seed,
        "status": "ok",
        "failure_reason": None,
        "n_steps": n_steps,
        "n_collisions": 0,
    }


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
        episodes.append(_ok_episode(episode_id, e, seed=100 + e, n_steps=n_steps))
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


def _road_dataset(
    rng: np.random.Generator, n_episodes: int = 2, n_steps: int = 5, n_traffic: int = 3
) -> tuple[pd.DataFrame, pd.DataFrame]:
    rows, episodes = [], []
    for e in range(n_episodes):
        episode_id = f"run{e}"
        lanes = rng.integers(0, N_LANES, size=n_traffic + 1)
        x0 = rng.uniform(10.0, 400.0, size=n_traffic + 1)
        for k in range(n_steps):
            t = round(0.1 * k, 10)
            for v in range(n_traffic + 1):
                is_ego = v == 0
                rows.append(
                    {
                        "episode_id": episode_id,
                        "t": t,
                        "vehicle_id": "ego" if is_ego else f"veh{v:03d}",
                        "is_ego": is_ego,
                        "x": x0[v] + 20.0 * t + rng.uniform(0, 1),
                        "y": lane_centre_y(lanes[v]) + rng.uniform(-0.5, 0.5),
                        "lane": int(lanes[v]),
                        "speed": rng.uniform(15.0, 30.0),
                        "heading": rng.uniform(-0.3, 0.3),
                        "length": VEHICLE_LENGTH_M if (is_ego or v % 2) else 12.0,
                        "width": VEHICLE_WIDTH_M,
                    }
                )
        episodes.append(_ok_episode(episode_id, e, seed=e, n_steps=n_steps))
    return pd.DataFrame(rows), pd.DataFrame(episodes)


@pytest.fixture
def road_dataset() -> Callable[..., tuple[pd.DataFrame, pd.DataFrame]]:
    """``make(rng, n_episodes=2, n_steps=5, n_traffic=3) -> (trajectories,
    episodes)``: tables in the bundled highway's frame (``y`` from the right
    road edge), episodes ``run0, run1, ...`` with an ``ego`` each, every other
    vehicle of the traffic a 12 m truck."""
    return _road_dataset


@pytest.fixture
def road_manifest() -> dict:
    """The manifest of :func:`road_dataset` data: the bundled highway's frame."""
    return {"scenario": {"lane_width_m": LANE_WIDTH_M}, "generator": {"test": 1}}


def _build_net(
    folder: Path,
    n_lanes: int = N_LANES,
    length_m: float = 600.0,
    lane_width_m: float = LANE_WIDTH_M,
) -> Path:
    (folder / "road.nod.xml").write_text(
        '<nodes>\n  <node id="start" x="0" y="0"/>\n'
        f'  <node id="end" x="{length_m}" y="0"/>\n</nodes>\n'
    )
    (folder / "road.edg.xml").write_text(
        f'<edges>\n  <edge id="road" from="start" to="end" numLanes="{n_lanes}" '
        f'speed="40" width="{lane_width_m}"/>\n</edges>\n'
    )
    net = folder / "road.net.xml"
    subprocess.run(
        [
            str(Path(sumo.SUMO_HOME) / "bin" / "netconvert"),
            "--node-files",
            str(folder / "road.nod.xml"),
            "--edge-files",
            str(folder / "road.edg.xml"),
            "--output-file",
            str(net),
            "--no-turnarounds",
            "true",
        ],
        check=True,
        capture_output=True,
        timeout=60,
    )
    return net


@pytest.fixture
def build_net() -> Callable[..., Path]:
    """``build(folder, n_lanes=N_LANES, length_m=600.0, lane_width_m=LANE_WIDTH_M)
    -> net path``: a straight west -> east edge ``road`` from (0, 0), built by
    SUMO's netconvert in ``folder``."""
    return _build_net


@pytest.fixture
def small_grid() -> Callable[..., DrivingGrid]:
    """``make(n_cells=12) -> DrivingGrid`` of the default road, 0.2 s steps."""

    def make(n_cells: int = 12) -> DrivingGrid:
        return DrivingGrid(
            n_cells=n_cells,
            cell_length_m=VEHICLE_LENGTH_M,
            lane_width_m=LANE_WIDTH_M,
            dt_s=0.2,
        )

    return make
