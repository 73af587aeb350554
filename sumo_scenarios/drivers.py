"""SUMO's own drivers on the scenario's road: driver types, their stream, their files.

The scenario of ``bcirl reproduce sumo-drivers`` (docs/ARCHITECTURE.md,
"sumo_scenarios/"): no scripted ego; every vehicle is driven by SUMO's own
models, Krauss car following and LC2013 lane changing (no sublanes), on the
straight road of :mod:`sumo_scenarios.network` (:class:`DriversScenario`:
by default five lanes of :data:`~bcirl.driving.road.LANE_WIDTH_M`, 1.5 km,
a 120 km/h limit).

Driver types (:class:`DriverType`): named vType parameter sets. The built-in
ones (:data:`DRIVER_TYPES`) differ no more than real driver types do:

=========== ======= ============= ============= =============
type        tau [s] accel [m/s²]  speedFactor   lcAssertive
=========== ======= ============= ============= =============
assertive   1.0     2.6           1.10          1.5
moderate    1.3     2.2           1.00          1.0
cautious    1.6     1.8           0.95          0.7
=========== ======= ============= ============= =============

``tau`` is the driver's desired time headway, ``accel`` its largest
acceleration, ``speedFactor`` its desired speed relative to the limit and
``lcAssertive`` its willingness to accept short gaps when changing lanes.
``moderate`` lies midway in ``tau`` and ``accel`` and takes SUMO's defaults
for the other two (the limit, ``lcAssertive`` 1): the average driver. Every
other attribute keeps SUMO's default, in particular ``sigma`` 0.5 (driver
imperfection) and ``speedDev`` 0.1 (each vehicle draws its own speed factor
around its type's), so drivers vary within a type too. :data:`TYPE_SETS`
holds the two- and three-type sets; :func:`read_driver_types` reads others
from a vType file.

Stream (:func:`place_stream`): one episode is one SUMO run of
``n_vehicles`` vehicles that enter at the start of the course, in order of a
Poisson stream of ``flow_vph`` vehicles per hour (exponential gaps, rounded
to the step), each on a random lane at the highest safe speed, and leave at
its end: each drives the whole course. The demonstrators (``n_per_type[k]``
of type ``k``) take random places of the stream, never among its first or
last :data:`EDGE_SHARE` (they meet traffic ahead and behind); the others are
of type :data:`TRAFFIC_TYPE`, SUMO's default passenger driver. Vehicle ids
are ``<type>.<episode:03d>.<place:03d>``, so that
:func:`demonstrator_pattern` (``re.search``) selects a type's vehicles.

Files (:func:`write_drivers_episode`): ``road.net.xml``, ``drivers.vtypes.xml``,
``episode.rou.xml`` and ``episode.sumocfg`` in one folder; ``sumo -c
episode.sumocfg`` writes the episode's FCD (:data:`FCD_FILE`). Every file is
written through :func:`bcirl.driving.atomic.write_atomic`.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from xml.sax.saxutils import quoteattr

import numpy as np

from bcirl.driving.atomic import write_atomic
from bcirl.driving.road import (
    DEFAULT_EDGE_ID,
    LANE_WIDTH_M,
    N_LANES,
    VEHICLE_LENGTH_M,
    VEHICLE_WIDTH_M,
)
from sumo_scenarios.network import check_road, network_file, xml_number
from sumo_scenarios.params import check_positive

#: vType of the vehicles that are not demonstrators (SUMO's default passenger)
TRAFFIC_TYPE = "traffic"
#: SUMO's models every type uses unless its parameters name others
CAR_FOLLOW_MODEL = "Krauss"
LANE_CHANGE_MODEL = "LC2013"
#: speed limit of the road [m/s] (120 km/h)
DEFAULT_SPEED_LIMIT_MPS = 120.0 / 3.6
#: share of the stream at either end where no demonstrator is placed
EDGE_SHARE = 0.1
#: the FCD file an episode's ``.sumocfg`` writes
FCD_FILE = "fcd.xml.gz"
#: the one route (the whole edge)
ROUTE_ID = "course"
#: what a type's name may hold (it starts its vehicles' ids)
TYPE_NAME = re.compile(r"^[A-Za-z0-9_-]+$")


@dataclass(frozen=True)
class DriverType:
    """One driver type: a named set of SUMO vType attributes.

    Attributes:
        name: the vType id (letters, digits, ``_``, ``-``); the ground-truth
            style of its vehicles.
        attributes: ``((attribute, value), ...)`` SUMO vType attributes (e.g.
            ``("tau", "1.0")``) over the defaults of :func:`vtype_attributes`.
    """

    name: str
    attributes: tuple[tuple[str, str], ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not TYPE_NAME.match(self.name):
            raise ValueError(
                f"driver type name {self.name!r} must be letters, digits, _ or -"
            )
        if self.name == TRAFFIC_TYPE:
            raise ValueError(f"{TRAFFIC_TYPE!r} is the traffic's type, not a driver's")
        keys = [key for key, _ in self.attributes]
        if "id" in keys or len(set(keys)) != len(keys):
            raise ValueError(
                f"driver type {self.name!r}: attributes must be unique and not 'id'"
            )

    def get(self, key: str, default: str | None = None) -> str | None:
        """The value of attribute ``key`` (``default`` when not set)."""
        return dict(self.attributes).get(key, default)


#: the built-in driver types (module docstring)
DRIVER_TYPES: dict[str, DriverType] = {
    "assertive": DriverType(
        "assertive",
        (
            ("tau", "1.0"),
            ("accel", "2.6"),
            ("speedFactor", "1.1"),
            ("lcAssertive", "1.5"),
        ),
    ),
    "moderate": DriverType(
        "moderate",
        (
            ("tau", "1.3"),
            ("accel", "2.2"),
            ("speedFactor", "1.0"),
            ("lcAssertive", "1.0"),
        ),
    ),
    "cautious": DriverType(
        "cautious",
        (
            ("tau", "1.6"),
            ("accel", "1.8"),
            ("speedFactor", "0.95"),
            ("lcAssertive", "0.7"),
        ),
    ),
}
#: number of types -> the built-in set
TYPE_SETS: dict[int, tuple[str, ...]] = {
    2: ("assertive", "cautious"),
    3: ("assertive", "moderate", "cautious"),
}


def type_set(n_types: int) -> tuple[DriverType, ...]:
    """The built-in set of ``n_types`` driver types (:data:`TYPE_SETS`).

    Raises:
        ValueError: no built-in set of that size.
    """
    if n_types not in TYPE_SETS:
        raise ValueError(
            f"no built-in set of {n_types} driver types; choose "
            f"{' or '.join(map(str, TYPE_SETS))}, names or a vType file"
        )
    return tuple(DRIVER_TYPES[name] for name in TYPE_SETS[n_types])


def read_driver_types(path: str | os.PathLike) -> tuple[DriverType, ...]:
    """The driver types of a vType file (``<vType id=... .../>`` elements).

    Each ``vType`` is one type, its id the name, its other attributes over
    the defaults of :func:`vtype_attributes` (a file may set ``sigma``,
    ``speedDev``, ``decel``, another ``carFollowModel``, ...).

    Raises:
        ValueError: a missing or malformed file, no ``vType``, a vType with
            child elements, a name twice, or a bad name.
    """
    src = Path(path)
    if not src.is_file():
        raise ValueError(f"driver type file {str(src)!r} does not exist")
    try:
        root = ET.parse(src).getroot()
    except ET.ParseError as exc:
        raise ValueError(f"{src}: not well-formed XML ({exc})") from None
    types = []
    for element in root.iter("vType"):
        if len(element):
            raise ValueError(f"{src}: vType {element.get('id')!r} has child elements")
        if element.get("id") is None:
            raise ValueError(f"{src}: a vType has no id")
        attributes = tuple((k, v) for k, v in element.attrib.items() if k != "id")
        types.append(DriverType(element.get("id"), attributes))
    if not types:
        raise ValueError(f"{src}: no <vType> elements")
    check_type_set(types)
    return tuple(types)


def driver_types(spec: str) -> tuple[DriverType, ...]:
    """Resolve a ``--types`` value: a number, comma-separated names or a file.

    Args:
        spec: ``"2"`` or ``"3"`` (:data:`TYPE_SETS`), names of
            :data:`DRIVER_TYPES` (``"assertive,cautious"``), or the path of a
            vType file (:func:`read_driver_types`; a value ending in ``.xml``
            or naming a file).

    Raises:
        ValueError: none of these.
    """
    text = str(spec).strip()
    if text.isdigit():
        return type_set(int(text))
    if text.lower().endswith(".xml") or Path(text).is_file():
        return read_driver_types(text)
    names = [name.strip() for name in text.split(",") if name.strip()]
    unknown = [name for name in names if name not in DRIVER_TYPES]
    if unknown or not names:
        raise ValueError(
            f"unknown driver type(s) {','.join(unknown) or repr(text)}; choose "
            f"from {','.join(DRIVER_TYPES)}, a number "
            f"({' or '.join(map(str, TYPE_SETS))}) or a vType file"
        )
    types = tuple(DRIVER_TYPES[name] for name in names)
    check_type_set(types)
    return types


def check_type_set(types: Sequence[DriverType]) -> None:
    """Raise ``ValueError`` unless ``types`` are at least one, each named once."""
    names = [t.name for t in types]
    if not names:
        raise ValueError("at least one driver type is needed")
    if len(set(names)) != len(names):
        raise ValueError(f"each driver type may be named once: {','.join(names)}")


def demonstrator_pattern(types: Sequence[DriverType]) -> str:
    """The importer's ``demonstrators`` expression selecting the types' vehicles.

    ``re.search`` semantics (:func:`demo_gen.importers.import_fcd`), so it is
    anchored: ``^(?:assertive|cautious)\\.`` matches ``assertive.000.017`` but
    neither ``traffic.000.003`` nor the vehicles of a type ``xassertive``.
    """
    return "^(?:" + "|".join(re.escape(t.name) for t in types) + r")\."


def vehicle_id(type_name: str, episode: int, place: int) -> str:
    """The id of the vehicle at ``place`` of episode ``episode``'s stream."""
    return f"{type_name}.{int(episode):03d}.{int(place):03d}"


