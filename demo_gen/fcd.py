"""SUMO FCD XML export of a dataset, in SUMO's network frame.

The FCD file (SUMO's floating car data, ``<fcd-export>``) has one
``<timestep time="...">`` per sampled time with one
``<vehicle id x y angle type speed pos lane slope/>`` per vehicle, as
``sumo --fcd-output`` writes it, so that a run can be replayed on top of the
network (e.g. ``python $SUMO_HOME/tools/fcdReplay.py -k highway.sumocfg -f
run.fcd.xml``, which opens sumo-gui) or passed to SUMO's own tools
(``traceExporter.py``, ...). :func:`demo_gen.importers.import_fcd` reads it back.

Frames (:class:`~bcirl.driving.road.RoadFrame`, whose docstring has the
mapping). The dataset holds vehicle centres in the road frame of
:mod:`bcirl.driving.road` (``docs/ARCHITECTURE.md``); SUMO's FCD gives network
coordinates of the *front bumper* and ``angle`` in navigational degrees. The
exported ``pos`` is ``x_net - x_origin_m`` (lane position of the front bumper)
and ``lane`` is ``f"{edge_id}_{lane}"``. With ``x_origin_m = y_origin_m = 0``
and ``centre_positions=False`` the mapping is the identity (a road built from
``(0, 0)`` whose dataset ``y`` is the network ``y``). The bundled highway
(``sumo_scenarios``) runs from ``(0, 0)`` with its
:data:`~bcirl.driving.road.N_LANES` lanes to the right of the edge line and
measures ``y`` from the right road edge, so it uses
``y_origin_m = -n_lanes * lane_width_m`` (:func:`frame_for_manifest`).

Vehicle types. The ego vehicle of an episode gets the episode's ``style`` as
its ``type`` (``"ego"`` where the style is unknown), every other vehicle the
type ``"other"``, so that ``bcirl import fcd ... --label-from vtype`` restores
the labels. FCD has no size attributes; :func:`export_fcd` can write the sizes
as ``<vType id length width/>`` definitions in a separate additional file
(``vtypes_path``), which the importer reads back (``vtypes=``). A type whose
vehicles have several sizes is split into ``"<type>@<length>x<width>"``.

Several episodes in one file are played one after another: episode ``k``
starts one step after episode ``k - 1`` ends, and its vehicle ids are
prefixed with ``"<episode_id>/"``. Export a single episode
(``episode_id=...``) for an exact round trip.

Replay (``replay_cfg=``, ``bcirl export fcd --replay FILE.sumocfg``): beside the
FCD it writes a network that matches the course (the dataset's lanes, lane
width and length; :func:`sumo_scenarios.network.replay_network_xml`), the
vehicle types and a ``.sumocfg`` that replays the FCD with SUMO's fcd-replay
device (``sumo -c FILE.sumocfg``, or ``sumo-gui -c``). The network is cut into
short segments and each FCD lane names its segment, so every vehicle leaves
at the end of its data (the device routes a vehicle over the edges its data
visit). Vehicles depart at speed 0 (``--default.departspeed``; the device
sets their recorded speed from the next step), so that none starts with an
emergency stop from SUMO's default insertion speed, and episodes are
:data:`REPLAY_EPISODE_GAP_S` apart, so that one episode's last vehicles have
left before the next starts. A vehicle whose data end while it stands still
stays where it stopped.
"""

from __future__ import annotations

import logging
import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any
from xml.sax.saxutils import quoteattr

import numpy as np
import pandas as pd

from bcirl.driving.atomic import check_new_output, write_atomic
from bcirl.driving.dataset import Dataset, read_dataset
from bcirl.driving.gridding import road_from_data
from bcirl.driving.road import DEFAULT_EDGE_ID, N_LANES, RoadFrame
from sumo_scenarios.files import configuration_xml
from sumo_scenarios.network import (
    REPLAY_SEGMENT_M,
    read_edge,
    replay_network_xml,
    replay_segment_ids,
)

logger = logging.getLogger(__name__)

EGO_TYPE_UNLABELLED = "ego"
OTHER_TYPE = "other"
_FCD_SCHEMA = "http://sumo.dlr.de/xsd/fcd_file.xsd"
#: Pause between two episodes of a replay [s] (module docstring).
REPLAY_EPISODE_GAP_S = 2.0


