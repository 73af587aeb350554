"""The dataset folder: continuous driving trajectories and episode metadata.

A dataset folder (written by ``bcirl generate`` and ``bcirl import``) holds

* ``trajectories.parquet``: long format, one row per vehicle per sampled time,
  sorted by ``(episode_id, t, vehicle_id)``; columns :data:`TRAJECTORY_COLUMNS`
  (units: ``t`` [s]; ``x`` [m] along the road, increasing in the driving
  direction; ``y`` [m] lateral, increasing to the left; ``lane`` 0 = rightmost
  (SUMO's convention); ``speed`` [m/s]; ``heading`` [rad], counter-clockwise
  from the +x axis, so 0 = driving straight along the road; ``length`` and
  ``width`` [m]).
* ``episodes.parquet``: one row per episode, sorted by ``episode_id``; columns
  :data:`EPISODE_COLUMNS`. ``status`` is ``"ok"`` or ``"failed"``; a failed
  episode carries a ``failure_reason`` and needs no trajectory rows. ``style``
  (the ground truth), ``controller``, ``seed`` and ``failure_reason`` may be
  null (e.g. for imported data).
* ``manifest.json``: ``schema_version`` (:data:`SCHEMA_VERSION`),
  ``toolkit_version``, ``scenario`` (dict), ``generator`` (dict), plus counts.

Invariants checked by :func:`validate_tables` (each violation raises a one-line
``ValueError`` naming the table, column and problem): every column present and
castable to its dtype; no null or non-finite trajectory values; no duplicate
``(episode_id, t, vehicle_id)`` rows; unique episode ids; known status values;
every ``ok`` episode has trajectory rows and every trajectory row belongs to a
listed episode; exactly one ego vehicle row per episode and sampled time, and
one ego vehicle id per episode.

All files are written atomically (temporary file in the same folder, then
``os.replace``). :class:`EpisodeStore` is the resumable incremental writer used
by batch generation: one part file per finished episode, consolidated by
:meth:`EpisodeStore.finalize`.

This module is simulator-independent (pandas and pyarrow only).
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import tempfile
import urllib.parse
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from bcirl import __version__

logger = logging.getLogger(__name__)

SCHEMA_VERSION = "1"

#: Column name -> pandas dtype of ``trajectories.parquet`` (all non-null).
TRAJECTORY_COLUMNS: dict[str, str] = {
    "episode_id": "str",
    "t": "float64",  # [s]
    "vehicle_id": "str",
    "is_ego": "bool",
    "x": "float64",  # [m] along the road, increasing in the driving direction
    "y": "float64",  # [m] lateral, increasing to the left
    "lane": "int64",  # 0 = rightmost lane
    "speed": "float64",  # [m/s]
    "heading": "float64",  # [rad] counter-clockwise from +x
    "length": "float64",  # [m]
    "width": "float64",  # [m]
}

#: Column name -> pandas dtype of ``episodes.parquet``.
EPISODE_COLUMNS: dict[str, str] = {
    "episode_id": "str",
    "style": "str",  # ground-truth style; null where unknown
    "controller": "str",  # null where unknown
    "simulator": "str",
    "seed": "Int64",  # null where unknown
    "status": "str",  # "ok" | "failed"
    "failure_reason": "str",  # null for ok episodes
    "n_steps": "int64",
    "n_collisions": "int64",
}

#: Episode columns that may hold nulls.
NULLABLE_EPISODE_COLUMNS = frozenset({"style", "controller", "seed", "failure_reason"})

STATUS_VALUES = ("ok", "failed")

TRAJECTORY_FILE = "trajectories.parquet"
EPISODE_FILE = "episodes.parquet"
MANIFEST_FILE = "manifest.json"
PARTS_DIR = ".parts"

#: Manifest keys that define the data (compared when resuming a store).
MANIFEST_DATA_KEYS = ("schema_version", "toolkit_version", "scenario", "generator")

_TRAJECTORY_KEY = ["episode_id", "t", "vehicle_id"]


@dataclass(frozen=True)
class Dataset:
    """A dataset folder in memory.

    Attributes:
        path: folder it was read from / written to (``None`` if only in memory).
        trajectories: long format, columns :data:`TRAJECTORY_COLUMNS`, one row per
            vehicle per sampled time, sorted by ``episode_id, t, vehicle_id``.
        episodes: one row per episode, columns :data:`EPISODE_COLUMNS`, sorted by
            ``episode_id``.
        manifest: the parsed ``manifest.json``.
    """

    path: Path | None
    trajectories: pd.DataFrame
    episodes: pd.DataFrame
    manifest: dict

    @property
    def episode_ids(self) -> tuple[str, ...]:
        """Ids of all episodes, sorted."""
        return tuple(self.episodes["episode_id"].tolist())

    def ok_episodes(self) -> pd.DataFrame:
        """The rows of :attr:`episodes` with status ``"ok"``."""
        return self.episodes[self.episodes["status"] == "ok"].reset_index(drop=True)


# ---------------------------------------------------------------------------
# Validation and dtype coercion


def _describe(value: Any) -> str:
    return f"{type(value).__name__} {value!r}"


def _first_bad(series: pd.Series, bad: np.ndarray) -> str:
    pos = int(np.flatnonzero(bad)[0])
    return f"row {pos}: {_describe(series.iloc[pos])}"


def coerce_column(
    table: str, name: str, series: pd.Series, dtype: str, nullable: bool
) -> pd.Series:
    """Cast one column to its canonical dtype or raise a one-line ValueError.

    Args:
        table: table name used in messages.
        name: column name used in messages.
        series: the values.
        dtype: one of ``"str"``, ``"bool"``, ``"float64"``, ``"int64"``, ``"Int64"``.
        nullable: whether nulls are allowed.

    Returns:
        The values with the dtype (a fresh index).

    Raises:
        ValueError: a missing or uncastable value (naming the first one).
    """
    where = f"{table}: column '{name}'"
    values = series.reset_index(drop=True)
    null = values.isna().to_numpy()
    if null.any() and not nullable:
        raise ValueError(
            f"{where} has {int(null.sum())} missing value(s) (first at row "
            f"{int(np.flatnonzero(null)[0])})"
        )
    if dtype == "str":
        if isinstance(values.dtype, pd.StringDtype):
            return values.astype("str")
        if values.dtype == object or pd.api.types.is_integer_dtype(values.dtype):
            if values.dtype == object:
                ok = (
                    np.array(
                        [
                            v is None
                            or isinstance(v, (str, int, np.integer))
                            or (isinstance(v, float) and np.isnan(v))
                            for v in values
                        ],
                        dtype=bool,
                    )
                    if len(values)
                    else np.zeros(0, dtype=bool)
                )
                ok &= ~np.array([isinstance(v, bool) for v in values], dtype=bool)
                if not ok.all():
                    raise ValueError(
                        f"{where} must hold strings ({_first_bad(values, ~ok)})"
                    )
            out = values.astype("str")
            out[null] = np.nan
            return out
        if len(values) == 0 or null.all():
            return values.astype("str")
        raise ValueError(f"{where} must hold strings, not {values.dtype}")
    if dtype == "bool":
        if values.dtype == bool:
            return values
        lookup = {"true": True, "false": False, "1": True, "0": False}
        out = []
        for pos, v in enumerate(values):
            if isinstance(v, (bool, np.bool_)):
                out.append(bool(v))
            elif isinstance(v, (int, np.integer)) and v in (0, 1):
                out.append(bool(v))
            elif isinstance(v, (float, np.floating)) and v in (0.0, 1.0):
                out.append(bool(v))
            elif isinstance(v, str) and v.strip().lower() in lookup:
                out.append(lookup[v.strip().lower()])
            else:
                raise ValueError(
                    f"{where} must hold booleans (row {pos}: {_describe(v)})"
                )
        return pd.Series(out, dtype=bool, name=values.name)
    # numeric columns
    if values.dtype == bool:
        raise ValueError(f"{where} must be numeric, not bool")
    numeric = pd.to_numeric(values, errors="coerce")
    malformed = numeric.isna().to_numpy() & ~null
    if malformed.any():
        raise ValueError(f"{where} must be numeric ({_first_bad(values, malformed)})")
    if dtype == "float64":
        return numeric.astype("float64")
    # integer columns
    as_float = numeric.astype("float64").to_numpy()
    finite = np.isfinite(as_float)
    bad = ~null & (~finite | (np.where(finite, as_float, 0.0) % 1.0 != 0.0))
    if bad.any():
        raise ValueError(f"{where} must hold integers ({_first_bad(values, bad)})")
    if dtype == "Int64":
        return numeric.astype("float64").astype("Int64")
    return numeric.astype("int64")


def _coerce_table(
    table: str,
    frame: pd.DataFrame,
    columns: Mapping[str, str],
    nullable: frozenset[str],
) -> pd.DataFrame:
    if not isinstance(frame, pd.DataFrame):
        raise ValueError(
            f"{table} must be a pandas DataFrame, not {type(frame).__name__}"
        )
    missing = [name for name in columns if name not in frame.columns]
    if missing:
        raise ValueError(f"{table}: missing column(s) {', '.join(map(repr, missing))}")
    data = {
        name: coerce_column(table, name, frame[name], dtype, name in nullable)
        for name, dtype in columns.items()
    }
    return pd.DataFrame(data)


def coerce_tables(
    trajectories: pd.DataFrame, episodes: pd.DataFrame
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Validate both tables and return them with canonical dtypes, sorted.

    Extra columns are dropped; the trajectories are sorted by
    ``(episode_id, t, vehicle_id)`` and the episodes by ``episode_id``.

    Args:
        trajectories: long-format table with at least :data:`TRAJECTORY_COLUMNS`.
        episodes: one row per episode with at least :data:`EPISODE_COLUMNS`.

    Returns:
        ``(trajectories, episodes)`` with the canonical dtypes and order.

    Raises:
        ValueError: one line naming the table, column and problem.
    """
    traj = _coerce_table("trajectories", trajectories, TRAJECTORY_COLUMNS, frozenset())
    eps = _coerce_table("episodes", episodes, EPISODE_COLUMNS, NULLABLE_EPISODE_COLUMNS)

    # trajectories: finite values, positive sizes, unique keys
    for name in ("t", "x", "y", "speed", "heading", "length", "width"):
        bad = ~np.isfinite(traj[name].to_numpy())
        if bad.any():
            row = traj.iloc[int(np.flatnonzero(bad)[0])]
            raise ValueError(
                f"trajectories: column '{name}' has {int(bad.sum())} NaN/infinite "
                f"value(s) (first: episode {row['episode_id']!r}, t={row['t']}, "
                f"vehicle {row['vehicle_id']!r})"
            )
    if (traj["lane"] < 0).any():
        raise ValueError(
            "trajectories: column 'lane' must not be negative (0 = rightmost)"
        )
    for name in ("length", "width"):
        if (traj[name] <= 0).any():
            raise ValueError(f"trajectories: column '{name}' must be positive")
    dup = traj.duplicated(subset=_TRAJECTORY_KEY)
    if dup.any():
        row = traj[dup].iloc[0]
        raise ValueError(
            f"trajectories: {int(dup.sum())} duplicate (episode_id, t, vehicle_id) "
            f"row(s) (first: {row['episode_id']!r}, t={row['t']}, "
            f"{row['vehicle_id']!r})"
        )

    # episodes: unique ids, status values, counts, failure reasons
    if len(eps) == 0:
        raise ValueError("episodes: the table is empty (a dataset needs an episode)")
    dup_ep = eps["episode_id"].duplicated()
    if dup_ep.any():
        raise ValueError(
            f"episodes: duplicate episode_id {eps['episode_id'][dup_ep].iloc[0]!r}"
        )
    bad_status = ~eps["status"].isin(STATUS_VALUES)
    if bad_status.any():
        raise ValueError(
            f"episodes: column 'status' must be one of {', '.join(STATUS_VALUES)} "
            f"(episode {eps['episode_id'][bad_status].iloc[0]!r} has "
            f"{eps['status'][bad_status].iloc[0]!r})"
        )
    for name in ("n_steps", "n_collisions"):
        if (eps[name] < 0).any():
            raise ValueError(f"episodes: column '{name}' must not be negative")
    failed = eps["status"] == "failed"
    no_reason = failed & (eps["failure_reason"].isna() | (eps["failure_reason"] == ""))
    if no_reason.any():
        raise ValueError(
            f"episodes: failed episode {eps['episode_id'][no_reason].iloc[0]!r} "
            "has no failure_reason"
        )

    # cross-table consistency
    listed = set(eps["episode_id"])
    present = set(traj["episode_id"].unique())
    orphans = sorted(present - listed)
    if orphans:
        raise ValueError(
            f"trajectories: episode {orphans[0]!r} is not listed in episodes "
            f"({len(orphans)} such episode(s))"
        )
    ok_ids = set(eps["episode_id"][~failed])
    empty = sorted(ok_ids - present)
    if empty:
        raise ValueError(
            f"episodes: ok episode {empty[0]!r} has no trajectory rows "
            f"({len(empty)} such episode(s))"
        )

    # exactly one ego per episode and time step, one ego vehicle per episode
    if len(traj):
        egos = traj.groupby(["episode_id", "t"], sort=True)["is_ego"].sum()
        wrong = egos[egos != 1]
        if len(wrong):
            (episode_id, t), count = wrong.index[0], int(wrong.iloc[0])
            raise ValueError(
                f"trajectories: episode {episode_id!r} at t={t} has {count} ego "
                "rows (exactly one needed per episode and time step)"
            )
        ego_ids = traj[traj["is_ego"]].groupby("episode_id")["vehicle_id"].nunique()
        several = ego_ids[ego_ids > 1]
        if len(several):
            raise ValueError(
                f"trajectories: episode {several.index[0]!r} has "
                f"{int(several.iloc[0])} different ego vehicle ids (one needed)"
            )

    traj = traj.sort_values(_TRAJECTORY_KEY, kind="mergesort").reset_index(drop=True)
    eps = eps.sort_values("episode_id", kind="mergesort").reset_index(drop=True)
    return traj, eps


