"""The kinematic driving MDP: dynamics, features, gridding, windows; brute force."""

from __future__ import annotations

import itertools
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
from scipy.special import logsumexp

from bcirl import reference as ref
from bcirl.driving import kinematic_features as kinematic_features_module
from bcirl.driving.kinematic import (
    LATERAL_MOVES,
    SPEED_CHANGES,
    KinematicGrid,
    action_index,
    action_parts,
    kinematic_transitions,
)
from bcirl.driving.kinematic_features import (
    WindowTraffic,
    kinematic_batch,
    kinematic_feature_names,
    kinematic_features,
)
from bcirl.driving.kinematic_gridding import grid_kinematic, kinematic_path
from bcirl.driving.mdps import grid_any, grid_from_dict
from bcirl.mdp import Demonstrations, MDPBatch
from bcirl.softvi import (
    demo_feature_counts,
    evaluate_pairs,
    policy,
    stored_feature_expectations,
)

NOISE = (0.2, 0.5, 0.3)


def tiny_grid(**kw) -> KinematicGrid:
    base = dict(n_speeds=3, window_steps=2, n_lanes=2, course_columns=20)
    base.update(kw)
    return KinematicGrid(**base)


def one_leader(grid: KinematicGrid, x_m: float, lane: int, speed: float):
    """A single other vehicle, at the same place at every time of one window."""
    n_tau = grid.window_steps + 1
    return WindowTraffic(
        window=np.zeros(n_tau, dtype=np.int64),
        tau=np.arange(n_tau),
        lane=np.full(n_tau, lane),
        x_m=np.full(n_tau, x_m),
        speed_mps=np.full(n_tau, speed),
        length_m=np.full(n_tau, 5.0),
    )


def test_transitions_follow_the_documented_dynamics():
    grid = tiny_grid(position_noise=NOISE)
    tr = kinematic_transitions(grid)
    p = tr.to_dense()
    for s in range(grid.n_states):
        lane, x, v = (int(q) for q in grid.decode(s))
        for a in range(grid.n_actions):
            dv, dl = (int(q) for q in action_parts(a))
            v2 = min(max(v + dv, 0), grid.n_speeds - 1)
            lane2 = lane + dl if 0 <= lane + dl < grid.n_lanes else lane
            want = np.zeros(grid.n_states)
            for e, pe in zip((-1, 0, 1), NOISE, strict=True):
                x2 = min(max(x + v2 + e, x), grid.n_columns - 1)
                want[grid.state(lane2, x2, v2)] += pe
            np.testing.assert_allclose(p[s, a], want, atol=1e-12)
    # every successor appears once per (s, a)
    live = np.isfinite(tr.log_prob)
    for s, a in itertools.product(range(0, grid.n_states, 7), range(grid.n_actions)):
        succ = tr.successors[s, a][live[s, a]]
        assert len(set(succ.tolist())) == succ.size


def test_actions_round_trip():
    for dv, dl in itertools.product(SPEED_CHANGES, LATERAL_MOVES):
        a = int(action_index(np.array(dv), np.array(dl)))
        assert tuple(int(q) for q in action_parts(a)) == (dv, dl)
    assert int(action_index(np.array(2), np.array(0))) == -1
    assert int(action_index(np.array(0), np.array(2))) == -1


def _tiny_batch(grid, rng, start, form="state"):
    """One window with one leader: features by state, or by slot (the gridding's)."""
    traffic = one_leader(grid, x_m=22.0, lane=0, speed=5.0)
    if form == "state":
        feats = kinematic_features(grid, traffic, np.array([0]), 5.0)
        batch = MDPBatch(
            kinematic_transitions(grid), feats, [start], [grid.window_steps]
        )
    else:
        batch = kinematic_batch(
            grid, traffic, [0], [start], [grid.window_steps], None, 5.0
        )
        assert batch.features.slots is not None
    theta = rng.normal(size=batch.n_features)
    return batch, batch.dense_features(0), theta


