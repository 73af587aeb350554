"""``bcirl generate``: headless batch generation of labelled demonstrations.

``bcirl generate --sim sumo --styles aggressive,evasive --controller rule|potential
--episodes N --seed S --workers W [--executor local|ray] [--ray-address
HOST:PORT] --out DATASET`` plus the
scenario options below. ``--episodes`` counts episodes *per style*. Running the
same command again resumes an interrupted batch (a finished one is left as it is).
Bad input gives a one-line error, exit status 2, and writes nothing. A bar on
stderr counts the episodes (``--quiet``, or its older name ``--no-progress``:
none).

Every default is the one of :class:`demo_gen.batch.GenerateConfig` (the
command's frozen config) and of its :class:`sumo_scenarios.ScenarioParams`.
"""

from __future__ import annotations

import argparse

from analysis.cli._parallel import add_executor_arguments
from analysis.cli._progress import Bars, add_quiet, is_quiet
from demo_gen import batch
from demo_gen.controllers import CONTROLLERS
from sumo_scenarios import ScenarioParams

#: CLI option -> (ScenarioParams field, help text).
SCENARIO_OPTIONS: dict[str, tuple[str, str]] = {
    "course_length": ("course_length_m", "course length [m]"),
    "lane_width": ("lane_width_m", "lane width [m]"),
    "vehicles": ("n_vehicles", "number of other vehicles"),
    "vehicle_speed": ("vehicle_speed_mps", "speed of the other vehicles [m/s]"),
    "traffic": ("traffic", "constant (paper) | sumo (ordinary SUMO drivers)"),
    "ego_max_speed": ("ego_max_speed_mps", "top speed of the ego [m/s]"),
    "time_limit": ("time_limit_s", "longest episode [s]"),
    "step_length": ("step_length_s", "simulation step, every step recorded [s]"),
}


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``generate`` to the ``bcirl`` parser."""
    p = sub.add_parser(
        "generate",
        help="generate labelled driving demonstrations",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    d = batch.GenerateConfig()
    p.add_argument("--sim", default=d.sim, help="simulator: sumo | highway-env")
    p.add_argument(
        "--styles",
        default=",".join(d.styles),
        help="comma-separated styles: aggressive, evasive, passive",
    )
    p.add_argument(
        "--controller", default=d.controller, help="controller family: rule | potential"
    )
    p.add_argument(
        "--episodes",
        type=int,
        default=d.episodes,
        help="episodes per style (default %(default)s)",
    )
    p.add_argument("--seed", type=int, default=d.seed, help="batch seed (>= 0)")
    add_executor_arguments(p, d, "episodes")
    p.add_argument("--out", required=True, help="dataset folder to write or resume")
    add_quiet(p, "--no-progress")
    g = p.add_argument_group("scenario")
    for option, (name, help_text) in SCENARIO_OPTIONS.items():
        default = getattr(d.scenario, name)
        g.add_argument(
            "--" + option.replace("_", "-"),
            type=type(default),
            default=default,
            help=f"{help_text} (default %(default)s)",
        )
    p.set_defaults(func=run)


def config_from_args(args: argparse.Namespace) -> batch.GenerateConfig:
    """Validated batch configuration from the parsed arguments.

    Raises:
        ValueError: any bad setting (one line).
    """
    scenario = ScenarioParams(
        **{
            name: getattr(args, option)
            for option, (name, _) in SCENARIO_OPTIONS.items()
        }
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
        ray_address=args.ray_address,
    )


def run(args: argparse.Namespace) -> int:
    """Handler of ``bcirl generate``; returns the exit status."""
    if args.controller not in CONTROLLERS:
        raise ValueError(
            f"unknown controller {args.controller!r} "
            f"(choose from {', '.join(sorted(CONTROLLERS))})"
        )
    config = config_from_args(args)
    # the bar appears with the first report, after the output folder and the
    # settings were checked, so that an error is the only line printed
    with Bars("generate", "episode", quiet=is_quiet(args)) as bars:

        def progress(done: int, total: int) -> None:
            bars("", done, total)

        summary = batch.generate(config, args.out, progress=progress)
    n = len(summary.dataset.episodes)
    print(
        f"wrote {args.out}: {n} episodes ({summary.n_failed} failed, "
        f"{summary.n_run} run now, {summary.n_resumed} resumed), "
        f"{len(summary.dataset.trajectories)} trajectory rows"
    )
    return 0
