"""Scripted driving demonstrations on the grid (paper: "Gridworld Driving Task").

Other vehicles start at random cells ahead of the ego and drive at constant,
random speeds slower than the ego (which moves at most one cell per step),
each in its own lane. The ego starts in column 0 of a random lane and follows
a stochastic scripted policy, a function of where the other vehicles are
relative to it *at the current step*; every action succeeds with probability
:data:`bcirl.driving.grid.SUCCESS_PROB` and otherwise the ego stays put. An
episode ends when the ego reaches the goal column or after ``max_steps``.

Styles (probabilities in :func:`style_policy`; ``d`` = +1 left, -1 right):

* ``aggressive``: after overtaking a car (the car one or two cells behind it
  in an adjacent lane) it cuts in in front of it with probability 0.85;
  blocked by a car ahead it overtakes closely on a free side; it steers
  towards lanes next to cars ahead so as to pass them closely.
* ``evasive``: whenever a car is near (within one lane and from two cells
  behind to five ahead) it moves, while going forward, to the adjacent lane
  with the fewest cars near it; it brakes rather than pass a car closely.
* ``passive``: keeps its lane; behind a slower car it mostly brakes and only
  rarely (probability 0.08 per step) changes lane to overtake.

Relative positions are as in :mod:`bcirl.driving.grid`: ``dlane = lane_v - lane``,
``dx = x_v - x`` in cells (positive ahead).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from bcirl.driving.grid import SUCCESS_PROB, DrivingGrid, intended_successors
from bcirl.driving.road import (
    LANE_WIDTH_M,
    N_ACTIONS,
    N_LANES,
    VEHICLE_LENGTH_M,
    VEHICLE_WIDTH_M,
    lane_centre_y,
)

STYLES: tuple[str, ...] = ("aggressive", "evasive", "passive")
FORWARD, BRAKE, LEFT, RIGHT, HARD_LEFT, HARD_RIGHT = range(N_ACTIONS)
_DIAG = {1: LEFT, -1: RIGHT}
_HARD = {1: HARD_LEFT, -1: HARD_RIGHT}
_PAD = 8  # columns of padding of the per-step occupancy grid


@dataclass(frozen=True)
class ScriptedConfig:
    """The scripted world.

    Attributes:
        n_cells: columns of the course, the goal column included.
        n_lanes: lanes.
        n_vehicles: other vehicles per episode.
        min_speed, max_speed: range of their constant speeds [cells/step]
            (the ego moves at most 1 cell/step).
        max_steps: episode length limit [steps]; default ``3 * n_cells``.
        cell_length_m: ``l`` [m] (vehicle length too).
        lane_width_m: ``b`` [m].
        dt_s: duration of a step [s].
    """

    n_cells: int = 50
    n_lanes: int = N_LANES
    n_vehicles: int = 12
    min_speed: float = 0.2
    max_speed: float = 0.5
    max_steps: int | None = None
    cell_length_m: float = VEHICLE_LENGTH_M
    lane_width_m: float = LANE_WIDTH_M
    dt_s: float = 0.2

    def __post_init__(self) -> None:
        if self.n_cells < 8:
            raise ValueError("the scripted course needs at least 8 columns")
        if self.n_vehicles < 0:
            raise ValueError("n_vehicles must be >= 0")
        if not 0.0 < self.min_speed <= self.max_speed < 1.0:
            raise ValueError("speeds must satisfy 0 < min_speed <= max_speed < 1")

    @property
    def grid(self) -> DrivingGrid:
        return DrivingGrid(
            n_cells=self.n_cells,
            cell_length_m=self.cell_length_m,
            lane_width_m=self.lane_width_m,
            dt_s=self.dt_s,
            x0_m=0.0,
            n_lanes=self.n_lanes,
        )

    @property
    def steps_limit(self) -> int:
        return int(self.max_steps or 3 * self.n_cells)


@dataclass(frozen=True)
class ScriptedEpisode:
    """One scripted demonstration.

    Attributes:
        style: the style that generated it.
        states: int64 ``[T + 1]`` ego states (``bcirl.driving.grid`` indices).
        actions: int64 ``[T]`` actions chosen (executed with success 0.95).
        other_lane: int64 ``[V]`` lane of each other vehicle.
        other_x_m: float64 ``[T + 1, V]`` road ``x`` of each other vehicle [m].
    """

    style: str
    states: np.ndarray
    actions: np.ndarray
    other_lane: np.ndarray
    other_x_m: np.ndarray


class _Scene:
    """Relative-position queries around the ego at one step."""

    def __init__(self, occ: np.ndarray, lane: int, x: int, n_lanes: int):
        self.occ, self.lane, self.x, self.n_lanes = occ, lane, x, n_lanes

    def on_road(self, d: int) -> bool:
        return 0 <= self.lane + d < self.n_lanes

    def cars(self, dlane: int, dx_lo: int, dx_hi: int) -> int:
        """Number of vehicles at ``dlane`` with ``dx_lo <= dx <= dx_hi``."""
        lane = self.lane + dlane
        if not 0 <= lane < self.n_lanes:
            return 0
        lo = max(_PAD + self.x + dx_lo, 0)
        return int(self.occ[lane, lo : _PAD + self.x + dx_hi + 1].sum())


def _normalised(p: np.ndarray, scene: _Scene) -> np.ndarray:
    """Remove off-road lateral actions and normalise."""
    p = np.asarray(p, dtype=np.float64).copy()
    for d in (1, -1):
        if not scene.on_road(d):
            p[_DIAG[d]] = 0.0
            p[_HARD[d]] = 0.0
    return p / p.sum()


def _near(q: _Scene, d: int) -> bool:
    """A vehicle near the ego's lane ``+ d``: within two cells behind to four ahead."""
    return bool(q.cars(d, -2, 4))