def _paths(p, horizon, start):
    n_actions = p.shape[1]
    paths = [([start], [])]
    for _ in range(horizon):
        paths = [
            (st + [int(s2)], ac + [a])
            for st, ac in paths
            for a in range(n_actions)
            for s2 in np.flatnonzero(p[st[-1], a] > 0)
        ]
    return paths


@pytest.mark.parametrize("form", ["state", "slot"])
def test_deterministic_log_partition_is_enumerated(rng, form):
    grid = tiny_grid(position_noise=(0.0, 1.0, 0.0))
    start = int(grid.state(0, 0, 1))
    batch, phi, theta = _tiny_batch(grid, rng, start, form)
    p = batch.transitions.to_dense()
    returns = [
        sum(phi[t, s, a] @ theta for t, (s, a) in enumerate(zip(st, ac, strict=False)))
        for st, ac in _paths(p, grid.window_steps, start)
    ]
    assert len(returns) == grid.n_actions**grid.window_steps
    ev = evaluate_pairs(batch, theta)
    assert ev.log_z[0] == pytest.approx(logsumexp(returns), rel=1e-12)


@pytest.mark.parametrize("form", ["state", "slot"])
def test_likelihood_occupancy_and_features_are_enumerated(rng, form):
    grid = tiny_grid(position_noise=NOISE)
    start = int(grid.state(1, 0, 2))
    batch, phi, theta = _tiny_batch(grid, rng, start, form)
    p = batch.transitions.to_dense()
    pi = policy(batch, 0, theta)
    _, log_pi = ref.soft_value_iteration(p, np.einsum("tsak,k->tsa", phi, theta))
    np.testing.assert_allclose(np.log(pi[0, start]), log_pi[0, start], atol=1e-12)
    total, fe = 0.0, np.zeros(batch.n_features)
    for st, ac in _paths(p, grid.window_steps, start):
        steps = list(enumerate(zip(st, ac, strict=False)))
        prob = np.prod([pi[t, s, a] * p[s, a, st[t + 1]] for t, (s, a) in steps])
        total += prob
        fe += prob * sum(phi[t, s, a] for t, (s, a) in steps)
        if prob > 1e-4:
            demos = Demonstrations.from_lists([np.array(st)], [np.array(ac)])
            ll = evaluate_pairs(batch, theta, demos=demos).loglik[0]
            assert ll == pytest.approx(np.log(prob), rel=1e-10)
    assert total == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(evaluate_pairs(batch, theta).feature_expectation[0], fe)


def test_headway_ttc_collision_and_lane_change_gaps():
    grid = KinematicGrid(n_speeds=6, window_steps=1, n_lanes=2, course_columns=50)
    names = kinematic_feature_names(grid)
    # ego at column 0 (centre 2.5 m); reaching level 4 (20 m/s), e = 0 -> column 4
    # (centre 22.5 m). Leader centre 47.5 m: gap 47.5 - 22.5 - 5 = 20 m -> 1.0 s;
    # leader at 10 m/s: closing 10 m/s -> ttc 2 s.
    traffic = one_leader(grid, x_m=47.5, lane=0, speed=10.0)
    feats = kinematic_features(grid, traffic, np.array([0]), 5.0)
    s = int(grid.state(0, 0, 4))
    keep = int(action_index(np.array(0), np.array(0)))
    on = {names[k] for k in feats.indicator[0, 0, s, keep] if k >= 0}
    assert on == {"speed:20m/s", "thw:0.8-1.2s", "ttc:1.5-3s"}
    # a lane change from lane 1 into lane 0 accepts a 1.0 s front gap
    s1 = int(grid.state(1, 0, 4))
    right = int(action_index(np.array(0), np.array(-1)))
    on = {names[k] for k in feats.indicator[0, 0, s1, right] if k >= 0}
    assert {"lc_front:1-2s", "thw:0.8-1.2s", "far:right"} <= on
    assert not any(n.startswith("lc_rear") for n in on)
    # braking hard into the leader's cell at a standstill is a collision
    traffic = one_leader(grid, x_m=4.0, lane=0, speed=0.0)
    feats = kinematic_features(grid, traffic, np.array([0]), 5.0)
    s = int(grid.state(0, 0, 1))
    brake = int(action_index(np.array(-1), np.array(0)))
    on = {names[k] for k in feats.indicator[0, 0, s, brake] if k >= 0}
    assert "collision" in on and "accel:brake" in on


