"""A/B timing of the soft-VI kernels against another checkout's, in one process.

On a shared, loaded machine two separate runs cannot be compared; this
script loads a baseline ``bcirl/_kernels.py`` (for example a ``git archive``
of main) beside the current one and times them alternately on the same
arrays, in CPU seconds of this process, reporting the median of the
per-round ratios. Both kernels' results are also compared: whether they are
bitwise equal, and their largest relative difference.

    python benchmarks/ab_kernels.py /tmp/main-src/bcirl/_kernels.py [--rounds 7]
"""

from __future__ import annotations

import argparse
import importlib.util
import inspect
import json
import sys
import time

import numba
import numpy as np

from analysis.bench import BenchConfig, synthetic_problem
from bcirl import _kernels
from bcirl.softvi import _schedule


def _load(path: str):
    spec = importlib.util.spec_from_file_location("baseline_kernels", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # numba's cache rebuilds by module name
    spec.loader.exec_module(module)
    return module


def _serial(kernels):
    """The module's evaluate kernel on the calling thread.

    ``evaluate_pairs_serial`` until 2026-12-24; since, ``evaluate_pairs``
    itself runs a single bucket on the calling thread.
    """
    return getattr(kernels, "evaluate_pairs_serial", None) or kernels.evaluate_pairs


def _args(kernels, batch, demos, thetas, keep: bool, want_fe: bool):
    """The serial evaluate kernel's arguments for this module's signature."""
    n_c = thetas.shape[0]
    pair_b = np.repeat(np.arange(batch.n_mdps), n_c)
    pair_c = np.tile(np.arange(n_c), batch.n_mdps)
    counts = batch.reachable_counts()
    time_ptr, level_ptr, reach = batch.reach
    if keep:
        offsets = np.zeros(pair_b.shape[0] + 1, dtype=np.int64)
        np.cumsum(counts[pair_b], out=offsets[1:])
        pi_store = np.empty((int(offsets[-1]), batch.n_actions))
    else:
        offsets = np.zeros(1, dtype=np.int64)
        pi_store = np.empty((0, batch.n_actions))
    n_pairs = pair_b.shape[0]
    fe = np.zeros((n_pairs, batch.n_features)) if want_fe else np.zeros((1, 1))
    tr, feats = batch.transitions, batch.features
    serial = _serial(kernels)
    # a compiled function before 2026-12-24, a Python one since
    params = inspect.signature(getattr(serial, "py_func", serial)).parameters
    # kernels from before the features' row map take none
    rows = (batch.feature_rows,) if "feat_rows" in params else ()
    head = (
        tr.successors,
        tr.prob,
        tr.log_prob,
        feats.indicator,
        feats.dense,
        *rows,
        feats.n_indicator,
        batch.discount,
        batch.start_state,
        batch.horizon,
        time_ptr,
        level_ptr,
        reach,
        demos.states,
        demos.actions,
        demos.lengths,
        thetas,
        pair_b,
        pair_c,
        want_fe,
        fe,
        np.zeros(n_pairs),
        np.zeros(n_pairs),
    )
    if "order" in params:
        sched = _schedule(counts[pair_b], pair_b, 1)
    else:
        sched = (1,)
    outputs = (len(head) - 3, len(head) - 2, len(head) - 1)  # fe, loglik, log_z
    return head + tuple(sched) + (pi_store, offsets), outputs


def _relative_gap(x: np.ndarray, y: np.ndarray) -> float:
    """The largest ``|x - y| / max(|x|, |y|)`` over the entries (0 where both are 0)."""
    scale = np.maximum(np.abs(x), np.abs(y))
    diff = np.abs(x - y)
    return float(np.max(np.where(scale > 0, diff / np.where(scale > 0, scale, 1), 0)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("baseline", help="path of the baseline bcirl/_kernels.py")
    parser.add_argument("--rounds", type=int, default=7)
    args = parser.parse_args()
    numba.set_num_threads(1)
    base = _load(args.baseline)
    batch, demos, rewards = synthetic_problem(BenchConfig())
    rng = np.random.default_rng(1)
    thetas = np.vstack([rewards, rng.normal(size=(1, batch.n_features))])
    updates = int(batch.reachable_counts().sum()) * batch.n_actions * thetas.shape[0]
    out = {"actual_updates": updates}
    for name, keep, want_fe in (
        ("loglik", False, False),
        ("loglik+policies", True, False),
        ("loglik+features", False, True),
    ):
        a_args, a_out = _args(base, batch, demos, thetas, keep, want_fe)
        b_args, b_out = _args(_kernels, batch, demos, thetas, keep, want_fe)
        run_base, run_new = _serial(base), _serial(_kernels)
        run_base(*a_args)  # compile / load
        run_new(*b_args)
        pairs = [(a_args[i], b_args[j]) for i, j in zip(a_out, b_out, strict=True)]
        if keep:  # the stored policies too
            pairs.append((a_args[-2], b_args[-2]))
        equal = all(np.array_equal(x, y) for x, y in pairs)
        gap = max(_relative_gap(x, y) for x, y in pairs)
        ratios, t_base, t_new = [], [], []
        for _ in range(args.rounds):
            t0 = time.process_time()
            run_base(*a_args)
            t1 = time.process_time()
            run_new(*b_args)
            t2 = time.process_time()
            t_base.append(t1 - t0)
            t_new.append(t2 - t1)
            ratios.append((t1 - t0) / (t2 - t1))
        out[name] = {
            "baseline_cpu_s": float(np.median(t_base)),
            "current_cpu_s": float(np.median(t_new)),
            "current_updates_per_cpu_s": updates / float(np.median(t_new)),
            "speedup_median": float(np.median(ratios)),
            "speedups": [round(r, 3) for r in ratios],
            "bitwise_equal": equal,
            "max_relative_difference": gap,
        }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
