"""The scenario's SUMO network: its plain-XML sources, netconvert and the cache.

The road is one straight SUMO edge (:data:`bcirl.driving.road.DEFAULT_EDGE_ID`)
of :data:`~bcirl.driving.road.N_LANES` lanes, built with netconvert from two
plain-XML files (nodes, edges). The default geometry is committed in ``data/``
(``highway.net.xml``); any other course length, lane width, number of lanes or
speed limit (the last two for other scenarios, e.g. :mod:`sumo_scenarios.drivers`)
is built once into a cache folder and reused.

Frame: in SUMO's network coordinates the road runs along +x from ``(0, 0)``
with its lanes to the right of the edge line (``spreadType="right"``), so the
road frame's ``y`` is ``y_net + N_LANES * lane_width_m`` (see
:class:`bcirl.driving.road.RoadFrame`).

A network of the user's own (``bcirl generate --net FILE --edge ID``) is read,
not built: :func:`read_edge` takes one straight multi-lane edge of it, in any
direction (its lanes, lane width, length and speed limit, and its road frame:
``x = 0`` at the edge start, ``y = 0`` at its right road edge, turned by the
edge's direction).

Every file is written through :func:`bcirl.driving.atomic.write_atomic`.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import sumo  # the eclipse-sumo wheel: its binaries
import sumolib

from bcirl.driving.atomic import write_atomic
from bcirl.driving.road import DEFAULT_EDGE_ID, LANE_WIDTH_M, N_LANES, RoadFrame
from sumo_scenarios.params import (
    DEFAULT_COURSE_LENGTH_M,
    ROAD_SPEED_LIMIT_MPS,
    ScenarioParams,
    check_positive,
)

#: Largest lateral spread of a lane's shape about the line of lane 0 that
#: still counts as a straight road [m].
STRAIGHT_TOLERANCE_M = 0.1
#: Largest difference between the widths of an edge's lanes [m].
LANE_WIDTH_TOLERANCE_M = 0.01

#: The committed scenario files.
DATA_DIR = Path(__file__).resolve().parent / "data"


def xml_number(value: float) -> str:
    """A length, speed or size as the scenario's XML files write it (2 decimals)."""
    return f"{float(value):.2f}"


def nodes_xml(course_length_m: float) -> str:
    """Plain-XML nodes of the road (``*.nod.xml`` text)."""
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        "<nodes>\n"
        '    <node id="start" x="0.00" y="0.00" type="priority"/>\n'
        f'    <node id="end" x="{xml_number(course_length_m)}" y="0.00" '
        'type="priority"/>\n'
        "</nodes>\n"
    )


def edges_xml(
    lane_width_m: float,
    n_lanes: int = N_LANES,
    speed_limit_mps: float = ROAD_SPEED_LIMIT_MPS,
) -> str:
    """Plain-XML edges of the road (``*.edg.xml`` text).

    Args:
        lane_width_m: lane width [m].
        n_lanes: lanes of the road.
        speed_limit_mps: the edge's speed limit [m/s] (SUMO's drivers aim at
            ``speedFactor`` times it).
    """
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        "<edges>\n"
        f'    <edge id="{DEFAULT_EDGE_ID}" from="start" to="end" '
        f'numLanes="{int(n_lanes)}" speed="{xml_number(speed_limit_mps)}" '
        f'width="{xml_number(lane_width_m)}" spreadType="right"/>\n'
        "</edges>\n"
    )


@dataclass(frozen=True)
class NetworkEdge:
    """A straight multi-lane edge of a SUMO network.

    Attributes:
        net_file: the ``.net.xml`` file (absolute path).
        edge_id: the edge.
        n_lanes: its lanes.
        lane_width_m: the width of each lane [m].
        length_m: its length [m].
        speed_limit_mps: its speed limit [m/s] (the fastest of its lanes).
        frame: its road frame (``x = 0`` at the edge start, ``y = 0`` at its
            right road edge, ``direction_rad`` the edge's direction).
    """

    net_file: str
    edge_id: str
    n_lanes: int
    lane_width_m: float
    length_m: float
    speed_limit_mps: float
    frame: RoadFrame