def frame_for_manifest(manifest: Mapping[str, Any]) -> RoadFrame:
    """The road frame of a dataset, from its manifest's scenario entries.

    Data generated on a network of the user's own (``net_file``, while it
    exists) take the frame of its edge (:func:`~sumo_scenarios.network.read_edge`).
    A scenario with ``lane_width_m`` (the bundled highway) measures ``y`` from
    the right road edge of ``n_lanes`` (default
    :data:`~bcirl.driving.road.N_LANES`) lanes lying to the right of the edge
    line; otherwise the offsets are 0. ``edge_id`` defaults to
    :data:`~bcirl.driving.road.DEFAULT_EDGE_ID`.

    Args:
        manifest: the dataset manifest.

    Returns:
        The :class:`RoadFrame`.
    """
    scenario = manifest.get("scenario") or {}
    edge_id = str(scenario.get("edge_id", DEFAULT_EDGE_ID))
    net_file = scenario.get("net_file")
    if net_file and Path(net_file).is_file():  # generated on the user's network
        return read_edge(net_file, edge_id).frame
    y_origin = 0.0
    if "lane_width_m" in scenario:
        y_origin = -float(scenario.get("n_lanes", N_LANES)) * float(
            scenario["lane_width_m"]
        )
    return RoadFrame(edge_id=edge_id, y_origin_m=y_origin)


#: characters XML 1.0 cannot hold (in a comment or anywhere else)
_NOT_XML = re.compile(r"[\x00-\x08\x0b\x0c\x0e-\x1f\ud800-\udfff\ufffe\uffff]")


def xml_comment_text(text: str) -> str:
    """``text`` made safe inside ``<!-- ... -->``.

    A comment may not hold ``--`` (nor end with ``-``; the caller adds a
    space) nor characters XML cannot hold (control characters, lone
    surrogates such as an undecodable file name's): those become ``\\uNNNN``
    escapes, and each ``--`` becomes ``-\\x2d``.
    """
    text = _NOT_XML.sub(lambda m: f"\\u{ord(m.group()):04x}", text)
    return text.replace("--", "-\\x2d")


def _fmt(value: float) -> str:
    text = f"{value:.6f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def _vehicle_types(traj: pd.DataFrame, styles: Mapping[str, Any]) -> pd.Series:
    """The FCD ``type`` of each trajectory row (see the module docstring)."""
    style = traj["episode_id"].map(styles)
    ego_type = style.where(style.notna(), EGO_TYPE_UNLABELLED).astype(str)
    base = ego_type.where(traj["is_ego"], OTHER_TYPE)
    sizes = pd.DataFrame(
        {"base": base, "length": traj["length"], "width": traj["width"]}
    )
    combos = sizes.drop_duplicates()
    n_sizes = combos.groupby("base")["length"].transform("size")
    names = np.where(
        n_sizes.to_numpy() == 1,
        combos["base"].to_numpy(),
        [
            f"{b}@{_fmt(le)}x{_fmt(w)}"
            for b, le, w in zip(
                combos["base"], combos["length"], combos["width"], strict=True
            )
        ],
    )
    lookup = dict(zip(map(tuple, combos.to_numpy().tolist()), names, strict=True))
    return pd.Series(
        [lookup[key] for key in map(tuple, sizes.to_numpy().tolist())],
        index=traj.index,
        dtype=object,
    )


def _layout(
    dataset: Dataset, episode_id: str | None, gap_s: float = 0.0
) -> pd.DataFrame:
    """Rows to export with their FCD ``time`` and ``id`` columns.

    Episode ``k`` starts one step (plus ``gap_s``) after episode ``k - 1`` ends.
    """
    traj = dataset.trajectories
    if episode_id is not None:
        if episode_id not in set(dataset.episodes["episode_id"]):
            raise ValueError(f"dataset has no episode {episode_id!r}")
        traj = traj[traj["episode_id"] == episode_id]
        if traj.empty:
            raise ValueError(f"episode {episode_id!r} has no trajectory rows")
        out = traj.assign(time=traj["t"], fcd_id=traj["vehicle_id"])
        return out.reset_index(drop=True)
    if traj.empty:
        raise ValueError("the dataset has no trajectory rows to export")
    if traj["episode_id"].nunique() == 1:
        return traj.assign(time=traj["t"], fcd_id=traj["vehicle_id"]).reset_index(
            drop=True
        )
    parts = []
    start = 0.0
    for eid, part in traj.groupby("episode_id", sort=True):
        times = np.unique(part["t"].to_numpy())
        step = float(np.median(np.diff(times))) if len(times) > 1 else 1.0
        offset = start - float(times[0])
        parts.append(
            part.assign(time=part["t"] + offset, fcd_id=f"{eid}/" + part["vehicle_id"])
        )
        start = float(times[-1]) + offset + step + gap_s
    return pd.concat(parts, ignore_index=True)


