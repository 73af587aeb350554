"""Gridding trajectories into driving MDPs: mapping, rule, bad input, round trip."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from bcirl.driving.dataset import make_manifest, read_dataset, write_dataset
from bcirl.driving.grid import DrivingGrid, cell_to_lane_x
from bcirl.driving.gridding import grid_dataset, grid_path
from bcirl.driving.road import (
    ACTION_DLANE,
    ACTION_DX,
    N_LANES,
    VEHICLE_LENGTH_M,
    VEHICLE_WIDTH_M,
)
from bcirl.mdp import check_demonstrations
from demo_gen.scripted import (
    ScriptedConfig,
    episodes_to_tables,
    generate_demonstrations,
)


def table(rows: list[dict]) -> pd.DataFrame:
    base = {
        "speed": 0.0,
        "heading": 0.0,
        "length": VEHICLE_LENGTH_M,
        "width": VEHICLE_WIDTH_M,
        "y": 0.0,
    }
    return pd.DataFrame([{**base, **r} for r in rows])


def episodes(ids: list[str], status: str = "ok") -> pd.DataFrame:
    return pd.DataFrame(
        {
            "episode_id": ids,
            "style": ["aggressive"] * len(ids),
            "controller": "rule",
            "simulator": "sumo",
            "seed": 0,
            "status": status,
            "failure_reason": None,
            "n_steps": 10,
            "n_collisions": 0,
        }
    )


def ego_rows(eid: str, t: np.ndarray, x: np.ndarray, lane: np.ndarray) -> list[dict]:
    return [
        {
            "episode_id": eid,
            "t": float(ti),
            "vehicle_id": "ego",
            "is_ego": True,
            "x": float(xi),
            "lane": int(li),
        }
        for ti, xi, li in zip(t, x, lane, strict=True)
    ]


def dataset(rows: list[dict], ids: list[str], status: str = "ok") -> SimpleNamespace:
    return SimpleNamespace(trajectories=table(rows), episodes=episodes(ids, status))


def test_exact_mapping_at_l_over_vmax():
    """An ego at constant speed, sampled every 0.1 s, with one lane change."""
    t = np.arange(0, 4.0001, 0.1)
    x = 100.0 + 25.0 * t  # 25 m/s, l = 5 m -> dt = 0.2 s, one cell per step
    lane = np.where(t < 1.95, 1, 2)
    rows = ego_rows("e0", t, x, lane)
    # a slow car in lane 2 that only appears at t = 1 s
    for ti in t[t >= 1.0]:
        rows.append(
            {
                "episode_id": "e0",
                "t": float(ti),
                "vehicle_id": "car",
                "is_ego": False,
                "x": 150.0 + 10.0 * (ti - 1.0),
                "lane": 2,
            }
        )
    g = grid_dataset(dataset(rows, ["e0"]))
    assert g.grid.dt_s == pytest.approx(0.2)
    assert g.grid.cell_length_m == VEHICLE_LENGTH_M  # the ego's length
    assert g.grid.x0_m == pytest.approx(97.5)
    assert g.exact_step_share == 1.0 and g.n_inexact_steps == 0
    lanes, cols = cell_to_lane_x(g.grid, g.demos.states[0, : g.demos.lengths[0] + 1])
    assert np.array_equal(np.diff(cols), np.ones(len(cols) - 1))  # one cell per step
    assert cols[0] == 0 and cols[-1] == g.grid.goal_column
    actions = g.demos.actions[0, : g.demos.lengths[0]]
    change = np.flatnonzero(np.diff(lanes))
    assert change.size == 1 and actions[change[0]] == 2  # "left" (+1 cell, +1 lane)
    assert set(actions.tolist()) == {0, 2}
    check_demonstrations(g.batch, g.demos)
    occ = g.occupancy[0]
    k = np.arange(occ.shape[0])
    tau = 0.2 * k
    seen = occ[:, 2].any(axis=1)
    assert not seen[tau < 0.99].any() and seen[tau > 1.01].all()  # only while recorded
    k5 = 10  # t = 2 s: the car is at 160 m -> column floor((160 - 97.5) / 5) = 12
    assert occ[k5, 2, 12] and occ[k5].sum() == 1
    assert g.styles == ("aggressive",) and g.episode_ids == ("e0",)


def test_inexact_steps_follow_the_rule_and_are_counted():
    grid = DrivingGrid(n_cells=20, dt_s=1.0)
    # real columns 0, 1, 3, 4, 5 (a skip of two cells) and a jump of two lanes
    lane = np.array([0, 0, 0, 2, 2, 2])
    col = np.array([0, 1, 3, 4, 5, 6])
    p_lane, p_col, actions, exact = grid_path(lane, col, grid.goal_column)
    assert p_col.tolist() == [0, 1, 2, 3, 4, 5]  # one cell behind after the skip
    assert p_lane.tolist() == [0, 0, 0, 1, 2, 2]  # one lane per step
    assert exact.tolist() == [True, False, False, False, False]
    assert np.all(ACTION_DX[actions] == np.diff(p_col))
    assert np.all(ACTION_DLANE[actions] == np.diff(p_lane))
    # the same through the table interface: counted
    t = np.arange(6, dtype=float)
    rows = ego_rows("e0", t, grid.centre_x(col), lane)
    g = grid_dataset(dataset(rows, ["e0"]), grid=grid)
    assert g.n_inexact_steps == 4 and g.exact_step_share == pytest.approx(1 / 5)
    check_demonstrations(g.batch, g.demos)
    # a path that catches up: two-cell skip, then standing still
    _, p_col, _, exact = grid_path(np.zeros(5, int), np.array([0, 2, 2, 2, 2]), 19)
    assert p_col.tolist() == [0, 1, 2, 2, 2] and exact.tolist() == [
        False,
        False,
        True,
        True,
    ]
    # backwards motion maps to brake
    _, p_col, actions, _ = grid_path(np.zeros(3, int), np.array([3, 2, 2]), 19)
    assert p_col.tolist() == [3, 3, 3] and actions.tolist() == [1, 1]


def test_path_stops_at_the_goal_column():
    p_lane, p_col, actions, _ = grid_path(np.zeros(6, int), np.arange(6), 3)
    assert p_col.tolist() == [0, 1, 2, 3] and len(actions) == 3


def straight(eid: str, n: int = 10) -> list[dict]:
    t = 0.1 * np.arange(n)
    return ego_rows(eid, t, 20.0 * t, np.ones(n, int))


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: dataset(straight("e0"), ["e0"], status="failed"), "no demonstrations"),
        (lambda: dataset([], ["e0"]), "no demonstrations"),
        (lambda: dataset(straight("e0", 1), ["e0"]), "shorter than 2 steps"),
        (
            lambda: dataset(straight("e0")[:1] + straight("e1"), ["e0", "e1"]),
            "shorter than 2 steps",
        ),
        (
            lambda: dataset(
                [
                    {**r, "x": np.nan} if i == 3 else r
                    for i, r in enumerate(straight("e0"))
                ],
                ["e0"],
            ),
            "NaN positions",
        ),
        (
            lambda: dataset(
                [
                    {**r, "lane": N_LANES} if i == 3 else r
                    for i, r in enumerate(straight("e0"))
                ],
                ["e0"],
            ),
            "outside the road",
        ),
        (
            lambda: dataset(
                [
                    {**r, "lane": -1} if i == 3 else r
                    for i, r in enumerate(straight("e0"))
                ],
                ["e0"],
            ),
            "outside the road",
        ),
    ],
)
def test_bad_input_is_a_one_line_value_error(make, message):
    with pytest.raises(ValueError, match=message) as err:
        grid_dataset(make())
    assert "\n" not in str(err.value)


def test_bad_input_other():
    data = dataset(straight("e0"), ["e0"])
    with pytest.raises(ValueError, match="feature set"):
        grid_dataset(data, "fancy")
    data.trajectories = data.trajectories.drop(columns=["lane"])
    with pytest.raises(ValueError, match="lane"):
        grid_dataset(data)
    # a NaN in another vehicle's row is bad input too
    rows = straight("e0") + [
        {
            "episode_id": "e0",
            "t": 0.0,
            "vehicle_id": "c",
            "is_ego": False,
            "x": np.nan,
            "lane": 0,
        }
    ]
    with pytest.raises(ValueError, match="NaN positions"):
        grid_dataset(dataset(rows, ["e0"]))


def test_failed_episodes_are_left_out():
    rows = straight("a") + straight("b")
    eps = pd.concat([episodes(["a"]), episodes(["b"], status="failed")])
    g = grid_dataset(SimpleNamespace(trajectories=table(rows), episodes=eps))
    assert g.episode_ids == ("a",) and g.n_demos == 1


@pytest.mark.parametrize("feature_set", ["paper", "rich"])
def test_round_trip_grid_to_continuous_and_back(tmp_path, feature_set):
    """Scripted grid demos -> dataset folder (cell centres) -> the same cells."""
    config = ScriptedConfig(n_cells=25, n_vehicles=6)
    demos = generate_demonstrations(
        config, {"aggressive": 3, "evasive": 3, "passive": 2}, np.random.default_rng(5)
    )
    traj, eps = episodes_to_tables(config, demos, seed=5)
    written = write_dataset(tmp_path / "ds", traj, eps, make_manifest({"k": 1}, {}))
    data = read_dataset(written.path)
    for grid in (None, config.grid):  # inferred geometry and the scripted one
        g = grid_dataset(data, feature_set, grid=grid)
        assert g.exact_step_share == 1.0
        assert g.grid.n_cells == config.n_cells and g.grid.dt_s == config.dt_s
        assert g.styles == tuple(d.style for d in demos)
        for i, d in enumerate(demos):
            n = int(g.demos.lengths[i])
            assert np.array_equal(g.demos.states[i, : n + 1], d.states)
            # the action is the one whose displacement was realised (a failed
            # move or an attempt off the road reads as "brake")
            lane, col = cell_to_lane_x(g.grid, d.states)
            moved = (np.diff(lane) != 0) | (np.diff(col) != 0)
            got = g.demos.actions[i, :n]
            assert np.array_equal(got[moved], d.actions[moved])
            assert np.all(got[~moved] == 1)
        check_demonstrations(g.batch, g.demos)
        # traffic: the cells of the other vehicles at each step
        d = demos[0]
        cols = g.grid.column_of(d.other_x_m[: g.demos.lengths[0]])
        for k in range(int(g.demos.lengths[0])):
            inside = cols[k] < g.grid.n_cells
            expect = np.zeros((g.grid.n_lanes, g.grid.n_cells), dtype=bool)
            expect[d.other_lane[inside], cols[k][inside]] = True
            assert np.array_equal(g.occupancy[0, k], expect)
