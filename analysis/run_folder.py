"""The run folder: one fit on disk, written whole or not at all, and read back.

Layout (docs/ARCHITECTURE.md, "Run folder"):

* ``fit.json``: human-readable: method, feature names, episode ids and styles,
  and for the model and the baseline each cluster's prior and reward weights
  by feature name plus the iteration history (clusters, log-likelihood,
  gradient norm, seconds, cluster sizes).
* ``fit.npz``: the arrays (``model_*`` and ``baseline_*``: reward weights
  ``[m, K]``, cluster weights ``[m]``, responsibilities ``[N, m]``, labels
  ``[N]``, per-demonstration log-likelihoods ``[N, m]``, history columns
  ``[I]``) and, for a gridded driving dataset, what the road figure draws
  (``road_*``: the grid's shape, then per panel its title, path ``[T + 1, 2]``
  and traffic ``[T', n_lanes, n_cells]``; :mod:`analysis.road_figure`) and
  what the trajectory figure draws (``tracks_*``: each demonstration's ego,
  subsampled: demonstration index, ``x``, ``y``, speed ``[M]`` and the road's
  lanes and lane width; :mod:`analysis.trajectory_figure`).
* the statistics baseline (:mod:`analysis.baseline`), where the fit has one:
  ``fit.json``'s ``gmm_baseline`` (the chosen number of components, the
  statistic names, the BIC per ``K``, the seed, the cluster sizes) and
  ``fit.npz``'s ``gmm_baseline_labels`` ``[N]``, ``gmm_baseline_bic``
  ``[n_K]`` and ``gmm_baseline_statistics`` ``[N, D]``. A run folder without
  them (a fit without a dataset, or an older run) loads with
  ``gmm_baseline=None``.
* ``config.json``: the resolved configuration
  (:meth:`analysis.pipeline.DatasetFit.run_config` builds the standard one).
  Keys read back: ``dataset`` (the dataset folder's path *relative to the
  run folder*, absolute only where no relative path exists, or ``None``),
  ``gridding`` (keyword arguments of
  :func:`bcirl.driving.gridding.grid_dataset`) and ``gridding_result``
  (exact-step share, counts and the grid geometry ``grid``), so that new data
  can be gridded the same way (:func:`analysis.classify.grid_like_run`);
  ``seed``; ``fit_config`` (the :class:`analysis.config.FitConfig` of the
  fit; runs of ``bcirl fit`` made before it hold its fields at the top
  level), which :func:`fit_record` reads back for ``bcirl rerun``; and
  ``provenance`` (:mod:`bcirl.driving.provenance`: versions, git commit,
  command line, date, the dataset's content hash). Runs without
  ``provenance`` (older ones) still load.

Axis conventions: ``N`` demonstrations, ``m`` clusters, ``K`` features, ``I``
iterations.
"""

from __future__ import annotations

import json
import logging
import math
import os
import re
import zipfile
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from analysis.baseline import BaselineResult
from analysis.config import FitConfig
from analysis.heldout import HeldOutEvidence
from analysis.outcome import EstimatorResult, FitOutcome, History
from analysis.road_figure import RoadFigure, RoadPanel
from analysis.trajectory_figure import EgoTracks
from bcirl.driving.atomic import (
    atomic_folder,
    check_new_output,
    write_atomic,
)
from bcirl.driving.provenance import provenance

log = logging.getLogger(__name__)

#: version of the run-folder layout; :func:`load_run` refuses any other.
RUN_SCHEMA_VERSION = "1"

_FILES = ("fit.json", "fit.npz", "config.json")


@dataclass(frozen=True)
class Run:
    """A run folder read back by :func:`load_run`.

    Attributes:
        path: the run folder.
        outcome: the fit.
        config: the resolved configuration saved with it.
        road: what the road figure draws, ``None`` where the run has none.
        tracks: what the trajectory figure draws, ``None`` where the run has
            none (a fit without a dataset, or an older run).
    """

    path: Path
    outcome: FitOutcome
    config: dict[str, Any]
    road: RoadFigure | None = None
    tracks: EgoTracks | None = None