@dataclass(frozen=True)
class DriversScenario:
    """The road and the traffic of one episode.

    Attributes:
        course_length_m: length of the road [m]; every vehicle drives all of it.
        n_lanes: lanes of the road.
        lane_width_m: lane width [m].
        speed_limit_mps: the road's speed limit [m/s].
        n_vehicles: vehicles per episode, the demonstrators included.
        flow_vph: mean rate at which they enter [vehicles per hour].
        step_length_s: SUMO's step [s]; every step is recorded.
        vehicle_length_m: length of every vehicle [m].
        vehicle_width_m: width of every vehicle [m].
    """

    course_length_m: float = 1500.0
    n_lanes: int = N_LANES
    lane_width_m: float = LANE_WIDTH_M
    speed_limit_mps: float = DEFAULT_SPEED_LIMIT_MPS
    n_vehicles: int = 100
    flow_vph: float = 4000.0
    step_length_s: float = 0.1
    vehicle_length_m: float = VEHICLE_LENGTH_M
    vehicle_width_m: float = VEHICLE_WIDTH_M

    def __post_init__(self) -> None:
        for name in (
            "course_length_m",
            "lane_width_m",
            "flow_vph",
            "step_length_s",
            "vehicle_length_m",
            "vehicle_width_m",
        ):
            check_positive(name, float(getattr(self, name)))
        check_road(self.n_lanes, self.speed_limit_mps)
        n = self.n_vehicles
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
            raise ValueError(f"n_vehicles must be an integer >= 1, got {n!r}")
        if self.vehicle_width_m >= self.lane_width_m:
            raise ValueError(
                f"lane_width_m {self.lane_width_m} must exceed "
                f"vehicle_width_m {self.vehicle_width_m}"
            )
        if self.course_length_m < 10 * self.vehicle_length_m:
            raise ValueError(
                f"course_length_m {self.course_length_m} is shorter than ten "
                "vehicle lengths"
            )

    @property
    def demonstrator_places(self) -> range:
        """The places of the stream a demonstrator may take (module docstring)."""
        first = int(math.floor(EDGE_SHARE * self.n_vehicles))
        return range(first, self.n_vehicles - first)

    def to_dict(self) -> dict[str, Any]:
        """The parameters as a JSON-ready dict (for the dataset manifest)."""
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class Stream:
    """The vehicles of one episode, in order of departure.

    Attributes:
        vehicle_ids: ``[n_vehicles]`` ids (:func:`vehicle_id`).
        types: ``[n_vehicles]`` vType of each.
        depart_s: ``[n_vehicles]`` departure times [s], non-decreasing, whole
            steps.
    """

    vehicle_ids: tuple[str, ...]
    types: tuple[str, ...]
    depart_s: np.ndarray

    @property
    def demonstrators(self) -> dict[str, str]:
        """``{vehicle id: driver type}`` of the vehicles not of the traffic."""
        return {
            vid: vtype
            for vid, vtype in zip(self.vehicle_ids, self.types, strict=True)
            if vtype != TRAFFIC_TYPE
        }


