"""Speed of the library (``bcirl bench``) on a problem of the driving experiment's size.

The synthetic problem: ``n_mdps`` (50) demonstration MDPs on the driving grid
(:class:`bcirl.driving.grid.DrivingGrid`: ``n_lanes`` lanes, by default
:data:`bcirl.driving.road.N_LANES`, ``n_cells`` (120) cells long, state
``lane * n_cells + x_cell``) with its transitions
(:func:`bcirl.driving.grid.driving_transitions`: the six driving actions with
two successors each, the intended cell or stay), horizon 100, per-MDP
time-indexed indicator features (18 context-action indicators) plus a dense
distance-to-goal feature, and 3 planted clusters plus the fresh one. Every
MDP starts in column 0, in a random lane.

Figures (JSON on stdout):

* state-action updates per second of batched soft value iteration and of the
  forward occupancy pass (from the stored policies, as BCIRL's M-step runs
  it), counted two ways: *actual* (the states really
  updated, after pruning those unreachable from the start) and *effective*
  (every state of every step);
* seconds per nonparametric BCIRL iteration;
* peak memory: the process's peak resident size (``getrusage``) and the
  policies the E-step keeps for the M-step;
* the same for the plain reference (:mod:`bcirl.reference`: dense numpy with
  ``scipy.special.logsumexp``, one MDP and one cluster at a time), measured in
  the same run on a few pairs and scaled per update, and the ratios.

``--scaling`` (:func:`run_scaling`) measures instead the scaling tables
(seconds per iteration and peak memory against demonstrations, course length
and clusters, each point in a fresh process), the cold start (:func:`cold_start`),
1 against 2 threads (:func:`thread_speedup`) and, when ``imitation`` is
installed, its MCE functions (:func:`peer_comparison`; ``make bench-peer``
runs it in an environment of its own, ``benchmarks/peer.py``).

Everything runs on one core: numba runs one thread (the library spreads
(MDP, cluster) pairs over ``numba.get_num_threads()`` threads otherwise) and
BLAS is limited to one thread for the reference.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, replace
from types import ModuleType, SimpleNamespace

import numba
import numpy as np
from threadpoolctl import threadpool_limits

from analysis.progress import Progress, Stages
from bcirl import _kernels, softvi
from bcirl import reference as ref
from bcirl.driving.grid import DrivingGrid, cell_to_lane_x, driving_transitions
from bcirl.driving.road import N_LANES, VEHICLE_LENGTH_M
from bcirl.estimators import NonparametricBCIRL, ParametricBCIRL
from bcirl.gridworld import make_problem
from bcirl.mdp import Demonstrations, Features, MDPBatch
from bcirl.softvi import (
    compile_kernels,
    evaluate_pairs,
    policy,
    sample_trajectory,
    stored_feature_expectations,
)


@dataclass(frozen=True)
class BenchConfig:
    """Size of the synthetic problem.

    Attributes:
        n_mdps: demonstration MDPs.
        n_lanes: lanes of the road.
        n_cells: cells along the road.
        horizon: decisions per demonstration.
        n_clusters: planted clusters (the fit adds a fresh one).
        bcirl_iterations: nonparametric iterations timed.
        reference_pairs: (MDP, cluster) pairs timed with the reference.
        seed: seed of the problem.
    """

    n_mdps: int = 50
    n_lanes: int = N_LANES
    n_cells: int = 120
    horizon: int = 100
    n_clusters: int = 3
    bcirl_iterations: int = 5
    reference_pairs: int = 3
    seed: int = 0


def synthetic_problem(cfg: BenchConfig) -> tuple[MDPBatch, Demonstrations, np.ndarray]:
    """The benchmark's batch, demonstrations and planted rewards."""
    rng = np.random.default_rng(cfg.seed)
    grid = DrivingGrid(n_cells=cfg.n_cells, n_lanes=cfg.n_lanes)
    tr = driving_transitions(grid)
    n_states, n_actions = tr.n_states, tr.n_actions
    context = rng.integers(0, 3, size=(cfg.n_mdps, cfg.horizon, n_states, 1))
    ind = (context * n_actions + np.arange(n_actions)[None, None, None, :]).astype(
        np.int8
    )[..., None]
    _, x = cell_to_lane_x(grid, np.arange(n_states))
    dist = ((cfg.n_cells - 1 - x) / cfg.n_cells)[None, None, :, None, None]
    dense = np.broadcast_to(dist, (1, 1, n_states, n_actions, 1)).copy()
    feats = Features(ind, dense, 3 * n_actions)
    starts = grid.state(rng.integers(0, cfg.n_lanes, size=cfg.n_mdps), 0)  # x = 0
    batch = MDPBatch(tr, feats, starts, np.full(cfg.n_mdps, cfg.horizon))
    rewards = rng.normal(0.0, 1.0, size=(cfg.n_clusters, feats.n_features))
    rewards[:, -1] = -2.0  # all make progress toward the goal
    labels = np.arange(cfg.n_mdps) % cfg.n_clusters
    state_seqs, action_seqs = [], []
    for b in range(cfg.n_mdps):
        pi = policy(batch, b, rewards[labels[b]])
        s_seq, a_seq = sample_trajectory(rng, tr, pi, int(starts[b]))
        state_seqs.append(s_seq)
        action_seqs.append(a_seq)
    return batch, Demonstrations.from_lists(state_seqs, action_seqs), rewards


