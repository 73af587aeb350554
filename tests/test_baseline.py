"""analysis.baseline: the statistics by hand, the BIC choice, and the baseline's
way through the run folder into the report."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from analysis.baseline import (
    MAX_COMPONENTS,
    STATISTIC_NAMES,
    THW_CAP_S,
    demo_statistics,
    fit_baseline,
    statistics_baseline,
)
from analysis.metrics import cluster_scores
from analysis.pipeline import fit_gridded
from analysis.report import write_report
from analysis.run_folder import load_run, save_run
from analysis.tables import BASELINE_SUMMARY_KEYS, baseline_comparison

DT_S = 0.1
LENGTH_M = 5.0


def _rows(episode_id: str, vehicle_id: str, t, x, lane, speed, is_ego=False):
    """Trajectory rows of one vehicle (scalars broadcast over the times ``t``)."""
    t = np.asarray(t, dtype=np.float64)
    return pd.DataFrame(
        {
            "episode_id": episode_id,
            "t": t,
            "vehicle_id": vehicle_id,
            "is_ego": is_ego,
            "x": np.broadcast_to(x, t.shape).astype(np.float64),
            "y": 0.0,
            "lane": np.broadcast_to(lane, t.shape).astype(np.int64),
            "speed": np.broadcast_to(speed, t.shape).astype(np.float64),
            "heading": 0.0,
            "length": LENGTH_M,
            "width": 2.0,
        }
    )


def _following() -> pd.DataFrame:
    """Episode ``follow``: the ego 20 m (centres) behind a leader, both 10 m/s.

    Distractors: a farther car ahead in the same lane, a closer one ahead in
    the next lane, one behind in the same lane. 21 samples, 2 s, lane 1.
    """
    t = DT_S * np.arange(21)
    return pd.concat(
        [
            _rows("follow", "ego", t, 100 + 10 * t, 1, 10.0, is_ego=True),
            _rows("follow", "lead", t, 120 + 10 * t, 1, 10.0),
            _rows("follow", "far", t, 160 + 10 * t, 1, 10.0),
            _rows("follow", "beside", t, 105 + 10 * t, 2, 10.0),
            _rows("follow", "behind", t, 90 + 10 * t, 1, 10.0),
        ]
    )


def _accelerating() -> pd.DataFrame:
    """Episode ``accel``: alone, speeds 0..10 m/s at 2 m/s^2, lanes 0,1,1,..,0.

    11 samples 0.5 s apart; the lane changes twice, x goes 0 -> 25 m.
    """
    t = 0.5 * np.arange(11)
    speed = 2.0 * t
    x = t**2  # x = a t^2 / 2
    lane = np.where((t > 0) & (t < 5), 1, 0)
    return _rows("accel", "ego", t, x, lane, speed, is_ego=True)


def test_statistics_against_hand_computed_values() -> None:
    traj = pd.concat([_accelerating(), _following()], ignore_index=True)
    stats = demo_statistics(traj, ["follow", "accel"])
    assert list(stats.index) == ["follow", "accel"]
    assert tuple(stats.columns) == STATISTIC_NAMES
    follow, accel = stats.loc["follow"], stats.loc["accel"]
    # the gap is 20 - 5/2 - 5/2 = 15 m at 10 m/s: 1.5 s throughout
    assert follow["thw_p10"] == pytest.approx(1.5)
    assert follow["thw_p50"] == pytest.approx(1.5)
    assert follow[["speed_p10", "speed_p50", "speed_p90"]].tolist() == [10.0] * 3
    assert follow["lane_changes_per_km"] == 0.0
    assert follow["accel_rms"] == pytest.approx(0.0, abs=1e-9)
    # speeds 0, 1, ..., 10 m/s: the percentiles are the values themselves
    assert accel["speed_p10"] == pytest.approx(1.0)
    assert accel["speed_p50"] == pytest.approx(5.0)
    assert accel["speed_p90"] == pytest.approx(9.0)
    assert accel["accel_rms"] == pytest.approx(2.0)
    assert accel["lane_changes_per_km"] == pytest.approx(2 / 0.025)
    # never a leader: the cap
    assert accel["thw_p10"] == accel["thw_p50"] == THW_CAP_S


def test_headway_percentiles_skip_slow_samples_and_cap() -> None:
    # leader 20 m ahead (gap 15 m); ego speeds 0 (skipped), 1, 3, 5, 10, 15 m/s
    t = DT_S * np.arange(6)
    speed = np.array([0.0, 1.0, 3.0, 5.0, 10.0, 15.0])
    traj = pd.concat(
        [
            _rows("e", "ego", t, 0.0, 0, speed, is_ego=True),
            _rows("e", "lead", t, 20.0, 0, 0.0),
        ]
    )
    stats = demo_statistics(traj, ["e"]).loc["e"]
    # headways 15 (capped to 10), 5, 3, 1.5, 1 s
    expected = np.minimum([15.0, 5.0, 3.0, 1.5, 1.0], THW_CAP_S)
    assert stats["thw_p10"] == pytest.approx(np.percentile(expected, 10))
    assert stats["thw_p50"] == pytest.approx(3.0)


def test_other_vehicles_at_other_times_are_interpolated_within_their_span() -> None:
    t = DT_S * np.arange(21)  # the ego at 0, 0.1, ..., 2 s
    # the leader is sampled half a step off the ego, from 1.05 s to 1.95 s:
    # at the ego's times 1.1 .. 1.9 s (9 samples) its centre is 20 m ahead
    t_lead = DT_S * (np.arange(10, 20) + 0.5)
    traj = pd.concat(
        [
            _rows("e", "ego", t, 10 * t, 0, 10.0, is_ego=True),
            _rows("e", "lead", t_lead, 20 + 10 * t_lead, 0, 10.0),
            # 15 m ahead (gap 10 m, 1 s) at 0 .. 0.2 s only: absent afterwards,
            # not extrapolated (it would then be the leader throughout)
            _rows("e", "gone", t[:3], 15 + 10 * t[:3], 0, 10.0),
        ]
    )
    stats = demo_statistics(traj, ["e"]).loc["e"]
    # headways: 1 s three times, then 1.5 s nine times
    assert stats["thw_p10"] == pytest.approx(1.0)
    assert stats["thw_p50"] == pytest.approx(1.5)
    # a car 9 m ahead (gap 4 m) in the next lane is ignored ...
    closer = _rows("e", "near", t_lead, 9 + 10 * t_lead, 1, 10.0)
    again = demo_statistics(pd.concat([traj, closer]), ["e"]).loc["e"]
    assert again["thw_p50"] == pytest.approx(1.5)
    # ... but in the ego's lane it is the leader: 0.4 s nine times
    closer["lane"] = 0
    nearer = demo_statistics(pd.concat([traj, closer]), ["e"]).loc["e"]
    assert nearer["thw_p10"] == pytest.approx(0.4)
    assert nearer["thw_p50"] == pytest.approx(0.4)


def test_statistics_refuse_bad_input() -> None:
    traj = _following()
    with pytest.raises(ValueError, match="unique"):
        demo_statistics(traj, ["follow", "follow"])
    with pytest.raises(ValueError, match="empty"):
        demo_statistics(traj, [])
    with pytest.raises(ValueError, match="at least 2 samples"):
        demo_statistics(traj, ["follow", "missing"])
    with pytest.raises(ValueError, match="column"):
        demo_statistics(traj.drop(columns="length"), ["follow"])


def _groups(rng: np.random.Generator, n_per: int, separation: float) -> np.ndarray:
    """``[2 n_per, 7]`` two Gaussian groups ``separation`` std apart on axes 0-2.

    (As driving styles differ in speed, headway and lane changes at once; a
    single axis 12 std apart does not pay for a second full covariance in 7
    dimensions at 50 demonstrations, and BIC rightly keeps one component.)
    """
    x = rng.normal(size=(2 * n_per, len(STATISTIC_NAMES)))
    x[n_per:, :3] += separation
    return x


@pytest.mark.parametrize("data_seed", range(5))
def test_bic_finds_two_separated_groups(data_seed: int) -> None:
    stats = _groups(np.random.default_rng(data_seed), 25, separation=12.0)
    truth = np.repeat([0, 1], 25)
    res = fit_baseline(stats, seed=0)
    assert res.n_components == 2
    assert res.bic.shape == (min(MAX_COMPONENTS, 50 // 8),)
    assert np.argmin(res.bic) == 1
    assert cluster_scores(truth, res.labels)["ari"] == 1.0


@pytest.mark.parametrize("data_seed", range(5))
def test_bic_keeps_one_blob_whole(data_seed: int) -> None:
    stats = _groups(np.random.default_rng(100 + data_seed), 25, separation=0.0)
    res = fit_baseline(stats, seed=0)
    assert res.n_components == 1
    assert (res.labels == 0).all()


def test_same_seed_same_labels_numbered_by_size(rng) -> None:
    third = rng.normal(size=(20, 7))
    third[:, :3] -= 12.0
    stats = np.vstack([_groups(rng, 25, 12.0), third])
    a, b = fit_baseline(stats, seed=3), fit_baseline(stats, seed=3)
    np.testing.assert_array_equal(a.labels, b.labels)
    np.testing.assert_array_equal(a.bic, b.bic)
    assert a.n_components == 3
    sizes = np.bincount(a.labels)
    assert sizes.tolist() == [25, 25, 20]


def test_constant_columns_and_tiny_data(rng) -> None:
    stats = _groups(rng, 25, 12.0)
    with_constant = stats.copy()
    with_constant[:, 3] = 7.0  # e.g. a lane-change rate of 0 everywhere
    a = fit_baseline(stats[:, [0, 1, 2, 4, 5, 6]], seed=0, names=list("abcdef"))
    b = fit_baseline(with_constant, seed=0)
    np.testing.assert_array_equal(a.labels, b.labels)
    # all constant, or too few demonstrations for a second full covariance
    flat = fit_baseline(np.ones((5, 7)), seed=0)
    assert flat.n_components == 1 and flat.labels.tolist() == [0] * 5
    one = fit_baseline(stats[:1], seed=0)
    assert one.n_components == 1 and one.labels.tolist() == [0]
    few = fit_baseline(stats[[0, 1, 2, 30, 31, 32]], seed=0)
    assert few.bic.shape == (1,) and few.n_components == 1
    with pytest.raises(ValueError, match="non-finite"):
        fit_baseline(np.full((3, 7), np.nan))
    with pytest.raises(ValueError, match="names"):
        fit_baseline(stats[:, :2])


def _toy_baseline(toy, perfect: bool):
    """A baseline for the toy's demonstrations: its styles exactly, or one cluster."""
    n = len(toy.episode_ids)
    left = np.array([s == "left" for s in toy.styles], dtype=np.float64)
    stats = np.random.default_rng(0).normal(size=(n, 2))
    if perfect:
        stats += 50.0 * left[:, None]
    res = fit_baseline(stats, seed=0, names=("a", "b"))
    assert res.n_components == (2 if perfect else 1)
    return res