def place_stream(
    scenario: DriversScenario,
    type_names: Sequence[str],
    n_per_type: Sequence[int],
    episode: int,
    rng: np.random.Generator,
) -> Stream:
    """Draw one episode's stream (module docstring).

    Args:
        scenario: the road and traffic.
        type_names: the driver types.
        n_per_type: demonstrators of each type in this episode.
        episode: the episode's index (in the vehicle ids).
        rng: the episode's generator.

    Returns:
        The :class:`Stream`.

    Raises:
        ValueError: more demonstrators than places for them.
    """
    if len(type_names) != len(n_per_type) or any(int(n) < 0 for n in n_per_type):
        raise ValueError("one demonstrator count >= 0 per driver type is needed")
    places = scenario.demonstrator_places
    n_demos = int(sum(n_per_type))
    if n_demos > len(places):
        raise ValueError(
            f"{n_demos} demonstrators per episode do not fit {scenario.n_vehicles} "
            f"vehicles (at most {len(places)}: none among the first or last "
            f"{EDGE_SHARE:.0%} of the stream); raise n_vehicles or episodes"
        )
    gaps_s = rng.exponential(3600.0 / scenario.flow_vph, scenario.n_vehicles)
    gaps_s[0] = 0.0
    step = scenario.step_length_s
    depart_s = np.round(np.cumsum(gaps_s) / step) * step
    chosen = rng.choice(np.asarray(places), size=n_demos, replace=False)
    labels = np.repeat(np.arange(len(type_names)), np.asarray(n_per_type, dtype=int))
    types = [TRAFFIC_TYPE] * scenario.n_vehicles
    for place, k in zip(chosen, rng.permutation(labels), strict=True):
        types[int(place)] = str(type_names[int(k)])
    ids = tuple(vehicle_id(t, episode, i) for i, t in enumerate(types))
    return Stream(vehicle_ids=ids, types=tuple(types), depart_s=depart_s)