def _best_time(fn: Callable[[], object], repeats: int = 3) -> float:
    """The shortest of ``repeats`` timed calls of ``fn`` [s]."""
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


#: the stages :func:`run_bench` reports
STAGES = ("problem", "soft-vi", "forward", "bcirl", "reference")


def run_bench(cfg: BenchConfig, progress: Progress | None = None) -> dict:
    """Measure the kernels, one BCIRL iteration and the reference; return figures.

    The kernel and BCIRL figures are for one thread (numba's thread count is
    set to 1 for the measurement and restored afterwards).

    Args:
        cfg: the problem's size.
        progress: gets each of :data:`STAGES` as it starts
            (:class:`analysis.progress.Stages`).
    """
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        return _run_bench(cfg, Stages(progress, STAGES))
    finally:
        numba.set_num_threads(threads)


def _run_bench(cfg: BenchConfig, stages: Stages) -> dict:
    """:func:`run_bench` with numba's thread count already set."""
    stages.start("problem")
    batch, demos, rewards = synthetic_problem(cfg)
    rng = np.random.default_rng(cfg.seed + 1)
    thetas = np.vstack([rewards, rng.normal(size=(1, batch.n_features))])
    n_c = thetas.shape[0]
    evaluate_pairs(batch.subset(np.arange(2)), thetas, demos=demos.subset(np.arange(2)))
    stages.start("soft-vi")
    t_vi = _best_time(
        lambda: evaluate_pairs(batch, thetas, demos=demos, want_features=False)
    )
    ev = evaluate_pairs(
        batch, thetas, demos=demos, want_features=False, keep_policies=True
    )
    every = np.arange(n_c * batch.n_mdps)
    stages.start("forward")
    t_fwd = _best_time(lambda: stored_feature_expectations(batch, ev.policies, every))

    stages.start("bcirl")
    est = NonparametricBCIRL(
        max_iter=cfg.bcirl_iterations,
        min_iter=cfg.bcirl_iterations,
        random_state=cfg.seed + 2,
    )
    est.fit(batch, demos)
    sec_iter = float(np.median([h.seconds for h in est.history_]))
    clusters_seen = float(np.mean([h.n_clusters for h in est.history_]))

    # Reference: dense numpy, one MDP and one cluster at a time.
    stages.start("reference")
    p_dense = batch.transitions.to_dense()
    ref_vi, ref_fwd = [], []
    with threadpool_limits(limits=1):
        for j in range(cfg.reference_pairs):
            b, c = j % batch.n_mdps, j % n_c
            phi = batch.features.to_dense_array(b)
            reward = phi @ thetas[c]
            t0 = time.perf_counter()
            _, log_pi = ref.soft_value_iteration(p_dense, reward)
            t1 = time.perf_counter()
            d_tsa = ref.occupancy(p_dense, log_pi, int(batch.start_state[b]))
            ref.feature_expectation(d_tsa, phi, batch.discount)
            t2 = time.perf_counter()
            ref_vi.append(t1 - t0)
            ref_fwd.append(t2 - t1)
    per_pair_updates = cfg.horizon * batch.n_states * batch.n_actions
    ref_vi_rate = per_pair_updates / float(np.median(ref_vi))
    ref_fwd_rate = per_pair_updates / float(np.median(ref_fwd))
    # Reference seconds per BCIRL iteration: the same pair work, one at a time.
    n = batch.n_mdps
    ref_sec_iter = (n * (clusters_seen + 1)) * float(np.median(ref_vi)) + n * (
        float(np.median(ref_vi)) + float(np.median(ref_fwd))
    )
    out = {
        "config": asdict(cfg),
        "n_states": batch.n_states,
        "n_actions": batch.n_actions,
        "n_pairs": n * n_c,
        "reachable_share": ev.actual_updates / ev.effective_updates,
        "soft_vi": {
            "seconds": t_vi,
            "actual_updates_per_s": ev.actual_updates / t_vi,
            "effective_updates_per_s": ev.effective_updates / t_vi,
        },
        "forward": {
            "seconds": t_fwd,
            "actual_updates_per_s": ev.actual_updates / t_fwd,
            "effective_updates_per_s": ev.effective_updates / t_fwd,
        },
        "bcirl": {
            "sec_per_iter": sec_iter,
            "mean_clusters": clusters_seen,
        },
        "memory": {
            "policy_store_mib": ev.policies.pi.nbytes / 2**20,
            "peak_rss_mib": _peak_rss_mib(),
        },
        "reference": {
            "soft_vi_updates_per_s": ref_vi_rate,
            "forward_updates_per_s": ref_fwd_rate,
            "sec_per_iter_estimate": ref_sec_iter,
            "pairs_timed": cfg.reference_pairs,
        },
    }
    out["ratios"] = {
        "soft_vi_actual_vs_reference": out["soft_vi"]["actual_updates_per_s"]
        / ref_vi_rate,
        "soft_vi_effective_vs_reference": out["soft_vi"]["effective_updates_per_s"]
        / ref_vi_rate,
        "forward_effective_vs_reference": out["forward"]["effective_updates_per_s"]
        / ref_fwd_rate,
        "sec_per_iter_reference_vs_bcirl": ref_sec_iter / sec_iter,
    }
    stages.finish()
    return out


