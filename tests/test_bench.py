"""``analysis.bench`` and ``bcirl bench``: the work its figures count; bad sizes."""

from __future__ import annotations

import itertools
import json
import tomllib
from dataclasses import replace
from pathlib import Path

import numba
import numpy as np
import pytest

import analysis.bench as bench
from analysis.bench import BenchConfig, run_bench, synthetic_problem
from analysis.cli import main
from bcirl.driving.grid import DrivingGrid, cell_to_lane_x
from bcirl.driving.road import N_ACTIONS, N_LANES
from benchmarks.peer import SIMULATORS, requirements

SMALL = BenchConfig(
    n_mdps=4, n_cells=12, horizon=15, bcirl_iterations=2, reference_pairs=1
)


def reachable_updates(cfg: BenchConfig) -> int:
    """State-action updates of one cluster over all MDPs, counted on the road.

    Every action pair ``(dx, dlane)`` in ``{0, 1} x {-1, 0, 1}`` exists and
    staying put always has positive probability, so from ``(lane0, 0)`` the
    cells reachable at step ``t`` are the columns ``0..min(t, goal)`` times
    the lanes within ``t`` of ``lane0`` (the goal column is absorbing, but
    it is entered with at most ``t`` lane changes behind).
    """
    grid = DrivingGrid(n_cells=cfg.n_cells, n_lanes=cfg.n_lanes)
    lanes, columns = cell_to_lane_x(grid, synthetic_problem(cfg)[0].start_state)
    assert np.all(columns == 0)
    total = 0
    for lane0, t in itertools.product(lanes, range(cfg.horizon)):
        n_columns = min(t, grid.goal_column) + 1
        n_near = sum(abs(lane - lane0) <= t for lane in range(cfg.n_lanes))
        total += n_columns * n_near * N_ACTIONS
    return total


class _OneSecondClock:
    """``time`` stand-in whose clock advances 1 s per reading."""

    def __init__(self) -> None:
        self._now = 0.0

    def perf_counter(self) -> float:
        self._now += 1.0
        return self._now


def test_bench_counts_the_work_it_times(monkeypatch):
    # with every timed interval 1 s long, each rate is the work counted
    monkeypatch.setattr(bench, "time", _OneSecondClock())
    out = run_bench(SMALL)
    n_clusters = SMALL.n_clusters + 1  # the planted ones and the fresh one
    n_states = SMALL.n_lanes * SMALL.n_cells
    per_pair = SMALL.horizon * n_states * N_ACTIONS  # every state of every step
    actual = n_clusters * reachable_updates(SMALL)
    effective = n_clusters * SMALL.n_mdps * per_pair
    assert (out["n_states"], out["n_actions"]) == (n_states, N_ACTIONS)
    assert out["n_pairs"] == n_clusters * SMALL.n_mdps
    assert 0 < actual < effective
    assert out["reachable_share"] == pytest.approx(actual / effective)
    for part in ("soft_vi", "forward"):
        assert out[part]["seconds"] == 1.0
        assert out[part]["actual_updates_per_s"] == actual
        assert out[part]["effective_updates_per_s"] == effective
    # the kept policies: one float per reachable (t, s, a) of every pair
    assert out["memory"]["policy_store_mib"] == actual * 8 / 2**20
    assert out["memory"]["peak_rss_mib"] > out["memory"]["policy_store_mib"]
    ref = out["reference"]
    assert ref["soft_vi_updates_per_s"] == per_pair  # the dense reference
    assert ref["forward_updates_per_s"] == per_pair
    ratios = out["ratios"]
    assert ratios["soft_vi_actual_vs_reference"] == pytest.approx(actual / per_pair)
    assert ratios["soft_vi_effective_vs_reference"] == pytest.approx(
        effective / per_pair
    )
    assert ratios["forward_effective_vs_reference"] == pytest.approx(
        effective / per_pair
    )
    # a BCIRL iteration's pair work, one pair and 1 s at a time: every MDP
    # against every cluster and a fresh draw, then its own cluster's solve
    # and forward pass
    mean_clusters = out["bcirl"]["mean_clusters"]
    assert 1.0 <= mean_clusters <= SMALL.n_mdps
    assert ref["sec_per_iter_estimate"] == pytest.approx(
        SMALL.n_mdps * (mean_clusters + 1) + 2 * SMALL.n_mdps
    )


