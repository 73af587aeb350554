"""The benchmark scripts without tests of their own run end to end.

Each runs as its users run it (``python benchmarks/NAME.py ...``), on the
tests' small scripted dataset and the smallest settings, and its output is
checked for what the script exists to say. A script the library moved away
from fails here rather than in the hands of the next person to measure.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(script: str, *args: object) -> str:
    """The script's stdout, run in the current folder (the test's own)."""
    result = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / script), *map(str, args)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    return result.stdout


def _json(text: str) -> dict:
    return json.loads(text[text.index("{") :])


def test_ab_kernels_against_this_checkout_is_bitwise_equal():
    out = _json(_run("ab_kernels.py", ROOT / "bcirl" / "_kernels.py", "--rounds", "1"))
    flat = json.dumps(out)
    assert '"bitwise_equal": true' in flat and '"bitwise_equal": false' not in flat
    assert re.search(r'"max_relative_difference": 0\.0\b', flat)


def test_iteration_cost_reports_the_ratios(scripted_dataset):
    out = _run("iteration_cost.py", scripted_dataset.path, "--repeats", "1")
    ratio = re.search(r"EM iteration / MaxEnt gradient: ([\d.]+)", out)
    assert ratio is not None and float(ratio.group(1)) > 0
    assert "demonstrations)" in out and "partition search" in out


def test_kinematic_scale_copies_the_dataset_and_reports_peak_memory(
    scripted_dataset,
):
    out = _json(_run("kinematic_scale.py", scripted_dataset.path, "--copies", "2"))
    assert out["demonstrations"] == 2 * 6  # the dataset's 6 episodes, twice
    peaks = [out[k] for k in out if k.startswith("peak_mib_")]
    assert len(peaks) == 4 and all(p > 0 for p in peaks)
    assert out["peak_mib_hessian"] >= out["peak_mib_dataset"]  # a running peak


def test_threads_estep_is_bitwise_the_same_on_one_and_two_threads(scripted_dataset):
    import numba

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("numba has one thread")
    out = _json(_run("threads_estep.py", scripted_dataset.path, "--rounds", "1"))
    # the script asserts equal log-likelihoods and policies before it reports
    assert out["bitwise_equal"] is True
    assert out["n_demos"] == 6 and out["styles"] == ["aggressive", "evasive"]
    assert set(out["seconds_median"]) == {"one", "two_balanced", "two_contiguous"}
    assert out["speedup_balanced_best"] > 0 and out["speedup_contiguous_best"] > 0


def test_library_threads_keeps_the_rewards(scripted_dataset):
    out = _run("library_threads.py", scripted_dataset.path, "--rounds", "1")
    assert "same rewards, bit for bit: True" in out


def test_bench_generate_runs_every_step_of_both_in_the_same_episodes():
    out = _json(
        _run("bench_generate.py", "--episodes", 2, "--workers", 1, "--cpu-episodes", 1)
    )
    assert out["episodes"] == 2 and out["other_vehicles"] == 30
    # 400 steps of 0.1 s and the start: no ego reaches the 1300 m course's end
    assert out["recorded_ego_samples"] == [401]
    assert out["status_counts"] == {"failed": 2}
    for key in ("generate_s_per_episode", "bare_sumo_s_per_episode"):
        assert out[key] > 0
    ratio = out["generate_s_per_episode"] / out["bare_sumo_s_per_episode"]
    assert out["ratio_generate_to_bare"] == pytest.approx(ratio, rel=1e-2)


def test_bench_highway_runs_the_same_episodes_in_both_simulators():
    out = _json(
        _run("bench_highway.py", "--episodes", 2, "--workers", 1, "--cpu-episodes", 1)
    )
    for sim in ("highway_env", "sumo"):
        assert out[f"{sim}_ego_samples"] == [401]
        assert out[f"{sim}_status_counts"] == {"failed": 2}
    # the same traffic in both: every vehicle at every sample
    assert out["highway_env_trajectory_rows"] == out["sumo_trajectory_rows"] > 0
    ratio = out["highway_env_per_episode_s"] / out["sumo_per_episode_s"]
    assert out["wall_ratio_highway_env_to_sumo"] == pytest.approx(ratio, rel=1e-2)


def test_sharded_fit_is_the_local_fit_bit_for_bit(scripted_dataset):
    out = _run("sharded.py", scripted_dataset.path, "--workers", 2)
    assert "same fit bit for bit: True" in out
    trips = re.search(r"sharded over 2 Ray workers: (\d+) round trips", out)
    assert trips is not None and int(trips.group(1)) > 0
    assert "(6 demonstrations)" in out


def test_laplace_check_scores_the_partitions_both_ways(scripted_dataset):
    out = _run("laplace_check.py", scripted_dataset.path, "--samples", 200, "-q")
    rows = {}
    for line in out.splitlines()[1:]:
        parts = line.split()
        name = "one reward" if "one reward" in line else "true styles"
        rows[name] = [float(x) for x in parts[-5:]]  # clusters .. min ESS
    assert set(rows) == {"true styles", "one reward"}  # two styles: no merges
    for _, laplace, importance, difference, ess in rows.values():
        assert difference == pytest.approx(importance - laplace, abs=0.02)
        assert abs(difference) < 5 and 1 <= ess <= 200
    assert rows["one reward"][0] == 1 and rows["true styles"][0] == 2


@pytest.fixture(autouse=True)
def _no_stray_output(tmp_path, monkeypatch):
    """The scripts write only to stdout: run them where a stray file shows."""
    monkeypatch.chdir(tmp_path)
    yield
    assert list(tmp_path.iterdir()) == []