def synthetic_dataset(rng, n_demos=4, n_lanes=5, steps=23, others=3):
    """Continuous trajectories made from random feasible kinematic paths."""
    rows, episodes, truth = [], [], []
    cell, dt = 5.0, 1.0
    for i in range(n_demos):
        level = np.empty(steps + 1, dtype=np.int64)
        lane = np.empty(steps + 1, dtype=np.int64)
        col = np.empty(steps + 1, dtype=np.int64)
        level[0], lane[0], col[0] = rng.integers(2, 5), rng.integers(n_lanes), 0
        for k in range(steps):
            level[k + 1] = min(max(level[k] + rng.choice(SPEED_CHANGES), 1), 6)
            lane[k + 1] = min(max(lane[k] + rng.choice(LATERAL_MOVES), 0), n_lanes - 1)
            col[k + 1] = col[k] + max(level[k + 1] + rng.integers(-1, 2), 0)
        truth.append((col, lane, level))
        eid = f"d{i}"
        t = np.arange(steps + 1) * dt
        x = (col + rng.uniform(0.4, 0.6, size=col.shape)) * cell
        rows.append(
            pd.DataFrame(
                dict(
                    episode_id=eid,
                    t=t,
                    vehicle_id="ego",
                    is_ego=True,
                    x=x,
                    lane=lane,
                    speed=level * cell / dt,
                    length=5.0,
                )
            )
        )
        for j in range(others):
            x_o = rng.uniform(0, 100) + rng.uniform(5, 25) * t
            rows.append(
                pd.DataFrame(
                    dict(
                        episode_id=eid,
                        t=t,
                        vehicle_id=f"o{j}",
                        is_ego=False,
                        x=x_o,
                        lane=int(rng.integers(n_lanes)),
                        speed=np.gradient(x_o, t),
                        length=5.0,
                    )
                )
            )
        episodes.append(dict(episode_id=eid, style="s" + str(i % 2), status="ok"))
    data = SimpleNamespace(
        trajectories=pd.concat(rows, ignore_index=True),
        episodes=pd.DataFrame(episodes),
        manifest={"scenario": {"n_lanes": n_lanes}},
    )
    return data, truth


def test_gridding_recovers_the_paths_exactly(rng):
    data, truth = synthetic_dataset(rng)
    g = grid_kinematic(data)
    assert g.exact_step_share == 1.0 and g.n_inexact_steps == 0
    assert g.grid.n_lanes == 5 and g.grid.dt_s == 1.0
    for path, (col, lane, level) in zip(g.paths, truth, strict=True):
        np.testing.assert_array_equal(path[:, 0], lane)
        np.testing.assert_array_equal(path[:, 1] - path[0, 1], col - col[0])
        np.testing.assert_array_equal(path[:, 2], level)
    # windows of 10 decisions: 23 steps -> 10 + 10 + 3
    np.testing.assert_array_equal(np.diff(g.batch.segments), [3] * 4)
    np.testing.assert_array_equal(g.batch.horizon[:3], [10, 10, 3])
    # the windows' states decode back to the path, in each window's frame
    for w in range(3):
        states = g.demos.states[w, : g.demos.lengths[w] + 1]
        lane, x, v = g.grid.decode(states)
        path = g.paths[0][10 * w : 10 * w + len(states)]
        np.testing.assert_array_equal(lane, path[:, 0])
        np.testing.assert_array_equal(x + g.window_origin[w], path[:, 1])
        np.testing.assert_array_equal(v, path[:, 2])
    # the same data gridded with the recorded grid give the same MDPs
    again = grid_any(data, "kinematic", grid=grid_from_dict(g.grid.to_dict()))
    np.testing.assert_array_equal(again.demos.states, g.demos.states)
    np.testing.assert_array_equal(
        again.batch.features.indicator, g.batch.features.indicator
    )


