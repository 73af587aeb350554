"""The driving grid MDP: transitions, feature definitions, rollouts, scripted styles."""

from __future__ import annotations

import numpy as np
import pytest

from bcirl.driving.features import (
    NO_VEHICLE_AHEAD,
    cell_contexts,
    driving_batch,
    driving_features,
    feature_names,
    headway_cells,
    proximity_levels,
)
from bcirl.driving.grid import (
    SUCCESS_PROB,
    DrivingGrid,
    cell_to_lane_x,
    driving_transitions,
    rollout,
)
from bcirl.driving.road import ACTION_DLANE, ACTION_DX, ACTIONS, action_of_displacement
from bcirl.mdp import Demonstrations, check_demonstrations
from bcirl.softvi import demo_feature_counts
from demo_gen.scripted import (
    STYLES,
    ScriptedConfig,
    generate_demonstrations,
    generate_episode,
    style_policy,
)


def small_grid(n_cells: int = 12) -> DrivingGrid:
    return DrivingGrid(n_cells=n_cells, cell_length_m=5.0, lane_width_m=3.2, dt_s=0.2)


def one_car(grid: DrivingGrid, lane: int, x: int, n_t: int = 1) -> np.ndarray:
    occ = np.zeros((1, n_t, grid.n_lanes, grid.n_cells), dtype=bool)
    occ[0, :, lane, x] = True
    return occ


def test_action_table_is_the_documented_one():
    assert ACTIONS == ("forward", "brake", "left", "right", "hard_left", "hard_right")
    pairs = set(zip(ACTION_DX.tolist(), ACTION_DLANE.tolist(), strict=True))
    assert pairs == {(1, 0), (0, 0), (1, 1), (1, -1), (0, 1), (0, -1)}
    for a in range(6):
        assert action_of_displacement(ACTION_DX[a], ACTION_DLANE[a]) == a
    bad = action_of_displacement(np.array([2, -1, 1]), np.array([0, 0, 2]))
    assert bad.tolist() == [-1, -1, -1]


def test_transitions_success_stay_offroad_goal():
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


def test_cell_to_lane_x_inverts_state():
    grid = small_grid()
    lane, x = cell_to_lane_x(grid, np.arange(grid.n_states))
    assert np.array_equal(grid.state(lane, x), np.arange(grid.n_states))
    assert lane.max() == grid.n_lanes - 1 and x.max() == grid.n_cells - 1


def test_contexts_follow_their_definitions():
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


def test_headway_cells():
    grid = small_grid(30)
    occ = one_car(grid, lane=1, x=20)
    occ[0, 0, 1, 25] = True
    hw = headway_cells(occ)[0, 0]
    assert hw[1, 19] == 1 and hw[1, 5] == 15 and hw[1, 20] == 5
    assert hw[1, 26] == NO_VEHICLE_AHEAD and hw[0, 5] == NO_VEHICLE_AHEAD


def test_proximity_levels():
    grid = small_grid()
    lv = proximity_levels(one_car(grid, lane=2, x=6))[0, 0]
    assert lv[2, 6] == 0 and lv[3, 7] == 1 and lv[1, 5] == 1
    assert lv[2, 9] == 2 and lv[2, 10] == 3 and lv[4, 6] == 3


def test_paper_features_one_context_indicator_per_step(rng):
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


def test_rich_features_cut_in_and_proximity():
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


def test_features_reject_bad_input():
    grid = small_grid()
    with pytest.raises(ValueError, match="feature set"):
        driving_features(grid, one_car(grid, 0, 0), "fancy")
    with pytest.raises(ValueError, match="occupancy"):
        driving_features(grid, np.zeros((1, 2, 3, grid.n_cells), dtype=bool))


def test_rollout_stays_on_grid_and_follows_reward(rng):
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


def test_scripted_episodes_are_feasible_and_seeded():
    config = ScriptedConfig(n_cells=20, n_vehicles=5)
    grid = config.grid
    a = generate_demonstrations(
        config, {"aggressive": 2, "evasive": 2}, np.random.default_rng(3)
    )
    b = generate_demonstrations(
        config, {"aggressive": 2, "evasive": 2}, np.random.default_rng(3)
    )
    assert [e.style for e in a] == ["aggressive"] * 2 + ["evasive"] * 2
    for ea, eb in zip(a, b, strict=True):
        assert np.array_equal(ea.states, eb.states)
        assert np.array_equal(ea.other_x_m, eb.other_x_m)
    states = [e.states for e in a]
    actions = [e.actions for e in a]
    demos = Demonstrations.from_lists(states, actions)
    occ = np.zeros((4, demos.actions.shape[1], grid.n_lanes, grid.n_cells), dtype=bool)
    batch = driving_batch(grid, occ, demos.states[:, 0], demos.lengths)
    check_demonstrations(batch, demos)  # every step is possible in the MDP
    assert demo_feature_counts(batch, demos).shape == (4, 19)
    for e in a:
        _, x = cell_to_lane_x(grid, e.states)
        assert x[0] == 0
        assert x[-1] == grid.goal_column or len(e.actions) == config.steps_limit
        assert np.all(np.diff(e.other_x_m, axis=0) > 0)  # others drive forward


def test_style_policies_differ_where_the_paper_says():
    n_lanes, pad = 5, 8
    occ = np.zeros((n_lanes, 30 + 2 * pad), dtype=np.int64)
    occ[1, pad + 9] = 1  # a car in lane 1, one cell behind an ego at (2, 10)
    aggressive = style_policy("aggressive", occ, 2, 10)
    evasive = style_policy("evasive", occ, 2, 10)
    assert aggressive[3] > 0.8  # cuts in to the right, in front of the car
    assert evasive[3] < 0.05 and evasive[2] + evasive[4] > 0.5  # moves away, left
    occ[:] = 0
    occ[2, pad + 11] = 1  # a slower car just ahead in the ego's lane
    passive = style_policy("passive", occ, 2, 10)
    assert passive[1] > 0.7  # follows it
    assert style_policy("aggressive", occ, 2, 10)[[2, 3]].sum() > 0.8  # overtakes
    for style in STYLES:
        p = style_policy(style, occ, 4, 10)
        assert p.sum() == pytest.approx(1.0)
        assert p[2] == 0.0 and p[4] == 0.0  # no move off the road
    with pytest.raises(ValueError, match="style"):
        generate_episode(ScriptedConfig(), "reckless", np.random.default_rng(0))
