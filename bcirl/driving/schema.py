"""The dataset schema: the columns of the two tables, their coercion and invariants.

A dataset (:mod:`bcirl.driving.dataset`) holds two tables in the road frame of
:mod:`bcirl.driving.road` (``docs/ARCHITECTURE.md``):

* trajectories, long format: one row per vehicle per sampled time, sorted by
  ``(episode_id, t, vehicle_id)``; columns :data:`TRAJECTORY_COLUMNS` (units:
  ``t`` [s]; ``x`` [m] along the road, increasing in the driving direction;
  ``y`` [m] lateral, increasing to the left; ``lane`` 0 = rightmost (SUMO's
  convention); ``speed`` [m/s]; ``heading`` [rad], counter-clockwise from the
  +x axis, so 0 = driving straight along the road; ``length`` and ``width``
  [m]);
* episodes: one row per episode, sorted by ``episode_id``; columns
  :data:`EPISODE_COLUMNS`. ``status`` is ``"ok"`` or ``"failed"``; a failed
  episode carries a ``failure_reason`` and needs no trajectory rows. ``style``
  (the ground truth), ``controller``, ``seed`` and ``failure_reason`` may be
  null (e.g. for imported data).

Invariants checked by :func:`coerce_tables` / :func:`validate_tables` (each
violation raises a one-line ``ValueError`` naming the table, column and
problem): every column present and castable to its dtype; no null or
non-finite trajectory values; no duplicate ``(episode_id, t, vehicle_id)``
rows; unique episode ids; ids and labels (:data:`TEXT_COLUMNS`) free of
control characters (XML, which :mod:`demo_gen.fcd` writes, cannot hold most
of them, and no id needs one); known status values; every ``ok`` episode has
trajectory rows and every trajectory row belongs to a listed episode; exactly
one ego vehicle row per episode and sampled time, and one ego vehicle id per
episode.

Simulator-independent (pandas only).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

import numpy as np
import pandas as pd

#: version of the dataset schema, written to and checked in every manifest
SCHEMA_VERSION = "1"

#: Column name -> pandas dtype of the trajectories table (all non-null).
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

#: Column name -> pandas dtype of the episodes table.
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

#: values of the episodes' ``status`` column
STATUS_VALUES = ("ok", "failed")

_TRAJECTORY_KEY = ["episode_id", "t", "vehicle_id"]

#: Table -> its id and label columns, which must hold no control character.
TEXT_COLUMNS: dict[str, tuple[str, ...]] = {
    "trajectories": ("episode_id", "vehicle_id"),
    "episodes": ("episode_id", "style", "controller", "simulator"),
}
#: C0 and C1 control characters, lone surrogates and the two non-characters
#: that XML 1.0 excludes.
_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f\ud800-\udfff\ufffe\uffff]")


def _check_text(table: str, frame: pd.DataFrame) -> None:
    for name in TEXT_COLUMNS[table]:
        values = frame[name].dropna().unique()
        bad = [v for v in values if _CONTROL.search(str(v))]
        if bad:
            raise ValueError(
                f"{table}: column '{name}' holds a control character ({bad[0]!r}); "
                "ids and labels must be printable"
            )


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
        # from the values themselves where they are integers: through float64
        # an integer above 2**53 would lose its last digits
        exact = [None if n else v for v, n in zip(values.tolist(), null, strict=True)]
        try:
            column = pd.array(exact, dtype="Int64")
        except (TypeError, ValueError):
            column = numeric.astype("float64").astype("Int64")
        return pd.Series(column, index=values.index, name=values.name)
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
    _check_text("trajectories", traj)
    _check_text("episodes", eps)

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