def read_edge(net_path: str | os.PathLike, edge_id: str) -> NetworkEdge:
    """Read a straight multi-lane edge of a SUMO network (sumolib), any direction.

    Args:
        net_path: the ``.net.xml`` file.
        edge_id: the road's edge.

    Returns:
        The :class:`NetworkEdge`.

    Raises:
        ValueError: a missing or unreadable file, an unknown edge, an edge
            whose lanes are not straight (each within
            :data:`STRAIGHT_TOLERANCE_M` of the line of lane 0's start and
            end), differ in width, or are closed to passenger cars.
    """
    path = Path(net_path)
    if not path.is_file():
        raise ValueError(f"input file {str(path)!r} does not exist")
    try:
        net = sumolib.net.readNet(str(path))
    except Exception as exc:  # sumolib raises various errors on bad files
        raise ValueError(f"{path}: cannot read the network ({exc})") from None
    if not net.hasEdge(edge_id):
        raise ValueError(f"{path}: the network has no edge {edge_id!r}")
    edge = net.getEdge(edge_id)
    lanes = edge.getLanes()
    shapes = [np.asarray(lane.getShape(), dtype=float)[:, :2] for lane in lanes]
    chord = shapes[0][-1] - shapes[0][0]
    if len(shapes[0]) < 2 or not np.hypot(*chord) > 0:
        raise ValueError(f"{path}: edge {edge_id!r} has no length")
    direction = float(np.arctan2(chord[1], chord[0]))
    along = np.array([np.cos(direction), np.sin(direction)])
    left = np.array([-along[1], along[0]])
    start = shapes[0][0]
    for lane, shape in zip(lanes, shapes, strict=True):
        offset = (shape - start) @ left  # lateral position of each shape point
        straight = (
            len(shape) >= 2
            and np.all(np.diff((shape - start) @ along) > 0)
            and np.ptp(offset) <= STRAIGHT_TOLERANCE_M
        )
        if not straight:
            raise ValueError(
                f"{path}: edge {edge_id!r} is not a straight road "
                f"(its lanes bend by more than {STRAIGHT_TOLERANCE_M:g} m)"
            )
        if not lane.allows("passenger"):
            raise ValueError(
                f"{path}: lane {lane.getID()!r} of edge {edge_id!r} is closed "
                "to passenger cars"
            )
    widths = np.array([lane.getWidth() for lane in lanes], dtype=float)
    if np.ptp(widths) > LANE_WIDTH_TOLERANCE_M:
        raise ValueError(
            f"{path}: the lanes of edge {edge_id!r} differ in width "
            f"({', '.join(f'{w:g}' for w in widths)} m)"
        )
    if direction == 0.0:  # west -> east: the origin without rounding
        origin = (float(start[0]), float(start[1]) - 0.5 * float(widths[0]))
    else:
        right_edge = start - 0.5 * float(widths[0]) * left
        origin = (float(right_edge[0]), float(right_edge[1]))
    frame = RoadFrame(
        edge_id=edge_id,
        x_origin_m=origin[0],
        y_origin_m=origin[1],
        direction_rad=direction,
    )
    return NetworkEdge(
        net_file=str(path.resolve()),
        edge_id=edge_id,
        n_lanes=len(lanes),
        lane_width_m=float(widths[0]),
        length_m=float(min(lane.getLength() for lane in lanes)),
        speed_limit_mps=float(max(lane.getSpeed() for lane in lanes)),
        frame=frame,
    )


def scenario_on_edge(
    edge: NetworkEdge, course_length_m: float | None = None, **values: Any
) -> ScenarioParams:
    """The scenario on a straight edge of the user's network.

    The lanes, their width and (unless given) the course length come from the
    edge; the course starts at the edge's start.

    Args:
        edge: the edge (:func:`read_edge`).
        course_length_m: the course [m]; ``None`` = the whole edge.
        **values: the other :class:`ScenarioParams` fields.

    Returns:
        The validated scenario.

    Raises:
        ValueError: an edge shorter than the course, a speed limit below the
            ego's top speed, or any invalid parameter.
    """
    course = edge.length_m if course_length_m is None else float(course_length_m)
    if course > edge.length_m + 1e-6:
        raise ValueError(
            f"edge {edge.edge_id!r} of {edge.net_file} is {edge.length_m:g} m long, "
            f"shorter than the course ({course:g} m)"
        )
    params = ScenarioParams(
        course_length_m=course,
        lane_width_m=edge.lane_width_m,
        n_lanes=edge.n_lanes,
        net_file=edge.net_file,
        edge_id=edge.edge_id,
        **values,
    )
    if params.ego_max_speed_mps > edge.speed_limit_mps + 1e-9:
        raise ValueError(
            f"edge {edge.edge_id!r} has the speed limit {edge.speed_limit_mps:g} m/s, "
            f"below the ego's top speed {params.ego_max_speed_mps:g} m/s "
            "(lower --ego-max-speed, and --vehicle-speed below it)"
        )
    return params


