"""Demonstrations by SUMO's own drivers: episodes of driver types -> FCD -> dataset.

:func:`generate_drivers` makes the dataset of ``bcirl reproduce sumo-drivers``
(docs/ARCHITECTURE.md): ``episodes`` SUMO runs of the scenario of
:mod:`sumo_scenarios.drivers` (Krauss and LC2013 drivers of the given
:class:`~sumo_scenarios.drivers.DriverType` s among default traffic), each run
headless with the ``sumo`` binary to FCD (:mod:`demo_gen.sumo_runs`, up to
``workers`` at a time), each FCD imported as a user would
(:func:`demo_gen.importers.import_fcd` with ``label_from="vtype"``, the
episode's vTypes and network, and the demonstrators
:func:`~sumo_scenarios.drivers.demonstrator_pattern`: the vehicles of the
driver types). The demonstrations of a type are split over the episodes as
evenly as possible (:meth:`DriversConfig.per_episode`).

A demonstration (one dataset episode, ``episode_id`` = the vehicle id) is
``ok`` when its vehicle drove the whole course without a gap
(:func:`drove_the_course`); otherwise it is kept with status ``failed`` and a
``failure_reason`` (e.g. a vehicle that SUMO removed after a collision, or
one still on the road at the run's time limit). A demonstrator that never
entered the road is recorded as ``failed`` without rows. The ``seed`` column
holds the SUMO seed of the demonstrator's run.

Determinism and resuming: episode ``k`` has the seed
:func:`demo_gen.batch.episode_seed` ``(seed, k)``, which draws its stream and
SUMO's seed, so the same settings give the same FCD (up to SUMO's header
comment) and the same dataset whatever ``workers``. The SUMO files of episode
``k`` are in ``sumo_dir/episode-<k:03d>`` (``sumo -c episode.sumocfg`` there
writes the FCD again); the dataset is written by an
:class:`~bcirl.driving.episode_store.EpisodeStore`, so a killed call keeps
each finished run's FCD and demonstrations, and the same call resumes without
duplicates (another call's settings are refused).
"""

from __future__ import annotations

import dataclasses
import logging
import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import sumolib

from bcirl.driving.atomic import write_atomic
from bcirl.driving.dataset import Dataset
from bcirl.driving.episode_store import EpisodeStore
from bcirl.driving.road import DEFAULT_EDGE_ID
from demo_gen.batch import episode_seed
from demo_gen.importers import frame_from_net, import_fcd
from demo_gen.sumo_runs import SumoRun, check_loads, run_sumo
from sumo_scenarios.drivers import (
    DriversEpisodeFiles,
    DriversScenario,
    DriverType,
    check_type_set,
    demonstrator_pattern,
    vtypes_xml,
    write_drivers_episode,
)
from sumo_scenarios.network import network_file

logger = logging.getLogger(__name__)

#: how the episodes' SUMO folders are named
EPISODE_FOLDER = "episode-{:03d}"
#: a demonstrator's largest time gap between two samples [steps]
MAX_GAP_STEPS = 1.5


