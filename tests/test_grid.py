"""The driving grid MDP: geometry, transitions, states, rollouts."""

from __future__ import annotations

import numpy as np
import pytest

from bcirl.driving.features import driving_batch
from bcirl.driving.grid import (
    SUCCESS_PROB,
    DrivingGrid,
    cell_to_lane_x,
    driving_transitions,
    rollout,
)


def test_grid_geometry_and_its_dict_round_trip():
    grid = DrivingGrid(n_cells=10, cell_length_m=4.0, dt_s=0.5, x0_m=-2.0, n_lanes=3)
    assert grid.n_states == 30 and grid.goal_column == 9
    assert grid.column_of(np.array([-2.0, 1.99, 2.0, -2.5])).tolist() == [0, 0, 1, -1]
    np.testing.assert_allclose(grid.centre_x(np.array([0, 9])), [0.0, 36.0])
    assert int(grid.state(2, 9)) == 29
    assert DrivingGrid.from_dict(grid.to_dict()) == grid
    with pytest.raises(ValueError, match="at least 2 columns"):
        DrivingGrid(n_cells=1)
    with pytest.raises(ValueError, match="dt_s must be a positive number"):
        DrivingGrid(n_cells=5, dt_s=0.0)


def test_transitions_success_stay_offroad_goal(small_grid):
    grid = small_grid()
    p = driving_transitions(grid).to_dense()
    assert np.allclose(p.sum(axis=2), 1.0)
    s = int(grid.state(2, 3))
    assert p[s, 0, grid.state(2, 4)] == pytest.approx(SUCCESS_PROB)
    assert p[s, 0, s] == pytest.approx(1 - SUCCESS_PROB)
    assert p[s, 2, grid.state(3, 4)] == pytest.approx(SUCCESS_PROB)  # left
    assert p[s, 5, grid.state(1, 3)] == pytest.approx(SUCCESS_PROB)  # hard right
    assert p[s, 1, s] == 1.0  # brake
    top = int(grid.state(grid.n_lanes - 1, 3))
    assert p[top, 2, top] == 1.0 and p[top, 4, top] == 1.0  # off the road: stay
    bottom = int(grid.state(0, 3))
    assert p[bottom, 3, bottom] == 1.0
    goal = int(grid.state(1, grid.goal_column))
    assert np.all(p[goal, :, goal] == 1.0)  # absorbing


def test_cell_to_lane_x_inverts_state(small_grid):
    grid = small_grid()
    lane, x = cell_to_lane_x(grid, np.arange(grid.n_states))
    assert np.array_equal(grid.state(lane, x), np.arange(grid.n_states))
    assert lane.max() == grid.n_lanes - 1 and x.max() == grid.n_cells - 1


def test_rollout_stays_on_grid_and_follows_reward(rng, small_grid):
    grid = small_grid(15)
    occ = np.zeros((2, 20, grid.n_lanes, grid.n_cells), dtype=bool)
    batch = driving_batch(grid, occ, grid.state(np.array([2, 2]), 0), [20, 20])

    class G:
        pass

    g = G()
    g.batch = batch
    theta = np.zeros(19)
    theta[0] = 5.0  # far:forward
    states = rollout(g, 1, theta, rng)
    assert states.shape == (21,)
    lane, x = cell_to_lane_x(grid, states)
    assert np.all(np.diff(x) >= 0) and np.all(np.abs(np.diff(lane)) <= 1)
    assert x[-1] == grid.goal_column  # forward-loving policy reaches the goal
    with pytest.raises(ValueError):
        rollout(g, 2, theta, rng)