def scenario_frame(params: ScenarioParams) -> RoadFrame:
    """The road frame of a scenario's network (what SUMO reports -> road frame).

    The generated road runs from ``(0, 0)`` along +x with its lanes to the
    right of the edge line; a network of the user's own is read
    (:func:`read_edge`).
    """
    if params.net_file is not None:
        return read_edge(params.net_file, params.edge_id).frame
    return RoadFrame(edge_id=params.edge_id, y_origin_m=-params.road_width_m)


def scenario_network(
    params: ScenarioParams, cache_dir: str | os.PathLike | None = None
) -> Path:
    """The network file a scenario drives on (the user's, or the generated road)."""
    if params.net_file is not None:
        return Path(params.net_file)
    return network_file(
        params.course_length_m, params.lane_width_m, cache_dir, n_lanes=params.n_lanes
    )


def check_road(n_lanes: int, speed_limit_mps: float) -> None:
    """Raise ``ValueError`` unless the lanes and speed limit make a road.

    Args:
        n_lanes: lanes of the road (an integer >= 1).
        speed_limit_mps: speed limit [m/s] (> 0; written with 2 decimals, so
            at least 0.01).
    """
    if isinstance(n_lanes, bool) or not isinstance(n_lanes, int) or n_lanes < 1:
        raise ValueError(
            f"the road needs an integer number of lanes >= 1, got {n_lanes!r}"
        )
    check_positive("speed_limit_mps", speed_limit_mps)
    if float(xml_number(speed_limit_mps)) <= 0:
        raise ValueError(f"speed limit {speed_limit_mps!r} m/s rounds to 0")


def netconvert_binary() -> str:
    """Path of the netconvert binary (eclipse-sumo wheel, else ``PATH``)."""
    return _sumo_binary("netconvert")


def sumo_binary() -> str:
    """Path of the sumo binary (eclipse-sumo wheel, else ``PATH``)."""
    return _sumo_binary("sumo")


def _sumo_binary(name: str) -> str:
    candidate = Path(sumo.SUMO_HOME) / "bin" / name
    if candidate.exists():
        return str(candidate)
    found = shutil.which(name)
    if found is None:  # pragma: no cover
        raise FileNotFoundError(f"SUMO binary {name!r} not found")
    return found


def run_netconvert(
    nodes: Path, edges: Path, out: Path, extra_options: tuple[str, ...] = ()
) -> None:
    """Build ``out`` (a ``.net.xml``) from plain-XML nodes and edges.

    Args:
        nodes: ``*.nod.xml`` file.
        edges: ``*.edg.xml`` file.
        out: network file to write (written atomically).
        extra_options: further netconvert options.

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
            *extra_options,
        ]
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False, cwd=tmp)
        built = Path(tmp) / out.name
        if proc.returncode != 0 or not built.exists():
            raise RuntimeError(f"netconvert failed: {proc.stderr.strip()[:500]}")
        write_atomic(out, built.read_bytes())


#: environment variable naming the cache's root folder
CACHE_ENV = "BCIRL_CACHE_DIR"


def default_cache_dir() -> Path:
    """Folder for networks built for non-default geometries.

    ``$BCIRL_CACHE_DIR/sumo_networks``, else a per-user folder in the system's
    temporary folder.
    """
    user = os.getuid() if hasattr(os, "getuid") else 0
    root = os.environ.get(CACHE_ENV) or os.path.join(
        tempfile.gettempdir(), f"bcirl-cache-{user}"
    )
    return Path(root) / "sumo_networks"


def network_file(
    course_length_m: float = DEFAULT_COURSE_LENGTH_M,
    lane_width_m: float = LANE_WIDTH_M,
    cache_dir: str | os.PathLike | None = None,
    *,
    n_lanes: int = N_LANES,
    speed_limit_mps: float = ROAD_SPEED_LIMIT_MPS,
) -> Path:
    """Locate (or build once) the network of a road.

    The default road is the committed ``data/highway.net.xml``; any other is
    built with netconvert into ``cache_dir`` (default :func:`default_cache_dir`)
    and reused afterwards.

    Args:
        course_length_m: course length [m].
        lane_width_m: lane width [m].
        cache_dir: where to build non-default networks.
        n_lanes: lanes of the road.
        speed_limit_mps: the edge's speed limit [m/s].

    Returns:
        Path of the ``.net.xml`` file.
    """
    check_positive("course_length_m", course_length_m)
    check_positive("lane_width_m", lane_width_m)
    check_road(n_lanes, speed_limit_mps)
    nodes = nodes_xml(course_length_m)
    edges = edges_xml(lane_width_m, n_lanes, speed_limit_mps)
    if nodes == nodes_xml(DEFAULT_COURSE_LENGTH_M) and edges == edges_xml(LANE_WIDTH_M):
        return DATA_DIR / "highway.net.xml"
    folder = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    key = hashlib.sha1((nodes + edges).encode()).hexdigest()[:12]
    out = folder / f"highway-{key}.net.xml"
    if out.exists():
        return out
    return build_network(
        folder,
        course_length_m,
        lane_width_m,
        stem=f"highway-{key}",
        n_lanes=n_lanes,
        speed_limit_mps=speed_limit_mps,
    )


#: Length of each edge of a replay network [m] (:func:`replay_network_xml`).
REPLAY_SEGMENT_M = 5.0


def replay_segment_ids(edge_id: str, n_segments: int) -> list[str]:
    """Edge ids of a replay network's segments, from its start."""
    return [f"{edge_id}.{i}" for i in range(n_segments)]


