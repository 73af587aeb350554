"""``bcirl bench``: its figures are consistent, and bad sizes exit with 2."""

from __future__ import annotations

import json

import numba
import pytest

from analysis.cli import main


def test_bench_prints_consistent_figures(capsys):
    threads = numba.get_num_threads()
    args = ["bench", "--n-mdps", "4", "--n-cells", "12", "--horizon", "15"]
    assert main(args + ["--iterations", "2", "--reference-pairs", "1"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert numba.get_num_threads() == threads  # restored after the one-thread run
    assert out["n_pairs"] == 4 * 4  # 3 planted clusters plus the fresh one
    assert 0.0 < out["reachable_share"] <= 1.0
    for part in ("soft_vi", "forward"):
        fig = out[part]
        assert fig["seconds"] > 0.0 and fig["actual_updates_per_s"] > 0.0
        # effective counts every state of every step, actual the reachable ones
        assert fig["effective_updates_per_s"] * out["reachable_share"] == (
            pytest.approx(fig["actual_updates_per_s"])
        )
    ref, ratios = out["reference"], out["ratios"]
    assert ratios["soft_vi_actual_vs_reference"] == pytest.approx(
        out["soft_vi"]["actual_updates_per_s"] / ref["soft_vi_updates_per_s"]
    )
    assert ratios["sec_per_iter_reference_vs_bcirl"] == pytest.approx(
        ref["sec_per_iter_estimate"] / out["bcirl"]["sec_per_iter"]
    )
    assert out["bcirl"]["sec_per_iter"] > 0.0


def test_bench_bad_sizes_exit_2(capsys):
    assert main(["bench", "--horizon", "0"]) == 2
    assert "--horizon must be >= 1" in capsys.readouterr().err
