"""Features of the driving grid: contexts, proximity, headways, both feature sets."""

from __future__ import annotations

import numpy as np
import pytest

from bcirl.driving.features import (
    NO_VEHICLE_AHEAD,
    cell_contexts,
    driving_features,
    feature_names,
    headway_cells,
    proximity_levels,
)
from bcirl.driving.grid import DrivingGrid


def one_car(grid: DrivingGrid, lane: int, x: int, n_t: int = 1) -> np.ndarray:
    occ = np.zeros((1, n_t, grid.n_lanes, grid.n_cells), dtype=bool)
    occ[0, :, lane, x] = True
    return occ


def test_contexts_follow_their_definitions(small_grid):
    grid = small_grid()
    ctx = cell_contexts(one_car(grid, lane=2, x=6))[0, 0]
    # the car relative to the ego cell: dlane = 2 - lane, dx = 6 - x
    assert ctx[2, 6] == 1  # in the car's cell: vicinity
    assert ctx[2, 2] == 1 and ctx[1, 2] == 1  # 4 ahead, same / adjacent lane
    assert ctx[2, 1] == 0  # 5 ahead: far
    assert ctx[0, 4] == 0  # two lanes away: far
    assert ctx[3, 5] == 2 and ctx[3, 6] == 2 and ctx[3, 8] == 2  # beside / just past
    assert ctx[3, 9] == 0  # three cells past it in an adjacent lane: far
    assert ctx[2, 8] == 1 and ctx[2, 9] == 0  # just ahead in its lane / further


def test_headway_cells(small_grid):
    grid = small_grid(30)
    occ = one_car(grid, lane=1, x=20)
    occ[0, 0, 1, 25] = True
    hw = headway_cells(occ)[0, 0]
    assert hw[1, 19] == 1 and hw[1, 5] == 15 and hw[1, 20] == 5
    assert hw[1, 26] == NO_VEHICLE_AHEAD and hw[0, 5] == NO_VEHICLE_AHEAD


def test_proximity_levels(small_grid):
    grid = small_grid()
    lv = proximity_levels(one_car(grid, lane=2, x=6))[0, 0]
    assert lv[2, 6] == 0 and lv[3, 7] == 1 and lv[1, 5] == 1
    assert lv[2, 9] == 2 and lv[2, 10] == 3 and lv[4, 6] == 3


def test_paper_features_one_context_indicator_per_step(rng, small_grid):
    grid = small_grid(20)
    occ = rng.random((3, 7, grid.n_lanes, grid.n_cells)) < 0.1
    feats = driving_features(grid, occ, "paper")
    assert feats.indicator.shape == (3, 7, grid.n_states, 6, 1)
    assert feats.indicator.dtype == np.int8
    assert feats.n_features == 19 and len(feature_names("paper")) == 19
    ind = feats.indicator[..., 0]
    goal = (np.arange(grid.n_states) % grid.n_cells) == grid.goal_column
    assert np.all(ind[:, :, goal] == -1)
    rest = ind[:, :, ~goal]
    assert np.all(rest % 6 == np.arange(6))  # the action part
    assert np.all((rest >= 0) & (rest < 18))
    ctx = cell_contexts(occ).reshape(3, 7, -1)[:, :, ~goal]
    assert np.array_equal(rest // 6, np.repeat(ctx[..., None], 6, axis=3))
    dense = feats.dense[0, 0, :, 0, 0]
    assert feats.dense.shape == (1, 1, grid.n_states, 6, 1)
    x = np.arange(grid.n_states) % grid.n_cells
    assert np.allclose(dense, (grid.goal_column - x) / grid.goal_column)


def test_rich_features_cut_in_and_proximity(small_grid):
    grid = small_grid()
    occ = one_car(grid, lane=2, x=6)
    feats = driving_features(grid, occ, "rich")
    names = feats.names
    assert len(names) == 29 and feats.indicator.shape[-1] == 4
    ind = feats.indicator[0, 0]
    # ego in lane 3, two cells past the car: moving right lands in front of it
    s = int(grid.state(3, 7))
    assert names[ind[s, 3, 1]] == "lat:cut_in"
    assert names[ind[s, 3, 0]] == "overtaking:right"
    # ego right behind the car, forward aims at the occupied cell
    s = int(grid.state(2, 5))
    assert names[ind[s, 0, 2]] == "next:occupied"
    assert ind[s, 0, 1] == -1  # not a lateral move
    assert ind[s, 2, 1] == -1  # left to (3, 6): as close as before
    assert names[ind[s, 2, 2]] == "next:touching"
    s = int(grid.state(4, 3))  # two lanes away (clear) -> right to (3, 4): near
    assert names[ind[s, 3, 1]] == "lat:closer"
    assert names[ind[s, 3, 2]] == "next:near"
    s = int(grid.state(3, 6))  # beside the car -> left to (4, 7): clear
    assert names[ind[s, 2, 1]] == "lat:farther"
    assert ind[s, 2, 2] == -1
    # headway aimed at: forward from (2, 2) aims at (2, 3), three cells behind
    s = int(grid.state(2, 2))
    assert names[ind[s, 0, 3]] == "gap:3-5"
    assert names[ind[s, 1, 3]] == "gap:3-5"  # brake: stays at (2, 2), gap 4
    assert ind[s, 2, 3] == -1  # left: nobody ahead in lane 3
    assert names[ind[int(grid.state(2, 4)), 0, 3]] == "gap:1-2"
    # far from everything: no lateral, proximity or headway feature
    s = int(grid.state(0, 0))
    assert ind[s, 0, 1] == -1 and ind[s, 0, 2] == -1 and ind[s, 0, 3] == -1
    # moving off the road is not a lateral move
    s = int(grid.state(4, 6))
    assert ind[s, 2, 1] == -1


def test_features_reject_bad_input(small_grid):
    grid = small_grid()
    with pytest.raises(ValueError, match="feature set"):
        driving_features(grid, one_car(grid, 0, 0), "fancy")
    with pytest.raises(ValueError, match="occupancy"):
        driving_features(grid, np.zeros((1, 2, 3, grid.n_cells), dtype=bool))