def vtype_attributes(
    scenario: DriversScenario, driver: DriverType | None
) -> dict[str, str]:
    """All written attributes of a vType: the defaults, then the type's own.

    The defaults: ``vClass`` passenger, the scenario's vehicle size,
    :data:`CAR_FOLLOW_MODEL` and :data:`LANE_CHANGE_MODEL`; ``None`` is the
    traffic type (:data:`TRAFFIC_TYPE`, nothing more).
    """
    attributes = {
        "id": TRAFFIC_TYPE if driver is None else driver.name,
        "vClass": "passenger",
        "length": xml_number(scenario.vehicle_length_m),
        "width": xml_number(scenario.vehicle_width_m),
        "carFollowModel": CAR_FOLLOW_MODEL,
        "laneChangeModel": LANE_CHANGE_MODEL,
    }
    if driver is not None:
        attributes.update(dict(driver.attributes))
    return attributes


def vtypes_xml(scenario: DriversScenario, types: Sequence[DriverType]) -> str:
    """The vTypes (``<additional>`` text): the driver types and the traffic."""
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', "<additional>"]
    for driver in (*types, None):
        attributes = vtype_attributes(scenario, driver)
        text = " ".join(f"{k}={quoteattr(v)}" for k, v in attributes.items())
        lines.append(f"    <vType {text}/>")
    lines.append("</additional>")
    return "\n".join(lines) + "\n"


def routes_xml(stream: Stream) -> str:
    """Route file text: every vehicle of ``stream`` over the whole course.

    Each enters at the start (``departPos="base"``: its rear at ``x = 0``) on
    a random lane at the highest safe speed (``departSpeed="max"``; SUMO
    delays an insertion that is not safe) and leaves at the end.
    """
    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        "<routes>",
        f'    <route id="{ROUTE_ID}" edges="{DEFAULT_EDGE_ID}"/>',
    ]
    for vid, vtype, depart in zip(
        stream.vehicle_ids, stream.types, stream.depart_s, strict=True
    ):
        lines.append(
            f"    <vehicle id={quoteattr(vid)} type={quoteattr(vtype)} "
            f'route="{ROUTE_ID}" depart="{xml_number(depart)}" departLane="random" '
            'departPos="base" departSpeed="max" arrivalPos="max"/>'
        )
    lines.append("</routes>")
    return "\n".join(lines) + "\n"


def end_time_s(scenario: DriversScenario, stream: Stream) -> float:
    """The run's time limit [s], long enough for every vehicle to drive the course.

    The last departure plus ten times the course at the speed limit: a
    vehicle slower than a tenth of the limit on average has not driven it.
    """
    travel_s = scenario.course_length_m / scenario.speed_limit_mps
    return float(np.ceil(float(stream.depart_s[-1]) + 10.0 * travel_s))


