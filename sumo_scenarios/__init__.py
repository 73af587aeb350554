"""SUMO files of the five-lane highway scenario and an API to locate and build them.

The scenario is a straight five-lane highway (one SUMO edge ``road``) built with
netconvert from the plain-XML sources in ``data/`` (``highway.nod.xml``,
``highway.edg.xml``). ``data/`` also holds the built network
(``highway.net.xml``), the vehicle types (``highway.vtypes.xml``), an example
route file (``highway.rou.xml``, traffic placed with seed 0 and a SUMO-driven
ego) and ``highway.sumocfg``, so that ``sumo -c sumo_scenarios/data/highway.sumocfg``
opens the scenario as it is.

Conventions (shared with the gridding code, keep them):

* ``x`` [m] along the road from the start of the course, increasing in the
  driving direction; the course is ``0 <= x <= course_length_m``.
* ``y`` [m] lateral, increasing to the left, ``y = 0`` at the right road edge,
  so that lane ``k`` (0 = rightmost, SUMO's convention) has its centre at
  ``(k + 0.5) * lane_width_m``; the left road edge is ``n_lanes * lane_width_m``.
* Positions are vehicle centres (SUMO reports front bumpers; the backend converts).
* The ego vehicle has the id :data:`EGO_ID`; the other vehicles ``veh000``, ...
* In SUMO's network coordinates the road runs along +x from ``(0, 0)`` with its
  lanes to the right of the edge line, so ``y = y_net + n_lanes * lane_width_m``.

Traffic placement (:func:`place_traffic`): each other vehicle gets a lane drawn
uniformly among the lanes with room left and a start position drawn uniformly
among the configurations with at least ``min_gap_m`` bumper to bumper in its
lane, inside the *traffic zone*
``traffic_start_m <= x_centre <= traffic_end_m``. By default the zone ends at
``course_length_m * (1 - vehicle_speed_mps / ego_max_speed_mps)``, the farthest
start the ego can still catch before the end of the course at its top speed, so
that every car is met. More vehicles than fit the zone is an impossible scenario
(``ValueError``).

Episode end: the episode ends with status ``ok`` when the ego reaches the far end
(SUMO removes it on arrival); if ``time_limit_s`` passes first, the batch records
it with status ``failed`` and a ``failure_reason`` starting with ``"time limit"``,
and keeps its trajectory (see :mod:`demo_gen.sumo_backend`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import os
import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from xml.sax.saxutils import quoteattr

import numpy as np

logger = logging.getLogger(__name__)

DATA_DIR = Path(__file__).resolve().parent / "data"
N_LANES = 5
EGO_ID = "ego"
EDGE_ID = "road"
ROUTE_ID = "course"
OTHER_ID_FORMAT = "veh{:03d}"
TRAFFIC_MODES = ("constant", "sumo")

#: Values of the committed network (``data/highway.net.xml``).
DEFAULT_COURSE_LENGTH_M = 1000.0
DEFAULT_LANE_WIDTH_M = 3.2
#: Edge speed limit [m/s]; above every vehicle's own maximum speed, so it never binds.
ROAD_SPEED_LIMIT_MPS = 40.0


@dataclass(frozen=True)
class ScenarioParams:
    """Parameters of the highway scenario, each with its default.

    Attributes:
        course_length_m: length of the course [m]; the goal is its far end.
        lane_width_m: lane width [m] (five lanes).
        n_vehicles: number of other vehicles (0 allowed).
        vehicle_speed_mps: speed of the other vehicles [m/s] (constant in the
            default traffic mode; their desired speed in traffic mode ``sumo``).
        traffic: ``"constant"`` (the paper: constant speed, no lane changes, they
            do not react to the ego) or ``"sumo"`` (ordinary SUMO drivers: Krauss
            car following and SL2015 sublane lane changes, so they react).
        ego_max_speed_mps: top speed of the ego [m/s].
        ego_start_speed_mps: speed of the ego at departure [m/s].
        ego_start_lane: lane of the ego at departure (0 = rightmost).
        vehicle_length_m: length of every vehicle, ego included [m]
            (a grid cell is one car length).
        vehicle_width_m: width of every vehicle [m].
        min_gap_m: smallest bumper-to-bumper gap between two other vehicles of
            one lane at the start [m].
        traffic_start_m: smallest start x (centre) of another vehicle [m].
        traffic_end_m: largest start x (centre) of another vehicle [m];
            ``None`` = ``course_length_m * (1 - vehicle_speed_mps /
            ego_max_speed_mps)``.
        step_length_s: simulation step [s]; every step is recorded.
        time_limit_s: longest episode [s].
        lateral_resolution_m: SUMO sublane width [m] (``--lateral-resolution``).
    """

    course_length_m: float = DEFAULT_COURSE_LENGTH_M
    lane_width_m: float = DEFAULT_LANE_WIDTH_M
    n_vehicles: int = 15
    vehicle_speed_mps: float = 20.0
    traffic: str = "constant"
    ego_max_speed_mps: float = 30.0
    ego_start_speed_mps: float = 25.0
    ego_start_lane: int = 2
    vehicle_length_m: float = 5.0
    vehicle_width_m: float = 1.8
    min_gap_m: float = 10.0
    traffic_start_m: float = 40.0
    traffic_end_m: float | None = None
    step_length_s: float = 0.1
    time_limit_s: float = 90.0
    lateral_resolution_m: float = 0.8

    def __post_init__(self) -> None:
        validate_params(self)

    @property
    def road_width_m(self) -> float:
        """Width of the carriageway [m]."""
        return N_LANES * self.lane_width_m

    @property
    def traffic_zone_m(self) -> tuple[float, float]:
        """``(first, last)`` admissible start x of another vehicle's centre [m]."""
        end = self.traffic_end_m
        if end is None:
            end = self.course_length_m * (
                1.0 - self.vehicle_speed_mps / self.ego_max_speed_mps
            )
        return float(self.traffic_start_m), float(end)

    @property
    def capacity(self) -> int:
        """Most other vehicles that fit the traffic zone with ``min_gap_m``."""
        first, last = self.traffic_zone_m
        spacing = self.vehicle_length_m + self.min_gap_m
        if last < first:
            return 0
        return N_LANES * (int(np.floor((last - first) / spacing + 1e-9)) + 1)

    @property
    def max_steps(self) -> int:
        """Number of simulation steps within the time limit."""
        return int(round(self.time_limit_s / self.step_length_s))

    def to_dict(self) -> dict[str, Any]:
        """The parameters as a JSON-ready dict (for the dataset manifest)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> ScenarioParams:
        """Build from :meth:`to_dict` output; ``ValueError`` on unknown keys."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - names)
        if unknown:
            raise ValueError(f"unknown scenario parameter(s): {', '.join(unknown)}")
        return cls(**values)