def _aggressive(q: _Scene) -> np.ndarray:
    cut = [
        d for d in (1, -1) if q.on_road(d) and q.cars(d, -2, -1) and not q.cars(d, 0, 1)
    ]
    if cut:  # just overtook a car in an adjacent lane: cut in in front of it
        p = np.array([0.06, 0.01, 0.0, 0.0, 0.02, 0.02])
        for d in cut:
            p[_DIAG[d]] = 0.89 / len(cut)
        return _normalised(p, q)
    if q.cars(0, 1, 2):  # blocked: overtake closely on a free side
        free = [d for d in (1, -1) if q.on_road(d) and not q.cars(d, 1, 1)]
        if free:
            p = np.array([0.06, 0.02, 0.0, 0.0, 0.01, 0.01])
            for d in free:
                p[_DIAG[d]] = 0.90 / len(free)
        else:
            p = np.array([0.30, 0.60, 0.03, 0.03, 0.02, 0.02])
        return _normalised(p, q)
    towards = [
        d
        for d in (1, -1)
        if q.on_road(d)
        and q.cars(2 * d, 1, 6)
        and not q.cars(d, -2, 6)
        and not q.cars(0, 1, 6)
    ]
    if towards:  # steer next to a car ahead so as to pass it closely
        p = np.array([0.60, 0.02, 0.0, 0.0, 0.0, 0.0])
        for d in towards:
            p[_DIAG[d]] = 0.38 / len(towards)
        return _normalised(p, q)
    return _normalised(np.array([0.94, 0.01, 0.02, 0.02, 0.005, 0.005]), q)


def _danger(q: _Scene, d: int) -> float:
    """Vehicles near lane ``lane + d`` (in it count double)."""
    return 2.0 * q.cars(d, -2, 5) + q.cars(d - 1, -2, 5) + q.cars(d + 1, -2, 5)