def test_kinematic_path_clips_and_catches_up():
    # a jump of +3 levels is not an action: clipped to +1, then caught up
    col = np.array([0, 2, 7, 12, 17])
    lane = np.zeros(5, dtype=np.int64)
    level = np.array([2, 2, 5, 5, 5])
    p_col, _, p_v, actions, noise, exact = kinematic_path(col, lane, level)
    np.testing.assert_array_equal(p_v, [2, 2, 3, 4, 5])
    assert exact.tolist() == [True, False, False, False]
    assert np.all(np.abs(noise) <= 1) and np.all(actions >= 0)


def test_the_road_comes_from_the_data(rng):
    data, _ = synthetic_dataset(rng, n_lanes=7)
    g = grid_kinematic(data)
    assert g.grid.n_lanes == 7
    data3, _ = synthetic_dataset(rng, n_lanes=3)
    data3.manifest = {"scenario": {"source": "table"}}  # imported: lanes seen
    assert grid_kinematic(data3).grid.n_lanes == 3
    data3.manifest = None  # the toolkit's own scenario: its five lanes
    assert grid_kinematic(data3).grid.n_lanes == 5
    data3.manifest = {"scenario": {"source": "table"}}
    assert grid_any(data3, "paper").grid.n_lanes == 3
    assert grid_any(data, "paper").grid.n_lanes == 7
    with pytest.raises(ValueError, match="7 lanes, the fitted run's 3"):
        grid_kinematic(data, grid=grid_kinematic(data3).grid)


def test_a_resolution_that_cannot_grid_the_data_is_refused_in_one_line(rng, caplog):
    data, _ = synthetic_dataset(rng)
    # a decision interval that would resample into more decisions than the
    # guard holds: refused before anything that size is allocated
    with pytest.raises(ValueError, match=r"dt_s=1e-09 s cuts .* decisions, more"):
        grid_kinematic(data, dt_s=1e-9)
    # every recorded speed below half a level: the data would never move
    with pytest.raises(ValueError, match="every recorded speed rounds to level 0"):
        grid_kinematic(data, cell_length_m=1e9)
    # cells of a centimetre: thousands of speed levels, windows too large
    with pytest.raises(ValueError, match=r"speed levels of 0.01 m/s .* states, more"):
        grid_kinematic(data, cell_length_m=0.01)
    # cells longer than the ego: gridded, with a warning
    with caplog.at_level("WARNING"):
        coarse = grid_kinematic(data, cell_length_m=8.0, dt_s=1.6)
    assert coarse.grid.cell_length_m == 8.0
    assert "cells of 8 m are longer than the ego vehicle (5 m)" in caplog.text
    caplog.clear()
    with caplog.at_level("WARNING"):
        grid_kinematic(data)
    assert "longer than the ego" not in caplog.text


@pytest.mark.parametrize("mdp", ["kinematic", "paper"])
def test_a_run_refuses_data_of_another_road(rng, mdp):
    data, _ = synthetic_dataset(rng, n_lanes=3)
    data.manifest = {"scenario": {"n_lanes": 5, "lane_width_m": 3.2}}
    run_grid = grid_any(data, mdp).grid
    assert grid_any(data, mdp, grid=run_grid).grid.to_dict() == run_grid.to_dict()
    data.manifest = {"scenario": {"n_lanes": 4, "lane_width_m": 3.2}}
    with pytest.raises(ValueError, match=r"\(4 lanes of 3.2 m\) is not the fitted "):
        grid_any(data, mdp, grid=run_grid)
    data.manifest = {"scenario": {"n_lanes": 5, "lane_width_m": 3.75}}
    with pytest.raises(ValueError, match=r"5 lanes of 3.75 m.*5 lanes of 3.2 m"):
        grid_any(data, mdp, grid=run_grid)