def _positive(name: str, value: float) -> None:
    if not np.isfinite(value) or value <= 0:
        raise ValueError(f"scenario parameter {name} must be positive, got {value!r}")


def validate_params(params: ScenarioParams) -> None:
    """Raise a one-line ``ValueError`` naming the first impossible parameter.

    Args:
        params: the scenario parameters.

    Raises:
        ValueError: a non-positive length, width, speed or step; a traffic mode
            other than :data:`TRAFFIC_MODES`; an ego start lane outside 0..4; a
            lane narrower than a vehicle; other vehicles not slower than the ego's
            top speed; more vehicles than fit the traffic zone; a traffic zone
            outside the course.
    """
    for name in (
        "course_length_m",
        "lane_width_m",
        "vehicle_speed_mps",
        "ego_max_speed_mps",
        "vehicle_length_m",
        "vehicle_width_m",
        "step_length_s",
        "time_limit_s",
        "lateral_resolution_m",
    ):
        _positive(name, float(getattr(params, name)))
    n = params.n_vehicles
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
        raise ValueError(
            f"scenario parameter n_vehicles must be an integer, "
            f"got {params.n_vehicles!r}"
        )
    if params.n_vehicles < 0:
        raise ValueError(
            f"scenario parameter n_vehicles must be >= 0, got {params.n_vehicles}"
        )
    if params.traffic not in TRAFFIC_MODES:
        raise ValueError(
            f"unknown traffic mode {params.traffic!r} "
            f"(choose from {', '.join(TRAFFIC_MODES)})"
        )
    if params.ego_start_lane not in range(N_LANES):
        raise ValueError(
            f"ego_start_lane must be in 0..{N_LANES - 1}, got {params.ego_start_lane!r}"
        )
    if not 0 <= params.ego_start_speed_mps <= params.ego_max_speed_mps:
        raise ValueError(
            "ego_start_speed_mps must be in [0, ego_max_speed_mps], "
            f"got {params.ego_start_speed_mps!r}"
        )
    if params.min_gap_m < 0:
        raise ValueError(f"min_gap_m must be >= 0, got {params.min_gap_m!r}")
    if params.vehicle_width_m >= params.lane_width_m:
        raise ValueError(
            f"lane_width_m {params.lane_width_m} must exceed "
            f"vehicle_width_m {params.vehicle_width_m}"
        )
    if params.vehicle_speed_mps >= params.ego_max_speed_mps:
        raise ValueError(
            f"vehicle_speed_mps {params.vehicle_speed_mps} must be below "
            f"ego_max_speed_mps {params.ego_max_speed_mps} "
            "(the ego is the faster vehicle)"
        )
    if params.course_length_m < 10 * params.vehicle_length_m:
        raise ValueError(
            f"course_length_m {params.course_length_m} is shorter than "
            f"ten vehicle lengths"
        )
    if params.lateral_resolution_m > params.lane_width_m:
        raise ValueError("lateral_resolution_m must not exceed lane_width_m")
    steps = params.time_limit_s / params.step_length_s
    if abs(steps - round(steps)) > 1e-6:
        raise ValueError(
            f"time_limit_s {params.time_limit_s} is not a whole number "
            f"of steps of {params.step_length_s} s"
        )
    if params.n_vehicles > 0:
        first, last = params.traffic_zone_m
        half = params.vehicle_length_m / 2
        if (
            first < params.vehicle_length_m + half
            or last > params.course_length_m - half
        ):
            raise ValueError(
                f"traffic zone [{first:g}, {last:g}] m must lie inside the course, "
                "ahead of the ego's start"
            )
        if params.n_vehicles > params.capacity:
            raise ValueError(
                f"{params.n_vehicles} vehicles do not fit the traffic zone "
                f"[{first:g}, {last:g}] m with min_gap_m {params.min_gap_m:g} "
                f"(at most {params.capacity})"
            )