def dataset_reference(
    dataset: str | os.PathLike | None, run_dir: str | os.PathLike
) -> str | None:
    """How a run folder's ``config.json`` names its dataset folder.

    Args:
        dataset: the dataset folder (``None``: none).
        run_dir: where the run folder is (or will be).

    Returns:
        The path relative to ``run_dir`` (so that a run moved together with
        its dataset still finds it), absolute where no relative path exists
        (another drive); ``None`` for no dataset.
    """
    if dataset is None:
        return None
    target = Path(dataset).resolve()
    try:
        return os.path.relpath(target, Path(run_dir).resolve())
    except ValueError:  # no relative path between them (another drive)
        return str(target)


#: ``bcirl fit DATASET`` without ``--out`` writes ``DATASET-runs/run-NNN``
RUNS_SUFFIX = "-runs"

#: a run folder's name in ``DATASET-runs`` (or its lock or temporary: ``.run-NNN.*``)
_RUN_NAME = re.compile(r"\.?run-(\d+)(?:\..*)?")


def next_run_dir(dataset: str | os.PathLike) -> Path:
    """The default run folder of ``bcirl fit DATASET``: ``DATASET-runs/run-NNN``.

    The folder ``DATASET-runs`` sits beside the dataset folder (as its path
    is given, links not followed), and ``NNN`` is one more than the highest
    number taken there (``001`` for the first run; a run being written
    counts, by its lock or temporary), so a new run never overwrites an
    earlier one nor sorts before it.

    Args:
        dataset: the dataset folder.

    Returns:
        The absolute path of the next run folder (not created).

    Raises:
        ValueError: ``dataset`` names no folder (a root or an empty path).
    """
    folder = Path(os.path.abspath(dataset))
    if not folder.name:
        raise ValueError(
            f"no run folder can be made beside {str(dataset)!r}; give --out"
        )
    return next_free_run(folder.parent / f"{folder.name}{RUNS_SUFFIX}")


def next_free_run(runs: str | os.PathLike) -> Path:
    """The next ``run-NNN`` in the folder ``runs``: one past the highest there.

    A run being written counts (by its lock or temporary, ``.run-NNN.*``);
    ``run-001`` when there is none (or no folder yet).

    Args:
        runs: the folder of the runs (it need not exist).

    Returns:
        ``runs/run-NNN`` (not created).
    """
    runs = Path(runs)
    taken = [0]
    if runs.is_dir():
        for entry in runs.iterdir():
            match = _RUN_NAME.fullmatch(entry.name)
            if match:
                taken.append(int(match.group(1)))
    return runs / f"run-{max(taken) + 1:03d}"


def check_run_dir_free(run_dir: str | os.PathLike) -> Path:
    """Check, before any work, that a new results folder can be made at ``run_dir``.

    The rule of every output folder
    (:func:`bcirl.driving.atomic.check_new_output`): an absent path or an
    empty folder is free; it must not be a symbolic link, and its folder must
    take new files.

    Returns:
        ``run_dir`` as a :class:`~pathlib.Path`.

    Raises:
        ValueError: ``run_dir`` holds something or is a symbolic link.
        OSError: its folder cannot be written (naming that folder).
    """
    return check_new_output(run_dir, folder=True)