def replay_network_xml(
    length_m: float,
    lane_width_m: float,
    n_lanes: int,
    edge_id: str = DEFAULT_EDGE_ID,
    segment_m: float = REPLAY_SEGMENT_M,
) -> bytes:
    """The network a replay of recorded FCD drives on (``.net.xml`` bytes).

    The road of the scenario (from ``(0, 0)`` along +x, lanes to the right of
    the edge line), cut into edges of ``segment_m``
    (:func:`replay_segment_ids`) without internal links. SUMO's fcd-replay
    device routes a vehicle over the edges its data visit, so each vehicle
    leaves the road at the end of the segment where its data end, instead of
    driving on to the end of the road.

    Args:
        length_m: length of the road [m] (rounded up to whole segments).
        lane_width_m: lane width [m].
        n_lanes: lanes.
        edge_id: stem of the segments' ids.
        segment_m: segment length [m].

    Returns:
        The built network file's bytes.
    """
    check_positive("length_m", length_m)
    check_positive("lane_width_m", lane_width_m)
    check_road(n_lanes, ROAD_SPEED_LIMIT_MPS)
    n = max(1, int(np.ceil(length_m / segment_m - 1e-9)))
    nodes = ['<?xml version="1.0" encoding="UTF-8"?>', "<nodes>"]
    for i in range(n + 1):
        nodes.append(
            f'    <node id="n{i}" x="{xml_number(i * segment_m)}" y="0.00" '
            'type="priority"/>'
        )
    nodes.append("</nodes>")
    edges = ['<?xml version="1.0" encoding="UTF-8"?>', "<edges>"]
    for i, eid in enumerate(replay_segment_ids(edge_id, n)):
        edges.append(
            f'    <edge id="{eid}" from="n{i}" to="n{i + 1}" '
            f'numLanes="{int(n_lanes)}" speed="{xml_number(ROAD_SPEED_LIMIT_MPS)}" '
            f'width="{xml_number(lane_width_m)}" spreadType="right"/>'
        )
    edges.append("</edges>")
    with tempfile.TemporaryDirectory(prefix="bcirl-replay-net-") as tmp:
        folder = Path(tmp)
        nod = write_atomic(folder / "replay.nod.xml", "\n".join(nodes) + "\n")
        edg = write_atomic(folder / "replay.edg.xml", "\n".join(edges) + "\n")
        out = folder / "replay.net.xml"
        run_netconvert(nod, edg, out, ("--no-internal-links", "true"))
        return out.read_bytes()


def strip_comments(xml_text: str) -> str:
    """XML text without comments and blank lines (to compare built networks)."""
    text = re.sub(r"<!--.*?-->", "", xml_text, flags=re.DOTALL)
    return "\n".join(line.rstrip() for line in text.splitlines() if line.strip())


def build_network(
    out_dir: str | os.PathLike,
    course_length_m: float = DEFAULT_COURSE_LENGTH_M,
    lane_width_m: float = LANE_WIDTH_M,
    stem: str = "highway",
    *,
    n_lanes: int = N_LANES,
    speed_limit_mps: float = ROAD_SPEED_LIMIT_MPS,
) -> Path:
    """Write ``{stem}.nod.xml``, ``{stem}.edg.xml`` and build ``{stem}.net.xml``.

    Args:
        out_dir: folder to write into (created).
        course_length_m: course length [m].
        lane_width_m: lane width [m].
        stem: file name stem.
        n_lanes: lanes of the road.
        speed_limit_mps: the edge's speed limit [m/s].

    Returns:
        Path of the built network.
    """
    folder = Path(out_dir)
    folder.mkdir(parents=True, exist_ok=True)
    nodes = write_atomic(folder / f"{stem}.nod.xml", nodes_xml(course_length_m))
    edges = write_atomic(
        folder / f"{stem}.edg.xml", edges_xml(lane_width_m, n_lanes, speed_limit_mps)
    )
    out = folder / f"{stem}.net.xml"
    run_netconvert(nodes, edges, out)
    return out
