"""Importers: SUMO FCD XML and long-format tables -> dataset folders.

FCD (:func:`import_fcd`). Reads the FCD output of any SUMO simulation
(``sumo --fcd-output FILE``) with sumolib's parser. The vehicles whose ids
match a regular expression (searched as ``re.search`` does, with the
``regex`` package and a time bound, :func:`matching_ids`; anchor it, e.g.
``'^ego'``, to match whole ids) become the demonstrations: one episode per
matching vehicle, ``episode_id`` = its vehicle id, holding every time step at
which it is present, with every other vehicle present at those times as its
traffic (other demonstrators included). ``label_from="vtype"`` takes the
ground-truth ``style`` from the demonstrator's vehicle type (its first
``type``). Positions are converted from network coordinates with a
:class:`~bcirl.driving.road.RoadFrame` (see :mod:`demo_gen.fcd`); ``net=``
derives it from the network of the simulation (the road's start and right
edge). FCD has no vehicle sizes: they come from ``<vType id length width>``
definitions in the given ``vtypes`` files (route or additional files),
otherwise SUMO's passenger default, the road's
:data:`~bcirl.driving.road.VEHICLE_LENGTH_M` x
:data:`~bcirl.driving.road.VEHICLE_WIDTH_M`. FCD records no collisions, so
``n_collisions`` is 0; ``simulator`` is ``"sumo"``; ``controller`` and
``seed`` are null.

Tables (:func:`import_table`). The long-format schema, one row per vehicle
per sampled time, from CSV (``.csv``, ``.csv.gz``) or Parquet (``.parquet``,
``.pq``):

=============== ======== ==================================================
column          type     meaning [unit]
=============== ======== ==================================================
``episode_id``  str      episode (demonstration) the row belongs to
``t``           float    time [s]
``vehicle_id``  str      vehicle
``is_ego``      bool     the demonstrator (``true``/``false`` or 1/0);
                         exactly one per episode and time
``x``           float    along the road, increasing in the driving
                         direction [m] (vehicle centre)
``y``           float    lateral, increasing to the left [m]
``lane``        int      lane index, 0 = rightmost
``speed``       float    [m/s]
``heading``     float    [rad], counter-clockwise from +x (0 = along the road)
``length``      float    vehicle length [m], > 0
``width``       float    vehicle width [m], > 0
=============== ======== ==================================================

Optional columns, constant within an episode: ``style`` (ground truth, empty
= unknown), ``controller``, ``simulator`` (default ``"imported"``), ``seed``
(int), ``n_collisions`` (int, default 0). Other columns are ignored. Every
missing or malformed column is reported in one line.
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import os
import time
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Sequence
from contextlib import nullcontext
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import regex
import sumolib

from bcirl.driving.atomic import output_lock
from bcirl.driving.dataset import (
    Dataset,
    check_output_folder,
    make_manifest,
    write_dataset,
)
from bcirl.driving.road import (
    DEFAULT_EDGE_ID,
    VEHICLE_LENGTH_M,
    VEHICLE_WIDTH_M,
    RoadFrame,
)
from bcirl.driving.schema import (
    EPISODE_COLUMNS,
    TRAJECTORY_COLUMNS,
    coerce_column,
    coerce_tables,
)
from sumo_scenarios.network import read_edge

logger = logging.getLogger(__name__)

LABEL_SOURCES = ("vtype",)
#: Longest time the ``--demonstrators`` expression may take over all vehicle
#: ids of a file [s]; a pattern with catastrophic backtracking is refused.
DEMONSTRATOR_TIMEOUT_S = 5.0
_FCD_VEHICLE_ATTRS = ["id", "x", "y", "angle", "type", "speed", "pos", "lane", "slope"]
_FCD_REQUIRED = ("x", "y", "angle", "speed", "lane")

#: Optional per-episode columns of the long-format table and their defaults.
TABLE_EPISODE_COLUMNS: dict[str, Any] = {
    "style": None,
    "controller": None,
    "simulator": "imported",
    "seed": None,
    "n_collisions": 0,
}


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _check_input(path: Path) -> None:
    if not path.is_file():
        why = "is not a file" if path.exists() else "does not exist"
        raise ValueError(f"input file {str(path)!r} {why}")


# ---------------------------------------------------------------------------
# FCD


def read_vtypes(paths: Iterable[str | os.PathLike]) -> dict[str, tuple[float, float]]:
    """Vehicle type sizes from SUMO route / additional files.

    Args:
        paths: XML files holding ``<vType id length width .../>`` elements.

    Returns:
        ``{type id: (length [m], width [m])}``; a missing attribute takes SUMO's
        passenger default (:data:`~bcirl.driving.road.VEHICLE_LENGTH_M`,
        :data:`~bcirl.driving.road.VEHICLE_WIDTH_M`).

    Raises:
        ValueError: a missing or malformed file, or a non-numeric size.
    """
    sizes: dict[str, tuple[float, float]] = {}
    for raw in paths:
        path = Path(raw)
        _check_input(path)
        try:
            for vtype in sumolib.xml.parse(str(path), "vType"):
                length = vtype.getAttributeSecure("length") or VEHICLE_LENGTH_M
                width = vtype.getAttributeSecure("width") or VEHICLE_WIDTH_M
                try:
                    sizes[vtype.id] = (float(length), float(width))
                except ValueError:
                    raise ValueError(
                        f"{path}: vType {vtype.id!r} has a non-numeric length/width"
                    ) from None
        except ET.ParseError as exc:
            raise ValueError(f"{path}: not well-formed XML ({exc})") from None
    return sizes


def frame_from_net(
    net_path: str | os.PathLike, edge_id: str, centre_positions: bool = True
) -> RoadFrame:
    """The road frame of a straight edge of a SUMO network (any direction).

    Dataset ``x = 0`` is the start of the edge and ``y = 0`` its right road
    edge (the outer side of lane 0), as in the bundled highway
    (:func:`sumo_scenarios.network.read_edge`).

    Args:
        net_path: the ``.net.xml`` file.
        edge_id: the road's edge.
        centre_positions: see :class:`~bcirl.driving.road.RoadFrame`.

    Returns:
        The :class:`~bcirl.driving.road.RoadFrame`.

    Raises:
        ValueError: a missing file, an unknown edge, or an edge that is not a
            straight road (see :func:`~sumo_scenarios.network.read_edge`).
    """
    frame = read_edge(net_path, edge_id).frame
    return dataclasses.replace(frame, centre_positions=centre_positions)


def read_fcd(path: str | os.PathLike) -> pd.DataFrame:
    """Parse an FCD XML file into one row per vehicle and time step.

    Args:
        path: the FCD file (``<fcd-export><timestep time><vehicle .../>``).

    Returns:
        Columns ``t`` [s], ``vehicle_id``, ``type`` (``None`` where absent),
        ``x_net``, ``y_net`` [m], ``angle`` [deg], ``speed`` [m/s], ``lane_id``,
        ``lane`` (the index after the last ``_`` of the lane id).

    Raises:
        ValueError: not well-formed XML, no ``<timestep>``, a vehicle without
            a required attribute, a malformed number or lane id, or a vehicle
            twice in one time step.
    """
    src = Path(path)
    _check_input(src)
    columns: dict[str, list] = {
        name: []
        for name in (
            "t",
            "vehicle_id",
            "type",
            "x_net",
            "y_net",
            "angle",
            "speed",
            "lane_id",
        )
    }
    n_steps = 0
    try:
        for step in sumolib.xml.parse(
            str(src),
            "timestep",
            element_attrs={"timestep": ["time"], "vehicle": _FCD_VEHICLE_ATTRS},
            heterogeneous=False,
        ):
            n_steps += 1
            time = _number(src, step.time, "time", "timestep", None)
            vehicles = step.getChild("vehicle") if step.hasChild("vehicle") else []
            for vehicle in vehicles:
                vid = vehicle.id
                if vid is None:
                    raise ValueError(f"{src}: a vehicle at t={time} has no id")
                for name in _FCD_REQUIRED:
                    if getattr(vehicle, name) is None:
                        raise ValueError(
                            f"{src}: vehicle {vid!r} at t={time} has no '{name}' "
                            "attribute"
                        )
                columns["t"].append(time)
                columns["vehicle_id"].append(vid)
                columns["type"].append(vehicle.type)
                columns["x_net"].append(_number(src, vehicle.x, "x", vid, time))
                columns["y_net"].append(_number(src, vehicle.y, "y", vid, time))
                columns["angle"].append(_number(src, vehicle.angle, "angle", vid, time))
                columns["speed"].append(_number(src, vehicle.speed, "speed", vid, time))
                columns["lane_id"].append(vehicle.lane)
    except ET.ParseError as exc:
        raise ValueError(f"{src}: not well-formed XML ({exc})") from None
    if n_steps == 0:
        raise ValueError(f"{src}: no <timestep> elements (not an FCD file?)")
    frame = pd.DataFrame(columns)
    lane_index = frame["lane_id"].str.rsplit("_", n=1).str[-1]
    lane = pd.to_numeric(lane_index, errors="coerce")
    bad = lane.isna() | (lane < 0)
    if bad.any():
        row = frame[bad].iloc[0]
        raise ValueError(
            f"{src}: vehicle {row['vehicle_id']!r} at t={row['t']} has lane "
            f"{row['lane_id']!r}, not '<edge>_<index>'"
        )
    frame["lane"] = lane.astype("int64")
    dup = frame.duplicated(["t", "vehicle_id"])
    if dup.any():
        row = frame[dup].iloc[0]
        raise ValueError(
            f"{src}: vehicle {row['vehicle_id']!r} appears twice at t={row['t']}"
        )
    return frame


def _number(
    src: Path, text: str | None, name: str, vehicle: str | None, time: float | None
) -> float:
    try:
        value = float(text)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        who = "timestep" if time is None else f"vehicle {vehicle!r} at t={time}"
        raise ValueError(f"{src}: {who} has malformed {name}={text!r}") from None
    if not np.isfinite(value):
        who = "timestep" if time is None else f"vehicle {vehicle!r} at t={time}"
        raise ValueError(f"{src}: {who} has non-finite {name}={text!r}")
    return value


def _demonstrator_pattern(demonstrators: str) -> regex.Pattern[str]:
    """The compiled ``--demonstrators`` expression; ValueError if malformed."""
    try:
        return regex.compile(demonstrators)
    except regex.error as exc:
        raise ValueError(
            f"bad --demonstrators pattern {demonstrators!r}: {exc}"
        ) from None


def matching_ids(
    demonstrators: str, ids: Sequence[str], timeout_s: float | None = None
) -> list[str]:
    """The ids that the expression ``demonstrators`` finds (``re.search``).

    Args:
        demonstrators: the regular expression.
        ids: the vehicle ids.
        timeout_s: the time the search may take over all ids [s]; ``None``:
            :data:`DEMONSTRATOR_TIMEOUT_S`.

    Returns:
        The matching ids, in the order given.

    Raises:
        ValueError: a malformed expression, or one that took longer than
            ``timeout_s`` (catastrophic backtracking, e.g. ``'^(a|a)+$'``).
    """
    pattern = _demonstrator_pattern(demonstrators)
    if timeout_s is None:
        timeout_s = DEMONSTRATOR_TIMEOUT_S
    deadline = time.monotonic() + timeout_s
    chosen = []
    try:
        for vid in ids:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError
            if pattern.search(vid, timeout=remaining):
                chosen.append(vid)
    except TimeoutError:
        raise ValueError(
            f"--demonstrators: the pattern took too long (over {timeout_s:g} s on "
            f"{len(ids)} vehicle ids); use one without nested repetition, e.g. "
            "'^ego'"
        ) from None
    return chosen


def fcd_tables(
    fcd: pd.DataFrame,
    demonstrators: str,
    label_from: str | None,
    sizes: dict[str, tuple[float, float]],
    frame: RoadFrame,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Turn parsed FCD rows into dataset tables (one episode per demonstrator).

    Args:
        fcd: output of :func:`read_fcd`.
        demonstrators: regular expression (``re.search``) on vehicle ids
            (:func:`matching_ids`).
        label_from: ``None`` or ``"vtype"``.
        sizes: ``{type: (length, width)}``; unknown types get SUMO's passenger
            default (:data:`~bcirl.driving.road.VEHICLE_LENGTH_M` x
            :data:`~bcirl.driving.road.VEHICLE_WIDTH_M`).
        frame: the road frame.

    Returns:
        ``(trajectories, episodes)`` (validated, canonical dtypes).

    Raises:
        ValueError: a bad pattern or label source, no matching vehicle, or a
            demonstrator without a type when labelling from types.
    """
    if label_from is not None and label_from not in LABEL_SOURCES:
        raise ValueError(
            f"unknown label source {label_from!r} (known: {', '.join(LABEL_SOURCES)})"
        )
    ids = sorted(fcd["vehicle_id"].unique())
    chosen = matching_ids(demonstrators, ids)
    if not chosen:
        sample = ", ".join(ids[:5]) + (", ..." if len(ids) > 5 else "")
        raise ValueError(
            f"no vehicle id matches --demonstrators {demonstrators!r} "
            f"(ids in the file: {sample})"
        )
    unknown = sorted(set(fcd["type"].dropna()) - set(sizes))
    if unknown:
        logger.warning(
            "no size for vehicle type(s) %s; using %.1f m x %.1f m",
            ", ".join(unknown),
            VEHICLE_LENGTH_M,
            VEHICLE_WIDTH_M,
        )
    types = fcd["type"]
    length = types.map(lambda k: sizes.get(k, (VEHICLE_LENGTH_M, VEHICLE_WIDTH_M))[0])
    width = types.map(lambda k: sizes.get(k, (VEHICLE_LENGTH_M, VEHICLE_WIDTH_M))[1])
    x, y, heading = frame.from_network(
        fcd["x_net"].to_numpy(),
        fcd["y_net"].to_numpy(),
        fcd["angle"].to_numpy(),
        length.to_numpy(dtype=float),
    )
    base = pd.DataFrame(
        {
            "t": fcd["t"],
            "vehicle_id": fcd["vehicle_id"],
            "x": x,
            "y": y,
            "lane": fcd["lane"],
            "speed": fcd["speed"],
            "heading": heading,
            "length": length.astype(float),
            "width": width.astype(float),
        }
    )
    parts, episodes = [], []
    for vid in chosen:
        own = fcd["vehicle_id"] == vid
        times = fcd.loc[own, "t"]
        part = base[base["t"].isin(set(times))]
        parts.append(part.assign(episode_id=vid, is_ego=part["vehicle_id"] == vid))
        style = None
        if label_from == "vtype":
            own_types = fcd.loc[own, "type"].dropna()
            if own_types.empty:
                raise ValueError(
                    f"--label-from vtype: demonstrator {vid!r} has no 'type' attribute"
                )
            style = str(own_types.iloc[0])
            if own_types.nunique() > 1:
                logger.warning("demonstrator %s changes type; labelled %s", vid, style)
        episodes.append(
            {
                "episode_id": vid,
                "style": style,
                "controller": None,
                "simulator": "sumo",
                "seed": None,
                "status": "ok",
                "failure_reason": None,
                "n_steps": int(times.nunique()),
                "n_collisions": 0,
            }
        )
    trajectories = pd.concat(parts, ignore_index=True)[list(TRAJECTORY_COLUMNS)]
    return coerce_tables(trajectories, pd.DataFrame(episodes))


