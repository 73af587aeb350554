"""Memory and time of the kinematic MDP at scale: a dataset copied N times.

The dataset's episodes are repeated ``--copies`` times under new episode
ids, gridded with the fit's defaults (``FitConfig().gridding()``), and the
heavy steps of a fit run once on the batch: the causal log-likelihood
gradient of ``--clusters`` random rewards (what every L-BFGS evaluation of
the M-step and of MaxEnt computes) and the causal Hessian of one (the
Laplace evidence). Each step reports the process's peak resident memory
after it (``getrusage``, so run one size per process) and its seconds.

    PYTHONPATH=. python benchmarks/kinematic_scale.py DATASET --copies 400
"""

from __future__ import annotations

import argparse
import json
import resource
import time
from dataclasses import replace

import numpy as np
import pandas as pd

from analysis.config import FitConfig
from bcirl.causal import causal_hessian_terms, causal_terms
from bcirl.driving.dataset import Dataset, read_dataset
from bcirl.driving.mdps import grid_any


def _peak_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def copied(data: Dataset, copies: int) -> Dataset:
    """``data``'s episodes ``copies`` times, each copy under new episode ids."""
    ids = data.episodes["episode_id"]
    step = int(ids.max()) + 1 if pd.api.types.is_integer_dtype(ids.dtype) else None

    def shifted(table: pd.DataFrame, k: int) -> pd.DataFrame:
        table = table.copy()
        if step is None:
            table["episode_id"] = table["episode_id"].astype(str) + f"~{k}"
        else:
            table["episode_id"] = table["episode_id"] + k * step
        return table

    def repeat(table: pd.DataFrame, keys: list[str]) -> pd.DataFrame:
        out = pd.concat([shifted(table, k) for k in range(copies)], ignore_index=True)
        return out.sort_values(keys, kind="stable", ignore_index=True)

    return replace(
        data,
        trajectories=repeat(data.trajectories, ["episode_id", "t", "vehicle_id"]),
        episodes=repeat(data.episodes, ["episode_id"]),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset")
    parser.add_argument("--copies", type=int, default=64)
    parser.add_argument("--clusters", type=int, default=2)
    args = parser.parse_args()
    data = copied(read_dataset(args.dataset), args.copies)
    out = {"peak_mib_dataset": _peak_mib()}
    t0 = time.perf_counter()
    gridded = grid_any(data, **FitConfig().gridding())
    batch, demos = gridded.batch, gridded.demos
    del data, gridded
    out.update(
        demonstrations=batch.n_mdps,
        windows=batch.n_windows,
        indicator_mib=batch.features.indicator.nbytes / 2**20,
        gridding_s=time.perf_counter() - t0,
        peak_mib_gridding=_peak_mib(),
    )
    rng = np.random.default_rng(0)
    thetas = rng.normal(size=(args.clusters, batch.n_features)) * 0.3
    t0 = time.perf_counter()
    causal_terms(batch, demos, thetas)
    out.update(gradient_s=time.perf_counter() - t0, peak_mib_gradient=_peak_mib())
    t0 = time.perf_counter()
    causal_hessian_terms(batch, demos, thetas[0])
    out.update(hessian_s=time.perf_counter() - t0, peak_mib_hessian=_peak_mib())
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