def _json_float(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _history_records(hist: History) -> list[dict[str, Any]]:
    """One JSON-ready dict per iteration."""
    return [
        {
            "iteration": int(hist.iteration[i]),
            "n_clusters": int(hist.n_clusters[i]),
            "loglik": _json_float(hist.loglik[i]),
            "grad_norm": _json_float(hist.grad_norm[i]),
            "seconds": float(hist.seconds[i]),
            "feature_error": _json_float(hist.feature_error[i]),
            "cluster_sizes": list(hist.cluster_sizes[i]),
        }
        for i in range(hist.n_iterations)
    ]


def _estimator_json(res: EstimatorResult, feature_names: tuple[str, ...]) -> dict:
    sizes = np.bincount(res.labels, minlength=res.n_clusters)
    return {
        "method": res.method,
        "n_clusters": res.n_clusters,
        "params": res.params,
        "cluster_prior": [float(w) for w in res.cluster_weights],
        "clusters": [
            {
                "cluster": j,
                "prior": float(res.cluster_weights[j]),
                "map_size": int(sizes[j]),
                "reward_weights": dict(
                    zip(feature_names, map(float, res.reward_weights[j]), strict=True)
                ),
            }
            for j in range(res.n_clusters)
        ],
        "sec_per_iter": _json_float(res.sec_per_iter),
        "history": _history_records(res.history),
    }


def _estimator_arrays(prefix: str, res: EstimatorResult) -> dict[str, np.ndarray]:
    hist = res.history
    width = max((len(s) for s in hist.cluster_sizes), default=0)
    sizes = np.full((hist.n_iterations, width), np.nan)
    for i, row in enumerate(hist.cluster_sizes):
        sizes[i, : len(row)] = row
    return {
        f"{prefix}_reward_weights": res.reward_weights,
        f"{prefix}_cluster_weights": res.cluster_weights,
        f"{prefix}_responsibilities": res.responsibilities,
        f"{prefix}_labels": res.labels,
        f"{prefix}_demo_loglik": res.demo_loglik,
        f"{prefix}_history_iteration": hist.iteration,
        f"{prefix}_history_n_clusters": hist.n_clusters,
        f"{prefix}_history_loglik": hist.loglik,
        f"{prefix}_history_grad_norm": hist.grad_norm,
        f"{prefix}_history_seconds": hist.seconds,
        f"{prefix}_history_cluster_sizes": sizes,
        f"{prefix}_history_feature_error": hist.feature_error,
    }


def _gmm_json(res: BaselineResult) -> dict[str, Any]:
    return {
        "n_components": res.n_components,
        "statistic_names": list(res.statistic_names),
        "bic": [_json_float(b) for b in res.bic],
        "seed": res.seed,
        "cluster_sizes": np.bincount(res.labels, minlength=res.n_components).tolist(),
    }


def _gmm_arrays(res: BaselineResult) -> dict[str, np.ndarray]:
    return {
        "gmm_baseline_labels": res.labels,
        "gmm_baseline_bic": res.bic,
        "gmm_baseline_statistics": res.statistics,
    }


def _gmm_from(
    meta: dict | None, arrays: dict[str, np.ndarray]
) -> BaselineResult | None:
    if meta is None:
        return None
    return BaselineResult(
        labels=arrays["gmm_baseline_labels"].astype(np.int64),
        n_components=int(meta["n_components"]),
        bic=arrays["gmm_baseline_bic"].astype(np.float64),
        statistic_names=tuple(str(s) for s in meta["statistic_names"]),
        statistics=arrays["gmm_baseline_statistics"].astype(np.float64),
        seed=int(meta["seed"]),
    )


def _road_arrays(road: RoadFigure) -> dict[str, np.ndarray]:
    arrays = {
        "road_shape": np.array([road.n_lanes, road.n_cells], dtype=np.int64),
        "road_titles": np.array([p.title for p in road.panels], dtype=np.str_),
    }
    for i, panel in enumerate(road.panels):
        arrays[f"road_cells_{i}"] = np.asarray(panel.cells, dtype=np.int64)
        if panel.traffic is not None:
            arrays[f"road_traffic_{i}"] = np.asarray(panel.traffic, dtype=bool)
    return arrays


def _tracks_arrays(tracks: EgoTracks) -> dict[str, np.ndarray]:
    return {
        "tracks_demo": np.asarray(tracks.demo, dtype=np.int64),
        "tracks_x": np.asarray(tracks.x, dtype=np.float32),
        "tracks_y": np.asarray(tracks.y, dtype=np.float32),
        "tracks_speed": np.asarray(tracks.speed, dtype=np.float32),
        "tracks_road": np.array([tracks.n_lanes, tracks.lane_width_m]),
    }


def _tracks_from(arrays: dict[str, np.ndarray]) -> EgoTracks | None:
    if "tracks_demo" not in arrays:
        return None  # a run without a dataset, or an older one
    n_lanes, lane_width_m = arrays["tracks_road"]
    return EgoTracks(
        demo=arrays["tracks_demo"].astype(np.int64),
        x=arrays["tracks_x"],
        y=arrays["tracks_y"],
        speed=arrays["tracks_speed"],
        n_lanes=int(n_lanes),
        lane_width_m=float(lane_width_m),
    )


def _save_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    # a file object: np.savez would append ".npz" to the temporary file's name
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)