def test_windowed_batch_sums_its_windows(rng):
    data, _ = synthetic_dataset(rng, n_demos=3, steps=14)
    g = grid_kinematic(data)
    batch, demos = g.batch, g.demos
    flat_b, flat_d = batch.flat(), demos.flat()
    assert batch.n_mdps == demos.n_demos == 3 and flat_b.n_mdps == 6
    thetas = rng.normal(size=(2, batch.n_features)) * 0.3
    ev = evaluate_pairs(batch, thetas, demos=demos, keep_policies=True)
    ev_flat = evaluate_pairs(flat_b, thetas, demos=flat_d)
    seg = batch.segments
    for i in range(3):
        for c in range(2):
            rows = [w * 2 + c for w in range(seg[i], seg[i + 1])]
            p = i * 2 + c
            assert ev.loglik[p] == pytest.approx(ev_flat.loglik[rows].sum(), rel=1e-12)
            assert ev.log_z[p] == pytest.approx(ev_flat.log_z[rows].sum(), rel=1e-12)
            np.testing.assert_allclose(
                ev.feature_expectation[p], ev_flat.feature_expectation[rows].sum(0)
            )
    which = np.array([5, 0, 3])
    np.testing.assert_allclose(
        stored_feature_expectations(batch, ev.policies, which),
        ev.feature_expectation[which],
        rtol=1e-12,
    )
    counts = demo_feature_counts(batch, demos)
    flat_counts = demo_feature_counts(flat_b, flat_d)
    np.testing.assert_allclose(counts, np.add.reduceat(flat_counts, seg[:-1]))
    np.testing.assert_array_equal(demos.steps, np.add.reduceat(demos.lengths, seg[:-1]))
    sub_b, sub_d = batch.subset(np.array([2, 0])), demos.subset(np.array([2, 0]))
    sub = evaluate_pairs(sub_b, thetas, demos=sub_d)
    np.testing.assert_allclose(sub.loglik, ev.loglik[[4, 5, 0, 1]], rtol=1e-12)


def test_kinematic_fit_saves_reports_and_classifies(rng, tmp_path):
    from analysis.classify import classify
    from analysis.config import FitConfig
    from analysis.pipeline import fit_dataset, save_fit
    from analysis.report import write_report
    from analysis.run_folder import load_run

    data, _ = synthetic_dataset(rng, n_demos=6, steps=14)
    fit = fit_dataset(
        data, FitConfig(mdp="kinematic", max_iter=5, seed=3, heldout_folds=2)
    )
    assert fit.outcome.feature_set == "kinematic"
    assert fit.outcome.feature_names == kinematic_feature_names(fit.gridded.grid)
    # the road figure holds the demonstrations' own cells, in absolute columns
    panel = fit.road.panels[0]
    b = fit.outcome.styles.index("s0")
    np.testing.assert_array_equal(panel.cells, fit.gridded.paths[b][:, :2])
    assert fit.road.n_cells == fit.gridded.grid.course_columns
    save_fit(tmp_path / "run", fit)
    summary = write_report(tmp_path / "run")
    # the summary table says what each figure was measured on
    rows = {
        cells[0]: cells[1:]
        for line in (tmp_path / "run" / "report.md").read_text().splitlines()
        if line.startswith("| ")
        and len(cells := [c.strip() for c in line.strip("|").split("|")]) == 3
    }
    assert rows["key"] == ["value", "measured on"]
    for key in ("purity", "ari", "mean_loglik_bcirl", "baseline_ari", "loglik_gap"):
        assert rows[key][1] == "in-sample", key
    for key in ("heldout_gain", "heldout_loglik_maxent", "heldout_likelihood_ratio"):
        assert rows[key][1] == "held out", key
    for key in ("n_demos", "heldout_folds", "sec_per_iter_bcirl", "iterations"):
        assert rows[key][1] == "", key
    assert int(rows["heldout_folds"][0]) == summary["heldout_folds"] == 2
    run = load_run(tmp_path / "run")
    table = classify(run, data)
    np.testing.assert_allclose(
        table["posterior"].to_numpy(),
        fit.outcome.model.responsibilities.max(axis=1),
        rtol=1e-9,
    )