# ---------------------------------------------------------------------------
# Traffic placement


@dataclass(frozen=True)
class Traffic:
    """Start state of the other vehicles of one episode.

    Attributes:
        vehicle_ids: ids, ``veh000`` ... in order of x.
        lane: ``[n]`` int start lanes (0 = rightmost).
        x_m: ``[n]`` start x of each centre [m], increasing within a lane.
        speed_mps: ``[n]`` start speeds [m/s].
    """

    vehicle_ids: tuple[str, ...]
    lane: np.ndarray
    x_m: np.ndarray
    speed_mps: np.ndarray


def place_traffic(params: ScenarioParams, rng: np.random.Generator) -> Traffic:
    """Draw the start lanes and positions of the other vehicles.

    Each vehicle in turn takes a lane uniformly among the lanes with room left;
    within a lane with ``k`` vehicles the positions are uniform over all
    configurations that keep ``min_gap_m`` (``k`` sorted uniforms on a shortened
    zone, shifted by one spacing each).

    Args:
        params: scenario parameters (validated).
        rng: the generator that places them.

    Returns:
        The traffic, sorted by x then lane.
    """
    n = int(params.n_vehicles)
    if n == 0:
        empty = np.zeros(0)
        return Traffic((), empty.astype(np.int64), empty, empty)
    first, last = params.traffic_zone_m
    spacing = params.vehicle_length_m + params.min_gap_m
    per_lane_capacity = params.capacity // N_LANES
    counts = np.zeros(N_LANES, dtype=np.int64)
    for _ in range(n):
        room = np.flatnonzero(counts < per_lane_capacity)
        counts[rng.choice(room)] += 1
    lanes, xs = [], []
    for lane, k in enumerate(counts):
        if k == 0:
            continue
        span = (last - first) - (k - 1) * spacing
        u = np.sort(rng.uniform(0.0, max(span, 0.0), size=k))
        xs.append(first + u + spacing * np.arange(k))
        lanes.append(np.full(k, lane, dtype=np.int64))
    lane_arr = np.concatenate(lanes)
    x_arr = np.concatenate(xs)
    order = np.lexsort((lane_arr, x_arr))
    ids = tuple(OTHER_ID_FORMAT.format(i) for i in range(n))
    return Traffic(
        ids, lane_arr[order], x_arr[order], np.full(n, float(params.vehicle_speed_mps))
    )