def write_run(
    folder: str | os.PathLike,
    outcome: FitOutcome,
    config: dict,
    road: RoadFigure | None = None,
    tracks: EgoTracks | None = None,
) -> Path:
    """Write the run files into an existing folder (none of them may exist).

    For building a run folder inside a larger folder that is itself written
    atomically (an experiment's results); :func:`save_run` makes a new one.

    Args:
        folder: the run folder (it exists).
        outcome: the fit.
        config: the resolved configuration (JSON-serialisable); a
            ``provenance`` block is added where it has none.
        road: what the road figure draws, if the data has a road grid.
        tracks: what the trajectory figure draws, if the fit had a dataset.

    Returns:
        ``folder``.

    Raises:
        ValueError: ``config`` is not JSON-serialisable.
        FileExistsError: a run file exists already.
    """
    path = Path(folder)
    config = {"run_schema_version": RUN_SCHEMA_VERSION, **config}
    if "provenance" not in config:  # a run without a dataset's (run_config's)
        config["provenance"] = provenance()
    try:
        config_text = json.dumps(config, indent=2, sort_keys=True, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"config is not JSON-serialisable: {exc}") from exc
    fit = {
        "schema_version": RUN_SCHEMA_VERSION,
        "method": outcome.method,
        "seed": outcome.seed,
        "n_demos": outcome.n_demos,
        "feature_set": outcome.feature_set,
        "feature_names": list(outcome.feature_names),
        "episode_ids": list(outcome.episode_ids),
        "styles": list(outcome.styles),
        "model": _estimator_json(outcome.model, outcome.feature_names),
        "baseline": _estimator_json(outcome.baseline, outcome.feature_names),
    }
    arrays = _estimator_arrays("model", outcome.model)
    arrays.update(_estimator_arrays("baseline", outcome.baseline))
    if outcome.gmm_baseline is not None:
        fit["gmm_baseline"] = _gmm_json(outcome.gmm_baseline)
        arrays.update(_gmm_arrays(outcome.gmm_baseline))
    if outcome.heldout is not None:
        held = outcome.heldout
        fit["heldout"] = {
            "n_folds": held.n_folds,
            "gain_per_fold": [float(g) for g in held.gain],
        }
        arrays["heldout_fold"] = held.fold
        arrays["heldout_model"] = held.model
        arrays["heldout_maxent"] = held.maxent
    if road is not None:
        arrays.update(_road_arrays(road))
    if tracks is not None:
        arrays.update(_tracks_arrays(tracks))
    fit_text = json.dumps(fit, indent=2, allow_nan=False) + "\n"
    write_atomic(path / "config.json", config_text + "\n", overwrite=False)
    write_atomic(path / "fit.json", fit_text, overwrite=False)
    write_atomic(path / "fit.npz", lambda tmp: _save_npz(tmp, arrays), overwrite=False)
    return path


def save_run(
    run_dir: str | os.PathLike,
    outcome: FitOutcome,
    config: dict,
    road: RoadFigure | None = None,
    tracks: EgoTracks | None = None,
) -> Path:
    """Write a new run folder atomically (:func:`bcirl.driving.atomic.atomic_folder`).

    Args:
        run_dir: the folder to create; it must not exist (or be empty).
        outcome: the fit.
        config: the resolved configuration (JSON-serialisable); should hold
            ``dataset`` and ``gridding`` so that new data can be gridded alike.
        road: what the road figure draws, if the data has a road grid.
        tracks: what the trajectory figure draws, if the fit had a dataset.

    Returns:
        The run folder.

    Raises:
        ValueError: ``run_dir`` already holds something; ``config`` is not
            JSON-serialisable.
    """
    path = check_run_dir_free(run_dir)
    with atomic_folder(path) as tmp:
        write_run(tmp, outcome, config, road, tracks)
    log.info("wrote run %s", path)
    return path


