"""The dataset folder: the :class:`Dataset` container, its manifest, its IO.

A dataset folder (written by ``bcirl generate`` and ``bcirl import``) holds

* ``trajectories.parquet`` and ``episodes.parquet``: the two tables of
  :mod:`bcirl.driving.schema` (columns, units in the road frame of
  :mod:`bcirl.driving.road`, invariants), with their canonical dtypes and
  order;
* ``manifest.json``: ``schema_version``
  (:data:`~bcirl.driving.schema.SCHEMA_VERSION`), ``toolkit_version``,
  ``scenario`` (dict), ``generator`` (dict), plus counts, and
  ``provenance`` (:func:`bcirl.driving.provenance.provenance`: versions, git
  commit, command line, date); a manifest without it (an older dataset)
  still reads.

Every file is written atomically through :mod:`bcirl.driving.atomic` (so it
gets the umask's permissions), and :func:`write_dataset` builds the whole
folder beside its target before renaming it into place. An unfinished batch
keeps its parts in ``.parts`` (:mod:`bcirl.driving.episode_store`). See
``docs/ARCHITECTURE.md``.

Simulator-independent (pandas and pyarrow only).
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from bcirl import __version__
from bcirl.driving.atomic import (
    atomic_folder,
    check_new_output,
    write_atomic,
)
from bcirl.driving.provenance import files_sha256, provenance
from bcirl.driving.schema import (
    EPISODE_COLUMNS,
    SCHEMA_VERSION,
    TRAJECTORY_COLUMNS,
    coerce_tables,
)

logger = logging.getLogger(__name__)

TRAJECTORY_FILE = "trajectories.parquet"
EPISODE_FILE = "episodes.parquet"
MANIFEST_FILE = "manifest.json"
#: folder of the parts of an unfinished batch (:mod:`bcirl.driving.episode_store`)
PARTS_DIR = ".parts"
#: the files that make a dataset, in the order :func:`dataset_sha256` hashes them
DATASET_FILES = (TRAJECTORY_FILE, EPISODE_FILE, MANIFEST_FILE)

#: Manifest keys that define the data (compared when resuming a store).
MANIFEST_DATA_KEYS = ("schema_version", "toolkit_version", "scenario", "generator")


@dataclass(frozen=True)
class Dataset:
    """A dataset folder in memory.

    Attributes:
        path: folder it was read from / written to (``None`` if only in memory).
        trajectories: ``[n_rows]`` long format, the columns of
            :data:`~bcirl.driving.schema.TRAJECTORY_COLUMNS` in that order (units
            there), one row per vehicle per sampled time, sorted by
            ``episode_id, t, vehicle_id``.
        episodes: ``[n_episodes]`` one row per episode, the columns of
            :data:`~bcirl.driving.schema.EPISODE_COLUMNS` in that order, sorted by
            ``episode_id``.
        manifest: the parsed ``manifest.json``.

    Raises:
        ValueError: a table that is not a DataFrame with the canonical columns,
            or a manifest that is not a dict (the values are checked by
            :func:`~bcirl.driving.schema.coerce_tables`, not here).
    """

    path: Path | None
    trajectories: pd.DataFrame
    episodes: pd.DataFrame
    manifest: dict

    def __post_init__(self) -> None:
        for name, columns in (
            ("trajectories", TRAJECTORY_COLUMNS),
            ("episodes", EPISODE_COLUMNS),
        ):
            table = getattr(self, name)
            if not isinstance(table, pd.DataFrame):
                raise ValueError(
                    f"{name} must be a pandas DataFrame, not {type(table).__name__}"
                )
            if list(table.columns) != list(columns):
                raise ValueError(
                    f"{name} must have the columns {', '.join(columns)} in that "
                    f"order, not {', '.join(map(str, table.columns))}"
                )
        if not isinstance(self.manifest, dict):
            raise ValueError(
                f"manifest must be a dict, not {type(self.manifest).__name__}"
            )

    @property
    def episode_ids(self) -> tuple[str, ...]:
        """Ids of all episodes, sorted."""
        return tuple(self.episodes["episode_id"].tolist())

    def ok_episodes(self) -> pd.DataFrame:
        """The rows of :attr:`episodes` with status ``"ok"``."""
        return self.episodes[self.episodes["status"] == "ok"].reset_index(drop=True)


# ---------------------------------------------------------------------------
# Manifests


def make_manifest(
    scenario: Mapping[str, Any] | None = None,
    generator: Mapping[str, Any] | None = None,
    **extra: Any,
) -> dict:
    """A manifest dict with the schema and toolkit versions filled in.

    Args:
        scenario: scenario parameters (JSON-serialisable).
        generator: generator / importer configuration (JSON-serialisable).
        **extra: further JSON-serialisable entries.

    Returns:
        ``{"schema_version", "toolkit_version", "scenario", "generator",
        "provenance", ...}``.
    """
    manifest = {
        "schema_version": SCHEMA_VERSION,
        "toolkit_version": __version__,
        "scenario": dict(scenario or {}),
        "generator": dict(generator or {}),
    }
    manifest.update(extra)
    return check_manifest(manifest)


def json_normal(value: Any) -> Any:
    """``value`` as it reads back from JSON (tuples -> lists, numpy -> python).

    Raises:
        TypeError: a value JSON cannot hold.
    """
    return json.loads(json.dumps(value, sort_keys=True, default=_json_default))


def _json_default(value: Any) -> Any:
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def check_manifest(manifest: Mapping[str, Any]) -> dict:
    """Complete and normalise a manifest.

    Args:
        manifest: at least ``scenario`` and ``generator`` dicts (filled in as
            empty when absent); the schema and toolkit versions and the
            ``provenance`` block (of this process) are filled in when absent.

    Returns:
        The manifest as it reads back from JSON.

    Raises:
        ValueError: not a dict, another schema version, a ``scenario`` or
            ``generator`` that is not a dict, or a value JSON cannot hold.
    """
    if not isinstance(manifest, Mapping):
        raise ValueError(f"manifest must be a dict, not {type(manifest).__name__}")
    out = dict(manifest)
    version = out.setdefault("schema_version", SCHEMA_VERSION)
    if str(version) != SCHEMA_VERSION:
        raise ValueError(
            f"manifest schema_version {version!r} is not {SCHEMA_VERSION!r}"
        )
    out["schema_version"] = SCHEMA_VERSION
    if "toolkit_version" not in out:
        out["toolkit_version"] = __version__
    if "provenance" not in out:
        out["provenance"] = provenance()
    for key in ("scenario", "generator"):
        out.setdefault(key, {})
        if not isinstance(out[key], Mapping):
            raise ValueError(f"manifest '{key}' must be a dict")
    try:
        return json_normal(out)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"manifest is not JSON serialisable: {exc}") from None


def _data_part(manifest: Mapping[str, Any]) -> dict:
    """The entries of a manifest that define the data."""
    return {key: json_normal(manifest.get(key)) for key in MANIFEST_DATA_KEYS}


def manifests_match(a: Mapping[str, Any], b: Mapping[str, Any]) -> bool:
    """Whether two manifests describe the same data (:data:`MANIFEST_DATA_KEYS`)."""
    return _data_part(a) == _data_part(b)


# ---------------------------------------------------------------------------
# Files


def write_json(path: Path, value: Any) -> None:
    """Write ``value`` as indented, key-sorted JSON, atomically."""
    text = json.dumps(value, indent=2, sort_keys=True, default=_json_default) + "\n"
    write_atomic(path, text)


def write_parquet(path: Path, frame: pd.DataFrame) -> None:
    """Write ``frame`` (without its index) as Parquet, atomically."""
    write_atomic(path, lambda tmp: frame.to_parquet(tmp, index=False))


def holds_dataset(folder: Path) -> bool:
    """Whether ``folder`` holds one of the three dataset files."""
    return any((folder / name).exists() for name in DATASET_FILES)


def dataset_sha256(folder: str | os.PathLike) -> str:
    """The content hash of a dataset folder: its three files, as written.

    :func:`bcirl.driving.provenance.files_sha256` of :data:`DATASET_FILES`;
    a run folder records it (``provenance.dataset_sha256``) so that
    ``bcirl rerun`` can tell whether its dataset changed since.

    Raises:
        OSError: a dataset file cannot be read (naming it).
    """
    return files_sha256(folder, DATASET_FILES)


def _counts(episodes: pd.DataFrame) -> dict:
    return {
        "n_episodes": int(len(episodes)),
        "n_ok": int((episodes["status"] == "ok").sum()),
        "n_failed": int((episodes["status"] == "failed").sum()),
    }


def write_dataset_files(
    folder: Path, traj: pd.DataFrame, eps: pd.DataFrame, manifest: dict
) -> dict:
    """Write the three dataset files into ``folder``, each atomically.

    The manifest is written last, so that a folder with a ``manifest.json``
    holds the tables too.

    Args:
        folder: an existing folder.
        traj: the trajectories, already coerced
            (:func:`~bcirl.driving.schema.coerce_tables`).
        eps: the episodes, already coerced.
        manifest: a checked manifest (:func:`check_manifest`).

    Returns:
        The manifest as written, with the episode counts added.
    """
    manifest = dict(manifest)
    manifest.update(_counts(eps))
    write_parquet(folder / TRAJECTORY_FILE, traj)
    write_parquet(folder / EPISODE_FILE, eps)
    write_json(folder / MANIFEST_FILE, manifest)
    return manifest


# ---------------------------------------------------------------------------
# Reading and writing whole datasets


def read_dataset(path: str | os.PathLike) -> Dataset:
    """Read and validate a dataset folder.

    Args:
        path: the dataset folder.

    Returns:
        The :class:`Dataset`, with canonical dtypes and sorted tables.

    Raises:
        ValueError: missing folder or files, unreadable files, another schema
            version, or tables that break the schema.
    """
    folder = Path(path)
    if not folder.is_dir():
        why = "is not a folder" if folder.exists() else "does not exist"
        raise ValueError(f"dataset folder {str(folder)!r} {why}")
    for name in (MANIFEST_FILE, TRAJECTORY_FILE, EPISODE_FILE):
        if not (folder / name).is_file():
            hint = (
                " (an unfinished generation; re-run it to finish)"
                if (folder / PARTS_DIR).is_dir()
                else ""
            )
            raise ValueError(f"{str(folder)!r} is not a dataset: no {name}{hint}")
    try:
        manifest = json.loads((folder / MANIFEST_FILE).read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(
            f"{folder / MANIFEST_FILE}: unreadable manifest ({exc})"
        ) from None
    if not isinstance(manifest, dict):
        raise ValueError(f"{folder / MANIFEST_FILE}: the manifest is not a JSON object")
    version = manifest.get("schema_version")
    if str(version) != SCHEMA_VERSION:
        raise ValueError(
            f"{str(folder)!r} has dataset schema version {version!r}; this toolkit "
            f"reads version {SCHEMA_VERSION!r}"
        )
    tables = []
    for name in (TRAJECTORY_FILE, EPISODE_FILE):
        try:
            tables.append(pd.read_parquet(folder / name))
        except Exception as exc:  # pyarrow raises several types
            raise ValueError(
                f"{folder / name}: unreadable parquet file ({exc})"
            ) from None
    try:
        traj, eps = coerce_tables(*tables)
    except ValueError as exc:
        raise ValueError(f"{str(folder)!r}: {exc}") from None
    return Dataset(path=folder, trajectories=traj, episodes=eps, manifest=manifest)


def write_dataset(
    out_dir: str | os.PathLike,
    trajectories: pd.DataFrame,
    episodes: pd.DataFrame,
    manifest: Mapping[str, Any],
) -> Dataset:
    """Validate and write a complete dataset folder atomically.

    The files are written into a temporary sibling folder that is renamed to
    ``out_dir`` at the end, so a failure leaves nothing behind.

    Args:
        out_dir: folder to create (it may exist if it is empty).
        trajectories: long-format table
            (:data:`~bcirl.driving.schema.TRAJECTORY_COLUMNS`).
        episodes: episode table (:data:`~bcirl.driving.schema.EPISODE_COLUMNS`).
        manifest: at least ``scenario`` and ``generator``; the schema and toolkit
            versions are filled in when absent.

    Returns:
        The written :class:`Dataset` (canonical dtypes, sorted).

    Raises:
        ValueError: bad tables or manifest, or ``out_dir`` is a file, holds a
            dataset or holds other files.
    """
    folder = Path(out_dir)
    check_output_folder(folder)
    manifest = check_manifest(manifest)
    traj, eps = coerce_tables(trajectories, episodes)
    with atomic_folder(folder) as tmp:
        manifest = write_dataset_files(tmp, traj, eps, manifest)
        check_output_folder(folder)  # nothing appeared meanwhile
    logger.info("wrote dataset %s (%d episodes, %d rows)", folder, len(eps), len(traj))
    return Dataset(path=folder, trajectories=traj, episodes=eps, manifest=manifest)


def check_output_folder(out_dir: str | os.PathLike) -> None:
    """Check that a dataset can be written to ``out_dir`` (before any work).

    The rule of every output folder
    (:func:`bcirl.driving.atomic.check_new_output`): absent or empty.

    Args:
        out_dir: the intended dataset folder.

    Raises:
        ValueError: it is a symbolic link or a file, already holds a dataset,
            or holds other files.
        OSError: its folder takes no new file (permissions, read-only, full).
    """
    folder = Path(out_dir)
    if folder.is_dir() and not folder.is_symlink() and holds_dataset(folder):
        raise ValueError(f"output {folder} already holds a dataset; not overwriting it")
    check_new_output(folder, folder=True)