def validate_tables(trajectories: pd.DataFrame, episodes: pd.DataFrame) -> None:
    """Check both tables against the dataset schema and its invariants.

    Args:
        trajectories: long-format table (see :data:`TRAJECTORY_COLUMNS`).
        episodes: episode table (see :data:`EPISODE_COLUMNS`).

    Raises:
        ValueError: one line naming the table, column and problem.
    """
    coerce_tables(trajectories, episodes)


# ---------------------------------------------------------------------------
# Manifests and atomic files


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
        ``{"schema_version", "toolkit_version", "scenario", "generator", ...}``.
    """
    manifest = {
        "schema_version": SCHEMA_VERSION,
        "toolkit_version": __version__,
        "scenario": dict(scenario or {}),
        "generator": dict(generator or {}),
    }
    manifest.update(extra)
    return _check_manifest(manifest)


def _json_normal(value: Any) -> Any:
    """``value`` as it reads back from JSON (tuples -> lists, numpy -> python)."""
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


def _check_manifest(manifest: Mapping[str, Any]) -> dict:
    """Complete and normalise a manifest; ValueError if it is unusable."""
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
    for key in ("scenario", "generator"):
        out.setdefault(key, {})
        if not isinstance(out[key], Mapping):
            raise ValueError(f"manifest '{key}' must be a dict")
    try:
        return _json_normal(out)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"manifest is not JSON serialisable: {exc}") from None


def _data_part(manifest: Mapping[str, Any]) -> dict:
    """The entries of a manifest that define the data."""
    return {key: _json_normal(manifest.get(key)) for key in MANIFEST_DATA_KEYS}


def manifests_match(a: Mapping[str, Any], b: Mapping[str, Any]) -> bool:
    """Whether two manifests describe the same data (:data:`MANIFEST_DATA_KEYS`)."""
    return _data_part(a) == _data_part(b)


def _atomic_write(path: Path, write: Any) -> None:
    """Write ``path`` through ``write(tmp_path)`` and ``os.replace``."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(Path(tmp))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _write_json(path: Path, value: Any) -> None:
    text = json.dumps(value, indent=2, sort_keys=True, default=_json_default) + "\n"
    _atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def _write_parquet(path: Path, frame: pd.DataFrame) -> None:
    _atomic_write(path, lambda tmp: frame.to_parquet(tmp, index=False))


