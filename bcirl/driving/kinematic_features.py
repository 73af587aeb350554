"""Features of the kinematic driving MDP, from the traffic of each window.

Every feature of action ``a`` in state ``s = (lane, x, v)`` at decision ``t``
of a window describes what the action does (:mod:`bcirl.driving.kinematic`):
the next state ``s' = (lane', x', v')`` at time ``t + 1`` and the traffic at
that time, except the paper's context, which is that of the current cell at
time ``t``. The ego stands at the centre of its cell; gaps are bumper to
bumper, from the other vehicles' recorded centres and lengths.

Feature set ``kinematic`` (indicators, one per group at most, then one dense):

* ``speed:<v>m/s`` [m/s]: the speed level ``v' >= 1`` reached (level 0, a
  standstill, is the reference);
* ``accel:hard_brake`` / ``accel:brake`` / ``accel:accelerate``: the speed
  change ``v' - v`` of -2, -1, +1 levels (``speed_step_mps`` per decision);
* ``<context>:left`` / ``<context>:right``: a lane change, by the paper's
  context of the current cell (``far``, ``vicinity``, ``overtaking``, as in
  :mod:`bcirl.driving.features`, in cells of ``cell_length_m``); together
  they are the lane-change indicators;
* ``collision``: the ego overlaps another vehicle at ``t + 1``; otherwise
  ``thw:<lo>-<hi>s``, the time headway [s] to the leader in ``lane'`` (gap /
  the ego's speed), in the bins of :data:`THW_BINS_S` (none beyond 3 s,
  without a leader, or at a standstill);
* ``ttc:<lo>-<hi>s``, the time to collision [s] with that leader (gap /
  closing speed, when closing), in the bins of :data:`TTC_BINS_S`;
* ``lc_front:<lo>-<hi>s`` and ``lc_rear:<lo>-<hi>s``, on a lane change only:
  the front gap [s] accepted in the new lane (gap to its leader / the ego's
  speed) and the rear gap [s] (gap to its follower / the follower's speed),
  in the bins of :data:`LANE_CHANGE_GAP_BINS_S`;
* ``dist_to_goal`` (dense): the distance still to drive, as a fraction of
  the course, stored as ``-x' / (course_columns - 1)``. It differs from the
  true distance by a constant per window; every trajectory of a window has
  the same number of decisions, so that constant changes no policy, no
  likelihood and no gradient.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bcirl._kernels import reachable_levels
from bcirl.driving.features import CONTEXTS, cell_contexts
from bcirl.driving.kinematic import (
    KinematicGrid,
    kinematic_transitions,
    successors,
)
from bcirl.mdp import Features, MDPBatch, consecutive_slots

#: the feature sets of the kinematic MDP
KINEMATIC_FEATURE_SETS: tuple[str, ...] = ("kinematic",)
#: time-headway bin edges [s]
THW_BINS_S: tuple[float, ...] = (0.0, 0.8, 1.2, 2.0, 3.0)
#: time-to-collision bin edges [s]
TTC_BINS_S: tuple[float, ...] = (0.0, 1.5, 3.0, 6.0)
#: bin edges of the gaps accepted at a lane change [s]
LANE_CHANGE_GAP_BINS_S: tuple[float, ...] = (0.0, 1.0, 2.0)
#: context window of the paper's features: columns behind and ahead [cells]
_CONTEXT_BEHIND, _CONTEXT_AHEAD = 2, 4
#: indicator groups: speed, accel, lane change, headway, ttc, lc front, lc rear
N_GROUPS = 7
_ACCEL_CHANGES = (-2, -1, 1)
#: memory of the traffic's gaps that the gridding holds at once [bytes]
_TRAFFIC_BYTES = 64 << 20


def _bin_names(prefix: str, edges: tuple[float, ...]) -> list[str]:
    names = [f"{prefix}:<{edges[1]:g}s"]
    names += [
        f"{prefix}:{lo:g}-{hi:g}s"
        for lo, hi in zip(edges[1:-1], edges[2:], strict=True)
    ]
    return names


def kinematic_feature_names(grid: KinematicGrid) -> tuple[str, ...]:
    """Names of the ``kinematic`` features (indicators first, then the dense one)."""
    names = [f"speed:{grid.speed_mps(v):g}m/s" for v in range(1, grid.n_speeds)]
    names += ["accel:hard_brake", "accel:brake", "accel:accelerate"]
    names += [f"{c}:{side}" for c in CONTEXTS for side in ("left", "right")]
    names += ["collision"] + _bin_names("thw", THW_BINS_S)
    names += _bin_names("ttc", TTC_BINS_S)
    names += _bin_names("lc_front", LANE_CHANGE_GAP_BINS_S)
    names += _bin_names("lc_rear", LANE_CHANGE_GAP_BINS_S)
    return tuple(names + ["dist_to_goal"])


@dataclass(frozen=True)
class WindowTraffic:
    """The other vehicles of every window, at the window's decision times.

    Rows are vehicle samples; ``tau = 0 .. window_steps`` is the decision
    time within the window (``tau = t`` at decision ``t``, ``t + 1`` after).

    Attributes:
        window: int64 ``[n]`` window of each sample.
        tau: int64 ``[n]`` time within the window.
        lane: int64 ``[n]`` lane (0 = rightmost).
        x_m: float ``[n]`` road ``x`` of the vehicle's centre [m].
        speed_mps: float ``[n]`` its speed [m/s].
        length_m: float ``[n]`` its length [m].
    """

    window: np.ndarray
    tau: np.ndarray
    lane: np.ndarray
    x_m: np.ndarray
    speed_mps: np.ndarray
    length_m: np.ndarray

    def windows(self, lo: int, hi: int) -> WindowTraffic:
        """The samples of windows ``lo..hi - 1``, renumbered from 0."""
        keep = (self.window >= lo) & (self.window < hi)
        return WindowTraffic(
            self.window[keep] - lo,
            self.tau[keep],
            self.lane[keep],
            self.x_m[keep],
            self.speed_mps[keep],
            self.length_m[keep],
        )


def _gaps(
    grid: KinematicGrid,
    traffic: WindowTraffic,
    origin: np.ndarray,
    ego_length_m: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Gaps [m] and speeds [m/s] of the leader and follower of every cell.

    Returns:
        ``(gap_front, v_lead, gap_rear, v_follow)``, each float
        ``[n_windows, window_steps + 1, n_lanes, n_columns]``; ``inf`` gaps
        (and speeds 0) where there is no such vehicle.
    """
    n_w, n_tau = origin.shape[0], grid.window_steps + 1
    n_l, n_x = grid.n_lanes, grid.n_columns
    shape = (n_w, n_tau, n_l, n_x)
    group = (traffic.window * n_tau + traffic.tau) * n_l + traffic.lane
    order = np.lexsort((traffic.x_m, group))
    g_sorted = group[order].astype(np.float64)
    x_sorted = traffic.x_m[order]
    span = 4.0 * max(float(np.abs(traffic.x_m).max(initial=0.0)), 1.0) + 1e3
    key = g_sorted * span + x_sorted
    # the ego's centre in every cell of every window
    ego_x = grid.centre_x(origin[:, None] + np.arange(n_x)[None, :])  # [W, X]
    q_group = (
        np.arange(n_w)[:, None, None] * n_tau + np.arange(n_tau)[None, :, None]
    ) * n_l + np.arange(n_l)[None, None, :]  # [W, T, L]
    q_key = q_group[..., None].astype(np.float64) * span + ego_x[:, None, None, :]
    pos = np.searchsorted(key, q_key.ravel(), side="right").reshape(shape)
    q_g = np.broadcast_to(q_group[..., None], shape)
    gap_front = np.full(shape, np.inf)
    v_lead = np.zeros(shape)
    gap_rear = np.full(shape, np.inf)
    v_follow = np.zeros(shape)
    if key.size == 0:
        return gap_front, v_lead, gap_rear, v_follow
    speed = traffic.speed_mps[order]
    length = traffic.length_m[order]
    ego_b = np.broadcast_to(ego_x[:, None, None, :], shape)
    lead = np.minimum(pos, key.size - 1)
    has_lead = (pos < key.size) & (g_sorted[lead] == q_g)
    gap_front[has_lead] = (
        x_sorted[lead] - ego_b - 0.5 * (length[lead] + ego_length_m)
    )[has_lead]
    v_lead[has_lead] = speed[lead][has_lead]
    back = np.maximum(pos - 1, 0)
    has_back = (pos > 0) & (g_sorted[back] == q_g)
    gap_rear[has_back] = (ego_b - x_sorted[back] - 0.5 * (length[back] + ego_length_m))[
        has_back
    ]
    v_follow[has_back] = speed[back][has_back]
    return gap_front, v_lead, gap_rear, v_follow