# --------------------------------------------------------------------------
# bcirl bench --scaling


@dataclass(frozen=True)
class ScalingConfig:
    """Sizes of ``bcirl bench --scaling`` (every other size is :class:`BenchConfig`'s).

    Each point of a table is the benchmark's problem with one size changed,
    fitted by :class:`~bcirl.estimators.ParametricBCIRL` with a fixed number
    of clusters (so that an iteration's work is set by the size alone), in a
    fresh process of its own (so that its peak memory is its own).

    Attributes:
        demonstrations: MDPs of the demonstrations table.
        course_m: road lengths of the course table [m]; the horizon grows
            with the course (the default problem's steps per cell).
        clusters: clusters of the clusters table.
        n_mdps: MDPs of the course and clusters tables, the threads and peer.
        base_course_m: road length of the other tables [m] (the default
            problem's 120 cells).
        n_clusters: clusters of the other two tables, the threads and peer.
        iterations: fit iterations timed per point (the median is reported).
        peer_pairs: (MDP, cluster) pairs timed with imitation's functions.
        cold_start: also time two fresh processes (:func:`cold_start`; the
            first compiles every kernel, a minute or more).
        seed: seed of the problems.
    """

    demonstrations: tuple[int, ...] = (50, 800, 5000)
    course_m: tuple[float, ...] = (200.0, 400.0, 800.0, 1600.0)
    clusters: tuple[int, ...] = (1, 2, 4, 8)
    n_mdps: int = 50
    base_course_m: float = 120 * VEHICLE_LENGTH_M
    n_clusters: int = 4
    iterations: int = 2
    peer_pairs: int = 3
    cold_start: bool = True
    seed: int = 0


#: the stages :func:`run_scaling` reports
SCALING_STAGES = (
    "demonstrations",
    "course",
    "clusters",
    "cold start",
    "threads",
    "peer",
)


def _peak_rss_mib() -> float:
    """Peak resident memory of this process so far [MiB] (Linux: KiB units)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _cells(course_m: float) -> int:
    """Cells of a course of ``course_m`` metres on the driving grid."""
    return max(2, int(round(course_m / VEHICLE_LENGTH_M)))


def _horizon(n_cells: int) -> int:
    """The default problem's steps per cell, for a road of ``n_cells``."""
    cfg = BenchConfig()
    return max(1, int(round(n_cells * cfg.horizon / cfg.n_cells)))


def _base(cfg: ScalingConfig) -> BenchConfig:
    """The problem of the scaling tables before one size is changed."""
    n_cells = _cells(cfg.base_course_m)
    return BenchConfig(
        n_mdps=cfg.n_mdps,
        n_cells=n_cells,
        horizon=_horizon(n_cells),
        n_clusters=cfg.n_clusters,
        seed=cfg.seed,
    )


