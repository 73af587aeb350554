"""Scripted grid demonstrations: feasibility, seeding, the styles' policies."""

from __future__ import annotations

import numpy as np
import pytest

from bcirl.driving.features import driving_batch
from bcirl.driving.grid import cell_to_lane_x
from bcirl.driving.road import N_LANES
from bcirl.mdp import Demonstrations, check_demonstrations
from bcirl.softvi import demo_feature_counts
from demo_gen.scripted import (
    STYLES,
    ScriptedConfig,
    generate_demonstrations,
    generate_episode,
    style_policy,
)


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
    n_lanes, pad = N_LANES, 8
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