def _contexts(
    grid: KinematicGrid, traffic: WindowTraffic, origin: np.ndarray
) -> np.ndarray:
    """int8 ``[n_windows, window_steps + 1, n_lanes, n_columns]`` paper contexts."""
    n_w, n_tau = origin.shape[0], grid.window_steps + 1
    lo, n_x = _CONTEXT_BEHIND, grid.n_columns
    width = lo + n_x + _CONTEXT_AHEAD + 1
    occ = np.zeros((n_w, n_tau, grid.n_lanes, width), dtype=bool)
    col = grid.column_of(traffic.x_m) - origin[traffic.window] + lo
    inside = (col >= 0) & (col < width)
    occ[
        traffic.window[inside], traffic.tau[inside], traffic.lane[inside], col[inside]
    ] = True
    return cell_contexts(occ)[..., lo : lo + n_x]


def _bins(values: np.ndarray, edges: tuple[float, ...], first: int) -> np.ndarray:
    """int8 feature index of ``values`` in ``[edges[k], edges[k + 1])``, else -1."""
    out = np.full(values.shape, -1, dtype=np.int8)
    for k, (lo, hi) in enumerate(zip(edges[:-1], edges[1:], strict=True)):
        out[(values >= lo) & (values < hi)] = first + k
    return out


