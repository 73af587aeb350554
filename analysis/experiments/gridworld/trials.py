"""The gridworld experiment's trial runner: every (setting, trial, method), seeded.

Each trial draws 3 planted rewards on the 8 x 8 gridworld
(:func:`bcirl.gridworld.make_problem`), samples demonstrations from their
MaxEnt policies and fits every requested method
(:mod:`analysis.experiments.gridworld.methods`). The problem of trial ``k`` of
setting ``s`` is drawn from ``[seed, s, k]`` and method ``m``'s fit from
``[seed, s, k, 1000 + m]`` (``s``, ``m`` the indices in ``SETTINGS`` and
``METHODS``), so a trial does not depend on what else runs with it, nor on
the worker that runs it: :func:`run_trials` runs the trials (:func:`run_trial`)
through an :class:`analysis.parallel.Executor`.

Tables: one row per (setting, method, trial), and one per (setting, method,
trial, iteration) with ``iteration`` 1-based. How each method is scored
(``iterations_to_true_k``, ``p_true_k``, ``main_clusters`` against
``state_main_clusters``): :mod:`analysis.experiments.gridworld.methods`.
"""

from __future__ import annotations

import time

import numpy as np
import pandas as pd

from analysis.experiments.gridworld.config import SETTINGS, GridworldConfig
from analysis.experiments.gridworld.methods import METHODS, with_prior_scale
from analysis.experiments.gridworld.planted import oracle_labels, planted_margin
from analysis.metrics import cluster_scores, iterations_to_true_k
from analysis.parallel import SERIAL, Executor, one_library_thread
from analysis.progress import Progress
from bcirl.gridworld import GridworldProblem, make_problem


def trial_problem(cfg: GridworldConfig, setting: str, trial: int) -> GridworldProblem:
    """The problem of trial ``trial`` of ``setting``, drawn from ``[seed, s, trial]``.

    ``s`` is the setting's place in :data:`SETTINGS`, not in
    ``cfg.settings``: a trial's problem does not depend on which other
    settings run with it.
    """
    return make_problem(
        np.random.default_rng([cfg.seed, list(SETTINGS).index(setting), trial]),
        n_rewards=cfg.n_rewards,
        n_per_reward=SETTINGS[setting],
        horizon=cfg.horizon,
    )


def method_rng(
    cfg: GridworldConfig, setting: str, trial: int, method: str
) -> np.random.Generator:
    """What seeds ``method``'s fit on that trial: ``[seed, s, trial, 1000 + m]``."""
    s_idx, m_idx = list(SETTINGS).index(setting), list(METHODS).index(method)
    return np.random.default_rng([cfg.seed, s_idx, trial, 1000 + m_idx])


def run_trial(cfg: GridworldConfig, item: tuple[str, int]) -> tuple[list, list]:
    """Every method on one problem: trial ``item = (setting, trial)``.

    Args:
        cfg: the experiment's configuration.
        item: the setting's name and the trial's index (its seeds: the
            module docstring).

    Returns:
        ``(trial_rows, iteration_rows)`` of this trial (one trial row per
        method).
    """
    with one_library_thread():
        return _run_trial(cfg, item)


def _run_trial(cfg: GridworldConfig, item: tuple[str, int]) -> tuple[list, list]:
    """:func:`run_trial`'s work."""
    setting, trial = item
    trial_rows, iter_rows = [], []
    problem = trial_problem(cfg, setting, trial)
    t0 = time.perf_counter()
    cfg = with_prior_scale(problem, cfg)  # every method of the trial uses it
    prior_seconds = time.perf_counter() - t0
    oracle = cluster_scores(problem.true_labels, oracle_labels(problem))["ari"]
    margin = planted_margin(problem, cfg)
    for method in cfg.methods:
        t0 = time.perf_counter()
        trace = METHODS[method](problem, method_rng(cfg, setting, trial, method), cfg)
        wall = time.perf_counter() - t0
        scores = cluster_scores(problem.true_labels, trace.labels)
        to_k = iterations_to_true_k(
            trace.main_clusters, cfg.n_rewards, run=trace.true_k_run
        )
        state = np.asarray(trace.state_clusters)
        converge_iter = to_k if to_k is not None else len(trace.seconds)
        trial_rows.append(
            {
                "setting": setting,
                "method": method,
                "trial": trial,
                "n_demos": problem.demos.n_demos,
                "iterations": len(trace.seconds),
                "iterations_to_true_k": to_k,
                "final_main_clusters": trace.main_clusters[-1],
                # the share of the second half in which the state has K
                "p_true_k": float(np.mean(state[len(state) // 2 :] == cfg.n_rewards)),
                "purity": scores["purity"],
                "ari": scores["ari"],
                "oracle_ari": oracle,
                "planted_margin": margin,
                "prior_scale": float(cfg.prior_scale),
                "prior_scale_seconds": prior_seconds,
                "nmi": scores["nmi"],
                "sec_per_iter": float(np.mean(trace.seconds)),
                "sec_to_true_k": float(np.sum(trace.seconds[:converge_iter]))
                if to_k is not None
                else None,
                "passes_to_true_k": int(np.sum(trace.passes[:converge_iter]))
                if to_k is not None and trace.passes
                else None,
                "wall_seconds": wall,
                "final_feature_error": trace.feature_error[-1],
            }
        )
        passes = trace.passes or (None,) * len(trace.seconds)
        for it, (mc, sc, nc, fe, sec, n_pass) in enumerate(
            zip(
                trace.main_clusters,
                trace.state_clusters,
                trace.n_clusters,
                trace.feature_error,
                trace.seconds,
                passes,
                strict=True,
            ),
            start=1,
        ):
            iter_rows.append(
                {
                    "setting": setting,
                    "method": method,
                    "trial": trial,
                    "iteration": it,
                    "main_clusters": mc,
                    "state_main_clusters": sc,
                    "n_clusters": nc,
                    "feature_error": fe,
                    "seconds": sec,
                    "soft_vi_passes": n_pass,
                }
            )
    return trial_rows, iter_rows


def run_trials(
    cfg: GridworldConfig,
    progress: Progress | None = None,
    executor: Executor = SERIAL,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Run every (setting, method, trial).

    Args:
        cfg: the experiment's configuration.
        progress: gets the trials (every method of one problem) done, of
            all settings' (task: the setting of the ``done``-th trial
            in order; :mod:`analysis.progress`).
        executor: runs the trials (:mod:`analysis.parallel`); the results
            are the same whichever.

    Returns:
        ``(trials, iterations)``: per-trial and per-iteration tables, in
        setting and trial order.
    """
    items = [
        (setting, trial) for setting in cfg.settings for trial in range(cfg.trials)
    ]

    def report(done: int, total: int) -> None:
        if progress is not None and total:
            progress(items[max(done - 1, 0)][0], done, total)

    results = executor.map(run_trial, cfg, items, report)
    trial_rows = [row for rows, _ in results for row in rows]
    iter_rows = [row for _, rows in results for row in rows]
    return pd.DataFrame(trial_rows), pd.DataFrame(iter_rows)