def _estimator_from(prefix: str, meta: dict, arrays: Any) -> EstimatorResult:
    sizes = arrays[f"{prefix}_history_cluster_sizes"]
    hist = History(
        iteration=arrays[f"{prefix}_history_iteration"].astype(np.int64),
        n_clusters=arrays[f"{prefix}_history_n_clusters"].astype(np.int64),
        loglik=arrays[f"{prefix}_history_loglik"].astype(np.float64),
        grad_norm=arrays[f"{prefix}_history_grad_norm"].astype(np.float64),
        seconds=arrays[f"{prefix}_history_seconds"].astype(np.float64),
        cluster_sizes=tuple(
            tuple(float(x) for x in row if not np.isnan(x)) for row in sizes
        ),
        feature_error=arrays.get(f"{prefix}_history_feature_error"),
    )
    return EstimatorResult(
        method=str(meta["method"]),
        reward_weights=arrays[f"{prefix}_reward_weights"],
        cluster_weights=arrays[f"{prefix}_cluster_weights"],
        responsibilities=arrays[f"{prefix}_responsibilities"],
        labels=arrays[f"{prefix}_labels"].astype(np.int64),
        demo_loglik=arrays[f"{prefix}_demo_loglik"],
        history=hist,
        params=dict(meta.get("params", {})),
    )


def _road_from(arrays: dict[str, np.ndarray]) -> RoadFigure | None:
    if "road_shape" not in arrays:
        return None
    n_lanes, n_cells = (int(v) for v in arrays["road_shape"])
    panels = tuple(
        RoadPanel(
            str(title),
            arrays[f"road_cells_{i}"],
            arrays.get(f"road_traffic_{i}"),
        )
        for i, title in enumerate(arrays["road_titles"])
    )
    return RoadFigure(n_lanes, n_cells, panels)


def load_run(run_dir: str | os.PathLike) -> Run:
    """Read a run folder written by :func:`save_run`.

    Raises:
        ValueError: missing folder or file, unreadable or inconsistent
            contents, or another :data:`RUN_SCHEMA_VERSION`.
    """
    path = Path(run_dir)
    if not path.is_dir():
        why = "is not a folder" if path.exists() else "does not exist"
        raise ValueError(f"run folder {path} {why}")
    missing = [name for name in _FILES if not (path / name).is_file()]
    if missing:
        raise ValueError(f"{path} is not a run folder: missing {', '.join(missing)}")
    try:
        fit = json.loads((path / "fit.json").read_text())
        config = json.loads((path / "config.json").read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"run folder {path}: unreadable JSON ({exc})") from exc
    if not isinstance(fit, dict) or not isinstance(config, dict):
        raise ValueError(f"run folder {path}: fit.json/config.json must hold objects")
    version = fit.get("schema_version")
    if version != RUN_SCHEMA_VERSION:
        raise ValueError(
            f"run folder {path} has schema version {version!r}; this toolkit reads "
            f"version {RUN_SCHEMA_VERSION!r} (re-run bcirl fit)"
        )
    try:
        with np.load(path / "fit.npz", allow_pickle=False) as npz:
            arrays = {name: npz[name] for name in npz.files}
    except (EOFError, zipfile.BadZipFile, ValueError) as exc:
        # not a zip (numpy then reads it as a pickle, which it refuses), or
        # one cut off; an operating-system error keeps its own message
        raise ValueError(
            f"run folder {path}: fit.npz is corrupt or truncated ({exc})"
        ) from exc
    try:
        model = _estimator_from("model", fit["model"], arrays)
        baseline = _estimator_from("baseline", fit["baseline"], arrays)
        outcome = FitOutcome(
            method=str(fit["method"]),
            model=model,
            baseline=baseline,
            episode_ids=tuple(str(e) for e in fit["episode_ids"]),
            styles=tuple(None if s is None else str(s) for s in fit["styles"]),
            feature_names=tuple(str(f) for f in fit["feature_names"]),
            feature_set=str(fit["feature_set"]),
            seed=int(fit["seed"]),
            gmm_baseline=_gmm_from(fit.get("gmm_baseline"), arrays),
            heldout=_heldout_from(arrays),
        )
        road = _road_from(arrays)
        tracks = _tracks_from(arrays)
    except (OSError, KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"run folder {path}: corrupt fit files ({exc!r})") from exc
    _check_consistent(path, outcome)
    if (
        tracks is not None
        and tracks.demo.size
        and (tracks.demo.min() < 0 or tracks.demo.max() >= outcome.n_demos)
    ):
        raise ValueError(f"run folder {path}: trajectories disagree with fit.json")
    return Run(path=path, outcome=outcome, config=config, road=road, tracks=tracks)