def import_fcd(
    path: str | os.PathLike,
    demonstrators: str,
    label_from: str | None = None,
    out: str | os.PathLike | None = None,
    *,
    vtypes: Sequence[str | os.PathLike] = (),
    net: str | os.PathLike | None = None,
    edge_id: str | None = None,
    centre_positions: bool = True,
    frame: RoadFrame | None = None,
) -> Dataset:
    """Import the FCD output of a SUMO simulation as a dataset.

    Args:
        path: the FCD XML file.
        demonstrators: regular expression (``re.search``) selecting the
            demonstrators' vehicle ids.
        label_from: ``"vtype"`` labels each episode with the demonstrator's
            vehicle type; ``None`` leaves ``style`` null.
        out: dataset folder to write (checked before parsing); ``None`` keeps the
            result in memory only.
        vtypes: route / additional files with the ``<vType>`` sizes.
        net: the simulation's ``.net.xml``: the road frame is derived from the
            demonstrators' edge (:func:`frame_from_net`); ``None``: network
            coordinates with zero offsets on edge ``edge_id``.
        edge_id: the road edge for ``net`` (default: the edge of the first
            demonstrator's first lane).
        centre_positions: convert SUMO's front-bumper positions to centres.
        frame: an explicit road frame (overrides ``net``, ``edge_id`` and
            ``centre_positions``).

    Returns:
        The :class:`~bcirl.driving.dataset.Dataset` (``path`` is ``out``).

    Raises:
        ValueError: bad input (one line naming the problem); nothing is written.
    """
    src = Path(path)
    if out is not None:
        check_output_folder(out)
    with output_lock(out) if out is not None else nullcontext():
        return _import_fcd(
            src,
            demonstrators,
            label_from,
            out,
            vtypes,
            net,
            edge_id,
            centre_positions,
            frame,
        )