def export_fcd(
    dataset: Dataset | str | os.PathLike,
    out_path: str | os.PathLike,
    *,
    episode_id: str | None = None,
    frame: RoadFrame | None = None,
    vtypes_path: str | os.PathLike | None = None,
    replay_cfg: str | os.PathLike | None = None,
    centre_positions: bool = True,
) -> Path:
    """Write a dataset (or one episode of it) as SUMO FCD XML, atomically.

    Args:
        dataset: a :class:`~bcirl.driving.dataset.Dataset` or a dataset folder.
        out_path: the FCD file to write (``.xml``); it must not exist (the
            folders above it are created).
        episode_id: export only this episode (exact round trip); ``None``
            exports every episode, one after another (module docstring).
        frame: the road frame; ``None`` = :func:`frame_for_manifest`.
        vtypes_path: also write the vehicle types and their sizes as a SUMO
            additional file here (must not exist); ``None`` skips it.
        replay_cfg: also write a replay (module docstring): this ``.sumocfg``,
            the network ``<stem>.net.xml`` beside it and the vehicle types
            (``vtypes_path``, default ``<stem>.vtypes.xml``); none may exist.
            The FCD is then in the replay network's frame (``frame`` must be
            ``None``).
        centre_positions: with ``replay_cfg``: the dataset holds vehicle
            centres (else front bumpers; see
            :class:`~bcirl.driving.road.RoadFrame`).

    Returns:
        ``out_path`` as a :class:`~pathlib.Path`.

    Raises:
        ValueError: an unknown or empty episode, an existing output file, or an
            output path that is not ``.xml``.
        FileExistsError: an output file appeared while the export ran (the
            files already written are removed).
    """
    if not isinstance(dataset, Dataset):
        dataset = read_dataset(dataset)
    out = Path(out_path)
    replay = Path(replay_cfg) if replay_cfg is not None else None
    net_path = None
    if replay is not None:
        if replay.suffix != ".sumocfg":
            raise ValueError(f"replay {str(replay)!r} must be a .sumocfg file")
        if frame is not None:
            raise ValueError("a replay builds its own network (no frame or --net)")
        stem = replay.with_suffix("")
        net_path = stem.with_name(stem.name + ".net.xml")
        if vtypes_path is None:
            vtypes_path = stem.with_name(stem.name + ".vtypes.xml")
    targets = [out] + ([Path(vtypes_path)] if vtypes_path is not None else [])
    targets += [net_path] if net_path is not None else []
    if len(set(targets)) != len(targets):
        raise ValueError("the FCD file and the vehicle-type file must differ")
    for target in targets + ([replay] if replay is not None else []):
        if target.suffix not in (".xml", ".sumocfg"):
            raise ValueError(f"output {str(target)!r} must be an .xml file")
        check_new_output(target, folder=False)  # its folders are created
    replay_road = None
    if replay is not None:
        lanes_seen = int(dataset.trajectories["lane"].max()) + 1
        n_lanes, lane_width = road_from_data(dataset, lanes_seen)
        frame = RoadFrame(
            edge_id=DEFAULT_EDGE_ID,
            y_origin_m=-float(n_lanes) * lane_width,
            centre_positions=centre_positions,
        )
        replay_road = (n_lanes, lane_width)
    frame = frame_for_manifest(dataset.manifest) if frame is None else frame
    rows = _layout(dataset, episode_id, REPLAY_EPISODE_GAP_S if replay else 0.0)
    styles = dict(
        zip(dataset.episodes["episode_id"], dataset.episodes["style"], strict=True)
    )
    rows["type"] = _vehicle_types(rows, styles).to_numpy()
    x_net, y_net, angle = frame.to_network(
        rows["x"].to_numpy(),
        rows["y"].to_numpy(),
        rows["heading"].to_numpy(),
        rows["length"].to_numpy(),
    )
    rows["x_net"], rows["y_net"], rows["angle"] = x_net, y_net, angle
    if frame.direction_rad == 0.0:
        rows["pos"] = np.maximum(x_net - frame.x_origin_m, 0.0)
    else:  # the lane position of the front bumper (or of the position held)
        half = 0.5 * rows["length"].to_numpy() * float(frame.centre_positions)
        front = rows["x"].to_numpy() + half * np.cos(rows["heading"].to_numpy())
        rows["pos"] = np.maximum(front, 0.0)
    rows = rows.sort_values(["time", "fcd_id"], kind="mergesort")

    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f"<!-- exported by bcirl from {xml_comment_text(str(dataset.path))} -->",
        '<fcd-export xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" '
        f'xsi:noNamespaceSchemaLocation="{_FCD_SCHEMA}">',
    ]
    ids = rows["fcd_id"].map({v: quoteattr(v) for v in rows["fcd_id"].unique()})
    types = rows["type"].map({v: quoteattr(v) for v in rows["type"].unique()})
    if replay_road is None:
        lanes = rows["lane"].map(
            {k: quoteattr(f"{frame.edge_id}_{k}") for k in rows["lane"].unique()}
        )
    else:
        course = (dataset.manifest.get("scenario") or {}).get("course_length_m")
        length = max(float(course or 0.0), float(rows["pos"].max()), 1.0)
        n_seg = int(np.ceil(length / REPLAY_SEGMENT_M - 1e-9))
        segment = np.minimum(
            np.floor(rows["pos"].to_numpy() / REPLAY_SEGMENT_M), n_seg - 1
        ).astype(np.int64)
        rows["pos"] = rows["pos"].to_numpy() - segment * REPLAY_SEGMENT_M
        seg_ids = replay_segment_ids(frame.edge_id, n_seg)
        lanes = pd.Series(
            [
                quoteattr(f"{seg_ids[i]}_{k}")
                for i, k in zip(segment, rows["lane"].to_numpy(), strict=True)
            ],
            index=rows.index,
        )
    template = (
        '        <vehicle id=%s x="%.6f" y="%.6f" angle="%.6f" type=%s '
        'speed="%.6f" pos="%.6f" lane=%s slope="0"/>'
    )
    vehicle_lines = [
        template % fields
        for fields in zip(
            ids.tolist(),
            rows["x_net"].tolist(),
            rows["y_net"].tolist(),
            rows["angle"].tolist(),
            types.tolist(),
            rows["speed"].tolist(),
            rows["pos"].tolist(),
            lanes.tolist(),
            strict=True,
        )
    ]
    times = rows["time"].to_numpy()
    starts = np.flatnonzero(np.r_[True, times[1:] != times[:-1]])
    ends = np.r_[starts[1:], len(times)]
    for start, end in zip(starts, ends, strict=True):
        lines.append(f'    <timestep time="{_fmt(float(times[start]))}">')
        lines.extend(vehicle_lines[start:end])
        lines.append("    </timestep>")
    lines.append("</fcd-export>")

    vtype_text = None
    if vtypes_path is not None:
        types = rows.drop_duplicates("type").sort_values("type")
        vtype_lines = [
            '<?xml version="1.0" encoding="UTF-8"?>',
            '<additional xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" '
            'xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/additional_file.xsd">',
        ]
        for rec in types.itertuples(index=False):
            vtype_lines.append(
                f'    <vType id={quoteattr(rec.type)} length="{_fmt(rec.length)}" '
                f'width="{_fmt(rec.width)}"/>'
            )
        vtype_lines.append("</additional>")
        vtype_text = "\n".join(vtype_lines) + "\n"

    texts: dict[Path, str | bytes] = {out: "\n".join(lines) + "\n"}
    if vtype_text is not None:
        texts[Path(vtypes_path)] = vtype_text
    if replay is not None and replay_road is not None and net_path is not None:
        times = np.unique(rows["time"].to_numpy())
        step = float(np.median(np.diff(times))) if len(times) > 1 else 1.0
        texts[net_path] = replay_network_xml(
            n_seg * REPLAY_SEGMENT_M, replay_road[1], replay_road[0], frame.edge_id
        )
        texts[replay] = _replay_cfg_text(
            replay, out, net_path, Path(vtypes_path), step, float(times[-1])
        )
    _write_texts(texts)
    logger.info("wrote %s (%d vehicle rows)", out, len(rows))
    return out


def _replay_cfg_text(
    cfg: Path, fcd: Path, net: Path, vtypes: Path, step_s: float, end_s: float
) -> str:
    """The ``.sumocfg`` of a replay (paths relative to its folder)."""

    def rel(path: Path) -> str:
        return os.path.relpath(path.resolve(), cfg.resolve().parent)

    options = {
        "input": {"net-file": rel(net), "additional-files": rel(vtypes)},
        "time": {"step-length": f"{step_s:g}", "end": f"{end_s + 60 * step_s:g}"},
        "processing": {
            "default.departspeed": "0",
            "time-to-teleport": "-1",
            "collision.action": "warn",
            "collision.mingap-factor": "0",
        },
        "devices": {"device.fcd-replay.files": rel(fcd)},
        "report": {"no-step-log": "true", "duration-log.disable": "true"},
    }
    return configuration_xml(options)


def _write_texts(texts: Mapping[Path, str | bytes]) -> None:
    """Write every file atomically; on a failure remove those already written."""
    written: list[Path] = []
    try:
        for path, text in texts.items():
            path.parent.mkdir(parents=True, exist_ok=True)
            written.append(write_atomic(path, text, overwrite=False))
    except BaseException:
        for path in written:
            path.unlink(missing_ok=True)
        raise
