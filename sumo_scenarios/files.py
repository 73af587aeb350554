"""The scenario's SUMO files: vehicle types, routes, ``.sumocfg``; episode files.

:func:`write_episode_files` writes what one episode needs (vehicle types, a
route file with the placed traffic, a ``.sumocfg`` pointing at the network of
:func:`~sumo_scenarios.network.network_file`); :func:`write_default_files`
rewrites the committed example in ``data/`` (traffic placed with seed 0 and a
SUMO-driven ego), so that ``sumo -c sumo_scenarios/data/highway.sumocfg`` opens
the scenario as it is.

Frame: the road frame of :mod:`bcirl.driving.road`; SUMO positions a vehicle by
its front bumper, so a centre ``x`` departs at ``departPos = x + length / 2``.
Every file is written through :func:`bcirl.driving.atomic.write_atomic`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from bcirl.driving.atomic import write_atomic
from sumo_scenarios.network import (
    DATA_DIR,
    build_network,
    scenario_network,
    xml_number,
)
from sumo_scenarios.params import (
    EGO_ID,
    EGO_MAX_ACCEL_MPS2,
    EGO_MAX_DECEL_MPS2,
    EGO_MAX_LATERAL_SPEED_MPS,
    ScenarioParams,
)
from sumo_scenarios.traffic import Traffic, place_traffic

#: The one route of the course (the whole edge).
ROUTE_ID = "course"


def vtypes_xml(params: ScenarioParams) -> str:
    """The vehicle types (``<additional>`` text) for the given parameters.

    ``ego``: the scripted demonstrator; its ``lcAccelLat`` is high so that a TraCI
    ``changeSublane`` request of ``v_lat * dt`` is carried out within one step
    (the controller enforces its own lateral-rate limit). ``other``: traffic of
    mode ``constant`` (the backend sets speedMode 0 / laneChangeMode 0).
    ``other_driver``: traffic of mode ``native`` (Krauss with driver imperfection
    ``sigma`` 0.5, SL2015 sublane lane changing).
    """
    length = xml_number(params.vehicle_length_m)
    width = xml_number(params.vehicle_width_m)
    ego_max = xml_number(params.ego_max_speed_mps)
    ego_accel = xml_number(EGO_MAX_ACCEL_MPS2)
    ego_decel = xml_number(EGO_MAX_DECEL_MPS2)
    ego_lat = xml_number(EGO_MAX_LATERAL_SPEED_MPS)
    other_max = xml_number(params.vehicle_speed_mps)
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        "<additional>\n"
        f'    <vType id="ego" vClass="passenger" length="{length}" width="{width}" '
        f'minGap="0.50" maxSpeed="{ego_max}" accel="{ego_accel}" '
        f'decel="{ego_decel}" emergencyDecel="9.00" sigma="0" speedFactor="1" '
        f'speedDev="0" maxSpeedLat="{ego_lat}" lcAccelLat="50.00" '
        'latAlignment="center" color="1,0,0"/>\n'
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
    ``x + length / 2``; the ego's rear is at ``x = 0``. The vehicles arrive at
    the end of the course (``arrivalPos``: the edge's end, or the course length
    on a longer edge of the user's network).
    """
    half = params.vehicle_length_m / 2
    arrival = "max" if params.net_file is None else xml_number(params.course_length_m)
    other_type = "other" if params.traffic == "constant" else "other_driver"
    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        "<routes>",
        f'    <route id="{ROUTE_ID}" edges={quoteattr(params.edge_id)}/>',
    ]
    lines.append(
        f'    <vehicle id="{EGO_ID}" type={quoteattr(ego_type)} route="{ROUTE_ID}" '
        f'depart="0.00" departPos="{xml_number(params.vehicle_length_m)}" '
        f'departLane="{params.ego_start_lane}" '
        f'departSpeed="{xml_number(params.ego_start_speed_mps)}" '
        f'arrivalPos="{arrival}" insertionChecks="none"/>'
    )
    for vid, lane, x, v in zip(
        traffic.vehicle_ids, traffic.lane, traffic.x_m, traffic.speed_mps, strict=True
    ):
        lines.append(
            f'    <vehicle id="{vid}" type="{other_type}" route="{ROUTE_ID}" '
            f'depart="0.00" departPos="{x + half:.3f}" departLane="{int(lane)}" '
            f'departSpeed="{xml_number(v)}" arrivalPos="{arrival}" '
            'insertionChecks="none"/>'
        )
    lines.append("</routes>")
    return "\n".join(lines) + "\n"


def sumo_options(params: ScenarioParams) -> dict[str, str]:
    """SUMO options of the scenario: step, sublanes, no teleports, collisions.

    Every run of the scenario uses them; :func:`sumocfg_xml` writes them.
    """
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
    return configuration_xml(
        {
            group: {
                key: options[key] if value is None else value
                for key, value in entries.items()
            }
            for group, entries in groups.items()
        }
    )


def configuration_xml(groups: dict[str, dict[str, str]]) -> str:
    """``.sumocfg`` text of option groups (``{group: {option: value}}``)."""
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', "<configuration>"]
    for group, entries in groups.items():
        lines.append(f"    <{group}>")
        for key, value in entries.items():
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

    Raises:
        ValueError: a negative seed.
    """
    if int(seed) < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    folder = Path(out_dir)
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(int(seed))
    traffic = place_traffic(params, rng)
    sumo_seed = int(rng.integers(0, 2**31 - 1))
    net = scenario_network(params, cache_dir)
    vtypes = write_atomic(folder / "episode.vtypes.xml", vtypes_xml(params))
    routes = write_atomic(
        folder / "episode.rou.xml", routes_xml(params, traffic, ego_type)
    )
    cfg = write_atomic(
        folder / "episode.sumocfg",
        sumocfg_xml(str(net), vtypes.name, routes.name, params, sumo_seed),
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

    Args:
        out_dir: folder to write into (default: the committed ``data/``).

    Returns:
        The written files, keyed as :func:`default_files`.
    """
    folder = Path(out_dir)
    params = ScenarioParams()
    build_network(folder, params.course_length_m, params.lane_width_m)
    traffic = place_traffic(params, np.random.default_rng(0))
    write_atomic(folder / "highway.vtypes.xml", vtypes_xml(params))
    write_atomic(folder / "highway.rou.xml", routes_xml(params, traffic))
    write_atomic(
        folder / "highway.sumocfg",
        sumocfg_xml(
            "highway.net.xml", "highway.vtypes.xml", "highway.rou.xml", params, seed=0
        ),
    )
    return {key: folder / path.name for key, path in default_files().items()}