def _import_fcd(
    src: Path,
    demonstrators: str,
    label_from: str | None,
    out: str | os.PathLike | None,
    vtypes: Sequence[str | os.PathLike],
    net: str | os.PathLike | None,
    edge_id: str | None,
    centre_positions: bool,
    frame: RoadFrame | None,
) -> Dataset:
    _check_input(src)
    sizes = read_vtypes(vtypes)
    fcd = read_fcd(src)
    if frame is not None:
        pass
    elif net is not None:
        if edge_id is None:
            chosen = set(matching_ids(demonstrators, list(fcd["vehicle_id"].unique())))
            matching = fcd[fcd["vehicle_id"].isin(chosen)]
            source = matching if len(matching) else fcd
            edge_id = str(source["lane_id"].iloc[0]).rsplit("_", 1)[0]
        frame = frame_from_net(net, edge_id, centre_positions)
    else:
        frame = RoadFrame(
            edge_id=edge_id or DEFAULT_EDGE_ID, centre_positions=centre_positions
        )
    trajectories, episodes = fcd_tables(fcd, demonstrators, label_from, sizes, frame)
    manifest = make_manifest(
        scenario={"source": "sumo-fcd", "frame": dataclasses.asdict(frame)},
        generator={
            "importer": "fcd",
            "file": src.name,
            "sha256": _sha256(src),
            "demonstrators": demonstrators,
            "label_from": label_from,
            "vtypes": [Path(p).name for p in vtypes],
            "net": None if net is None else Path(net).name,
        },
    )
    if out is None:
        return Dataset(
            path=None, trajectories=trajectories, episodes=episodes, manifest=manifest
        )
    return write_dataset(out, trajectories, episodes, manifest)


