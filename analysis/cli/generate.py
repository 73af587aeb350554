"""``bcirl generate``: headless batch generation of labelled demonstrations.

``bcirl generate --sim sumo --styles aggressive,evasive --controller rule|potential
--episodes N --seed S --workers W [--executor local|ray] --out DATASET`` plus the
scenario options below. ``--episodes`` counts episodes *per style*. Running the
same command again resumes an interrupted batch (a finished one is left as it is).
Bad input gives a one-line error, exit status 2, and writes nothing.
"""

from __future__ import annotations

import argparse
import sys

from demo_gen import batch
from sumo_scenarios import ScenarioParams

#: CLI option -> ScenarioParams field.
SCENARIO_OPTIONS = {
    "course_length": "course_length_m",
    "lane_width": "lane_width_m",
    "vehicles": "n_vehicles",
    "vehicle_speed": "vehicle_speed_mps",
    "traffic": "traffic",
    "ego_max_speed": "ego_max_speed_mps",
    "time_limit": "time_limit_s",
    "step_length": "step_length_s",
}


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``generate`` to the ``bcirl`` parser."""
    p = sub.add_parser(
        "generate",
        help="generate labelled driving demonstrations",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--sim", default="sumo", help="simulator: sumo | highway-env")
    p.add_argument(
        "--styles",
        default="aggressive,evasive",
        help="comma-separated styles: aggressive, evasive, passive",
    )
    p.add_argument(
        "--controller", default="rule", help="controller family: rule | potential"
    )
    p.add_argument("--episodes", type=int, default=25, help="episodes per style")
    p.add_argument("--seed", type=int, default=0, help="batch seed (>= 0)")
    p.add_argument("--workers", type=int, default=1, help="worker processes")
    p.add_argument("--executor", default="local", help="local | ray")
    p.add_argument("--out", required=True, help="dataset folder to write or resume")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    g = p.add_argument_group("scenario")
    d = ScenarioParams()
    g.add_argument(
        "--course-length",
        type=float,
        default=d.course_length_m,
        help="course length [m] (default %(default)s)",
    )
    g.add_argument(
        "--lane-width",
        type=float,
        default=d.lane_width_m,
        help="lane width [m] (default %(default)s)",
    )
    g.add_argument(
        "--vehicles",
        type=int,
        default=d.n_vehicles,
        help="number of other vehicles (default %(default)s)",
    )
    g.add_argument(
        "--vehicle-speed",
        type=float,
        default=d.vehicle_speed_mps,
        help="speed of the other vehicles [m/s] (default %(default)s)",
    )
    g.add_argument(
        "--traffic",
        default=d.traffic,
        help="constant (paper) | sumo (ordinary SUMO drivers)",
    )
    g.add_argument(
        "--ego-max-speed",
        type=float,
        default=d.ego_max_speed_mps,
        help="top speed of the ego [m/s] (default %(default)s)",
    )
    g.add_argument(
        "--time-limit",
        type=float,
        default=d.time_limit_s,
        help="longest episode [s] (default %(default)s)",
    )
    g.add_argument(
        "--step-length",
        type=float,
        default=d.step_length_s,
        help="simulation step, every step recorded [s] (default %(default)s)",
    )
    p.set_defaults(func=run)


def config_from_args(args: argparse.Namespace) -> batch.GenerateConfig:
    """Validated batch configuration from the parsed arguments.

    Raises:
        ValueError: any bad setting (one line).
    """
    scenario = ScenarioParams(
        **{field: getattr(args, option) for option, field in SCENARIO_OPTIONS.items()}
    )
    styles = tuple(s.strip() for s in str(args.styles).split(",") if s.strip())
    return batch.GenerateConfig(
        sim=args.sim,
        styles=styles,
        controller=args.controller,
        episodes=args.episodes,
        seed=args.seed,
        scenario=scenario,
        workers=args.workers,
        executor=args.executor,
    )


def run(args: argparse.Namespace) -> int:
    """Handler of ``bcirl generate``; returns the exit status."""
    if args.controller not in batch.CONTROLLERS:
        raise ValueError(
            f"unknown controller {args.controller!r} "
            f"(choose from {', '.join(sorted(batch.CONTROLLERS))})"
        )
    config = config_from_args(args)
    bar = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(
            total=config.episodes * len(config.styles),
            unit="episode",
            desc="generate",
            file=sys.stderr,
        )

    def progress(done: int, total: int) -> None:
        if bar is not None:
            bar.n = done
            bar.refresh()

    try:
        summary = batch.generate(config, args.out, progress=progress)
    finally:
        if bar is not None:
            bar.close()
    n = len(summary.dataset.episodes)
    print(
        f"wrote {args.out}: {n} episodes ({summary.n_failed} failed, "
        f"{summary.n_run} run now, {summary.n_resumed} resumed), "
        f"{len(summary.dataset.trajectories)} trajectory rows"
    )
    return 0