def _evasive(q: _Scene) -> np.ndarray:
    if not (_near(q, 0) or _near(q, 1) or _near(q, -1)):
        return _normalised(np.array([0.92, 0.04, 0.01, 0.01, 0.01, 0.01]), q)
    here = _danger(q, 0)
    sides = [(_danger(q, d), d) for d in (1, -1) if q.on_road(d)]
    best = min((dg for dg, _ in sides), default=np.inf)
    if best < here:  # move away, towards the adjacent lane with the fewest cars
        best_sides = [d for dg, d in sides if dg == best]
        p = np.array([0.06, 0.04, 0.0, 0.0, 0.0, 0.0])
        for d in best_sides:
            p[_DIAG[d]] = 0.70 / len(best_sides)
            p[_HARD[d]] = 0.20 / len(best_sides)
        return _normalised(p, q)
    if q.cars(0, 1, 4) or q.cars(1, 0, 2) or q.cars(-1, 0, 2):  # hang back
        return _normalised(np.array([0.12, 0.84, 0.01, 0.01, 0.01, 0.01]), q)
    return _normalised(np.array([0.85, 0.09, 0.015, 0.015, 0.015, 0.015]), q)


def _passive(q: _Scene) -> np.ndarray:
    if q.cars(0, 1, 2):  # follow the slower car; rarely overtake it
        p = np.array([0.12, 0.80, 0.0, 0.0, 0.0, 0.0])
        free = [d for d in (1, -1) if q.on_road(d) and not q.cars(d, -1, 2)]
        for d in free or [1, -1]:
            p[_DIAG[d]] = 0.08 / len(free or [1, -1])
        return _normalised(p + 1e-3, q)
    return _normalised(np.array([0.90, 0.08, 0.005, 0.005, 0.005, 0.005]), q)


_POLICIES = {"aggressive": _aggressive, "evasive": _evasive, "passive": _passive}


def style_policy(style: str, occ: np.ndarray, lane: int, x: int) -> np.ndarray:
    """Distribution over the six actions of a scripted style.

    Args:
        style: one of :data:`STYLES`.
        occ: ``[n_lanes, n_cells + 2 * 8]`` vehicle counts per cell at this
            step, padded with 8 empty columns on each side.
        lane, x: the ego cell.

    Returns:
        ``[6]`` probabilities (:data:`bcirl.driving.road.ACTIONS` order).
    """
    if style not in _POLICIES:
        raise ValueError(f"unknown style {style!r}; choose from {', '.join(STYLES)}")
    return _POLICIES[style](_Scene(occ, lane, x, occ.shape[0]))


def generate_episode(
    config: ScriptedConfig, style: str, rng: np.random.Generator
) -> ScriptedEpisode:
    """Run one scripted episode.

    Args:
        config: the world.
        style: one of :data:`STYLES`.
        rng: the only source of randomness.

    Returns:
        The episode.
    """
    if style not in _POLICIES:
        raise ValueError(f"unknown style {style!r}; choose from {', '.join(STYLES)}")
    grid = config.grid
    n_v, n_steps = config.n_vehicles, config.steps_limit
    lane0 = int(rng.integers(config.n_lanes))
    other_lane = rng.integers(config.n_lanes, size=n_v)
    start_cell = rng.uniform(3.0, 0.75 * config.n_cells, size=n_v)
    speed = rng.uniform(config.min_speed, config.max_speed, size=n_v)
    t_all = np.arange(n_steps + 1, dtype=np.float64)
    pos = start_cell[None, :] + speed[None, :] * t_all[:, None]  # [T+1, V] cells
    x_m = grid.x0_m + pos * grid.cell_length_m
    cols = grid.column_of(x_m)
    target = intended_successors(grid)
    states = [int(grid.state(lane0, 0))]
    actions: list[int] = []
    policy = _POLICIES[style]
    width = config.n_cells + 2 * _PAD
    for t in range(n_steps):
        s = states[-1]
        lane, x = divmod(s, config.n_cells)
        if x == grid.goal_column:
            break
        occ = np.zeros((config.n_lanes, width), dtype=np.int64)
        inside = (cols[t] >= -_PAD) & (cols[t] < config.n_cells + _PAD)
        np.add.at(occ, (other_lane[inside], cols[t][inside] + _PAD), 1)
        p = policy(_Scene(occ, lane, x, config.n_lanes))
        a = int(rng.choice(N_ACTIONS, p=p))
        nxt = int(target[s, a]) if rng.random() < SUCCESS_PROB else s
        actions.append(a)
        states.append(nxt)
    n_t = len(actions)
    return ScriptedEpisode(
        style,
        np.array(states, dtype=np.int64),
        np.array(actions, dtype=np.int64),
        other_lane.astype(np.int64),
        x_m[: n_t + 1].copy(),
    )