# ---------------------------------------------------------------------------
# Files


def _f(value: float) -> str:
    return f"{float(value):.2f}"


def nodes_xml(course_length_m: float) -> str:
    """Plain-XML nodes of the road (``*.nod.xml`` text)."""
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        "<nodes>\n"
        '    <node id="start" x="0.00" y="0.00" type="priority"/>\n'
        f'    <node id="end" x="{_f(course_length_m)}" y="0.00" type="priority"/>\n'
        "</nodes>\n"
    )


def edges_xml(lane_width_m: float) -> str:
    """Plain-XML edges of the road (``*.edg.xml`` text)."""
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        "<edges>\n"
        f'    <edge id="{EDGE_ID}" from="start" to="end" numLanes="{N_LANES}" '
        f'speed="{_f(ROAD_SPEED_LIMIT_MPS)}" width="{_f(lane_width_m)}" '
        'spreadType="right"/>\n'
        "</edges>\n"
    )


def netconvert_binary() -> str:
    """Path of the netconvert binary (eclipse-sumo wheel, else ``PATH``)."""
    return _sumo_binary("netconvert")


def sumo_binary() -> str:
    """Path of the sumo binary (eclipse-sumo wheel, else ``PATH``)."""
    return _sumo_binary("sumo")


def _sumo_binary(name: str) -> str:
    try:
        import sumo  # the eclipse-sumo wheel

        candidate = Path(sumo.SUMO_HOME) / "bin" / name
        if candidate.exists():
            return str(candidate)
    except ImportError:  # pragma: no cover - the wheel is a dependency
        pass
    found = shutil.which(name)
    if found is None:  # pragma: no cover
        raise FileNotFoundError(f"SUMO binary {name!r} not found")
    return found


def run_netconvert(nodes: Path, edges: Path, out: Path) -> None:
    """Build ``out`` (a ``.net.xml``) from plain-XML nodes and edges.

    Args:
        nodes: ``*.nod.xml`` file.
        edges: ``*.edg.xml`` file.
        out: network file to write (written atomically).

    Raises:
        RuntimeError: netconvert failed (its stderr in the message).
    """
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out.parent, prefix=".netconvert-") as tmp:
        # run on copies with bare names, so the header comment names no folder
        shutil.copyfile(nodes, Path(tmp) / nodes.name)
        shutil.copyfile(edges, Path(tmp) / edges.name)
        cmd = [
            netconvert_binary(),
            "--node-files",
            nodes.name,
            "--edge-files",
            edges.name,
            "--output-file",
            out.name,
            "--no-turnarounds",
            "true",
            "--no-warnings",
            "true",
        ]
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False, cwd=tmp)
        built = Path(tmp) / out.name
        if proc.returncode != 0 or not built.exists():
            raise RuntimeError(f"netconvert failed: {proc.stderr.strip()[:500]}")
        os.replace(built, out)