def kinematic_features(
    grid: KinematicGrid,
    traffic: WindowTraffic,
    origin: np.ndarray,
    ego_length_m: float,
) -> Features:
    """Time-indexed ``kinematic`` features of every window and state (docstring).

    Indexed by state (small problems and tests): :func:`kinematic_batch`
    keeps the same indicators for the reachable rows only.

    Args:
        grid: the resolution and road.
        traffic: the other vehicles of every window.
        origin: int64 ``[n_windows]`` absolute column of each window's column 0.
        ego_length_m: the ego's length [m].

    Returns:
        :class:`bcirl.mdp.Features`: int8 indicators ``[n_windows,
        window_steps, S, A, 7]`` and one dense feature ``[1, 1, S, A, 1]``.
    """
    maker = _IndicatorMaker(grid, traffic, origin, ego_length_m)
    n_w, n_t = maker.origin.shape[0], grid.window_steps
    every = np.arange(grid.n_states)
    ind = np.empty((n_w, n_t, grid.n_states, grid.n_actions, N_GROUPS), np.int8)
    for w in range(n_w):
        for t in range(n_t):
            maker.fill(ind[w, t], w, t, every)
    names = maker.names
    return Features(ind, _dist_to_goal(grid), len(names) - 1, names)


def _dist_to_goal(grid: KinematicGrid) -> np.ndarray:
    """The dense ``dist_to_goal`` ``[1, 1, S, A, 1]`` (the same in every window)."""
    _, x2, _ = grid.decode(successors(grid))
    dense = -x2 / max(grid.course_columns - 1, 1)
    return dense.astype(np.float64)[None, None, :, :, None]


class _IndicatorMaker:
    """The indicators of chosen states at decision ``t`` of window ``w``."""

    def __init__(
        self,
        grid: KinematicGrid,
        traffic: WindowTraffic,
        origin: np.ndarray,
        ego_length_m: float,
    ) -> None:
        self.grid = grid
        self.origin = np.asarray(origin, dtype=np.int64)
        self.names = kinematic_feature_names(grid)
        n_s, n_a = grid.n_states, grid.n_actions
        self.lane, self.x, v = grid.decode(np.arange(n_s))
        nxt = successors(grid)  # [S, A]
        self.lane2, self.x2, v2 = grid.decode(nxt)
        self.moved = self.lane2 != self.lane[:, None]
        self.side = np.where(self.lane2 > self.lane[:, None], 0, 1)
        # indices of the groups' first features
        i_accel = grid.n_speeds - 1
        self.i_lat = i_accel + len(_ACCEL_CHANGES)
        self.i_coll = self.i_lat + 2 * len(CONTEXTS)
        self.i_thw = self.i_coll + 1
        self.i_ttc = self.i_thw + len(THW_BINS_S) - 1
        self.i_front = self.i_ttc + len(TTC_BINS_S) - 1
        self.i_rear = self.i_front + len(LANE_CHANGE_GAP_BINS_S) - 1
        self.speed_idx = np.where(v2 >= 1, v2 - 1, -1).astype(np.int8)
        change = v2 - v[:, None]
        self.accel_idx = np.full((n_s, n_a), -1, dtype=np.int8)
        for k, c in enumerate(_ACCEL_CHANGES):
            self.accel_idx[change == c] = i_accel + k
        self.gaps = _gaps(grid, traffic, self.origin, ego_length_m)
        self.ctx = _contexts(grid, traffic, self.origin)
        self.v2_mps = grid.speed_mps(v2)

    def fill(self, out: np.ndarray, w: int, t: int, states: np.ndarray) -> None:
        """``out[i, a, g]``: indicator group ``g`` of ``(states[i], a)``."""
        gap_f, v_lead, gap_r, v_fol = self.gaps
        lane, x = self.lane[states], self.x[states]
        lane2, x2 = self.lane2[states], self.x2[states]
        moved, v2_mps = self.moved[states], self.v2_mps[states]
        out[..., 0] = self.speed_idx[states]
        out[..., 1] = self.accel_idx[states]
        with np.errstate(divide="ignore", invalid="ignore"):
            c_now = self.ctx[w, t][lane, x].astype(np.int64)
            lat = self.i_lat + 2 * c_now[:, None] + self.side[states]
            out[..., 2] = np.where(moved, lat, -1)
            gf = gap_f[w, t + 1][lane2, x2]
            gr = gap_r[w, t + 1][lane2, x2]
            vl = v_lead[w, t + 1][lane2, x2]
            vf = v_fol[w, t + 1][lane2, x2]
            thw = np.where(v2_mps > 0, gf / v2_mps, np.inf)
            head = _bins(thw, THW_BINS_S, self.i_thw)
            head[(gf < 0) | (gr < 0)] = self.i_coll
            out[..., 3] = head
            closing = v2_mps - vl
            ttc = np.where((closing > 0) & (gf >= 0), gf / closing, np.inf)
            out[..., 4] = _bins(ttc, TTC_BINS_S, self.i_ttc)
            rear_s = np.where(vf > 0, gr / vf, np.inf)
            front = _bins(
                np.where(gf >= 0, thw, np.inf), LANE_CHANGE_GAP_BINS_S, self.i_front
            )
            rear = _bins(
                np.where(gr >= 0, rear_s, np.inf), LANE_CHANGE_GAP_BINS_S, self.i_rear
            )
            out[..., 5] = np.where(moved, front, -1)
            out[..., 6] = np.where(moved, rear, -1)