def sumocfg_xml(
    scenario: DriversScenario, end_s: float, sumo_seed: int, names: dict[str, str]
) -> str:
    """``.sumocfg`` text of one episode.

    Krauss and LC2013 (no ``lateral-resolution``), no teleports of jammed
    vehicles, a vehicle that collides is removed (so it has not driven the
    course), FCD at every step into ``names["fcd"]``.

    Args:
        scenario: the road and traffic.
        end_s: the time limit [s].
        sumo_seed: SUMO's ``--seed``.
        names: file names of ``net``, ``vtypes``, ``routes`` and ``fcd``.
    """
    groups = {
        "input": {
            "net-file": names["net"],
            "additional-files": names["vtypes"],
            "route-files": names["routes"],
        },
        "output": {"fcd-output": names["fcd"]},
        "time": {"step-length": f"{scenario.step_length_s:g}", "end": f"{end_s:g}"},
        "processing": {"time-to-teleport": "-1", "collision.action": "remove"},
        "report": {
            "no-step-log": "true",
            "no-warnings": "true",
            "duration-log.disable": "true",
        },
        "random_number": {"seed": str(int(sumo_seed))},
    }
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', "<configuration>"]
    for group, entries in groups.items():
        lines.append(f"    <{group}>")
        for key, value in entries.items():
            lines.append(f"        <{key} value={quoteattr(value)}/>")
        lines.append(f"    </{group}>")
    lines.append("</configuration>")
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class DriversEpisodeFiles:
    """The files of one episode.

    Attributes:
        folder: where they are.
        sumocfg: ``sumo -c sumocfg`` (run in ``folder``) writes :attr:`fcd`.
        net: the road network.
        vtypes: the driver and traffic vTypes.
        routes: the stream.
        fcd: the FCD file the run writes (absent until then).
        stream: the episode's vehicles.
        sumo_seed: SUMO's ``--seed``.
        end_s: the run's time limit [s].
    """

    folder: Path
    sumocfg: Path
    net: Path
    vtypes: Path
    routes: Path
    fcd: Path
    stream: Stream
    sumo_seed: int
    end_s: float


def write_drivers_episode(
    folder: str | os.PathLike,
    scenario: DriversScenario,
    types: Sequence[DriverType],
    n_per_type: Sequence[int],
    episode: int,
    seed: int,
    cache_dir: str | os.PathLike | None = None,
) -> DriversEpisodeFiles:
    """Write the network, vTypes, routes and ``.sumocfg`` of one episode.

    Args:
        folder: where to write (created).
        scenario: the road and traffic.
        types: the driver types.
        n_per_type: demonstrators of each type in this episode.
        episode: the episode's index.
        seed: the episode's seed (>= 0): ``np.random.default_rng(seed)``
            draws the stream, then SUMO's seed.
        cache_dir: where the network is built once
            (:func:`~sumo_scenarios.network.network_file`).

    Returns:
        The :class:`DriversEpisodeFiles`.

    Raises:
        ValueError: a negative seed, or the demonstrators do not fit.
    """
    if int(seed) < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    check_type_set(types)
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(int(seed))
    stream = place_stream(scenario, [t.name for t in types], n_per_type, episode, rng)
    sumo_seed = int(rng.integers(0, 2**31 - 1))
    end_s = end_time_s(scenario, stream)
    built = network_file(
        scenario.course_length_m,
        scenario.lane_width_m,
        cache_dir,
        n_lanes=scenario.n_lanes,
        speed_limit_mps=scenario.speed_limit_mps,
    )
    names = {
        "net": "road.net.xml",
        "vtypes": "drivers.vtypes.xml",
        "routes": "episode.rou.xml",
        "fcd": FCD_FILE,
    }
    net = write_atomic(out / names["net"], built.read_bytes())
    vtypes = write_atomic(out / names["vtypes"], vtypes_xml(scenario, types))
    routes = write_atomic(out / names["routes"], routes_xml(stream))
    cfg = write_atomic(
        out / "episode.sumocfg", sumocfg_xml(scenario, end_s, sumo_seed, names)
    )
    return DriversEpisodeFiles(
        folder=out,
        sumocfg=cfg,
        net=net,
        vtypes=vtypes,
        routes=routes,
        fcd=out / names["fcd"],
        stream=stream,
        sumo_seed=sumo_seed,
        end_s=end_s,
    )