def generate_demonstrations(
    config: ScriptedConfig, styles: dict[str, int], rng: np.random.Generator
) -> list[ScriptedEpisode]:
    """``styles[name]`` episodes of each style, in the order given.

    Raises:
        ValueError: unknown style, negative count, or no episodes at all.
    """
    if sum(styles.values()) < 1 or min(styles.values(), default=0) < 0:
        raise ValueError("ask for at least one demonstration and no negative counts")
    return [
        generate_episode(config, style, rng)
        for style, count in styles.items()
        for _ in range(count)
    ]


def episodes_to_tables(
    config: ScriptedConfig, episodes: list[ScriptedEpisode], seed: int | None = None
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Continuous trajectories (ego at cell centres) and the episode table.

    The tables follow :mod:`bcirl.driving.schema`: one row per vehicle per
    step, times ``t = k * dt_s``; the ego is drawn at the centre of its cell,
    the other vehicles at their real positions, every vehicle
    :data:`~bcirl.driving.road.VEHICLE_WIDTH_M` wide and one cell long, at the
    centre of its lane.

    Returns:
        ``(trajectories, episodes)`` DataFrames.
    """
    grid = config.grid
    traj_parts, ep_rows = [], []
    for i, ep in enumerate(episodes):
        eid = f"grid-{i:04d}"
        n = ep.states.shape[0]
        t = grid.dt_s * np.arange(n)
        lane, col = np.divmod(ep.states, config.n_cells)
        ego_x = grid.centre_x(col)
        ego_speed = np.append(np.diff(ego_x), 0.0) / grid.dt_s
        n_v = ep.other_lane.shape[0]
        vid = ["ego"] + [f"v{j:02d}" for j in range(n_v)]
        x_all = np.column_stack([ego_x, ep.other_x_m])  # [n, V + 1]
        lane_all = np.column_stack([lane, np.broadcast_to(ep.other_lane, (n, n_v))])
        speed_all = np.column_stack(
            [
                ego_speed,
                np.broadcast_to(
                    np.diff(ep.other_x_m, axis=0).mean(axis=0) / grid.dt_s
                    if n > 1
                    else np.zeros(n_v),
                    (n, n_v),
                ),
            ]
        )
        traj_parts.append(
            pd.DataFrame(
                {
                    "episode_id": eid,
                    "t": np.repeat(t, n_v + 1),
                    "vehicle_id": np.tile(np.array(vid, dtype=object), n),
                    "is_ego": np.tile(np.arange(n_v + 1) == 0, n),
                    "x": x_all.ravel(),
                    "y": lane_centre_y(lane_all.ravel(), grid.lane_width_m),
                    "lane": lane_all.ravel().astype(np.int64),
                    "speed": speed_all.ravel(),
                    "heading": 0.0,
                    "length": grid.cell_length_m,
                    "width": VEHICLE_WIDTH_M,
                }
            )
        )
        occupied = _ego_collisions(grid, ep)
        ep_rows.append(
            {
                "episode_id": eid,
                "style": ep.style,
                "controller": "scripted-grid",
                "simulator": "grid",
                "seed": -1 if seed is None else int(seed),
                "status": "ok",
                "failure_reason": None,
                "n_steps": int(n - 1),
                "n_collisions": int(occupied),
            }
        )
    trajectories = pd.concat(traj_parts, ignore_index=True)
    trajectories = trajectories.sort_values(
        ["episode_id", "t", "vehicle_id"], kind="stable"
    ).reset_index(drop=True)
    return trajectories, pd.DataFrame(ep_rows)


def _ego_collisions(grid: DrivingGrid, ep: ScriptedEpisode) -> int:
    """Steps at which the ego shares its cell with another vehicle."""
    lane, col = np.divmod(ep.states, grid.n_cells)
    cols = grid.column_of(ep.other_x_m)
    same = (cols == col[:, None]) & (ep.other_lane[None, :] == lane[:, None])
    return int(same.any(axis=1).sum())
