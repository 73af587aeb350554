"""``bcirl generate``: headless batch generation of labelled demonstrations.

``bcirl generate --sim sumo --styles aggressive,evasive --controller rule|potential
--episodes N --seed S --workers W [--executor local|ray] [--ray-address
HOST:PORT] --out DATASET`` plus the
scenario options below. ``--episodes`` counts episodes *per style*. Running the
same command again resumes an interrupted batch (a finished one is left as it is).
``--controller`` also takes a controller of your own, ``module:attribute`` or
``path/to/file.py:attribute``, and ``--styles`` then the styles it declares
(the protocol: demo_gen/controllers/base.py; an example:
examples/my_controller.py). ``--workers 1`` runs the episodes in this process.
Bad input gives a one-line error, exit status 2, and writes nothing. A bar on
stderr counts the episodes (``--quiet``, or its older name ``--no-progress``:
none).

Every default is the one of :class:`demo_gen.batch.GenerateConfig` (the
command's frozen config) and of its :class:`sumo_scenarios.ScenarioParams`.
``--lanes`` and ``--lane-width`` set the generated road (both simulators);
``--net FILE.net.xml --edge ID`` (SUMO only) drives on a straight edge (any
direction) of a network of your own instead, whose lanes, lane width, length and
speed limit decide the road (``--course-length``, if given, must fit on it).
"""

from __future__ import annotations

import argparse

from analysis.cli._parallel import add_executor_arguments
from analysis.cli._parser import add_seed
from analysis.cli._progress import Bars, add_quiet, is_quiet
from demo_gen import batch
from demo_gen.controllers import CONTROLLERS
from sumo_scenarios import TRAFFIC_ALIASES, TRAFFIC_MODES, ScenarioParams
from sumo_scenarios.network import read_edge, scenario_on_edge

#: what ``bcirl generate --help`` says about the command (plain text)
DESCRIPTION = """\
Run a batch of headless episodes, each style's controller driving the ego, and
write the labelled demonstrations into the dataset folder OUT. --episodes
counts episodes per style.

Running the same command again resumes an interrupted batch (a finished one is
left as it is). Bad input gives a one-line error, exit status 2, and writes
nothing. A bar on stderr counts the episodes (--quiet, or its older name
--no-progress: none)."""

#: CLI option -> (ScenarioParams field, help text).
SCENARIO_OPTIONS: dict[str, tuple[str, str]] = {
    "course_length": ("course_length_m", "course length [m]"),
    "lanes": ("n_lanes", "lanes of the road"),
    "lane_width": ("lane_width_m", "lane width [m]"),
    "vehicles": ("n_vehicles", "number of other vehicles"),
    "vehicle_speed": ("vehicle_speed_mps", "speed of the other vehicles [m/s]"),
    "traffic": (
        "traffic",
        "constant (the paper's: constant speed, no lane changes) or native (the "
        "simulator's own drivers; its older name: sumo)",
    ),
    "ego_max_speed": ("ego_max_speed_mps", "top speed of the ego [m/s]"),
    "time_limit": ("time_limit_s", "longest episode [s]"),
    "step_length": ("step_length_s", "simulation step, every step recorded [s]"),
}
#: Scenario options that a network of the user's own (--net) decides; given
#: with --net, --lanes and --lane-width conflict, and --course-length must fit.
ROAD_OPTIONS = ("course_length", "lanes", "lane_width")


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``generate`` to the ``bcirl`` parser."""
    p = sub.add_parser(
        "generate",
        help="generate labelled driving demonstrations",
        description=DESCRIPTION,
    )
    d = batch.GenerateConfig()
    p.add_argument("--sim", default=d.sim, choices=batch.SIMULATORS, help="simulator")
    p.add_argument(
        "--styles",
        default=",".join(d.styles),
        help="comma-separated styles: aggressive, evasive, passive, or those "
        "your own controller declares",
    )
    p.add_argument(
        "--controller",
        default=d.controller,
        help=f"controller family: {' or '.join(CONTROLLERS)}, or your own as "
        "MODULE:ATTRIBUTE or FILE.py:ATTRIBUTE",
    )
    p.add_argument(
        "--episodes", type=int, default=d.episodes, help="episodes per style"
    )
    add_seed(p, d.seed, "batch seed")
    add_executor_arguments(p, d, "episodes")
    p.add_argument(
        "--out",
        required=True,
        help="dataset folder to write (new or empty) or to resume",
    )
    add_quiet(p, "--no-progress")
    g = p.add_argument_group("scenario")
    for option, (name, help_text) in SCENARIO_OPTIONS.items():
        default = getattr(d.scenario, name)
        g.add_argument(
            "--" + option.replace("_", "-"),
            type=_traffic_mode if option == "traffic" else type(default),
            choices=TRAFFIC_MODES if option == "traffic" else None,
            # None: not given (the road options are then the network's with --net)
            default=None if option in ROAD_OPTIONS else default,
            help=f"{help_text} (default {default})"
            if option in ROAD_OPTIONS
            else help_text,
        )
    g.add_argument(
        "--net",
        metavar="FILE.net.xml",
        default=None,
        help="drive on a straight edge of your own SUMO network "
        "(--sim sumo; its lanes, lane width, length and speed limit)",
    )
    g.add_argument(
        "--edge",
        metavar="EDGE_ID",
        default=None,
        help="the edge of --net to drive on",
    )
    p.set_defaults(func=run)


def _traffic_mode(text: str) -> str:
    """``--traffic``'s value, an older name mapped to the mode (``sumo``: native)."""
    return TRAFFIC_ALIASES.get(text, text)


def config_from_args(args: argparse.Namespace) -> batch.GenerateConfig:
    """Validated batch configuration from the parsed arguments.

    Raises:
        ValueError: any bad setting (one line).
    """
    values = {
        name: getattr(args, option)
        for option, (name, _) in SCENARIO_OPTIONS.items()
        if getattr(args, option) is not None
    }
    if args.net is None:
        if args.edge is not None:
            raise ValueError("--edge needs --net")
        scenario = ScenarioParams(**values)
    else:
        if args.edge is None:
            raise ValueError("--net needs --edge (the edge to drive on)")
        conflicting = [
            "--" + option.replace("_", "-")
            for option in ("lanes", "lane_width")
            if getattr(args, option) is not None
        ]
        if conflicting:
            raise ValueError(
                "--net takes the road from the network: "
                f"{' and '.join(conflicting)} conflict with it"
            )
        edge = read_edge(args.net, args.edge)
        scenario = scenario_on_edge(edge, values.pop("course_length_m", None), **values)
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