def test_a_subset_views_its_batch_features_and_computes_what_a_copy_does(rng):
    import pickle

    from bcirl.causal import causal_hessian, causal_terms
    from bcirl.mdp import Features

    data, _ = synthetic_dataset(rng, n_demos=4, steps=14)
    batch, demos = grid_kinematic(data).batch, grid_kinematic(data).demos
    slots = batch.features.slots
    assert slots.shape[0] == batch.n_windows > 1
    every = np.arange(batch.n_mdps)
    assert batch.subset(every) is batch and demos.subset(every) is demos
    idx = np.array([3, 1, 1])
    sub, sub_d = batch.subset(idx), demos.subset(idx)
    # no copy: the subset reads its batch's arrays at its own slots
    assert np.shares_memory(sub.features.indicator, batch.features.indicator)
    rows = np.concatenate(
        [np.arange(batch.segments[i], batch.segments[i + 1]) for i in idx]
    )
    np.testing.assert_array_equal(sub.features.slots, slots[rows])
    np.testing.assert_array_equal(sub.feature_rows[:, 2], slots[rows, 0])
    # the same MDPs with arrays of their own
    own_f = sub.features.compact()
    want = np.concatenate([batch.features.indicator[0, 0, a:z] for a, z in slots[rows]])
    np.testing.assert_array_equal(own_f.indicator[0, 0], want)
    own = MDPBatch(
        batch.transitions,
        own_f,
        sub.start_state,
        sub.horizon,
        sub.discount,
        segments=sub.segments,
    )
    back = pickle.loads(pickle.dumps(sub))  # travels as its own slots only
    np.testing.assert_array_equal(back.features.indicator, own_f.indicator)
    np.testing.assert_array_equal(back.features.slots, own_f.slots)
    thetas = rng.normal(size=(2, batch.n_features)) * 0.3
    ref_ev = evaluate_pairs(own, thetas, demos=sub_d, keep_policies=True)
    views = (sub, back, batch.subset(np.array([0, 3, 1, 2])).subset([1, 2, 2]))
    # and indexed by state (-1 at the rows no path reaches): the same figures
    by_state = own.by_state()
    assert by_state.features.slots is None
    assert by_state.features.indicator.shape[:3] == (
        own.n_windows,
        own.horizon.max(),
        own.n_states,
    )
    for b in (*views, by_state, by_state.by_slot()):
        ev = evaluate_pairs(b, thetas, demos=sub_d, keep_policies=True)
        np.testing.assert_array_equal(ev.loglik, ref_ev.loglik)
        np.testing.assert_array_equal(ev.log_z, ref_ev.log_z)
        np.testing.assert_array_equal(
            ev.feature_expectation, ref_ev.feature_expectation
        )
        np.testing.assert_array_equal(
            stored_feature_expectations(b, ev.policies, [0, 5]),
            stored_feature_expectations(own, ref_ev.policies, [0, 5]),
        )
        np.testing.assert_array_equal(
            demo_feature_counts(b, sub_d), demo_feature_counts(own, sub_d)
        )
        got, want = causal_terms(b, sub_d, thetas), causal_terms(own, sub_d, thetas)
        np.testing.assert_array_equal(got.grad, want.grad)
        np.testing.assert_array_equal(
            causal_hessian(b, sub_d, thetas[0]), causal_hessian(own, sub_d, thetas[0])
        )
        np.testing.assert_array_equal(
            policy(b.flat(), 4, thetas[1]), policy(own.flat(), 4, thetas[1])
        )
        np.testing.assert_array_equal(
            b.flat().dense_features(4), own.flat().dense_features(4)
        )
    np.testing.assert_array_equal(
        by_state.by_slot().features.indicator, own_f.indicator
    )
    f = batch.features
    with pytest.raises(ValueError, match="feature rows outside"):
        Features(f.indicator, f.dense, f.n_indicator, f.names, [0, 1], f.slots)
    with pytest.raises(ValueError, match="one row per MDP"):
        MDPBatch(batch.transitions, sub.features, batch.start_state, batch.horizon)
    with pytest.raises(ValueError, match="do not match the MDPs' reachable rows"):
        MDPBatch(batch.transitions, f, batch.start_state, batch.horizon - 1)
    with pytest.raises(ValueError, match="slots outside"):
        Features(f.indicator, f.dense, f.n_indicator, f.names, slots=slots + 1)
    with pytest.raises(ValueError, match="no dense form of their own"):
        f.to_dense_array(0)


