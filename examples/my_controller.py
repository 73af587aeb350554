"""A minimal ego controller of your own, with two styles of its own.

Run it with::

    bcirl generate --controller examples/my_controller.py:LaneKeeper \
                   --styles cruiser,weaver --episodes 5 --out data/mine

(or ``--controller examples.my_controller:LaneKeeper`` where ``examples`` is
importable, e.g. under ``python -m analysis.cli`` from the repository root).
The protocol it follows is in ``demo_gen/controllers/base.py``: the attribute
named after the colon is a factory ``(style, rng, limits) -> controller`` (here
the class itself), it declares its style names as ``styles``, and the
controller answers each step's :class:`~demo_gen.controllers.Observation` with
a :class:`~demo_gen.controllers.Command`.
"""

from __future__ import annotations

import numpy as np

from demo_gen.controllers import Command, Observation, VehicleLimits, track

INF = float("inf")


class LaneKeeper:
    """Drives at a desired speed; a ``cruiser`` follows, a ``weaver`` passes.

    Both keep to the centre of a lane and slow down behind a slower car. The
    ``cruiser`` stays in its lane; the ``weaver`` wants to go faster and moves
    to the next lane whose gap ahead is longer, when the gap behind there is
    long enough.

    Args:
        style: ``"cruiser"`` or ``"weaver"``.
        rng: the episode's generator (the desired speed varies per episode).
        limits: the ego's limits.

    Raises:
        ValueError: another style.
    """

    #: The styles this controller drives (``bcirl generate --styles``).
    styles = ("cruiser", "weaver")
    #: Desired speed per style [m/s], before the episode's variation.
    DESIRED_SPEED_MPS = {"cruiser": 24.0, "weaver": 29.0}
    #: Relative spread of the desired speed between episodes.
    SPEED_SPREAD = 0.05
    #: Gap ahead below which the car in front is followed [m].
    REACT_GAP_M = 40.0
    #: Gap ahead at which the ego drives at the speed of the car in front [m].
    FOLLOW_GAP_M = 20.0
    #: Shortest gap behind in a lane the weaver moves into [m].
    MIN_GAP_BEHIND_M = 12.0
    #: How close to a lane centre the ego must be to choose another lane [m].
    SETTLED_M = 0.3

    def __init__(
        self, style: str, rng: np.random.Generator, limits: VehicleLimits
    ) -> None:
        if style not in self.styles:
            raise ValueError(f"LaneKeeper drives {self.styles}, not {style!r}")
        self.style = style
        self.limits = limits
        spread = rng.uniform(1 - self.SPEED_SPREAD, 1 + self.SPEED_SPREAD)
        desired = self.DESIRED_SPEED_MPS[style] * float(spread)
        self.desired_speed_mps = min(desired, limits.max_speed_mps)
        self.lane: int | None = None

    def _gaps(self, obs: Observation, lane: int) -> tuple[float, float, float]:
        """Gap ahead [m], speed of the car ahead [m/s] and gap behind [m]."""
        ego, others = obs.ego, obs.others
        in_lane = others.lane == lane
        dx = others.x_m - ego.x_m
        half = (others.length_m + ego.length_m) / 2
        ahead = in_lane & (dx >= 0)
        behind = in_lane & (dx < 0)
        gap_ahead, speed_ahead, gap_behind = INF, INF, INF
        if ahead.any():
            i = np.flatnonzero(ahead)[np.argmin(dx[ahead])]
            gap_ahead, speed_ahead = float(dx[i] - half[i]), float(others.speed_mps[i])
        if behind.any():
            gap_behind = float(np.min(-dx[behind] - half[behind]))
        return gap_ahead, speed_ahead, gap_behind

    def act(self, obs: Observation) -> Command:
        """Speed and lateral command toward the chosen lane's centre."""
        road = obs.road
        lane = obs.ego.lane if self.lane is None else self.lane
        gap, speed_ahead, _ = self._gaps(obs, lane)
        settled = abs(obs.ego.y_m - float(road.lane_center(lane))) < self.SETTLED_M
        if self.style == "weaver" and gap < self.REACT_GAP_M and settled:
            for other in (lane + 1, lane - 1):  # left first, as drivers pass
                if not 0 <= other < road.n_lanes:
                    continue
                other_gap, other_speed, other_behind = self._gaps(obs, other)
                if other_gap > gap and other_behind > self.MIN_GAP_BEHIND_M:
                    lane, gap, speed_ahead = other, other_gap, other_speed
                    break
        self.lane = lane
        speed = self.desired_speed_mps
        if gap < self.REACT_GAP_M:
            speed = min(speed, speed_ahead + (gap - self.FOLLOW_GAP_M) / 2)
        target_y = float(road.lane_center(lane))
        return track(obs, max(speed, 0.0), target_y, self.limits)