def default_cache_dir() -> Path:
    """Folder for networks built for non-default geometries."""
    user = os.getuid() if hasattr(os, "getuid") else 0
    root = os.environ.get("BCIRL_CACHE_DIR") or os.path.join(
        tempfile.gettempdir(), f"bcirl-cache-{user}"
    )
    return Path(root) / "sumo_networks"


def network_file(
    course_length_m: float = DEFAULT_COURSE_LENGTH_M,
    lane_width_m: float = DEFAULT_LANE_WIDTH_M,
    cache_dir: str | os.PathLike | None = None,
) -> Path:
    """Locate (or build once) the network of a course length and lane width.

    The default geometry is the committed ``data/highway.net.xml``; any other is
    built with netconvert into ``cache_dir`` (default :func:`default_cache_dir`)
    and reused afterwards.

    Args:
        course_length_m: course length [m].
        lane_width_m: lane width [m].
        cache_dir: where to build non-default networks.

    Returns:
        Path of the ``.net.xml`` file.
    """
    _positive("course_length_m", course_length_m)
    _positive("lane_width_m", lane_width_m)
    if _f(course_length_m) == _f(DEFAULT_COURSE_LENGTH_M) and _f(lane_width_m) == _f(
        DEFAULT_LANE_WIDTH_M
    ):
        return DATA_DIR / "highway.net.xml"
    folder = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    key = hashlib.sha1(
        (nodes_xml(course_length_m) + edges_xml(lane_width_m)).encode()
    ).hexdigest()[:12]
    out = folder / f"highway-{key}.net.xml"
    if out.exists():
        return out
    return build_network(folder, course_length_m, lane_width_m, stem=f"highway-{key}")


def strip_comments(xml_text: str) -> str:
    """XML text without comments and blank lines (to compare built networks)."""
    text = re.sub(r"<!--.*?-->", "", xml_text, flags=re.DOTALL)
    return "\n".join(line.rstrip() for line in text.splitlines() if line.strip())


def build_network(
    out_dir: str | os.PathLike,
    course_length_m: float = DEFAULT_COURSE_LENGTH_M,
    lane_width_m: float = DEFAULT_LANE_WIDTH_M,
    stem: str = "highway",
) -> Path:
    """Write ``{stem}.nod.xml``, ``{stem}.edg.xml`` and build ``{stem}.net.xml``.

    Args:
        out_dir: folder to write into (created).
        course_length_m: course length [m].
        lane_width_m: lane width [m].
        stem: file name stem.

    Returns:
        Path of the built network.
    """
    folder = Path(out_dir)
    folder.mkdir(parents=True, exist_ok=True)
    nodes = folder / f"{stem}.nod.xml"
    edges = folder / f"{stem}.edg.xml"
    _atomic_text(nodes, nodes_xml(course_length_m))
    _atomic_text(edges, edges_xml(lane_width_m))
    out = folder / f"{stem}.net.xml"
    run_netconvert(nodes, edges, out)
    return out


def _atomic_text(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            handle.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def vtypes_xml(params: ScenarioParams) -> str:
    """The vehicle types (``<additional>`` text) for the given parameters.

    ``ego``: the scripted demonstrator; its ``lcAccelLat`` is high so that a TraCI
    ``changeSublane`` request of ``v_lat * dt`` is carried out within one step
    (the controller enforces its own lateral-rate limit). ``other``: traffic of
    mode ``constant`` (the backend sets speedMode 0 / laneChangeMode 0).
    ``other_driver``: traffic of mode ``sumo`` (Krauss with driver imperfection
    ``sigma`` 0.5, SL2015 sublane lane changing).
    """
    length, width = _f(params.vehicle_length_m), _f(params.vehicle_width_m)
    ego_max = _f(params.ego_max_speed_mps)
    other_max = _f(params.vehicle_speed_mps)
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        "<additional>\n"
        f'    <vType id="ego" vClass="passenger" length="{length}" width="{width}" '
        f'minGap="0.50" maxSpeed="{ego_max}" accel="3.00" decel="6.00" '
        'emergencyDecel="9.00" sigma="0" speedFactor="1" speedDev="0" '
        'maxSpeedLat="3.00" lcAccelLat="50.00" latAlignment="center" color="1,0,0"/>\n'
        f'    <vType id="other" vClass="passenger" length="{length}" width="{width}" '
        f'minGap="2.50" maxSpeed="{other_max}" accel="2.60" decel="4.50" sigma="0" '
        'speedFactor="1" speedDev="0" maxSpeedLat="1.00" latAlignment="center" '
        'color="1,1,0"/>\n'
        f'    <vType id="other_driver" vClass="passenger" length="{length}" '
        f'width="{width}" minGap="2.50" maxSpeed="{other_max}" accel="2.60" '
        'decel="4.50" sigma="0.5" speedFactor="1" speedDev="0" maxSpeedLat="1.00" '
        'latAlignment="center" color="0,1,1"/>\n'
        "</additional>\n"
    )