def test_bench_prints_figures_of_a_one_thread_run(capsys):
    threads = numba.get_num_threads()
    args = ["bench", "--n-mdps", "4", "--n-cells", "12", "--horizon", "15"]
    assert main(args + ["--iterations", "2", "--reference-pairs", "1"]) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    # its stages on stderr, the last one finished
    err = captured.err.replace("\r", "\n")
    assert "bench: problem:   0%" in err and "bench: reference: 100%" in err
    assert numba.get_num_threads() == threads  # restored after the one-thread run
    n_clusters = SMALL.n_clusters + 1
    effective = n_clusters * SMALL.n_mdps * SMALL.horizon * out["n_states"] * N_ACTIONS
    assert out["reachable_share"] == pytest.approx(
        n_clusters * reachable_updates(SMALL) / effective
    )
    for part in ("soft_vi", "forward"):
        fig = out[part]
        assert fig["seconds"] > 0.0
        assert fig["effective_updates_per_s"] * fig["seconds"] == pytest.approx(
            effective
        )
    assert out["bcirl"]["sec_per_iter"] > 0.0
    assert all(v > 0.0 for v in out["ratios"].values())


def test_bench_bad_sizes_exit_2(capsys):
    assert main(["bench", "--horizon", "0"]) == 2
    assert "--horizon must be >= 1" in capsys.readouterr().err


def test_bench_quiet_prints_the_figures_alone(capsys):
    args = ["bench", "--n-mdps", "2", "--n-cells", "10", "--horizon", "8", "--quiet"]
    assert main(args + ["--iterations", "1", "--reference-pairs", "1"]) == 0
    captured = capsys.readouterr()
    assert captured.err == "" and json.loads(captured.out)["bcirl"]["sec_per_iter"] > 0


@pytest.mark.slow
def test_bench_scaling_tables_at_a_tiny_size(capsys):
    # one point per table (each runs in a fresh process of its own)
    args = ["bench", "--scaling", "--n-mdps", "2", "--n-cells", "8", "-q"]
    args += ["--demonstrations", "3", "--courses-m", "30", "--clusters", "1"]
    assert main(args + ["--scaling-iterations", "1", "--no-cold-start"]) == 0
    out = json.loads(capsys.readouterr().out)
    (demos,) = out["demonstrations"]
    assert demos["n_mdps"] == 3 and demos["n_states"] == 8 * N_LANES
    (course,) = out["course"]
    assert course["course_m"] == 30.0 and course["n_states"] == 6 * N_LANES
    assert course["horizon"] == round(6 * BenchConfig().horizon / BenchConfig().n_cells)
    (clusters,) = out["clusters"]
    assert clusters["n_clusters"] == 1 and demos["n_clusters"] == 4
    # the shorter road (and horizon) of the course point has fewer rows
    assert clusters["reachable_rows"] > course["reachable_rows"] > 0
    for point in out["demonstrations"] + out["course"] + out["clusters"]:
        assert point["iterations"] == 1 and point["sec_per_iter"] > 0
        assert point["peak_rss_mib"] > 10  # a Python process with numpy, numba
    assert out["cold_start"] == {"skipped": "not asked for"}
    threads = out["threads"]
    if numba.config.NUMBA_NUM_THREADS < 2:
        assert "one thread" in threads["skipped"]
    else:
        assert threads["speedup"] == pytest.approx(
            threads["one_thread_s"] / threads["two_threads_s"]
        )
        assert (
            threads["reachable_rows_small_half"] < threads["reachable_rows_large_half"]
        )
    if "skipped" in out["peer"]:
        assert "imitation" in out["peer"]["skipped"]


@pytest.mark.parametrize(
    ("flag", "value", "message"),
    [
        ("--demonstrations", "0,5", "--demonstrations values must be > 0"),
        ("--courses-m", "far", "--courses-m must be comma-separated numbers"),
        ("--scaling-iterations", "0", "--scaling-iterations must be >= 1"),
    ],
)
def test_bench_scaling_bad_sizes_exit_2(capsys, flag, value, message):
    assert main(["bench", "--scaling", flag, value]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_thread_split_by_work_beats_contiguous_chunks_on_uneven_mdps():
    batch, _, _ = synthetic_problem(replace(SMALL, n_mdps=6))
    uneven = bench._uneven(batch)  # the first 3 MDPs a third as long
    split = bench.thread_split(uneven, 2)
    total = 2 * int(uneven.reachable_counts().sum())
    for name in ("balanced", "contiguous"):
        rows = split[name]["rows_per_thread"]
        assert sum(rows) == total
        assert split[name]["speedup_cap"] == total / max(rows)
    # contiguous: the 3 short MDPs on one thread, the 3 long on the other
    assert split["contiguous"]["speedup_cap"] < 1.5
    assert split["balanced"]["speedup_cap"] > split["contiguous"]["speedup_cap"]


def test_the_peer_environment_gets_every_dependency_but_the_simulators():
    pyproject = Path(__file__).resolve().parents[1] / "pyproject.toml"
    deps = tomllib.loads(pyproject.read_text())["project"]["dependencies"]
    got = requirements()
    assert not any(d.startswith(SIMULATORS) for d in got)
    assert set(deps) - set(got) == {d for d in deps if d.startswith(SIMULATORS)}
    assert any(d.startswith("numba") for d in got)
    assert any(d.startswith("highway-env") for d in deps)  # what peer leaves out