def kinematic_batch(
    grid: KinematicGrid,
    traffic: WindowTraffic,
    origin: np.ndarray,
    start_state: np.ndarray,
    horizon: np.ndarray,
    segments: np.ndarray,
    ego_length_m: float,
) -> MDPBatch:
    """The windowed batch: one chain of window MDPs per demonstration.

    Args:
        grid: the resolution and road.
        traffic: the other vehicles of every window.
        origin: ``[n_windows]`` absolute column of each window's column 0.
        start_state: ``[n_windows]`` observed start state of each window.
        horizon: ``[n_windows]`` decisions of each window (``<= window_steps``).
        segments: ``[n_demos + 1]`` the windows of each demonstration.
        ego_length_m: the ego's length [m].

    Returns:
        The :class:`bcirl.mdp.MDPBatch` (undiscounted, windowed), its
        indicators by slot: those of :func:`kinematic_features` at the
        reachable rows only (docs/ARCHITECTURE.md, "Features by slot").
    """
    transitions = kinematic_transitions(grid)
    start_state = np.ascontiguousarray(start_state, dtype=np.int64)
    horizon = np.ascontiguousarray(horizon, dtype=np.int64)
    reach = reachable_levels(
        transitions.successors, transitions.log_prob, start_state, horizon
    )
    time_ptr, level_ptr, states = reach
    origin = np.asarray(origin, dtype=np.int64)
    first = level_ptr[time_ptr[:-1]]
    slots = consecutive_slots(level_ptr[time_ptr[:-1] + horizon] - first)
    slot_ptr = slots[:, 0]
    ind = np.empty((1, 1, int(slots[-1:, 1].sum()), grid.n_actions, N_GROUPS), np.int8)
    # the traffic's gaps of a few windows at a time: their memory stays small
    per_window = 4 * 8 * (grid.window_steps + 1) * grid.n_lanes * grid.n_columns
    step = max(1, _TRAFFIC_BYTES // per_window)
    for w0 in range(0, start_state.shape[0], step):
        w1 = min(w0 + step, start_state.shape[0])
        maker = _IndicatorMaker(
            grid, traffic.windows(w0, w1), origin[w0:w1], ego_length_m
        )
        for w in range(w0, w1):
            for t in range(int(horizon[w])):
                lo, hi = level_ptr[time_ptr[w] + t], level_ptr[time_ptr[w] + t + 1]
                at = slot_ptr[w] + lo - first[w]
                maker.fill(ind[0, 0, at : at + hi - lo], w - w0, t, states[lo:hi])
    names = kinematic_feature_names(grid)
    features = Features(
        ind,
        _dist_to_goal(grid),
        len(names) - 1,
        names,
        slots=slots,
    )
    return MDPBatch(
        transitions, features, start_state, horizon, reach=reach, segments=segments
    )