def _holds_dataset(folder: Path) -> bool:
    return any(
        (folder / name).exists()
        for name in (MANIFEST_FILE, TRAJECTORY_FILE, EPISODE_FILE)
    )


def _counts(episodes: pd.DataFrame) -> dict:
    return {
        "n_episodes": int(len(episodes)),
        "n_ok": int((episodes["status"] == "ok").sum()),
        "n_failed": int((episodes["status"] == "failed").sum()),
    }


def _write_files(
    folder: Path, traj: pd.DataFrame, eps: pd.DataFrame, manifest: dict
) -> dict:
    """Write the three files atomically (manifest last); returns the manifest."""
    manifest = dict(manifest)
    manifest.update(_counts(eps))
    _write_parquet(folder / TRAJECTORY_FILE, traj)
    _write_parquet(folder / EPISODE_FILE, eps)
    _write_json(folder / MANIFEST_FILE, manifest)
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
        raise ValueError(f"dataset folder {str(folder)!r} does not exist")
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
        trajectories: long-format table (see :data:`TRAJECTORY_COLUMNS`).
        episodes: episode table (see :data:`EPISODE_COLUMNS`).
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
    manifest = _check_manifest(manifest)
    traj, eps = coerce_tables(trajectories, episodes)
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(
        tempfile.mkdtemp(dir=folder.parent, prefix=f".{folder.name}.", suffix=".tmp")
    )
    try:
        manifest = _write_files(tmp, traj, eps, manifest)
        check_output_folder(folder)  # nothing appeared meanwhile
        os.replace(tmp, folder)  # atomic; replaces an empty folder
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    logger.info("wrote dataset %s (%d episodes, %d rows)", folder, len(eps), len(traj))
    return Dataset(path=folder, trajectories=traj, episodes=eps, manifest=manifest)


