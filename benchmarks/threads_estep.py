"""The E-step's pair evaluation of a real dataset on 1 and 2 threads.

Grids a dataset folder (for example the one ``bcirl reproduce driving-sumo``
leaves in its results folder) into the MDP the fit uses by default
(``--mdp``, ``--features``: :class:`analysis.config.FitConfig`) and times
what one nonparametric E-step evaluates: every demonstration under
``--clusters`` rewards (drawn as fresh ones are), log-likelihoods and kept
policies. Three timings per round, in one process: one thread; two threads
with pairs split by reachable work (the library's split); two threads with
contiguous chunks (the split before it). Reports medians of wall-clock
seconds and of the per-round speed-ups, the speed-ups of the fastest rounds
(what the threads can do where nothing else runs: on one 2-core virtual
machine, three runs on each of three driving-sumo datasets gave balanced
medians of 1.23 to 1.94 and fastest rounds of 1.64 to 1.98), and checks
that the three give bitwise equal results.

    NUMBA_NUM_THREADS=2 python benchmarks/threads_estep.py results/driving-sumo/dataset
"""

from __future__ import annotations

import argparse
import json
import time

import numba
import numpy as np

from analysis.bench import thread_split
from analysis.config import FitConfig
from bcirl import softvi
from bcirl.driving.dataset import read_dataset
from bcirl.driving.mdps import grid_any


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset")
    parser.add_argument("--mdp", default=FitConfig().mdp)
    parser.add_argument("--features", default=FitConfig().feature_set)
    parser.add_argument("--clusters", type=int, default=3)
    parser.add_argument("--rounds", type=int, default=7)
    args = parser.parse_args()
    if numba.config.NUMBA_NUM_THREADS < 2:
        raise SystemExit("needs NUMBA_NUM_THREADS >= 2")
    gridded = grid_any(read_dataset(args.dataset), args.mdp, args.features)
    batch, demos = gridded.batch, gridded.demos
    rng = np.random.default_rng(0)
    thetas = rng.normal(0.0, 0.5, size=(args.clusters, batch.n_features))

    def e_step(threads: int, contiguous: bool) -> softvi.PairEvaluation:
        numba.set_num_threads(threads)
        softvi._FORCE[0] = "parallel" if threads > 1 else "serial"
        softvi._CONTIGUOUS[0] = contiguous
        try:
            return softvi.evaluate_pairs(
                batch, thetas, demos=demos, want_features=False, keep_policies=True
            )
        finally:
            softvi._FORCE[0] = None
            softvi._CONTIGUOUS[0] = False

    runs = {"one": (1, False), "two_balanced": (2, False), "two_contiguous": (2, True)}
    results = {name: e_step(*how) for name, how in runs.items()}  # compile
    for name in ("two_balanced", "two_contiguous"):
        assert np.array_equal(results[name].loglik, results["one"].loglik)
        assert np.array_equal(results[name].policies.pi, results["one"].policies.pi)
    times: dict[str, list[float]] = {name: [] for name in runs}
    for _ in range(args.rounds):
        for name, how in runs.items():
            t0 = time.perf_counter()
            e_step(*how)
            times[name].append(time.perf_counter() - t0)
    one = np.array(times["one"])
    counts = batch.reachable_counts()
    labels = gridded.styles if hasattr(gridded, "styles") else None
    out = {
        "n_demos": batch.n_mdps,
        "n_clusters": args.clusters,
        "reachable_rows": int(counts.sum()),
        "reachable_rows_min_max": [int(counts.min()), int(counts.max())],
        "seconds_median": {k: float(np.median(v)) for k, v in times.items()},
        "speedup_balanced_median": float(
            np.median(one / np.array(times["two_balanced"]))
        ),
        "speedup_contiguous_median": float(
            np.median(one / np.array(times["two_contiguous"]))
        ),
        "speedup_balanced_best": float(one.min() / min(times["two_balanced"])),
        "speedup_contiguous_best": float(one.min() / min(times["two_contiguous"])),
        "bitwise_equal": True,
        "split": thread_split(batch, args.clusters),
    }
    if labels is not None:
        out["styles"] = sorted(set(map(str, labels)))
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
