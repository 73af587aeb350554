"""The gridworld trial runner (:mod:`analysis.experiments.gridworld.trials`)."""

from __future__ import annotations

import pandas as pd

from analysis.experiments.gridworld.config import GridworldConfig
from analysis.experiments.gridworld.trials import run_trials


def test_a_trial_does_not_depend_on_what_else_runs():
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