@pytest.mark.parametrize("one_window_at_a_time", [False, True])
def test_features_by_slot_are_those_by_state_at_the_reachable_rows(
    rng, monkeypatch, one_window_at_a_time
):
    """The gridding's indicators by slot against kinematic_features (by state).

    Also with the traffic's gaps made one window at a time (the gridding of
    many windows holds a few windows' at once).
    """
    if one_window_at_a_time:
        monkeypatch.setattr(kinematic_features_module, "_TRAFFIC_BYTES", 1)
    grid = KinematicGrid(n_speeds=4, window_steps=3, n_lanes=3, course_columns=12)
    n_tau = grid.window_steps + 1
    traffic = WindowTraffic(  # two windows, a leader and a follower in each
        window=np.repeat([0, 0, 1, 1], n_tau),
        tau=np.tile(np.arange(n_tau), 4),
        lane=np.repeat([1, 2, 0, 1], n_tau),
        x_m=np.concatenate(
            [x + 6.0 * np.arange(n_tau) for x in (30.0, 4.0, 25.0, 40.0)]
        ),
        speed_mps=np.full(4 * n_tau, 6.0),
        length_m=np.full(4 * n_tau, 4.5),
    )
    origin = np.array([0, 2])
    start = np.array([grid.state(1, 1, 2), grid.state(0, 0, 1)])
    horizon = np.array([3, 2])
    by_state = kinematic_features(grid, traffic, origin, 4.5)
    batch = kinematic_batch(grid, traffic, origin, start, horizon, None, 4.5)
    time_ptr, level_ptr, reach = batch.reach
    ind = batch.features.indicator[0, 0]
    n_slots = 0
    for w in range(2):
        slot = batch.features.slots[w, 0]
        for t in range(horizon[w]):
            lo, hi = level_ptr[time_ptr[w] + t], level_ptr[time_ptr[w] + t + 1]
            states = reach[lo:hi]
            assert states.size == 1 if t == 0 else states.size > 1
            np.testing.assert_array_equal(
                ind[slot : slot + states.size], by_state.indicator[w, t, states]
            )
            slot += states.size
            n_slots += states.size
        assert slot == batch.features.slots[w, 1]
    assert ind.shape[0] == n_slots < horizon.sum() * grid.n_states
    np.testing.assert_array_equal(batch.features.dense, by_state.dense)
    # and the same figures as the batch with the features by state
    whole = MDPBatch(batch.transitions, by_state, start, horizon, reach=batch.reach)
    thetas = rng.normal(size=(3, batch.n_features))
    for want_features in (False, True):
        a = evaluate_pairs(batch, thetas, want_features=want_features)
        b = evaluate_pairs(whole, thetas, want_features=want_features)
        np.testing.assert_array_equal(a.log_z, b.log_z)
        if want_features:
            np.testing.assert_array_equal(a.feature_expectation, b.feature_expectation)
