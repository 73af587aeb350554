"""The highway scenario in SUMO: parameters, traffic, network, files.

The scenario is a straight highway (one SUMO edge, by default the five-lane
road geometry of :mod:`bcirl.driving.road`; ``n_lanes`` and ``lane_width_m``
change it) built with netconvert from the plain-XML sources in
``data/`` (``highway.nod.xml``, ``highway.edg.xml``), or a straight edge of a
network of the user's own (:func:`sumo_scenarios.network.read_edge`).
``data/`` also holds the built network (``highway.net.xml``), the vehicle
types (``highway.vtypes.xml``), an example route file (``highway.rou.xml``,
traffic placed with seed 0 and a SUMO-driven ego) and ``highway.sumocfg``, so
that ``sumo -c sumo_scenarios/data/highway.sumocfg`` opens the scenario as it
is.

Modules, lowest first:

* :mod:`~sumo_scenarios.params`: :class:`ScenarioParams` and its validation;
* :mod:`~sumo_scenarios.traffic`: :func:`place_traffic`, the other vehicles'
  start;
* :mod:`~sumo_scenarios.network`: the network's sources, netconvert, the cache
  of non-default networks, the SUMO binaries;
* :mod:`~sumo_scenarios.files`: vehicle types, routes, ``.sumocfg`` and the
  files of one episode.

Beside them, :mod:`~sumo_scenarios.drivers` is the scenario of ``bcirl
reproduce sumo-drivers``: no scripted ego, SUMO's own drivers of named vType
sets on the same road (import it from there).

Frame: the road frame of :mod:`bcirl.driving.road` (``x`` [m] along the road
from the start of the course, ``y`` [m] to the left from the right road edge,
lane 0 = rightmost, vehicle centres; SUMO reports front bumpers and the
backends convert). The ego vehicle has the id :data:`EGO_ID`; the other
vehicles ``veh000``, ...

Episode end: the episode ends with status ``ok`` when the ego reaches the far
end (SUMO removes it on arrival); if ``time_limit_s`` passes first, the batch
records it with status ``failed`` and a ``failure_reason`` starting with
``"time limit"``, and keeps its trajectory (see :mod:`demo_gen.backends`).
The design is in ``docs/ARCHITECTURE.md``.
"""

from sumo_scenarios.files import (
    EpisodeFiles,
    default_files,
    routes_xml,
    sumo_options,
    sumocfg_xml,
    vtypes_xml,
    write_default_files,
    write_episode_files,
)
from sumo_scenarios.network import (
    DATA_DIR,
    build_network,
    edges_xml,
    network_file,
    nodes_xml,
    run_netconvert,
    strip_comments,
    sumo_binary,
)
from sumo_scenarios.params import (
    EGO_ID,
    ROAD_SPEED_LIMIT_MPS,
    TRAFFIC_ALIASES,
    TRAFFIC_MODES,
    ScenarioParams,
    validate_params,
)
from sumo_scenarios.traffic import Traffic, place_traffic

__all__ = [
    "DATA_DIR",
    "EGO_ID",
    "ROAD_SPEED_LIMIT_MPS",
    "TRAFFIC_ALIASES",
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
    "strip_comments",
    "sumo_binary",
    "sumo_options",
    "sumocfg_xml",
    "validate_params",
    "vtypes_xml",
    "write_default_files",
    "write_episode_files",
]