def routes_xml(params: ScenarioParams, traffic: Traffic, ego_type: str = "ego") -> str:
    """Route file text: the ego at the start and the other vehicles of ``traffic``.

    Every vehicle departs at time 0 at its place (``insertionChecks="none"``, so
    that SUMO inserts all of them in the first step), front bumper at
    ``x + length / 2``; the ego's rear is at ``x = 0``.
    """
    half = params.vehicle_length_m / 2
    other_type = "other" if params.traffic == "constant" else "other_driver"
    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        "<routes>",
        f'    <route id="{ROUTE_ID}" edges="{EDGE_ID}"/>',
    ]
    lines.append(
        f'    <vehicle id="{EGO_ID}" type={quoteattr(ego_type)} route="{ROUTE_ID}" '
        f'depart="0.00" departPos="{_f(params.vehicle_length_m)}" '
        f'departLane="{params.ego_start_lane}" '
        f'departSpeed="{_f(params.ego_start_speed_mps)}" arrivalPos="max" '
        'insertionChecks="none"/>'
    )
    for vid, lane, x, v in zip(
        traffic.vehicle_ids, traffic.lane, traffic.x_m, traffic.speed_mps, strict=True
    ):
        lines.append(
            f'    <vehicle id="{vid}" type="{other_type}" route="{ROUTE_ID}" '
            f'depart="0.00" departPos="{x + half:.3f}" departLane="{int(lane)}" '
            f'departSpeed="{_f(v)}" arrivalPos="max" insertionChecks="none"/>'
        )
    lines.append("</routes>")
    return "\n".join(lines) + "\n"


#: SUMO options every run of the scenario uses (also written to the .sumocfg).
def sumo_options(params: ScenarioParams) -> dict[str, str]:
    """SUMO options of the scenario: step, sublanes, no teleports, collisions."""
    return {
        "step-length": f"{params.step_length_s:g}",
        "lateral-resolution": f"{params.lateral_resolution_m:g}",
        "time-to-teleport": "-1",
        "collision.action": "warn",
        "collision.mingap-factor": "0",
        "end": f"{params.time_limit_s:g}",
        "no-step-log": "true",
        "no-warnings": "true",
        "duration-log.disable": "true",
    }


def sumocfg_xml(
    net: str, vtypes: str, routes: str, params: ScenarioParams, seed: int = 0
) -> str:
    """``.sumocfg`` text pointing at the given files (paths as written)."""
    groups = {
        "input": {"net-file": net, "additional-files": vtypes, "route-files": routes},
        "time": {"step-length": None, "end": None},
        "processing": {
            "lateral-resolution": None,
            "time-to-teleport": None,
            "collision.action": None,
            "collision.mingap-factor": None,
        },
        "report": {
            "no-step-log": None,
            "no-warnings": None,
            "duration-log.disable": None,
        },
        "random_number": {"seed": str(int(seed))},
    }
    options = sumo_options(params)
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', "<configuration>"]
    for group, entries in groups.items():
        lines.append(f"    <{group}>")
        for key, value in entries.items():
            value = options[key] if value is None else value
            lines.append(f"        <{key} value={quoteattr(value)}/>")
        lines.append(f"    </{group}>")
    lines.append("</configuration>")
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class EpisodeFiles:
    """The files of one episode's scenario.

    Attributes:
        sumocfg: configuration; ``sumo -c sumocfg`` runs the episode's traffic
            with a SUMO-driven ego.
        net: network file.
        vtypes: vehicle types (additional file).
        routes: route file (ego and other vehicles).
        traffic: the placed other vehicles.
        sumo_seed: SUMO's ``--seed``.
    """

    sumocfg: Path
    net: Path
    vtypes: Path
    routes: Path
    traffic: Traffic
    sumo_seed: int