@dataclass(frozen=True)
class DriversConfig:
    """What :func:`generate_drivers` makes.

    Attributes:
        types: the driver types (one style each).
        scenario: the road and the traffic of each episode.
        n_per_type: demonstrations per type, over all episodes.
        episodes: SUMO runs.
        seed: the batch seed (>= 0).
        workers: SUMO processes at once (not part of the data).
    """

    types: tuple[DriverType, ...]
    scenario: DriversScenario = DriversScenario()
    n_per_type: int = 24
    episodes: int = 3
    seed: int = 0
    workers: int = 2

    def validate(self) -> None:
        """Raise ``ValueError`` on impossible settings (before any work)."""
        check_type_set(self.types)
        for name in ("n_per_type", "episodes", "workers"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        if (
            isinstance(self.seed, bool)
            or not isinstance(self.seed, int)
            or self.seed < 0
        ):
            raise ValueError(f"seed must be an integer >= 0, got {self.seed!r}")
        per_episode = sum(self.per_episode()[0])
        places = len(self.scenario.demonstrator_places)
        if per_episode > places:
            raise ValueError(
                f"{per_episode} demonstrators per episode do not fit "
                f"{self.scenario.n_vehicles} vehicles (at most {places}); raise "
                "the vehicles per episode or the episodes"
            )

    def per_episode(self) -> list[tuple[int, ...]]:
        """``[episodes]`` demonstrators of each type in each episode."""
        base, extra = divmod(self.n_per_type, self.episodes)
        counts = [base + (k < extra) for k in range(self.episodes)]
        return [tuple(n for _ in self.types) for n in counts]

    @property
    def demonstrators(self) -> str:
        """The importer's ``demonstrators`` expression."""
        return demonstrator_pattern(self.types)

    def manifest(self, frame: dict[str, Any]) -> dict[str, Any]:
        """The dataset manifest's data-defining entries (``workers`` aside)."""
        return {
            "scenario": {
                "source": "sumo-fcd",
                "frame": frame,
                **self.scenario.to_dict(),
            },
            "generator": {
                "generator": "sumo-drivers",
                "sumo_version": sumolib.__version__,
                "types": [dataclasses.asdict(t) for t in self.types],
                "n_per_type": self.n_per_type,
                "episodes": self.episodes,
                "seed": self.seed,
                "importer": "fcd",
                "demonstrators": self.demonstrators,
                "label_from": "vtype",
            },
        }


@dataclass(frozen=True)
class DriversSummary:
    """What :func:`generate_drivers` did.

    Attributes:
        dataset: the finished dataset.
        n_run: SUMO runs made by this call.
        n_resumed: episodes found finished from an earlier call.
        n_failed: demonstrations with status ``failed``.
    """

    dataset: Dataset
    n_run: int
    n_resumed: int
    n_failed: int


def drove_the_course(
    ego: pd.DataFrame, course_length_m: float, step_length_s: float
) -> str | None:
    """Why a demonstrator's rows are not the whole course; ``None`` if they are.

    The rows must start with its rear within one vehicle length of the start,
    end with its front within one vehicle length plus one step's travel of
    the end (SUMO removes a vehicle when its front reaches the end), and
    have no gap longer than :data:`MAX_GAP_STEPS` steps.

    Args:
        ego: the demonstrator's rows (``t``, ``x`` centre, ``speed``,
            ``length``), sorted by time.
        course_length_m: the course [m].
        step_length_s: SUMO's step [s].
    """
    t = ego["t"].to_numpy(dtype=float)
    x = ego["x"].to_numpy(dtype=float)
    length = float(ego["length"].iloc[0])
    if x[0] - length / 2 > length:
        return f"entered at x = {x[0]:.1f} m, not at the start"
    front_m = x[-1] + length / 2 + float(ego["speed"].iloc[-1]) * step_length_s
    if front_m < course_length_m - length:
        return f"left the road at x = {x[-1]:.1f} m, not at its end (t = {t[-1]:g} s)"
    gaps = np.diff(t)
    if gaps.size and gaps.max() > MAX_GAP_STEPS * step_length_s:
        return f"a gap of {gaps.max():g} s in its samples"
    return None


def road_network(
    scenario: DriversScenario, cache_dir: str | os.PathLike | None = None
) -> Path:
    """The scenario's network (built once into ``cache_dir``)."""
    return network_file(
        scenario.course_length_m,
        scenario.lane_width_m,
        cache_dir,
        n_lanes=scenario.n_lanes,
        speed_limit_mps=scenario.speed_limit_mps,
    )


def check_types(config: DriversConfig, net: Path) -> None:
    """Raise ``ValueError`` unless SUMO loads the types (before anything is written).

    The vTypes are written to a temporary folder, removed afterwards
    (:func:`demo_gen.sumo_runs.check_loads`).
    """
    with tempfile.TemporaryDirectory(prefix="bcirl-drivers-check-") as tmp:
        vtypes = write_atomic(
            Path(tmp) / "drivers.vtypes.xml", vtypes_xml(config.scenario, config.types)
        )
        check_loads(net, vtypes)


def episode_files(
    config: DriversConfig, sumo_dir: Path, cache_dir: str | os.PathLike | None
) -> list[DriversEpisodeFiles]:
    """Write (again: the same bytes) the SUMO files of every episode."""
    return [
        write_drivers_episode(
            sumo_dir / EPISODE_FOLDER.format(k),
            config.scenario,
            config.types,
            counts,
            episode=k,
            seed=episode_seed(config.seed, k),
            cache_dir=cache_dir,
        )
        for k, counts in enumerate(config.per_episode())
    ]


def import_episode(
    files: DriversEpisodeFiles, config: DriversConfig
) -> list[tuple[dict[str, Any], pd.DataFrame | None]]:
    """One episode's demonstrations from its FCD: ``[(episode row, rows)]``.

    The FCD is imported as ``bcirl import fcd FCD --demonstrators PATTERN
    --label-from vtype --vtypes drivers.vtypes.xml --net road.net.xml`` does;
    then each demonstration that is not the whole course
    (:func:`drove_the_course`) becomes ``failed``, and a demonstrator absent
    from the FCD a ``failed`` row without trajectory.
    """
    dataset = import_fcd(
        files.fcd,
        config.demonstrators,
        label_from="vtype",
        vtypes=[files.vtypes],
        net=files.net,
    )
    trajectories = dataset.trajectories
    by_episode = dict(tuple(trajectories.groupby("episode_id", sort=False)))
    rows = []
    for row in dataset.episodes.to_dict("records"):
        part = by_episode[row["episode_id"]]
        ego = part[part["is_ego"]].sort_values("t")
        reason = drove_the_course(
            ego, config.scenario.course_length_m, config.scenario.step_length_s
        )
        row["seed"] = files.sumo_seed
        if reason is not None:
            row["status"], row["failure_reason"] = "failed", reason
        rows.append((row, part.drop(columns="episode_id")))
    found = set(dataset.episode_ids)
    for vid, vtype in files.stream.demonstrators.items():
        if vid not in found:
            row = {
                "episode_id": vid,
                "style": vtype,
                "simulator": "sumo",
                "seed": files.sumo_seed,
                "status": "failed",
                "failure_reason": f"not on the road before t = {files.end_s:g} s",
                "n_steps": 0,
                "n_collisions": 0,
            }
            rows.append((row, None))
    return rows


def generate_drivers(
    config: DriversConfig,
    dataset_dir: str | os.PathLike,
    sumo_dir: str | os.PathLike,
    cache_dir: str | os.PathLike | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> DriversSummary:
    """Run the episodes and import them into ``dataset_dir`` (resuming if possible).

    Args:
        config: what to make.
        dataset_dir: the dataset folder to create or resume.
        sumo_dir: the folder of the episodes' SUMO files and FCD.
        cache_dir: where the network is built once.
        progress: called as ``progress(done, total)`` after each episode
            (``done`` counts resumed episodes too).

    Returns:
        A :class:`DriversSummary`.

    Raises:
        ValueError: bad settings, ``dataset_dir`` holds another dataset, or a
            SUMO run failed.
    """
    config.validate()
    net = road_network(config.scenario, cache_dir)
    check_types(config, net)
    frame = frame_from_net(net, DEFAULT_EDGE_ID)
    store = EpisodeStore(Path(dataset_dir), config.manifest(dataclasses.asdict(frame)))
    finished = store.open()  # refuses another call's settings: before any file
    files = episode_files(config, Path(sumo_dir), cache_dir)
    todo = [
        k for k, f in enumerate(files) if not set(f.stream.demonstrators) <= finished
    ]
    n_resumed = len(files) - len(todo)
    if n_resumed:
        logger.info("resuming: %d of %d episodes finished", n_resumed, len(files))
    done = n_resumed
    if progress is not None:
        progress(done, len(files))

    def store_episode(k: int) -> None:
        nonlocal done
        for row, part in import_episode(files[k], config):
            store.write_episode(row, part)
        done += 1
        if progress is not None:
            progress(done, len(files))

    have_fcd = [k for k in todo if files[k].fcd.is_file()]
    for k in have_fcd:
        store_episode(k)
    to_run = [k for k in todo if k not in have_fcd]
    runs = [SumoRun(files[k].sumocfg, files[k].fcd) for k in to_run]
    run_sumo(runs, config.workers, on_done=lambda i: store_episode(to_run[i]))
    dataset = store.finalize()
    n_failed = int((dataset.episodes["status"] == "failed").sum())
    return DriversSummary(dataset, len(to_run), n_resumed, n_failed)