def test_the_baseline_round_trips_through_the_run_folder(tmp_path, toy) -> None:
    out = fit_gridded(toy, "maxent", max_iter=3)
    assert out.gmm_baseline is None  # no dataset, no baseline
    gmm = _toy_baseline(toy, perfect=True)
    save_run(tmp_path / "run", replace(out, gmm_baseline=gmm), {"dataset": None})
    got = load_run(tmp_path / "run").outcome.gmm_baseline
    assert got is not None
    np.testing.assert_array_equal(got.labels, gmm.labels)
    np.testing.assert_array_equal(got.bic, gmm.bic)
    np.testing.assert_array_equal(got.statistics, gmm.statistics)
    assert (got.n_components, got.statistic_names, got.seed) == (
        2,
        gmm.statistic_names,
        0,
    )
    fit = json.loads((tmp_path / "run" / "fit.json").read_text())
    assert fit["gmm_baseline"]["n_components"] == 2
    assert sorted(fit["gmm_baseline"]["cluster_sizes"]) == [8, 8]
    # a run folder without it (older, or a fit without a dataset) loads
    save_run(tmp_path / "old", out, {"dataset": None})
    assert "gmm_baseline" not in json.loads((tmp_path / "old" / "fit.json").read_text())
    assert load_run(tmp_path / "old").outcome.gmm_baseline is None