def write_episode_files(
    out_dir: str | os.PathLike,
    params: ScenarioParams,
    seed: int,
    cache_dir: str | os.PathLike | None = None,
    ego_type: str = "ego",
) -> EpisodeFiles:
    """Write the vehicle types, route file and ``.sumocfg`` of one episode.

    Args:
        out_dir: folder to write ``episode.{vtypes.xml,rou.xml,sumocfg}`` into.
        params: scenario parameters.
        seed: episode seed; it places the traffic (``np.random.default_rng(seed)``)
            and seeds SUMO.
        cache_dir: where non-default networks are built (see :func:`network_file`).
        ego_type: vType of the ego (``"ego"``).

    Returns:
        The written files and the traffic.
    """
    if int(seed) < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    folder = Path(out_dir)
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(int(seed))
    traffic = place_traffic(params, rng)
    sumo_seed = int(rng.integers(0, 2**31 - 1))
    net = network_file(params.course_length_m, params.lane_width_m, cache_dir)
    vtypes = folder / "episode.vtypes.xml"
    routes = folder / "episode.rou.xml"
    cfg = folder / "episode.sumocfg"
    _atomic_text(vtypes, vtypes_xml(params))
    _atomic_text(routes, routes_xml(params, traffic, ego_type))
    _atomic_text(
        cfg, sumocfg_xml(str(net), vtypes.name, routes.name, params, sumo_seed)
    )
    return EpisodeFiles(cfg, net, vtypes, routes, traffic, sumo_seed)


def default_files() -> dict[str, Path]:
    """Paths of the committed scenario files in ``data/``."""
    names = {
        "nodes": "highway.nod.xml",
        "edges": "highway.edg.xml",
        "net": "highway.net.xml",
        "vtypes": "highway.vtypes.xml",
        "routes": "highway.rou.xml",
        "sumocfg": "highway.sumocfg",
    }
    return {key: DATA_DIR / name for key, name in names.items()}


def write_default_files(out_dir: str | os.PathLike = DATA_DIR) -> dict[str, Path]:
    """(Re)write the committed scenario files: sources, network, types, cfg.

    The example route file places the default traffic with seed 0 and lets SUMO
    drive the ego (type ``ego``, SUMO's car following, no script).
    """
    folder = Path(out_dir)
    params = ScenarioParams()
    build_network(folder, params.course_length_m, params.lane_width_m)
    traffic = place_traffic(params, np.random.default_rng(0))
    _atomic_text(folder / "highway.vtypes.xml", vtypes_xml(params))
    _atomic_text(folder / "highway.rou.xml", routes_xml(params, traffic))
    _atomic_text(
        folder / "highway.sumocfg",
        sumocfg_xml(
            "highway.net.xml", "highway.vtypes.xml", "highway.rou.xml", params, seed=0
        ),
    )
    return {key: folder / path.name for key, path in default_files().items()}


__all__ = [
    "DATA_DIR",
    "EGO_ID",
    "EDGE_ID",
    "N_LANES",
    "TRAFFIC_MODES",
    "EpisodeFiles",
    "ScenarioParams",
    "Traffic",
    "build_network",
    "default_files",
    "edges_xml",
    "network_file",
    "nodes_xml",
    "place_traffic",
    "routes_xml",
    "run_netconvert",
    "sumo_binary",
    "sumo_options",
    "sumocfg_xml",
    "validate_params",
    "vtypes_xml",
    "write_default_files",
    "write_episode_files",
]
