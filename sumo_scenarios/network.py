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

Every file is written through :func:`bcirl.driving.atomic.write_atomic`.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import sumo  # the eclipse-sumo wheel: its binaries

from bcirl.driving.atomic import write_atomic
from bcirl.driving.road import DEFAULT_EDGE_ID, LANE_WIDTH_M, N_LANES
from sumo_scenarios.params import (
    DEFAULT_COURSE_LENGTH_M,
    ROAD_SPEED_LIMIT_MPS,
    check_positive,
)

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