def test_the_report_sets_the_baseline_beside_the_model(tmp_path, toy) -> None:
    out = fit_gridded(toy, "maxent", max_iter=3)  # one cluster: ARI 0
    save_run(tmp_path / "a", replace(out, gmm_baseline=_toy_baseline(toy, True)), {})
    summary = write_report(tmp_path / "a")
    assert summary["baseline_n_clusters"] == 2
    assert summary["baseline_purity"] == 1.0 and summary["baseline_ari"] == 1.0
    assert summary["baseline_nmi"] == pytest.approx(1.0)
    assert json.loads((tmp_path / "a" / "summary.json").read_text()) == summary
    report = (tmp_path / "a" / "report.md").read_text()
    assert "| baseline_ari | 1 |" in report.replace("1.0 ", "1 ")
    assert "| statistics baseline (GMM) | 2 |" in report
    assert "MaxEnt IRL's ARI (0.000) is below the baseline's (1.000)." in report
    scores = pd.read_csv(tmp_path / "a" / "tables" / "scores.csv")
    assert scores["clustering"].tolist() == ["MaxEnt IRL", "statistics baseline (GMM)"]

    save_run(tmp_path / "b", replace(out, gmm_baseline=_toy_baseline(toy, False)), {})
    summary = write_report(tmp_path / "b")
    assert summary["baseline_ari"] == 0.0
    report = (tmp_path / "b" / "report.md").read_text()
    assert "is equal to the baseline's (0.000)." in report

    save_run(tmp_path / "c", out, {})  # no baseline: no baseline lines
    summary = write_report(tmp_path / "c")
    assert not set(BASELINE_SUMMARY_KEYS) & set(summary)
    report = (tmp_path / "c" / "report.md").read_text()
    assert "statistics baseline" not in report and "baseline_" not in report


def test_baseline_comparison() -> None:
    assert baseline_comparison({"ari": 0.8, "baseline_ari": 0.4}) == "above"
    assert baseline_comparison({"ari": 0.4, "baseline_ari": 0.8}) == "below"
    assert baseline_comparison({"ari": 0.5, "baseline_ari": 0.5}) == "equal to"
    assert baseline_comparison({"ari": None, "baseline_ari": None}) is None
    assert baseline_comparison({"ari": 0.5}) is None


def test_statistics_baseline_is_the_fit_of_the_statistics() -> None:
    traj = pd.concat([_accelerating(), _following()], ignore_index=True)
    res = statistics_baseline(traj, ["accel", "follow"], seed=5)
    stats = demo_statistics(traj, ["accel", "follow"])
    np.testing.assert_array_equal(res.statistics, stats.to_numpy())
    assert res.statistic_names == STATISTIC_NAMES and res.seed == 5
    assert res.n_components == 1  # two demonstrations: one component only
