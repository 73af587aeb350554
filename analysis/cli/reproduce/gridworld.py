"""The paper's "Simple Gridworld Task": many seeded trials, two settings.

``bcirl reproduce gridworld``: its options (:func:`add_arguments`), their
validation into a :class:`~analysis.experiments.gridworld.config.GridworldConfig`
(:func:`config_from_args`) and :func:`run`, which runs
:func:`analysis.experiments.gridworld.experiment.run_experiment` (the trials
and the results folder) with a bar of its trials and prints the summary
(:mod:`._options`), four figures per setting and method. The trials run
where ``--workers``, ``--executor`` and ``--ray-address`` say
(:mod:`analysis.cli._parallel`), with the same results whichever.
"""

from __future__ import annotations

import argparse

from analysis.cli._parallel import add_executor_arguments, parallel_from_args
from analysis.cli._parser import add_prior_scale, add_seed
from analysis.cli.reproduce._options import print_summary, stage_bars
from analysis.config import FitConfig
from analysis.experiments.gridworld.config import SETTINGS, GridworldConfig
from analysis.experiments.gridworld.experiment import run_experiment
from analysis.experiments.gridworld.methods import METHODS
from analysis.parallel import Parallel, open_executor

#: what the closing summary gives per setting and method (``ten/bcirl.mean_ari``)
PRINTED_RESULTS = (
    "median_iterations_to_true_k",
    "median_sec_to_true_k",
    "median_passes_to_true_k",
    "found_true_k",
    "mean_p_true_k",
    "mean_ari",
    "mean_sec_per_iter",
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``bcirl reproduce gridworld``."""
    d = GridworldConfig()
    parser.add_argument("--out", default=d.out, help="results folder (new or empty)")
    add_seed(parser, d.seed, "master seed")
    parser.add_argument(
        "--trials", type=int, default=d.trials, help="trials per setting"
    )
    parser.add_argument(
        "--settings",
        default=",".join(d.settings),
        help=f"comma list of {sorted(SETTINGS)}",
    )
    parser.add_argument(
        "--methods",
        default=",".join(d.methods),
        help=f"comma list of {sorted(METHODS)}",
    )
    parser.add_argument(
        "--horizon", type=int, default=d.horizon, help="decisions per demonstration"
    )
    parser.add_argument(
        "--max-iter", type=int, default=d.max_iter, help="iteration budget per fit"
    )
    parser.add_argument(
        "--alpha", type=float, default=d.alpha, help="CRP concentration"
    )
    parser.add_argument(
        "--lr", type=float, default=d.learning_rate, help="BCIRL learning rate"
    )
    add_prior_scale(parser, d.prior_scale)
    parser.add_argument(
        "--n-steps",
        type=int,
        default=d.n_steps,
        help="BCIRL gradient steps per cluster and iteration",
    )
    parser.add_argument(
        "--reseat",
        choices=("paper", "sequential"),
        default=d.reseat,
        help="CRP prior when reseating a demonstration",
    )
    parser.add_argument(
        "--n-fresh",
        type=int,
        default=d.n_fresh,
        help="BCIRL fresh clusters drawn from the prior per iteration",
    )
    parser.add_argument(
        "--no-split-merge",
        action="store_true",
        help="method bcirl without its split and merge moves",
    )
    parser.add_argument(
        "--split-criterion",
        choices=("aic", "bic"),
        default=d.split_criterion,
        help="penalty that a split or merge must beat",
    )
    parser.add_argument(
        "--no-converged-moves",
        action="store_true",
        help="BCIRL: judge splits and merges on the proposals' few-step fits only",
    )
    parser.add_argument(
        "--no-map-prior",
        action="store_true",
        help="the paper's maximum-likelihood M-step",
    )
    parser.add_argument(
        "--dpm-iterations",
        type=int,
        default=d.dpm_iterations,
        help="DPM-BIRL sweeps (default: --max-iter)",
    )
    parser.add_argument(
        "--dpm-proposal-scale",
        type=float,
        default=d.dpm_proposal_scale,
        help="DPM-BIRL Langevin proposal scale per decision",
    )
    parser.add_argument(
        "--dpm-mh-steps",
        type=int,
        default=d.dpm_mh_steps,
        help="DPM-BIRL MH steps per cluster and sweep",
    )
    parser.add_argument(
        "--no-dpm-split-merge",
        action="store_true",
        help="DPM-BIRL without its Jain-Neal split-merge moves",
    )
    parser.add_argument(
        "--dpm-prior-scale",
        type=float,
        default=d.dpm_prior_scale,
        help="std of DPM-BIRL's reward prior (default: --prior-scale)",
    )
    add_executor_arguments(parser, Parallel(), "trials")


def config_from_args(args: argparse.Namespace) -> GridworldConfig:
    """Validate the options into a :class:`GridworldConfig` (ValueError if bad)."""
    settings = tuple(s for s in args.settings.split(",") if s)
    methods = tuple(m for m in args.methods.split(",") if m)
    for s in settings:
        if s not in SETTINGS:
            raise ValueError(f"unknown setting {s!r}; choose from {sorted(SETTINGS)}")
    for m in methods:
        if m not in METHODS:
            raise ValueError(f"unknown method {m!r}; choose from {sorted(METHODS)}")
    if not settings or not methods:
        raise ValueError("at least one setting and one method are needed")
    for name in ("trials", "horizon", "max_iter", "n_steps", "n_fresh"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 1")
    if args.alpha <= 0 or args.lr <= 0:
        raise ValueError("--alpha and --lr must be > 0")
    FitConfig(prior_scale=args.prior_scale).validate()
    if args.dpm_iterations is not None and args.dpm_iterations < 1:
        raise ValueError("--dpm-iterations must be >= 1")
    if args.dpm_mh_steps < 0 or args.dpm_proposal_scale <= 0:
        raise ValueError("--dpm-mh-steps must be >= 0, --dpm-proposal-scale > 0")
    if args.dpm_prior_scale is not None and args.dpm_prior_scale <= 0:
        raise ValueError("--dpm-prior-scale must be > 0")
    return GridworldConfig(
        out=args.out,
        seed=args.seed,
        trials=args.trials,
        settings=settings,
        methods=methods,
        horizon=args.horizon,
        max_iter=args.max_iter,
        alpha=args.alpha,
        learning_rate=args.lr,
        prior_scale=args.prior_scale,
        n_steps=args.n_steps,
        map_prior=not args.no_map_prior,
        reseat=args.reseat,
        n_fresh=args.n_fresh,
        split_merge=not args.no_split_merge,
        split_criterion=args.split_criterion,
        converged_moves=not args.no_converged_moves,
        dpm_iterations=args.dpm_iterations,
        dpm_proposal_scale=args.dpm_proposal_scale,
        dpm_mh_steps=args.dpm_mh_steps,
        dpm_split_merge=not args.no_dpm_split_merge,
        dpm_prior_scale=args.dpm_prior_scale,
    )


def run(args: argparse.Namespace) -> int:
    """``bcirl reproduce gridworld``: run the trials, write the results folder.

    Args:
        args: the parsed options of :func:`add_arguments`.

    Returns:
        0.

    Raises:
        ValueError: bad options.
        ValueError: the results folder exists and is not empty (checked
            before any trial runs).
    """
    cfg = config_from_args(args)
    parallel = parallel_from_args(args)
    with open_executor(parallel) as executor, stage_bars(args, unit="trial") as bars:
        summary = run_experiment(cfg, progress=bars, executor=executor)
    results = {
        key: {name: res[name] for name in PRINTED_RESULTS}
        for key, res in summary["results"].items()
    }
    print_summary("gridworld", results, None, cfg.out)
    return 0
