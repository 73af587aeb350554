"""The statistics baseline: a Gaussian mixture on per-demonstration driving statistics.

Every run report sets a plain clustering beside BCIRL's (docs/ARCHITECTURE.md,
"Report"), so that a user sees at once whether inverse RL adds anything for
their data. The baseline is fixed here, once, for every dataset:

1. :func:`demo_statistics`: per demonstration (the ego vehicle of one
   episode) the statistics :data:`STATISTIC_NAMES`, from the dataset's
   long-format trajectories (docs/ARCHITECTURE.md, "File formats"):

   * ``speed_p10``, ``speed_p50``, ``speed_p90`` [m/s]: percentiles
     :data:`SPEED_PERCENTILES` of the ego's speed samples;
   * ``thw_p10``, ``thw_p50`` [s]: percentiles :data:`THW_PERCENTILES` of the
     time headway, the bumper-to-bumper gap to the leader divided by the
     ego's speed. The leader at a sample is the nearest other vehicle whose
     centre is ahead of the ego's centre in the ego's lane; the gap is
     ``x_leader - length_leader / 2 - (x_ego + length_ego / 2)``, clipped at
     0 (overlap). Samples without a leader, or with the ego slower than
     :data:`MIN_SPEED_MPS`, are left out. Headways are capped at
     :data:`THW_CAP_S` (a far leader counts as no closer than none), and a
     demonstration that never has a leader gets the cap;
   * ``lane_changes_per_km`` [1/km]: the number of samples at which the
     ego's lane index differs from the previous sample's, per km travelled
     (the sum of ``|dx|``); 0 for an ego that travels less than
     :data:`MIN_DISTANCE_M`;
   * ``accel_rms`` [m/s^2]: the root mean square of the finite differences
     ``d speed / dt`` between consecutive ego samples.

   **Time alignment.** Generated data samples every vehicle at the ego's
   times; imported data need not. Each other vehicle is placed at each ego
   sample time inside its own recorded time span: its ``x`` linearly
   interpolated between its two samples around that time, its ``lane`` and
   ``length`` those of the nearer of the two. Outside its span it is absent
   (no extrapolation). Aligned data are thus used exactly as recorded.

2. :func:`fit_baseline`: the statistics standardised (zero mean, unit
   variance; a constant column carries no information and is dropped), then a
   scikit-learn ``GaussianMixture`` (full covariance, :data:`N_INIT` starts,
   ``random_state=seed``, ``reg_covar`` :data:`REG_COVAR`) for each
   ``K = 1 .. K_max``, and the ``K`` of least BIC. ``K_max`` is
   :data:`MAX_COMPONENTS`, lowered for small data to
   ``n_demos // (n_statistics + 1)`` (at least 1): a component needs
   ``n_statistics + 1`` demonstrations for a full covariance that is not
   singular, and a singular one wins BIC spuriously. Clusters are numbered by
   decreasing size.

The baseline is not tuned per dataset: every constant is module-level.

Axis conventions: ``N`` demonstrations, ``D`` statistics, ``n_K`` candidate
numbers of components (``K = 1 .. n_K``).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from sklearn.mixture import GaussianMixture
from threadpoolctl import threadpool_limits

log = logging.getLogger(__name__)

#: percentiles of the ego's speed [%] -> ``speed_p10``, ``speed_p50``, ``speed_p90``
SPEED_PERCENTILES = (10, 50, 90)
#: percentiles of the time headway [%] -> ``thw_p10``, ``thw_p50``
THW_PERCENTILES = (10, 50)
#: time headway [s] of a demonstration without a leader; the cap of every headway
THW_CAP_S = 10.0
#: ego speed [m/s] below which a sample has no time headway
MIN_SPEED_MPS = 0.1
#: distance [m] below which a demonstration's lane-change rate is 0
MIN_DISTANCE_M = 1.0
#: largest number of mixture components tried
MAX_COMPONENTS = 8
#: EM starts per number of components (the best is kept)
N_INIT = 5
#: covariance regularisation, in standardised units (a share of each variance)
REG_COVAR = 1e-3
#: standard deviation below which a standardised column counts as constant
CONSTANT_STD = 1e-12

#: the statistics, in column order
STATISTIC_NAMES: tuple[str, ...] = (
    *(f"speed_p{p}" for p in SPEED_PERCENTILES),
    *(f"thw_p{p}" for p in THW_PERCENTILES),
    "lane_changes_per_km",
    "accel_rms",
)

_COLUMNS = ("episode_id", "t", "vehicle_id", "is_ego", "x", "lane", "speed", "length")


@dataclass(frozen=True)
class BaselineResult:
    """The statistics baseline's clustering of ``N`` demonstrations.

    Attributes:
        labels: int ``[N]`` cluster of each demonstration, ``0 .. n_components
            - 1``, numbered by decreasing size.
        n_components: the number of components chosen (least BIC).
        bic: float ``[n_K]`` BIC of ``K = 1 .. n_K`` components (lower is
            better).
        statistic_names: ``D`` names of the statistics.
        statistics: float ``[N, D]`` the statistics, unstandardised (units in
            the module docstring).
        seed: ``random_state`` of the mixtures.
    """

    labels: np.ndarray
    n_components: int
    bic: np.ndarray
    statistic_names: tuple[str, ...]
    statistics: np.ndarray
    seed: int

    @property
    def n_demos(self) -> int:
        return int(self.labels.shape[0])

    @property
    def candidate_k(self) -> np.ndarray:
        """int ``[n_K]``: the numbers of components tried, ``1 .. n_K``."""
        return np.arange(1, self.bic.shape[0] + 1)


def _check_trajectories(trajectories: pd.DataFrame) -> None:
    if not isinstance(trajectories, pd.DataFrame):
        raise ValueError("trajectories must be a pandas DataFrame")
    missing = [c for c in _COLUMNS if c not in trajectories.columns]
    if missing:
        raise ValueError(f"trajectories lack the column(s) {', '.join(missing)}")


def _ego_table(rows: pd.DataFrame, ids: list[str]) -> pd.DataFrame:
    """The ego rows sorted by (demonstration, t), checked."""
    ego = rows[rows["is_ego"]].sort_values(["code", "t"], kind="stable")
    counts = np.bincount(ego["code"].to_numpy(), minlength=len(ids))
    if (counts < 2).any():
        eid = ids[int(np.flatnonzero(counts < 2)[0])]
        raise ValueError(f"episode {eid}: the ego needs at least 2 samples")
    if (ego.groupby("code")["vehicle_id"].nunique() != 1).any():
        raise ValueError("an episode has more than one ego vehicle")
    code = ego["code"].to_numpy()
    same = code[1:] == code[:-1]
    if (np.diff(ego["t"].to_numpy())[same] <= 0).any():
        eid = ids[int(code[1:][same & (np.diff(ego["t"].to_numpy()) <= 0)][0])]
        raise ValueError(f"episode {eid}: ego times are not increasing")
    return ego


def _leader_gaps(ego: pd.DataFrame, others: pd.DataFrame) -> np.ndarray:
    """``[n_ego_samples]`` bumper-to-bumper gap [m] to the leader, NaN for none.

    Each other vehicle is placed at the ego's sample times inside its own span
    (module docstring, "Time alignment"). Searches run over sorted keys
    ``group * width + t`` so that one ``searchsorted`` serves every group.
    """
    n_ego = len(ego)
    gaps = np.full(n_ego, np.nan)
    if others.empty:
        return gaps
    others = others.drop_duplicates(["code", "vehicle_id", "t"])
    others = others.sort_values(["code", "vehicle_id", "t"], kind="stable")
    o_t = others["t"].to_numpy(dtype=np.float64)
    e_t = ego["t"].to_numpy(dtype=np.float64)
    t0 = min(o_t.min(), e_t.min())
    width = float(np.ceil(max(o_t.max(), e_t.max()) - t0)) + 1.0
    group = others.groupby(["code", "vehicle_id"], sort=False).ngroup().to_numpy()
    starts = np.flatnonzero(np.r_[True, group[1:] != group[:-1]])
    ends = np.r_[starts[1:], group.shape[0]]  # rows of group g: starts[g]:ends[g]
    g_code = others["code"].to_numpy()[starts]
    # ego samples inside each vehicle's span: ego rows lo[g]:hi[g]
    e_key = ego["code"].to_numpy() * width + (e_t - t0)
    lo = np.searchsorted(e_key, g_code * width + (o_t[starts] - t0), side="left")
    hi = np.searchsorted(e_key, g_code * width + (o_t[ends - 1] - t0), side="right")
    n_pairs = np.maximum(hi - lo, 0)
    pair_g = np.repeat(np.arange(starts.shape[0]), n_pairs)
    offset = np.arange(pair_g.shape[0]) - np.repeat(
        np.cumsum(n_pairs) - n_pairs, n_pairs
    )
    pair_e = lo[pair_g] + offset
    # the vehicle's samples k0 <= t < k1 around each ego time
    o_key = group * width + (o_t - t0)
    t_q = e_t[pair_e]
    k0 = np.searchsorted(o_key, pair_g * width + (t_q - t0), side="right") - 1
    k0 = np.clip(k0, starts[pair_g], ends[pair_g] - 1)
    k1 = np.minimum(k0 + 1, ends[pair_g] - 1)
    span = o_t[k1] - o_t[k0]
    w = np.clip(
        np.divide(t_q - o_t[k0], span, out=np.zeros_like(t_q), where=span > 0), 0, 1
    )
    o_x = others["x"].to_numpy(dtype=np.float64)
    x_q = o_x[k0] + w * (o_x[k1] - o_x[k0])
    near = np.where(w <= 0.5, k0, k1)
    lane_q = others["lane"].to_numpy()[near]
    length_q = others["length"].to_numpy(dtype=np.float64)[near]
    e_x = ego["x"].to_numpy(dtype=np.float64)[pair_e]
    ahead = (lane_q == ego["lane"].to_numpy()[pair_e]) & (x_q > e_x)
    e_front = e_x + 0.5 * ego["length"].to_numpy(dtype=np.float64)[pair_e]
    gap = np.maximum(x_q - 0.5 * length_q - e_front, 0.0)[ahead]
    nearest = pd.Series(gap).groupby(pair_e[ahead]).min()
    gaps[nearest.index.to_numpy()] = nearest.to_numpy()
    return gaps


def demo_statistics(
    trajectories: pd.DataFrame, episode_ids: Sequence[str]
) -> pd.DataFrame:
    """The statistics :data:`STATISTIC_NAMES` of each demonstration (module docstring).

    Args:
        trajectories: the dataset's long-format trajectories (columns of
            docs/ARCHITECTURE.md, "File formats"; at least ``episode_id, t,
            vehicle_id, is_ego, x, lane, speed, length``).
        episode_ids: ``N`` episodes, one demonstration each (its ego vehicle).

    Returns:
        ``[N, D]`` float table indexed by ``episode_id`` in the order given,
        columns :data:`STATISTIC_NAMES`.

    Raises:
        ValueError: missing columns, no or duplicate episode ids, an episode
            without an ego with at least 2 samples at increasing times, more
            than one ego vehicle in an episode.
    """
    _check_trajectories(trajectories)
    ids = [str(e) for e in episode_ids]
    if not ids:
        raise ValueError("no demonstrations: episode_ids is empty")
    if len(set(ids)) != len(ids):
        raise ValueError("episode ids must be unique")
    codes = pd.Categorical(trajectories["episode_id"].astype(str), categories=ids).codes
    keep = codes >= 0
    rows = trajectories.loc[keep, list(_COLUMNS[1:])].copy()
    rows["code"] = codes[keep].astype(np.int64)
    rows["is_ego"] = rows["is_ego"].astype(bool)
    ego = _ego_table(rows, ids)
    n = len(ids)
    code = ego["code"].to_numpy()
    t = ego["t"].to_numpy(dtype=np.float64)
    speed = ego["speed"].to_numpy(dtype=np.float64)
    x = ego["x"].to_numpy(dtype=np.float64)
    lane = ego["lane"].to_numpy()
    same = code[1:] == code[:-1]  # consecutive samples of one demonstration
    step_code = code[1:][same]

    out = pd.DataFrame(index=pd.Index(ids, name="episode_id"))
    by_demo = pd.Series(speed).groupby(code)
    for p in SPEED_PERCENTILES:
        out[f"speed_p{p}"] = by_demo.quantile(p / 100).to_numpy()

    gaps = _leader_gaps(ego, rows[~rows["is_ego"]])
    has_thw = np.isfinite(gaps) & (speed >= MIN_SPEED_MPS)
    thw = np.minimum(gaps[has_thw] / speed[has_thw], THW_CAP_S)
    by_demo = pd.Series(thw).groupby(code[has_thw])
    for p in THW_PERCENTILES:
        value = by_demo.quantile(p / 100).reindex(range(n), fill_value=THW_CAP_S)
        out[f"thw_p{p}"] = value.to_numpy()

    changes = np.bincount(step_code, weights=np.diff(lane)[same] != 0, minlength=n)
    distance_m = np.bincount(step_code, weights=np.abs(np.diff(x))[same], minlength=n)
    moved = distance_m >= MIN_DISTANCE_M
    per_km = np.zeros(n)
    per_km[moved] = changes[moved] / (distance_m[moved] / 1000.0)
    out["lane_changes_per_km"] = per_km

    accel = (np.diff(speed) / np.diff(t))[same]
    n_steps = np.bincount(step_code, minlength=n)
    out["accel_rms"] = np.sqrt(np.bincount(step_code, accel**2, minlength=n) / n_steps)
    return out.astype(np.float64)


def _standardised(stats: np.ndarray) -> np.ndarray:
    """``[N, D']`` zero-mean unit-variance columns; constant columns dropped."""
    std = stats.std(axis=0)
    varying = std > CONSTANT_STD * np.maximum(1.0, np.abs(stats).max(axis=0))
    return (stats[:, varying] - stats[:, varying].mean(axis=0)) / std[varying]


def _by_size(labels: np.ndarray) -> np.ndarray:
    """Labels renumbered ``0, 1, ...`` by decreasing cluster size (ties: first seen)."""
    values, first, counts = np.unique(labels, return_index=True, return_counts=True)
    order = np.lexsort((first, -counts))
    rank = np.empty(values.shape[0], dtype=np.int64)
    rank[order] = np.arange(values.shape[0])
    return rank[np.searchsorted(values, labels)]


def fit_baseline(
    stats: np.ndarray,
    seed: int = 0,
    *,
    names: Sequence[str] = STATISTIC_NAMES,
) -> BaselineResult:
    """Cluster demonstrations by their statistics: the BIC-chosen Gaussian mixture.

    Args:
        stats: ``[N, D]`` statistics (e.g. :func:`demo_statistics`).
        seed: ``random_state`` of every mixture.
        names: ``D`` names of the statistics.

    Returns:
        The :class:`BaselineResult` (module docstring: standardisation,
        candidate ``K``, numbering).

    Raises:
        ValueError: ``stats`` not ``[N, D]`` with ``N >= 1``, non-finite
            values, or ``len(names) != D``.
    """
    stats = np.asarray(stats, dtype=np.float64)
    if stats.ndim != 2 or stats.shape[0] < 1 or stats.shape[1] < 1:
        raise ValueError(f"stats must be [n_demos, n_statistics], got {stats.shape}")
    if not np.all(np.isfinite(stats)):
        raise ValueError("stats hold non-finite values")
    names = tuple(str(s) for s in names)
    if len(names) != stats.shape[1]:
        raise ValueError(f"{len(names)} names for {stats.shape[1]} statistics")
    z = _standardised(stats)
    n_demos, n_dims = z.shape
    k_max = 1 if n_dims == 0 else max(1, min(MAX_COMPONENTS, n_demos // (n_dims + 1)))
    if n_dims == 0:  # every statistic constant: one cluster, nothing to fit
        bic = np.zeros(1)
        labels = np.zeros(n_demos, dtype=np.int64)
    else:
        # the mixtures are tiny: BLAS/OpenMP threads only contend with each other
        with threadpool_limits(limits=1):
            fits = [
                GaussianMixture(
                    n_components=k,
                    covariance_type="full",
                    n_init=N_INIT,
                    reg_covar=REG_COVAR,
                    random_state=int(seed),
                ).fit(z)
                for k in range(1, k_max + 1)
            ]
            bic = np.array([gmm.bic(z) for gmm in fits])
            labels = _by_size(fits[int(np.argmin(bic))].predict(z))
    n_components = int(np.argmin(bic)) + 1
    log.info("statistics baseline: %d component(s) of %d tried", n_components, bic.size)
    return BaselineResult(
        labels=labels.astype(np.int64),
        n_components=n_components,
        bic=bic,
        statistic_names=names,
        statistics=stats,
        seed=int(seed),
    )


def statistics_baseline(
    trajectories: pd.DataFrame, episode_ids: Sequence[str], seed: int = 0
) -> BaselineResult:
    """:func:`fit_baseline` on :func:`demo_statistics`: the report's baseline.

    Args:
        trajectories: the dataset's long-format trajectories.
        episode_ids: ``N`` episodes, in demonstration order.
        seed: ``random_state`` of the mixtures.

    Raises:
        ValueError: as :func:`demo_statistics`.
    """
    stats = demo_statistics(trajectories, episode_ids)
    return fit_baseline(stats.to_numpy(), seed, names=tuple(stats.columns))
