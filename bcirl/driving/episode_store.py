"""The resumable incremental writer of a dataset folder, one episode at a time.

Batch generation (:mod:`demo_gen.batch`) hands every finished episode to an
:class:`EpisodeStore`, which writes it as one atomic part under
``<dataset>/.parts``; a killed batch resumes from the parts that are there, and
:meth:`EpisodeStore.finalize` consolidates them into the dataset folder of
:mod:`bcirl.driving.dataset` (``docs/ARCHITECTURE.md``). The tables follow
:mod:`bcirl.driving.schema`.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import urllib.parse
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pandas as pd

from bcirl.driving.atomic import (
    check_new_output,
    refuse_symlink,
    remove_stale_temporaries,
)
from bcirl.driving.dataset import (
    EPISODE_FILE,
    MANIFEST_FILE,
    PARTS_DIR,
    Dataset,
    check_manifest,
    holds_dataset,
    json_normal,
    manifests_match,
    read_dataset,
    write_dataset_files,
    write_json,
    write_parquet,
)
from bcirl.driving.schema import (
    EPISODE_COLUMNS,
    NULLABLE_EPISODE_COLUMNS,
    TRAJECTORY_COLUMNS,
    coerce_tables,
)

logger = logging.getLogger(__name__)

__all__ = ["EpisodeStore"]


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
    ``.parts``. On opening, each part is read back: one that is truncated or
    corrupt is removed with a warning, so that its episode runs again; the
    temporaries a killed run left are removed. The store does not lock the
    folder: its one writer holds :func:`bcirl.driving.atomic.output_lock`.

    Args:
        out_dir: the dataset folder.
        manifest: at least ``scenario`` and ``generator`` dicts; the schema and
            toolkit versions and the provenance block (of the process that
            opens the store, the one that finishes the dataset) are filled in
            when absent.
    """

    def __init__(self, out_dir: str | os.PathLike, manifest: Mapping[str, Any]) -> None:
        self.out_dir = Path(out_dir)
        self.manifest = manifest
        self._opened = False
        self._checked: dict | None = None

    @property
    def parts_dir(self) -> Path:
        """The folder of the finished episodes' parts."""
        return self.out_dir / PARTS_DIR

    def _manifest(self) -> dict:
        # checked once: the parts and the dataset get the same provenance block
        if self._checked is None:
            self._checked = check_manifest(self.manifest)
        return self._checked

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
        refuse_symlink(folder)
        if folder.exists() and not folder.is_dir():  # refused as by every command
            check_new_output(folder, folder=True)
        refuse_symlink(self.parts_dir)
        remove_stale_temporaries(folder)
        remove_stale_temporaries(self.parts_dir)
        parts_manifest = self.parts_dir / MANIFEST_FILE
        finished_dataset = (folder / MANIFEST_FILE).is_file()
        if finished_dataset or (
            folder.is_dir() and holds_dataset(folder) and not parts_manifest.is_file()
        ):
            # a finished dataset; dataset files without manifest.json next to a
            # parts folder are the leftovers of an interrupted finalize()
            if not _describes(folder / MANIFEST_FILE, manifest):
                raise ValueError(f"output folder {str(folder)!r} holds another dataset")
            self._opened = True
            finished = set(self._finished_parts(check=True))
            eps = pd.read_parquet(folder / EPISODE_FILE, columns=["episode_id"])
            return finished | set(eps["episode_id"].astype(str))
        if parts_manifest.is_file():
            if not _describes(parts_manifest, manifest):
                raise ValueError(
                    f"output folder {str(folder)!r} holds another dataset "
                    "(unfinished, made with other settings)"
                )
            self._opened = True
            finished = self._finished_parts(check=True)
            logger.info("resuming %s: %d episodes finished", folder, len(finished))
            return set(finished)
        check_new_output(folder, folder=True)  # a new dataset: absent or empty
        self.parts_dir.mkdir(parents=True, exist_ok=True)
        write_json(parts_manifest, manifest)
        self._opened = True
        return set()

    def _finished_parts(self, check: bool = False) -> dict[str, Path]:
        """Episode id -> JSON path of each finished part.

        Args:
            check: read each part back; remove (with a warning) one that is
                truncated or corrupt, so that its episode is run again.
        """
        finished: dict[str, Path] = {}
        if not self.parts_dir.is_dir():
            return finished
        for path in sorted(self.parts_dir.glob("ep-*.json")):
            try:
                record = json.loads(path.read_text(encoding="utf-8"))
                episode_id = str(record["episode"]["episode_id"])
                n_rows = int(record["n_rows"])
            except (OSError, ValueError, KeyError, TypeError) as exc:
                problem = f"unreadable record ({type(exc).__name__})"
                self._drop_broken(path, None, problem)
                continue
            if check:
                _, problem = _read_part(path.with_suffix(".parquet"), n_rows)
                if problem is not None:
                    self._drop_broken(path, episode_id, problem)
                    continue
            finished[episode_id] = path
        return finished

    def _drop_broken(self, path: Path, episode_id: str | None, problem: str) -> None:
        """Remove a broken part (record first: its episode becomes unfinished)."""
        what = "its episode" if episode_id is None else f"episode {episode_id!r}"
        logger.warning("%s: %s; %s is run again", path.with_suffix(""), problem, what)
        path.unlink(missing_ok=True)
        path.with_suffix(".parquet").unlink(missing_ok=True)

    def write_episode(
        self, episode: Mapping[str, Any], trajectory: pd.DataFrame | None
    ) -> None:
        """Write one finished episode atomically (replacing an earlier copy).

        Args:
            episode: one row of :data:`~bcirl.driving.schema.EPISODE_COLUMNS`
                (nullable columns may be left out).
            trajectory: its rows of
                :data:`~bcirl.driving.schema.TRAJECTORY_COLUMNS`; ``episode_id``
                may be left out; ``None`` or empty for a failed episode.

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
        write_parquet(self.parts_dir / f"{stem}.parquet", traj)
        write_json(self.parts_dir / f"{stem}.json", record)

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
                # leftover parts (of an interrupted finalize) must be rows of it
                traj, eps = self._consolidate(finished)
                ids = set(eps["episode_id"])
                own_traj = dataset.trajectories[
                    dataset.trajectories["episode_id"].isin(ids)
                ].reset_index(drop=True)
                own_eps = dataset.episodes[
                    dataset.episodes["episode_id"].isin(ids)
                ].reset_index(drop=True)
                if not (traj.equals(own_traj) and eps.equals(own_eps)):
                    raise ValueError(
                        f"{str(folder)!r}: unfinished parts disagree with the finished "
                        "dataset; it is left as it is"
                    )
            shutil.rmtree(self.parts_dir, ignore_errors=True)
            return dataset
        if not finished:
            raise ValueError(f"{str(folder)!r}: no finished episode to write")
        traj, eps = self._consolidate(finished)
        manifest = write_dataset_files(folder, traj, eps, self._manifest())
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
            frame, problem = _read_part(
                path.with_suffix(".parquet"), int(record["n_rows"])
            )
            if frame is None:  # broken since open(): the next run redoes it
                self._drop_broken(path, str(episode_id), str(problem))
                raise ValueError(
                    f"{path.with_suffix('.parquet')}: {problem}; removed, run the "
                    "same command again to redo its episode"
                )
            if len(frame):
                frames.append(frame)
        empty = pd.DataFrame(
            {name: pd.Series(dtype=dtype) for name, dtype in TRAJECTORY_COLUMNS.items()}
        )
        trajectories = pd.concat(frames, ignore_index=True) if frames else empty
        return coerce_tables(trajectories, pd.DataFrame(rows))


def _read_part(path: Path, n_rows: int) -> tuple[pd.DataFrame | None, str | None]:
    """A part's trajectory rows, or ``None`` and what is wrong with the file."""
    try:
        frame = pd.read_parquet(path)
    except FileNotFoundError:
        return None, "missing trajectory file"
    except Exception as exc:  # pyarrow raises several types for a broken file
        text = str(exc).strip().splitlines()
        return None, f"truncated or corrupt ({text[0] if text else type(exc).__name__})"
    if len(frame) != n_rows:
        return None, f"truncated ({len(frame)} of {n_rows} rows)"
    missing = [name for name in TRAJECTORY_COLUMNS if name not in frame.columns]
    if missing:
        return None, f"corrupt (no column {missing[0]!r})"
    return frame, None


def _describes(path: Path, manifest: Mapping[str, Any]) -> bool:
    """Whether the manifest file ``path`` is readable and describes the same data."""
    try:
        existing = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return False
    return isinstance(existing, dict) and manifests_match(existing, manifest)


def _episode_record(row: pd.Series) -> dict:
    """One episode row as a JSON-ready dict (nulls as None)."""
    out = {}
    for name in EPISODE_COLUMNS:
        value = row[name]
        out[name] = None if pd.isna(value) else json_normal(value)
    return out