def check_output_folder(out_dir: str | os.PathLike) -> None:
    """Check that a dataset can be written to ``out_dir`` (before any work).

    Args:
        out_dir: the intended dataset folder.

    Raises:
        ValueError: it is a file, already holds a dataset, or holds other files.
    """
    folder = Path(out_dir)
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"output {str(folder)!r} exists and is not a folder")
    if folder.is_dir():
        if _holds_dataset(folder):
            raise ValueError(f"output folder {str(folder)!r} already holds a dataset")
        if any(folder.iterdir()):
            raise ValueError(f"output folder {str(folder)!r} is not empty")


# ---------------------------------------------------------------------------
# Incremental, resumable writing


def _part_stem(episode_id: str) -> str:
    """A file-name-safe, reversible stem for an episode id."""
    return "ep-" + urllib.parse.quote(episode_id, safe="-_.")


class EpisodeStore:
    """Resumable incremental writer of a dataset folder, one episode at a time.

    Layout while generating: ``out_dir/.parts/manifest.json`` (the manifest the
    store was opened with), and per finished episode
    ``out_dir/.parts/ep-<id>.parquet`` (its trajectory rows) followed by
    ``out_dir/.parts/ep-<id>.json`` (its episode row); the JSON file marks the
    episode as finished. :meth:`finalize` writes the dataset files and removes
    ``.parts``.

    Args:
        out_dir: the dataset folder.
        manifest: at least ``scenario`` and ``generator`` dicts; the schema and
            toolkit versions are filled in when absent.
    """

    def __init__(self, out_dir: str | os.PathLike, manifest: Mapping[str, Any]) -> None:
        self.out_dir = Path(out_dir)
        self.manifest = manifest
        self._opened = False

    @property
    def parts_dir(self) -> Path:
        return self.out_dir / PARTS_DIR

    def _manifest(self) -> dict:
        return _check_manifest(self.manifest)

    def open(self) -> set[str]:
        """Create the folder, or resume one made with an equal manifest.

        Returns:
            The ids of the episodes already finished (empty for a new folder).

        Raises:
            ValueError: the folder holds another dataset (a manifest whose data
                entries differ), unrelated files, or is a file.
        """
        manifest = self._manifest()
        folder = self.out_dir
        if folder.exists() and not folder.is_dir():
            raise ValueError(f"output {str(folder)!r} exists and is not a folder")
        parts_manifest = self.parts_dir / MANIFEST_FILE
        finished_dataset = (folder / MANIFEST_FILE).is_file()
        if finished_dataset or (
            folder.is_dir() and _holds_dataset(folder) and not parts_manifest.is_file()
        ):
            # a finished dataset; dataset files without manifest.json next to a
            # parts folder are the leftovers of an interrupted finalize()
            final = folder / MANIFEST_FILE
            try:
                existing = json.loads(final.read_text(encoding="utf-8"))
            except (OSError, json.JSONDecodeError):
                existing = None
            if not isinstance(existing, dict) or not manifests_match(
                existing, manifest
            ):
                raise ValueError(f"output folder {str(folder)!r} holds another dataset")
            self._opened = True
            finished = set(self._finished_parts())
            eps = pd.read_parquet(folder / EPISODE_FILE, columns=["episode_id"])
            return finished | set(eps["episode_id"].astype(str))
        if parts_manifest.is_file():
            try:
                existing = json.loads(parts_manifest.read_text(encoding="utf-8"))
            except (OSError, json.JSONDecodeError):
                existing = None
            if not isinstance(existing, dict) or not manifests_match(
                existing, manifest
            ):
                raise ValueError(
                    f"output folder {str(folder)!r} holds another dataset "
                    "(unfinished, made with other settings)"
                )
            self._opened = True
            finished = self._finished_parts()
            logger.info("resuming %s: %d episodes finished", folder, len(finished))
            return set(finished)
        if folder.is_dir() and any(folder.iterdir()):
            raise ValueError(
                f"output folder {str(folder)!r} is not empty and holds no dataset"
            )
        self.parts_dir.mkdir(parents=True, exist_ok=True)
        _write_json(parts_manifest, manifest)
        self._opened = True
        return set()

    def _finished_parts(self) -> dict[str, Path]:
        """Episode id -> JSON path of each finished part."""
        finished: dict[str, Path] = {}
        if not self.parts_dir.is_dir():
            return finished
        for path in sorted(self.parts_dir.glob("ep-*.json")):
            try:
                record = json.loads(path.read_text(encoding="utf-8"))
            except (OSError, json.JSONDecodeError):
                logger.warning("ignoring unreadable part %s", path)
                continue
            finished[str(record["episode"]["episode_id"])] = path
        return finished

    def write_episode(
        self, episode: Mapping[str, Any], trajectory: pd.DataFrame | None
    ) -> None:
        """Write one finished episode atomically (replacing an earlier copy).

        Args:
            episode: one row of :data:`EPISODE_COLUMNS` (nullable columns may be
                left out).
            trajectory: its rows of :data:`TRAJECTORY_COLUMNS`; ``episode_id`` may
                be left out; ``None`` or empty for a failed episode.

        Raises:
            ValueError: the store is not open, or the episode / trajectory
                break the schema.
        """
        if not self._opened:
            raise ValueError("EpisodeStore.open() must be called before write_episode")
        row = {name: episode.get(name) for name in EPISODE_COLUMNS}
        for name in EPISODE_COLUMNS:
            if name not in episode and name not in NULLABLE_EPISODE_COLUMNS:
                raise ValueError(f"episode: missing field {name!r}")
        episode_id = row["episode_id"]
        if not isinstance(episode_id, str) or not episode_id:
            raise ValueError(
                f"episode: episode_id must be a non-empty string, not {episode_id!r}"
            )
        if trajectory is None:
            trajectory = pd.DataFrame({name: [] for name in TRAJECTORY_COLUMNS})
        trajectory = trajectory.copy()
        if "episode_id" not in trajectory.columns:
            trajectory["episode_id"] = episode_id
        elif len(trajectory) and (trajectory["episode_id"] != episode_id).any():
            raise ValueError(
                f"episode {episode_id!r}: trajectory rows of another episode_id"
            )
        traj, eps = coerce_tables(trajectory, pd.DataFrame([row]))
        record = {"episode": _episode_record(eps.iloc[0]), "n_rows": int(len(traj))}
        stem = _part_stem(episode_id)
        self.parts_dir.mkdir(parents=True, exist_ok=True)
        _write_parquet(self.parts_dir / f"{stem}.parquet", traj)
        _write_json(self.parts_dir / f"{stem}.json", record)

    def finalize(self) -> Dataset:
        """Consolidate the parts into the dataset files; idempotent.

        The tables are sorted (trajectories by ``episode_id, t, vehicle_id``,
        episodes by ``episode_id``), so the result does not depend on the order
        in which episodes finished. A finished dataset is returned as it is
        (after checking that leftover parts agree with it).

        Returns:
            The finished :class:`Dataset`.

        Raises:
            ValueError: the store is not open, holds no episode, leftover parts
                disagree with the finished dataset, or the tables break the
                schema.
        """
        if not self._opened:
            raise ValueError("EpisodeStore.open() must be called before finalize")
        folder = self.out_dir
        finished = self._finished_parts()
        if (folder / MANIFEST_FILE).is_file():
            dataset = read_dataset(folder)
            if finished:
                traj, eps = self._consolidate(finished)
                if not (
                    traj.equals(dataset.trajectories) and eps.equals(dataset.episodes)
                ):
                    raise ValueError(
                        f"{str(folder)!r}: unfinished parts disagree with the finished "
                        "dataset; it is left as it is"
                    )
            shutil.rmtree(self.parts_dir, ignore_errors=True)
            return dataset
        if not finished:
            raise ValueError(f"{str(folder)!r}: no finished episode to write")
        traj, eps = self._consolidate(finished)
        manifest = _write_files(folder, traj, eps, self._manifest())
        shutil.rmtree(self.parts_dir, ignore_errors=True)
        logger.info("finalized %s (%d episodes, %d rows)", folder, len(eps), len(traj))
        return Dataset(path=folder, trajectories=traj, episodes=eps, manifest=manifest)

    def _consolidate(
        self, finished: dict[str, Path]
    ) -> tuple[pd.DataFrame, pd.DataFrame]:
        rows = []
        frames = []
        for episode_id in sorted(finished):
            path = finished[episode_id]
            record = json.loads(path.read_text(encoding="utf-8"))
            rows.append(record["episode"])
            frame = pd.read_parquet(path.with_suffix(".parquet"))
            if len(frame) != int(record["n_rows"]):
                raise ValueError(f"{path.with_suffix('.parquet')}: truncated part file")
            if len(frame):
                frames.append(frame)
        empty = pd.DataFrame(
            {name: pd.Series(dtype=dtype) for name, dtype in TRAJECTORY_COLUMNS.items()}
        )
        trajectories = pd.concat(frames, ignore_index=True) if frames else empty
        return coerce_tables(trajectories, pd.DataFrame(rows))


def _episode_record(row: pd.Series) -> dict:
    """One episode row as a JSON-ready dict (nulls as None)."""
    out = {}
    for name in EPISODE_COLUMNS:
        value = row[name]
        out[name] = None if pd.isna(value) else _json_normal(value)
    return out


def episode_table(rows: Iterable[Mapping[str, Any]]) -> pd.DataFrame:
    """Build an episode table with the canonical columns from dict rows.

    Args:
        rows: one mapping per episode; nullable columns may be left out.

    Returns:
        A DataFrame with the columns of :data:`EPISODE_COLUMNS` (not yet validated).
    """
    rows = list(rows)
    return pd.DataFrame(
        {name: [row.get(name) for row in rows] for name in EPISODE_COLUMNS}
    )
