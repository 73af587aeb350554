"""The gridworld report (:mod:`analysis.experiments.gridworld.report`)."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from analysis.experiments.gridworld.config import GridworldConfig
from analysis.experiments.gridworld.report import (
    head_to_head,
    report_markdown,
    summarise,
    write_results,
)


def _trials() -> pd.DataFrame:
    """Four trials of ``bcirl`` (three found the true k) and two of a method
    that never did."""
    rows = []
    for trial, (to_k, ari, margin) in enumerate(
        [(3, 1.0, 5.0), (None, 0.2, -1.0), (5, 0.8, 2.0), (7, 0.6, 1.0)]
    ):
        rows.append(
            dict(
                setting="ten",
                method="bcirl",
                trial=trial,
                iterations_to_true_k=to_k,
                ari=ari,
                oracle_ari=1.0,
                planted_margin=margin,
                purity=0.5 + 0.1 * trial,
                sec_per_iter=0.1 * (trial + 1),
                sec_to_true_k=None if to_k is None else 0.5 * to_k,
            )
        )
    for trial in range(2):
        rows.append(
            dict(
                setting="ten",
                method="never",
                trial=trial,
                iterations_to_true_k=None,
                ari=0.0,
                oracle_ari=1.0,
                planted_margin=-1.0,
                purity=0.4,
                sec_per_iter=1.0,
                sec_to_true_k=None,
            )
        )
    return pd.DataFrame(rows)


def test_summarise_counts_the_trials_that_found_the_true_k():
    table = summarise(_trials()).set_index("method")
    found = table.loc["bcirl"]
    assert found["trials"] == 4 and found["found_true_k"] == 0.75
    # of 3, 5, 7 (the trials that got there); with the fourth as never: 3, 5, 7, inf
    assert found["median_iterations_to_true_k"] == 5.0
    assert found["median_iterations_all_trials"] == 6.0
    assert (found["q25_iterations"], found["q75_iterations"]) == (4.0, 6.0)
    assert found["planted_supported"] == 0.75
    assert found["mean_ari_supported"] == pytest.approx((1.0 + 0.8 + 0.6) / 3)
    assert found["mean_ari"] == pytest.approx(2.6 / 4)
    assert found["mean_purity"] == pytest.approx(0.65)
    assert found["mean_sec_per_iter"] == pytest.approx(0.25)
    assert found["median_sec_to_true_k"] == 2.5
    never = table.loc["never"]
    assert never["found_true_k"] == 0.0 and never["planted_supported"] == 0.0
    for name in (
        "median_iterations_to_true_k",
        "median_iterations_all_trials",
        "mean_ari_supported",
        "median_sec_to_true_k",
    ):
        assert never[name] is None or np.isnan(never[name]), name


def test_report_has_the_summary_and_trial_tables():
    trials = _trials()
    table = summarise(trials)
    text = report_markdown(GridworldConfig(), table, trials, ["a.png"])
    lines = text.splitlines()
    assert (
        "| setting | method | trials | found_true_k |"
        in lines[lines.index("## Summary") + 2]
    )
    assert "| ten | bcirl | 4 | 0.75 | 5 | 6 | 4 | 6 |" in text
    assert "![a.png](figures/a.png)" in lines
    trial_rows = [ln for ln in lines[lines.index("## Trials") :] if "| ten |" in ln]
    assert len(trial_rows) == len(trials)
    # DPM-BIRL's setup is described only when it runs
    assert "DPM-BIRL (Choi & Kim 2012)" not in text
    cfg = GridworldConfig(methods=("bcirl", "dpm-birl"), dpm_mh_steps=5)
    text = report_markdown(cfg, table, trials, ["a.png"])
    assert "DPM-BIRL (Choi & Kim 2012)" in text and "5 Langevin MH step(s)" in text


def test_write_results_writes_every_file(tmp_path):
    trials = _trials()
    iters = pd.DataFrame(
        dict(
            setting="ten",
            method=["bcirl"] * 2 + ["never"] * 2,
            trial=0,
            iteration=[1, 2, 1, 2],
            main_clusters=[1, 3, 1, 1],
            n_clusters=[2, 3, 1, 1],
            feature_error=[1.0, 0.5, 1.0, 1.0],
            seconds=0.1,
        )
    )
    summary = write_results(GridworldConfig(), trials, iters, tmp_path)
    assert json.loads((tmp_path / "summary.json").read_text()) == json.loads(
        json.dumps(summary, default=float)
    )
    assert set(summary["results"]) == {"ten/bcirl", "ten/never"}
    pd.testing.assert_frame_equal(
        pd.read_csv(tmp_path / "trials.csv"), trials, check_dtype=False
    )
    assert len(pd.read_csv(tmp_path / "iterations.csv")) == 4
    assert len(pd.read_csv(tmp_path / "summary_table.csv")) == 2
    figures = ("feature_error.png", "n_clusters.png", "true_k_share.png")
    for name in ("report.md", *(f"figures/{f}" for f in figures)):
        assert (tmp_path / name).is_file(), name
    html = (tmp_path / "report.html").read_text()  # the same, figures embedded
    assert html.count('src="data:image/png;base64,') == 3
    assert "<table>" in html and 'src="figures/' not in html
    assert not [p for p in tmp_path.rglob(".*")]  # no temporary files left


def test_head_to_head_counts_where_dpm_birl_wins():
    """Five shared trials (and one bcirl trial alone), checked by hand."""
    # (ari, found-at, seconds, passes) per trial: bcirl, dpm-birl
    bcirl = [
        (1.0, 2, 4.0, 100),
        (0.5, None, None, None),
        (0.8, 3, 2.0, 50),
        (0.7, 2, 1.0, 90),
        (0.6, None, None, None),
        (0.9, 1, 1.0, 10),
    ]
    dpm = [
        (1.0, 4, 3.0, 200),
        (0.9, 6, 5.0, 300),
        (0.7, None, None, None),
        (0.9, 5, 2.0, 40),
        (0.6, None, None, None),
    ]
    rows = []
    for method, runs in (("bcirl", bcirl), ("dpm-birl", dpm)):
        for trial, (ari, to_k, sec, passes) in enumerate(runs):
            rows.append(
                dict(
                    setting="ten",
                    method=method,
                    trial=trial,
                    ari=ari,
                    iterations_to_true_k=to_k,
                    sec_to_true_k=sec,
                    passes_to_true_k=passes,
                )
            )
    rows.append(
        dict(
            setting="paper",
            method="bcirl",
            trial=0,
            ari=1.0,
            iterations_to_true_k=1,
            sec_to_true_k=1.0,
            passes_to_true_k=1,
        )
    )
    got = head_to_head(pd.DataFrame(rows))
    assert got.to_dict("records") == [
        {
            "setting": "ten",
            "method": "dpm-birl",
            "against": "bcirl",
            "trials": 5,
            "higher_ari": 2,  # trials 1 and 3
            "equal_ari": 2,  # trials 0 and 4
            "lower_ari": 1,  # trial 2
            "only_found_k": 1,  # trial 1
            "only_other_found_k": 1,  # trial 2
            "both_found_k": 2,  # trials 0 and 3
            "fewer_seconds": 1,  # trial 0
            "fewer_passes": 1,  # trial 3
        }
    ]
    assert head_to_head(pd.DataFrame(rows[-1:])).empty  # never ran together
    text = report_markdown(
        GridworldConfig(),
        summarise(
            pd.DataFrame(rows).assign(
                oracle_ari=1.0, planted_margin=1.0, purity=1.0, sec_per_iter=1.0
            )
        ),
        pd.DataFrame(rows),
        [],
        got,
    )
    assert "## Where DPM-BIRL wins" in text
