"""The kinematic driving MDP: lane x cell x speed level, in windows of fixed time.

Where the paper's grid (:mod:`bcirl.driving.grid`) has no speed, this MDP has
the dimensions drivers differ in: speed, time gaps, acceleration and lane
changes (docs/ARCHITECTURE.md, "The two driving MDPs").

Units and resolution (:class:`KinematicGrid`, all parameters):

* decision interval ``dt_s`` [s] (default 1 s);
* cells of ``cell_length_m`` [m] along the road (default 5 m, one car);
* speed levels ``v = 0 .. n_speeds - 1`` of ``speed_step_mps = cell_length_m
  / dt_s`` [m/s] each (default 5 m/s): at level ``v`` the vehicle advances
  ``v`` cells per decision.

State ``s = (lane * n_columns + x) * n_speeds + v``: the lane (0 = rightmost),
the column ``x`` in the window's own frame (0 = the column the window starts
in) and the speed level. Actions ``a = i * 3 + j``: the speed change
``SPEED_CHANGES[i]`` [levels] times the lateral move ``LATERAL_MOVES[j]``
(keep, left, right).

Dynamics: those that gridded data exhibit. From ``(lane, x, v)`` action
``(dv, dlane)`` leads to ``v' = clip(v + dv, 0, n_speeds - 1)`` and ``lane' =
lane + dlane`` for certain (a lane change off the road keeps the lane), and
to ``x' = x + v' + e``: the speed level is the recorded speed rounded, so the
cells really advanced differ from ``v'`` by the rounding, ``e`` in
{-1, 0, +1} with the probabilities :attr:`KinematicGrid.position_noise`
(measured on the gridded data, the same for every state and action). ``x'``
never falls behind ``x`` (at a standstill ``e = -1`` stays put) and is
clipped to the last column, which a window never reaches within its horizon
(``n_columns = window_steps * n_speeds + 1``).

Windows. A demonstration is cut into windows of ``window_steps`` decisions
(the last one may be shorter); each window is its own finite-horizon MDP that
starts at the state the demonstration was observed in, in the frame of that
state's column, with that window's traffic (:mod:`bcirl.mdp`, "Windowed
demonstrations"). A demonstration's log-likelihood is the sum over its
windows. This is the approximation that keeps the cost linear in the course
length: the policy plans ``window_steps`` decisions ahead instead of to the
end of the course, and every window restarts from the observed state.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from bcirl.driving.road import LANE_WIDTH_M, N_LANES, VEHICLE_LENGTH_M
from bcirl.mdp import Transitions

#: speed changes of the actions [levels per decision]
SPEED_CHANGES: tuple[int, ...] = (-2, -1, 0, 1)
#: lateral moves of the actions [lanes; +1 = to the left]
LATERAL_MOVES: tuple[int, ...] = (0, 1, -1)
SPEED_CHANGE_NAMES = {-2: "hard_brake", -1: "brake", 0: "hold", 1: "accelerate"}
LATERAL_NAMES = {0: "keep", 1: "left", -1: "right"}
N_KINEMATIC_ACTIONS = len(SPEED_CHANGES) * len(LATERAL_MOVES)
#: default decision interval [s]
DEFAULT_DT_S = 1.0
#: default cell length [m] (one car)
DEFAULT_CELL_LENGTH_M = VEHICLE_LENGTH_M
#: default decisions per window
DEFAULT_WINDOW_STEPS = 10


def action_index(speed_change: np.ndarray, lateral: np.ndarray) -> np.ndarray:
    """Action of speed changes and lateral moves (``-1`` where none matches)."""
    dv = np.asarray(speed_change, dtype=np.int64)
    dl = np.asarray(lateral, dtype=np.int64)
    i = dv - SPEED_CHANGES[0]
    ok = (i >= 0) & (i < len(SPEED_CHANGES)) & (np.abs(dl) <= 1)
    j = np.where(dl == 0, 0, np.where(dl > 0, 1, 2))
    return np.where(ok, i * len(LATERAL_MOVES) + j, -1)


def action_parts(action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(speed_change [levels], lateral [lanes])`` of action indices."""
    a = np.asarray(action, dtype=np.int64)
    dv = np.asarray(SPEED_CHANGES, dtype=np.int64)[a // len(LATERAL_MOVES)]
    dl = np.asarray(LATERAL_MOVES, dtype=np.int64)[a % len(LATERAL_MOVES)]
    return dv, dl


def action_names() -> tuple[str, ...]:
    """Names ``"<speed change>+<lateral move>"`` of the actions, in index order."""
    return tuple(
        f"{SPEED_CHANGE_NAMES[dv]}+{LATERAL_NAMES[dl]}"
        for dv in SPEED_CHANGES
        for dl in LATERAL_MOVES
    )


@dataclass(frozen=True)
class KinematicGrid:
    """Resolution, road and windows of the kinematic MDP.

    Attributes:
        n_speeds: speed levels ``0 .. n_speeds - 1``.
        cell_length_m: cell length along the road [m].
        dt_s: decision interval [s].
        window_steps: decisions per window.
        n_lanes: lanes of the road.
        lane_width_m: lane width [m] (for drawing; lanes are indexed).
        x0_m: road ``x`` of the start of absolute column 0 [m].
        course_columns: absolute columns of the course (for drawing and the
            distance to the goal).
        position_noise: probabilities of ``e = -1, 0, +1`` cells (module
            docstring); they sum to 1.
    """

    n_speeds: int
    cell_length_m: float = DEFAULT_CELL_LENGTH_M
    dt_s: float = DEFAULT_DT_S
    window_steps: int = DEFAULT_WINDOW_STEPS
    n_lanes: int = N_LANES
    lane_width_m: float = LANE_WIDTH_M
    x0_m: float = 0.0
    course_columns: int = 2
    position_noise: tuple[float, float, float] = (0.0, 1.0, 0.0)

    def __post_init__(self) -> None:
        noise = tuple(float(p) for p in self.position_noise)
        if (
            len(noise) != 3
            or not all(np.isfinite(p) and p >= 0 for p in noise)
            or abs(sum(noise) - 1.0) > 1e-9
            or noise[1] <= 0
        ):
            raise ValueError(
                "position_noise must be 3 probabilities summing to 1 (e = 0 > 0), "
                f"got {self.position_noise!r}"
            )
        object.__setattr__(self, "position_noise", noise)
        for name in ("n_speeds", "window_steps", "n_lanes", "course_columns"):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if self.n_speeds < 2:
            raise ValueError(f"n_speeds must be >= 2, got {self.n_speeds}")
        for name in ("cell_length_m", "dt_s", "lane_width_m"):
            value = float(getattr(self, name))
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value}")
        if not np.isfinite(self.x0_m):
            raise ValueError("x0_m must be finite")

    @property
    def speed_step_mps(self) -> float:
        """Speed of one level [m/s]."""
        return self.cell_length_m / self.dt_s

    @property
    def n_columns(self) -> int:
        """Columns of a window's frame: the farthest a window can reach, plus one."""
        return self.window_steps * self.n_speeds + 1

    @property
    def n_states(self) -> int:
        return self.n_lanes * self.n_columns * self.n_speeds

    @property
    def n_actions(self) -> int:
        return N_KINEMATIC_ACTIONS

    def state(self, lane: np.ndarray, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """State index of ``(lane, window column, speed level)``."""
        lane = np.asarray(lane, dtype=np.int64)
        x = np.asarray(x, dtype=np.int64)
        v = np.asarray(v, dtype=np.int64)
        return (lane * self.n_columns + x) * self.n_speeds + v

    def decode(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(lane, window column, speed level)`` of state indices."""
        s = np.asarray(state, dtype=np.int64)
        v = s % self.n_speeds
        rest = s // self.n_speeds
        return rest // self.n_columns, rest % self.n_columns, v

    def column_of(self, x_m: np.ndarray) -> np.ndarray:
        """Absolute column (unclipped) holding road positions ``x_m``."""
        x_m = np.asarray(x_m, dtype=np.float64)
        return np.floor((x_m - self.x0_m) / self.cell_length_m).astype(np.int64)

    def centre_x(self, column: np.ndarray) -> np.ndarray:
        """Road ``x`` [m] of the centre of absolute columns."""
        column = np.asarray(column, dtype=np.float64)
        return self.x0_m + (column + 0.5) * self.cell_length_m

    def speed_mps(self, level: np.ndarray) -> np.ndarray:
        """Speed [m/s] of levels."""
        return np.asarray(level, dtype=np.float64) * self.speed_step_mps

    def to_dict(self) -> dict:
        """Plain-JSON form (see :meth:`from_dict`), with ``"mdp": "kinematic"``."""
        out = {
            k: (int(v) if isinstance(v, int | np.integer) else float(v))
            for k, v in asdict(self).items()
            if k != "position_noise"
        }
        noise = [float(p) for p in self.position_noise]
        return {"mdp": "kinematic", **out, "position_noise": noise}

    @classmethod
    def from_dict(cls, data: dict) -> KinematicGrid:
        """Inverse of :meth:`to_dict`."""
        return cls(
            n_speeds=int(data["n_speeds"]),
            cell_length_m=float(data["cell_length_m"]),
            dt_s=float(data["dt_s"]),
            window_steps=int(data["window_steps"]),
            n_lanes=int(data["n_lanes"]),
            lane_width_m=float(data["lane_width_m"]),
            x0_m=float(data["x0_m"]),
            course_columns=int(data["course_columns"]),
            position_noise=tuple(float(p) for p in data["position_noise"]),
        )


def successors(grid: KinematicGrid, e: int = 0) -> np.ndarray:
    """int64 ``[n_states, n_actions]``: the next state of every action for ``e``.

    ``e = 0`` (the default) is the state the action aims at, which the
    features describe (module docstring).
    """
    lane, x, v = grid.decode(np.arange(grid.n_states))
    dv, dl = action_parts(np.arange(N_KINEMATIC_ACTIONS))
    v2 = np.clip(v[:, None] + dv[None, :], 0, grid.n_speeds - 1)
    x2 = np.clip(x[:, None] + v2 + e, x[:, None], grid.n_columns - 1)
    lane2 = lane[:, None] + dl[None, :]
    lane2 = np.where((lane2 >= 0) & (lane2 < grid.n_lanes), lane2, lane[:, None])
    return grid.state(lane2, x2, v2)


def kinematic_transitions(grid: KinematicGrid) -> Transitions:
    """The shared transition model: ``e = -1, 0, +1`` with ``position_noise``.

    Where two values of ``e`` lead to the same cell (a standstill, the last
    column) their probabilities are merged into the ``e = 0`` entry, so that
    every successor appears once; an impossible ``e`` is a padding entry.
    """
    with np.errstate(divide="ignore"):
        log_p = np.log(np.asarray(grid.position_noise, dtype=np.float64))
    succ = np.stack([successors(grid, e) for e in (-1, 0, 1)], axis=2)
    n_s = grid.n_states
    prob = np.broadcast_to(np.exp(log_p), succ.shape).copy()
    for k in (0, 2):
        same = succ[..., k] == succ[..., 1]
        prob[..., 1] += np.where(same, prob[..., k], 0.0)
        prob[..., k] = np.where(same, 0.0, prob[..., k])
    dead = prob <= 0
    own = np.broadcast_to(np.arange(n_s)[:, None, None], succ.shape)
    succ = np.where(dead, own, succ).astype(np.int32)
    with np.errstate(divide="ignore"):
        log_prob = np.where(dead, -np.inf, np.log(np.where(dead, 1.0, prob)))
    return Transitions(succ, log_prob)