def _heldout_from(arrays: dict[str, np.ndarray]) -> HeldOutEvidence | None:
    if "heldout_fold" not in arrays:
        return None  # a run without held-out evidence, or an older one
    return HeldOutEvidence(
        fold=arrays["heldout_fold"].astype(np.int64),
        model=arrays["heldout_model"].astype(np.float64),
        maxent=arrays["heldout_maxent"].astype(np.float64),
    )


def _check_consistent(path: Path, outcome: FitOutcome) -> None:
    n, n_feat = outcome.n_demos, len(outcome.feature_names)
    for res in (outcome.model, outcome.baseline):
        m = res.n_clusters
        ok = (
            res.reward_weights.shape == (m, n_feat)
            and res.cluster_weights.shape == (m,)
            and res.responsibilities.shape == (n, m)
            and res.labels.shape == (n,)
            and res.demo_loglik.shape == (n, m)
            and len(outcome.styles) == n
            and (n == 0 or (res.labels.min() >= 0 and res.labels.max() < m))
        )
        if not ok:
            raise ValueError(f"run folder {path}: array shapes disagree with fit.json")
    gmm = outcome.gmm_baseline
    if gmm is not None and not (
        gmm.labels.shape == (n,)
        and gmm.statistics.shape == (n, len(gmm.statistic_names))
        and 1 <= gmm.n_components <= gmm.bic.shape[0]
        and (n == 0 or (gmm.labels.min() >= 0 and gmm.labels.max() < gmm.n_components))
    ):
        raise ValueError(
            f"run folder {path}: statistics baseline disagrees with fit.json"
        )


@dataclass(frozen=True)
class FitRecord:
    """What a run's ``config.json`` says its fit was, to repeat it (``bcirl rerun``).

    Attributes:
        dataset: the dataset folder, absolute (``None``: the run has none).
        fit: the fit's configuration.
        dataset_sha256: the dataset's content hash at fit time
            (:func:`bcirl.driving.dataset.dataset_sha256`); ``None`` for a run
            made before runs recorded it.
    """

    dataset: Path | None
    fit: FitConfig
    dataset_sha256: str | None


#: FitConfig fields added after runs were recorded without them, with the
#: value their absence meant (the kinematic resolution: the MDP's default,
#: which the run's grid records as well)
_ADDED_FIELDS: dict[str, Any] = {"cell_length_m": None, "dt_s": None}


def fit_record(config: dict[str, Any], folder: str | os.PathLike) -> FitRecord:
    """Read back the fit a run's ``config.json`` records.

    The fit is ``config["fit_config"]``; a run of ``bcirl fit`` made before
    that entry existed has the same fields at the top level. Every field of
    :class:`~analysis.config.FitConfig` must be there: a default that was
    not recorded may have changed since. The exceptions are the fields of
    :data:`_ADDED_FIELDS`, added later, whose absence has one meaning.

    Args:
        config: the parsed ``config.json``.
        folder: the folder ``config["dataset"]`` is relative to (the run's).

    Returns:
        The :class:`FitRecord`.

    Raises:
        ValueError: the record lacks a field, has unknown ones or fails
            :meth:`~analysis.config.FitConfig.validate`.
    """
    names = [f.name for f in fields(FitConfig)]
    recorded = config.get("fit_config", config)
    if not isinstance(recorded, dict):
        raise ValueError("config.json: 'fit_config' is not an object")
    recorded = {**_ADDED_FIELDS, **recorded}
    missing = [name for name in names if name not in recorded]
    if missing:
        raise ValueError(
            f"config.json records no {missing[0]!r}: not the record of a fit "
            "(bcirl fit or bcirl reproduce)"
        )
    if "fit_config" in config:
        unknown = sorted(set(recorded) - set(names))
        if unknown:
            raise ValueError(
                f"config.json: unknown fit setting {unknown[0]!r} (a newer toolkit?)"
            )
    fit = FitConfig(**{name: recorded[name] for name in names})
    fit.validate()
    dataset = config.get("dataset")
    if dataset is not None and not isinstance(dataset, str):
        raise ValueError("config.json: 'dataset' is not a path")
    block = config.get("provenance")
    digest = block.get("dataset_sha256") if isinstance(block, dict) else None
    return FitRecord(
        dataset=None if dataset is None else Path(folder, dataset).resolve(),
        fit=fit,
        dataset_sha256=None if digest is None else str(digest),
    )
