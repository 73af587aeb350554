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
* the same for the plain reference (:mod:`bcirl.reference`: dense numpy with
  ``scipy.special.logsumexp``, one MDP and one cluster at a time), measured in
  the same run on a few pairs and scaled per update, and the ratios.

Everything runs on one core: numba runs one thread (the library spreads
(MDP, cluster) pairs over ``numba.get_num_threads()`` threads otherwise) and
BLAS is limited to one thread for the reference.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numba
import numpy as np
from threadpoolctl import threadpool_limits

from analysis.progress import Progress, Stages
from bcirl import reference as ref
from bcirl.driving.grid import DrivingGrid, cell_to_lane_x, driving_transitions
from bcirl.driving.road import N_LANES
from bcirl.estimators import NonparametricBCIRL
from bcirl.mdp import Demonstrations, Features, MDPBatch
from bcirl.softvi import (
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