# ---------------------------------------------------------------------------
# Long-format tables


def _read_table(src: Path) -> pd.DataFrame:
    name = src.name.lower()
    if name.endswith((".csv", ".csv.gz")):
        try:
            return pd.read_csv(src, dtype=str, keep_default_na=True)
        except (
            pd.errors.ParserError,
            pd.errors.EmptyDataError,
            UnicodeDecodeError,
        ) as exc:
            message = str(exc).strip().splitlines()[0] if str(exc).strip() else "empty"
            raise ValueError(f"{src}: unreadable CSV ({message})") from None
    if name.endswith((".parquet", ".pq")):
        try:
            return pd.read_parquet(src)
        except Exception as exc:  # pyarrow raises several types
            message = str(exc).strip().splitlines()[0]
            raise ValueError(f"{src}: unreadable Parquet ({message})") from None
    raise ValueError(
        f"{src}: unknown table type {''.join(src.suffixes) or '(none)'!r} "
        "(expected .csv, .csv.gz, .parquet or .pq)"
    )


def table_tables(
    table: pd.DataFrame, source: str = "table"
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Split a long-format table into dataset tables (see the module docstring).

    Args:
        table: the long-format table.
        source: name used in error messages.

    Returns:
        ``(trajectories, episodes)`` (validated, canonical dtypes).

    Raises:
        ValueError: every missing or malformed column, in one line.
    """
    problems = []
    missing = [name for name in TRAJECTORY_COLUMNS if name not in table.columns]
    if missing:
        problems.append(f"missing column(s) {', '.join(map(repr, missing))}")
    data = {}
    for name, dtype in TRAJECTORY_COLUMNS.items():
        if name in table.columns:
            try:
                data[name] = coerce_column(source, name, table[name], dtype, False)
            except ValueError as exc:
                problems.append(str(exc).removeprefix(f"{source}: "))
    per_episode = {}
    for name in TABLE_EPISODE_COLUMNS:
        if name not in table.columns:
            continue
        values = table[name]
        if isinstance(values.dtype, pd.StringDtype) or values.dtype == object:
            values = values.where(values.str.strip() != "", None)
        try:
            dtype = EPISODE_COLUMNS[name]
            per_episode[name] = coerce_column(
                source, name, values, "Int64" if dtype == "int64" else dtype, True
            )
        except ValueError as exc:
            problems.append(str(exc).removeprefix(f"{source}: "))
    if problems:
        raise ValueError(f"{source}: " + "; ".join(problems))
    trajectories = pd.DataFrame(data)
    if trajectories.empty:
        raise ValueError(f"{source}: the table has no rows")
    groups = trajectories.groupby("episode_id", sort=True)
    episodes = pd.DataFrame(
        {
            "episode_id": list(groups.groups),
            "n_steps": groups["t"].nunique().to_numpy(),
        }
    )
    for name, default in TABLE_EPISODE_COLUMNS.items():
        if name not in per_episode:
            episodes[name] = default
            continue
        column = per_episode[name]
        varying = column.groupby(trajectories["episode_id"]).nunique(dropna=False)
        if (varying > 1).any():
            raise ValueError(
                f"{source}: column '{name}' varies within episode "
                f"{varying[varying > 1].index[0]!r} (it must be constant per episode)"
            )
        first = column.groupby(trajectories["episode_id"], sort=True).first()
        episodes[name] = first.reindex(episodes["episode_id"]).to_numpy()
        if default is not None:
            episodes[name] = episodes[name].where(episodes[name].notna(), default)
    episodes["status"] = "ok"
    episodes["failure_reason"] = None
    try:
        return coerce_tables(trajectories, episodes[list(EPISODE_COLUMNS)])
    except ValueError as exc:
        raise ValueError(f"{source}: {exc}") from None


def import_table(
    path: str | os.PathLike, out: str | os.PathLike | None = None
) -> Dataset:
    """Import a long-format CSV or Parquet table as a dataset.

    Args:
        path: ``.csv``, ``.csv.gz``, ``.parquet`` or ``.pq`` file.
        out: dataset folder to write (checked before reading); ``None`` keeps the
            result in memory only.

    Returns:
        The :class:`~bcirl.driving.dataset.Dataset`.

    Raises:
        ValueError: an unknown file type, an unreadable file, or missing /
            malformed columns (all named in one line); nothing is written.
    """
    src = Path(path)
    if out is not None:
        check_output_folder(out)
    with output_lock(out) if out is not None else nullcontext():
        return _import_table(src, out)


def _import_table(src: Path, out: str | os.PathLike | None) -> Dataset:
    _check_input(src)
    table = _read_table(src)
    trajectories, episodes = table_tables(table, source=str(src))
    manifest = make_manifest(
        scenario={"source": "table"},
        generator={"importer": "table", "file": src.name, "sha256": _sha256(src)},
    )
    if out is None:
        return Dataset(
            path=None, trajectories=trajectories, episodes=episodes, manifest=manifest
        )
    return write_dataset(out, trajectories, episodes, manifest)