def scaling_point(cfg: BenchConfig, iterations: int) -> dict:
    """One point of a scaling table: seconds per fit iteration and peak memory.

    Meant to run in a fresh process (:func:`run_scaling` spawns one per
    point): the peak memory is the process's own. The kernels are compiled
    (or loaded) before the timed iterations; numba runs one thread.
    """
    numba.set_num_threads(1)
    t0 = time.perf_counter()
    batch, demos, _ = synthetic_problem(cfg)
    t_problem = time.perf_counter() - t0
    compile_kernels(batch, demos)
    est = ParametricBCIRL(
        n_clusters=cfg.n_clusters, max_iter=iterations, tol=0.0, random_state=cfg.seed
    )
    est.fit(batch, demos)
    counts = batch.reachable_counts()
    return {
        "n_mdps": cfg.n_mdps,
        "course_m": cfg.n_cells * VEHICLE_LENGTH_M,
        "n_states": batch.n_states,
        "horizon": cfg.horizon,
        "n_clusters": cfg.n_clusters,
        "reachable_rows": int(counts.sum()),
        "sec_per_iter": float(np.median([h.seconds for h in est.history_])),
        "iterations": len(est.history_),
        "problem_s": t_problem,
        "peak_rss_mib": _peak_rss_mib(),
    }


#: what :func:`cold_start` runs in a fresh interpreter, in a run's order:
#: import; a tiny driving-type problem (int8 indicators), whose reachable
#: levels compile as a gridding's do; every kernel of a fit, as a fit warms up
#: (:func:`bcirl.precompile.warm_up`); one fit iteration. Prints the times as
#: JSON.
_COLD_START = """
import json, time
t0 = time.perf_counter()
import numpy as np
from bcirl.estimators import NonparametricBCIRL
from bcirl.precompile import tiny_problem, warm_up
t1 = time.perf_counter()
batch, demos = tiny_problem(np.int8)
t2 = time.perf_counter()
warm_up(batch, demos)
t3 = time.perf_counter()
NonparametricBCIRL(max_iter=1, min_iter=1, random_state=0).fit(batch, demos)
t4 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "problem_s": t2 - t1,
                  "compile_kernels_s": t3 - t2, "first_iteration_s": t4 - t3,
                  "total_s": t4 - t0}))
"""


def cold_start() -> dict:
    """Start-up times of a fresh process, with an empty numba cache and a filled one.

    Runs :data:`_COLD_START` twice in new interpreters sharing one new, empty
    ``NUMBA_CACHE_DIR``: the first compiles every kernel (a cache miss), the
    second loads them.
    """
    out = {}
    with tempfile.TemporaryDirectory(prefix="bcirl-numba-") as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache, NUMBA_NUM_THREADS="1")
        for name in ("cold", "warm"):
            t0 = time.perf_counter()
            done = subprocess.run(
                [sys.executable, "-c", _COLD_START],
                env=env,
                capture_output=True,
                text=True,
                check=True,
            )
            out[name] = json.loads(done.stdout.strip().splitlines()[-1])
            out[name]["wall_s"] = time.perf_counter() - t0
    return out


