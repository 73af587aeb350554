"""The gridworld problem and ``bcirl reproduce gridworld``."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from analysis.cli import main
from bcirl.gridworld import (
    gridworld_transitions,
    macro_cell_features,
    make_problem,
    sample_rewards,
)


def test_gridworld_transitions_follow_the_paper():
    tr = gridworld_transitions(8, 0.2)
    p = tr.to_dense()
    # from the centre cell (3, 3) = 27, "E" succeeds w.p. 0.8 + 0.2 / 4
    assert p[27, 2, 28] == pytest.approx(0.85)
    for s2 in (19, 35, 26):  # N, S, W neighbours
        assert p[27, 2, s2] == pytest.approx(0.05)
    # into the north wall from the corner: N, and failures N or W, stay put
    assert p[0, 0, 0] == pytest.approx(0.8 + 0.05 + 0.05)
    np.testing.assert_allclose(p.sum(axis=2), 1.0)


def test_macro_cells_and_planted_rewards(rng):
    feats = macro_cell_features(8, 2)
    dense = feats.to_dense_array()[0]
    assert dense.shape == (64, 4, 16)
    np.testing.assert_array_equal(dense.sum(axis=2), 1.0)
    assert dense[0, 0, 0] == 1 and dense[9, 3, 0] == 1 and dense[63, 1, 15] == 1
    rewards = sample_rewards(rng, 3, 16)
    assert np.all(np.any(rewards != 0, axis=1))
    assert len({tuple(r) for r in rewards}) == 3
    assert np.all(np.abs(rewards) <= 1)


def test_problem_demonstrations_are_valid(rng):
    prob = make_problem(rng, n_per_reward=2, horizon=12)
    assert prob.demos.n_demos == 6
    np.testing.assert_array_equal(prob.true_labels, [0, 0, 1, 1, 2, 2])
    np.testing.assert_array_equal(prob.demos.lengths, 12)
    np.testing.assert_array_equal(prob.demos.states[:, 0], prob.batch.start_state)


def test_reproduce_gridworld_quick(tmp_path, capsys):
    out = tmp_path / "gw"
    args = [
        "reproduce",
        "gridworld",
        "--out",
        str(out),
        "--trials",
        "3",
        "--settings",
        "ten",
        "--horizon",
        "100",
        "--max-iter",
        "12",
    ]
    assert main(args) == 0
    for name in (
        "report.md",
        "summary.json",
        "trials.csv",
        "iterations.csv",
        "summary_table.csv",
        "config.json",
        "figures/feature_error.png",
        "figures/n_clusters.png",
    ):
        assert (out / name).is_file(), name
    summary = json.loads((out / "summary.json").read_text())
    res = summary["results"]["ten/bcirl"]
    assert res["trials"] == 3
    trials = pd.read_csv(out / "trials.csv")
    assert set(trials["method"]) == {"bcirl", "bcirl-paper"}
    ten = trials[trials["method"] == "bcirl"]
    # relaxed: the quick run clusters the 30 demonstrations far better than chance
    assert ten["purity"].mean() > 0.7
    assert ten["ari"].mean() > 0.4
    # the oracle labels each demonstration by its most likely planted reward
    assert (trials["oracle_ari"] > 0.5).all() and (trials["oracle_ari"] <= 1.0).all()
    assert res["mean_oracle_ari"] == pytest.approx(ten["oracle_ari"].mean())
    # the planted partition's margin over its best merge, one per trial
    assert np.isfinite(trials["planted_margin"]).all()
    assert (trials.groupby("trial")["planted_margin"].nunique() == 1).all()
    assert res["planted_supported"] == pytest.approx((ten["planted_margin"] > 0).mean())
    iters = pd.read_csv(out / "iterations.csv")
    fe = iters[iters["method"] == "bcirl"].groupby("iteration")["feature_error"].mean()
    assert fe.iloc[-1] < fe.iloc[0]  # the learned behaviour approaches the experts'
    assert "median iterations to true k" in capsys.readouterr().out
    # a finished result is never overwritten, bad names give exit status 2
    assert main(args) == 2
    assert (
        main(
            [
                "reproduce",
                "gridworld",
                "--out",
                str(tmp_path / "x"),
                "--methods",
                "nope",
            ]
        )
        == 2
    )
    assert not (tmp_path / "x").exists()


def test_gridworld_split_merge_options():
    import argparse

    from analysis.experiments.gridworld import add_arguments, config_from_args

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    cfg = config_from_args(parser.parse_args([]))
    assert cfg.split_merge and cfg.split_criterion == "aic"
    assert cfg.converged_moves
    cfg = config_from_args(
        parser.parse_args(["--no-split-merge", "--split-criterion", "bic"])
    )
    assert not cfg.split_merge and cfg.split_criterion == "bic"
    assert not config_from_args(
        parser.parse_args(["--no-converged-moves"])
    ).converged_moves
    with pytest.raises(SystemExit):
        parser.parse_args(["--split-criterion", "aicc"])


def test_a_trial_does_not_depend_on_what_else_runs():
    from analysis.experiments.gridworld import GridworldConfig, run_trials

    small = dict(trials=1, horizon=20, max_iter=3)
    both, _ = run_trials(GridworldConfig(**small))
    alone, _ = run_trials(
        GridworldConfig(settings=("ten",), methods=("bcirl-paper",), **small)
    )
    row = both[(both["setting"] == "ten") & (both["method"] == "bcirl-paper")]
    cols = ["ari", "purity", "final_feature_error", "iterations_to_true_k"]
    pd.testing.assert_frame_equal(
        row[cols].reset_index(drop=True).astype(float),
        alone[cols].reset_index(drop=True).astype(float),
    )


def test_planted_margin_tells_alike_rewards_from_distinct_ones():
    from analysis.experiments.gridworld import GridworldConfig, planted_margin

    cfg = GridworldConfig()
    distinct = np.zeros((3, 16))
    distinct[0, 0], distinct[1, 15], distinct[2, 5] = 2.0, 2.0, 2.0
    alike = distinct.copy()
    alike[1] = alike[0]  # two planted "styles" with one reward
    margins = {}
    for name, rewards in (("distinct", distinct), ("alike", alike)):
        problem = make_problem(
            np.random.default_rng(3), 3, 8, horizon=100, rewards=rewards
        )
        margins[name] = planted_margin(problem, cfg)
    # distinct rewards: the planted partition beats every merge by far; two
    # groups of one reward: merging them scores better than keeping them
    assert margins["distinct"] > 15.0
    assert margins["alike"] < 0.0
    with pytest.raises(ValueError, match="rewards must be"):
        make_problem(np.random.default_rng(0), 3, 1, rewards=np.zeros((2, 16)))
