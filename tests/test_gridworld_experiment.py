"""``bcirl reproduce gridworld`` end to end: the trials and the results folder.

The experiment is :mod:`analysis.experiments.gridworld.experiment`; its options
(:mod:`analysis.cli.reproduce.gridworld`) are tested in ``test_cli_reproduce.py``.
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from analysis.cli import main


@pytest.mark.slow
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
    # the closing summary: key: value lines, the figures of summary.json
    printed = dict(
        line.split(": ", 1) for line in capsys.readouterr().out.strip().splitlines()
    )
    assert printed["experiment"] == "gridworld"
    assert printed["report"] == str(out / "report.md")
    assert float(printed["ten/bcirl.mean_ari"]) == pytest.approx(
        summary["results"]["ten/bcirl"]["mean_ari"], abs=1e-3
    )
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