def _uneven(batch: MDPBatch) -> MDPBatch:
    """``batch`` with its first half of MDPs cut to a third of the horizon."""
    horizon = batch.horizon.copy()
    horizon[: batch.n_mdps // 2] = np.maximum(1, horizon[: batch.n_mdps // 2] // 3)
    return MDPBatch(
        batch.transitions, batch.features, batch.start_state, horizon, batch.discount
    )


def _median_wall(fn: Callable[[], object], repeats: int = 5) -> float:
    """The median of ``repeats`` timed calls of ``fn`` [s, wall clock]."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def thread_split(batch: MDPBatch, n_clusters: int) -> dict:
    """Reachable rows per thread of two threads, by each split of the pairs.

    For every MDP against ``n_clusters`` rewards: the split by work (the
    library's) and contiguous chunks (the one before it), with the speed-up
    two free cores could reach with each (total rows over the busier
    thread's), which a loaded machine cannot show in seconds.
    """
    counts = batch.reachable_counts()
    pair_b = np.repeat(np.arange(batch.n_mdps), n_clusters)
    work = counts[pair_b]
    group_ptr = np.arange(batch.n_mdps + 1, dtype=np.int64) * n_clusters
    order, ptr = _kernels.balanced_buckets(work, group_ptr, 2)
    half = pair_b.size // 2
    splits = {
        "balanced": [work[order[ptr[t] : ptr[t + 1]]] for t in (0, 1)],
        "contiguous": [work[:half], work[half:]],
    }
    out = {}
    for name, (a, b) in splits.items():
        loads = [int(a.sum()), int(b.sum())]
        out[name] = {"rows_per_thread": loads, "speedup_cap": sum(loads) / max(loads)}
    return out


def thread_speedup(cfg: ScalingConfig) -> dict:
    """The E-step's pair evaluation on 1 and on 2 threads (wall clock, medians).

    The problem's MDPs in two sizes (the first half with a third of the
    horizon) against ``n_clusters`` rewards, log-likelihoods and kept
    policies as the E-step runs them: on one thread, on two threads with
    contiguous chunks of pairs (the split before this one) and on two threads
    split by reachable work.
    """
    if numba.config.NUMBA_NUM_THREADS < 2:
        return {"skipped": "numba has one thread (NUMBA_NUM_THREADS=1)"}
    batch, _, _ = synthetic_problem(_base(cfg))
    batch = _uneven(batch)
    rng = np.random.default_rng(cfg.seed + 1)
    thetas = rng.normal(size=(cfg.n_clusters, batch.n_features))

    def e_step() -> None:
        evaluate_pairs(batch, thetas, want_features=False, keep_policies=True)

    threads = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        e_step()
        one = _median_wall(e_step)
        numba.set_num_threads(2)
        softvi._FORCE[0] = "parallel"
        e_step()
        two = _median_wall(e_step)
        softvi._CONTIGUOUS[0] = True
        contiguous = _median_wall(e_step)
    finally:
        softvi._CONTIGUOUS[0] = False
        softvi._FORCE[0] = None
        numba.set_num_threads(threads)
    counts = batch.reachable_counts()
    half = batch.n_mdps // 2
    return {
        "n_mdps": batch.n_mdps,
        "n_clusters": cfg.n_clusters,
        "reachable_rows_small_half": int(counts[:half].sum()),
        "reachable_rows_large_half": int(counts[half:].sum()),
        "one_thread_s": one,
        "two_threads_s": two,
        "two_threads_contiguous_s": contiguous,
        "speedup": one / two,
        "speedup_contiguous": one / contiguous,
        "split": thread_split(batch, cfg.n_clusters),
    }


def peer_comparison(cfg: ScalingConfig) -> dict:
    """Ours against imitation's ``mce_partition_fh`` + ``mce_occupancy_measures``.

    On two problems: the benchmark's driving grid at its horizon
    (``driving_grid``), and the paper's 8 × 8 gridworld
    (:func:`bcirl.gridworld.make_problem`: 20% failed moves, horizon 40;
    ``gridworld``). Both with a state-only reward (imitation's functions take
    ``R[s]``) and no discount: one backward and forward pass per (MDP,
    cluster) pair, timed on ``peer_pairs`` pairs with imitation and on every
    pair of the problem with :func:`~bcirl.softvi.evaluate_pairs`, one
    thread each. The log partition functions and expected visits of the
    timed pairs are compared. Skipped when ``imitation`` is not installed:
    it does not install beside highway-env (gymnasium 0.29 against 1.x), and
    ``make bench-peer`` runs this in an environment of its own
    (``benchmarks/peer.py``).
    """
    try:
        from imitation.algorithms import mce_irl  # optional: benchmarks/peer.py
    except ImportError:
        return {
            "skipped": "imitation is not installed (make bench-peer runs the "
            "comparison in an environment of its own)"
        }
    bench = _base(cfg)
    road, _, _ = synthetic_problem(bench)
    grid = make_problem(np.random.default_rng(cfg.seed), n_per_reward=bench.n_mdps // 3)
    return {
        "imitation": mce_irl.__name__,
        "driving_grid": _peer_on(road, cfg, mce_irl),
        "gridworld": _peer_on(grid.batch, cfg, mce_irl),
    }


def _peer_on(batch: MDPBatch, cfg: ScalingConfig, mce_irl: ModuleType) -> dict:
    """:func:`peer_comparison` on the MDPs of ``batch``."""
    rng = np.random.default_rng(cfg.seed + 3)
    n_states, n_actions = batch.n_states, batch.n_actions
    rewards = rng.normal(0.0, 1.0, size=(cfg.n_clusters, n_states))
    # feature s is "in state s": theta_c is cluster c's R[s]
    ind = np.broadcast_to(
        np.arange(n_states, dtype=np.int32)[:, None, None], (n_states, n_actions, 1)
    )[None, None]
    feats = Features(ind, np.zeros((1, 1, n_states, n_actions, 0)), n_states)
    ours = MDPBatch(batch.transitions, feats, batch.start_state, batch.horizon, 1.0)
    p_dense = batch.transitions.to_dense()
    with threadpool_limits(limits=1):
        threads = numba.get_num_threads()
        numba.set_num_threads(1)
        try:
            evaluate_pairs(ours, rewards)  # compiled (or loaded) before the timing
            t_ours = _best_time(lambda: evaluate_pairs(ours, rewards))
        finally:
            numba.set_num_threads(threads)
        ev = evaluate_pairs(ours, rewards)
        n_pairs = ours.n_mdps * cfg.n_clusters
        peer_times, gaps_z, gaps_fe = [], [], []
        for j in range(cfg.peer_pairs):
            b, c = j % ours.n_mdps, j % cfg.n_clusters
            start = np.zeros(n_states)
            start[ours.start_state[b]] = 1.0
            env = SimpleNamespace(
                horizon=int(ours.horizon[b]),
                state_dim=n_states,
                action_dim=n_actions,
                transition_matrix=p_dense,
                reward_matrix=rewards[c],
                initial_state_dist=start,
            )
            t0 = time.perf_counter()
            value, _, pi = mce_irl.mce_partition_fh(env, reward=rewards[c])
            d_ts, _ = mce_irl.mce_occupancy_measures(env, reward=rewards[c], pi=pi)
            peer_times.append(time.perf_counter() - t0)
            p = b * cfg.n_clusters + c
            gaps_z.append(abs(value[0, ours.start_state[b]] - ev.log_z[p]))
            fe_peer = d_ts[: env.horizon].sum(axis=0)  # expected visits per state
            gaps_fe.append(float(np.max(np.abs(fe_peer - ev.feature_expectation[p]))))
    per_pair_peer = float(np.median(peer_times))
    per_pair_ours = t_ours / n_pairs
    return {
        "n_states": n_states,
        "n_actions": n_actions,
        "horizon": int(ours.horizon.max()),
        "pairs_ours": n_pairs,
        "pairs_imitation": cfg.peer_pairs,
        "imitation_s_per_pair": per_pair_peer,
        "ours_s_per_pair": per_pair_ours,
        "speedup": per_pair_peer / per_pair_ours,
        "max_log_z_gap": float(max(gaps_z)),
        "max_visit_gap": float(max(gaps_fe)),
    }


def _spawned(cfgs: list[BenchConfig], iterations: int) -> list[dict]:
    """:func:`scaling_point` of each config, each in a fresh spawned process."""
    out = []
    ctx = multiprocessing.get_context("spawn")
    for cfg in cfgs:
        with ProcessPoolExecutor(1, mp_context=ctx) as pool:
            out.append(pool.submit(scaling_point, cfg, iterations).result())
    return out


def run_scaling(cfg: ScalingConfig, progress: Progress | None = None) -> dict:
    """The scaling tables, the cold start, threads and the peer (``--scaling``).

    Args:
        cfg: the sizes.
        progress: gets each of :data:`SCALING_STAGES` as it starts.
    """
    stages = Stages(progress, SCALING_STAGES)
    base = _base(cfg)

    stages.start("demonstrations")
    demos = _spawned(
        [replace(base, n_mdps=n) for n in cfg.demonstrations], cfg.iterations
    )
    stages.start("course")
    course = _spawned(
        [
            replace(base, n_cells=_cells(m), horizon=_horizon(_cells(m)))
            for m in cfg.course_m
        ],
        cfg.iterations,
    )
    stages.start("clusters")
    clusters = _spawned(
        [replace(base, n_clusters=k) for k in cfg.clusters], cfg.iterations
    )
    stages.start("cold start")
    cold = cold_start() if cfg.cold_start else {"skipped": "not asked for"}
    stages.start("threads")
    threads = thread_speedup(cfg)
    stages.start("peer")
    peer = peer_comparison(cfg)
    stages.finish()
    return {
        "config": asdict(cfg),
        "demonstrations": demos,
        "course": course,
        "clusters": clusters,
        "cold_start": cold,
        "threads": threads,
        "peer": peer,
    }
