"""The road, once: lanes, lane width, vehicle size, frames and the grid's actions.

Every package that needs the road's geometry takes it from here
(:mod:`sumo_scenarios`, :mod:`demo_gen`, the gridding, the figures), so that
the data flows one way and a default changes in one place. Physical
constants carry their units.

Road frame (the dataset frame): ``x`` [m] along the road from the start of the
course, increasing in the driving direction; ``y`` [m] lateral, increasing to
the left, ``y = 0`` at the right road edge, so that lane ``k`` (0 = rightmost,
SUMO's convention) has its centre at :func:`lane_centre_y`; ``heading`` [rad]
counter-clockwise from +x; positions are vehicle *centres*.

SUMO's frame (:class:`RoadFrame`): FCD gives network coordinates of the
*front bumper* and ``angle`` in navigational degrees (0 = north, clockwise, so
east = 90). For a straight road running west -> east (along +x)::

    x_net = x_origin_m + x + f * length / 2 * cos(heading)
    y_net = y_origin_m + y + f * length / 2 * sin(heading)
    angle = (90 - degrees(heading)) mod 360

with ``f = 1`` when the dataset holds centres (``centre_positions=True``, the
default) and ``f = 0`` when it holds front bumpers. A straight road in another
direction (``direction_rad`` = ``d``, counter-clockwise from +x) is the same
road turned by ``d`` about the origin: with ``c = cos d``, ``s = sin d`` and
``(a, b) = (x + f * length / 2 * cos(heading), y + f * length / 2 *
sin(heading))``::

    x_net = x_origin_m + c * a - s * b
    y_net = y_origin_m + s * a + c * b
    angle = (90 - degrees(heading + d)) mod 360

The grid's actions (the paper's six; used by the driving grid MDP and by
gridded trajectories)::

    index  name         dx [cells]  dlane
    0      forward      +1           0
    1      brake         0           0
    2      left         +1          +1
    3      right        +1          -1
    4      hard_left     0          +1
    5      hard_right    0          -1
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: lanes of the default road
N_LANES = 5
#: lane width [m]
LANE_WIDTH_M = 3.2
#: length of every vehicle of the default scenario, ego included [m]; one grid cell
VEHICLE_LENGTH_M = 5.0
#: width of every vehicle of the default scenario [m]
VEHICLE_WIDTH_M = 1.8
#: SUMO edge id of the straight road
DEFAULT_EDGE_ID = "road"

ACTIONS: tuple[str, ...] = (
    "forward",
    "brake",
    "left",
    "right",
    "hard_left",
    "hard_right",
)
#: cell displacement along the road of each action [cells]
ACTION_DX = np.array([1, 0, 1, 1, 0, 0], dtype=np.int64)
#: lane displacement of each action (+1 = one lane to the left)
ACTION_DLANE = np.array([0, 0, 1, -1, 1, -1], dtype=np.int64)
N_ACTIONS = len(ACTIONS)


def lane_centre_y(
    lane: np.ndarray | int, lane_width_m: float = LANE_WIDTH_M
) -> np.ndarray:
    """Road-frame ``y`` [m] of the centre of lanes ``lane`` (0 = rightmost)."""
    return (np.asarray(lane, dtype=np.float64) + 0.5) * lane_width_m


def action_of_displacement(dx: np.ndarray, dlane: np.ndarray) -> np.ndarray:
    """Index of the action with displacement ``(dx, dlane)``; -1 if none.

    Args:
        dx: cell displacements along the road.
        dlane: lane displacements.

    Returns:
        int64 action indices of the same shape.
    """
    dx = np.asarray(dx, dtype=np.int64)
    dlane = np.asarray(dlane, dtype=np.int64)
    table = np.full((2, 3), -1, dtype=np.int64)  # [dx, dlane + 1]
    table[ACTION_DX, ACTION_DLANE + 1] = np.arange(N_ACTIONS)
    ok = (dx >= 0) & (dx <= 1) & (np.abs(dlane) <= 1)
    out = np.full(dx.shape, -1, dtype=np.int64)
    out[ok] = table[dx[ok], dlane[ok] + 1]
    return out


@dataclass(frozen=True)
class RoadFrame:
    """Mapping between the dataset road frame and SUMO network coordinates.

    Attributes:
        edge_id: SUMO edge of the straight road; FCD lanes are ``"<edge_id>_<k>"``.
        x_origin_m: network x [m] of dataset ``x = 0``.
        y_origin_m: network y [m] of dataset ``y = 0``.
        centre_positions: the dataset holds vehicle centres (SUMO reports front
            bumpers, so half a vehicle length is added along the heading);
            ``False``: the dataset holds front bumpers as SUMO does.
        direction_rad: direction of the road in network coordinates [rad],
            counter-clockwise from +x (0: west -> east).
    """

    edge_id: str = DEFAULT_EDGE_ID
    x_origin_m: float = 0.0
    y_origin_m: float = 0.0
    centre_positions: bool = True
    direction_rad: float = 0.0

    def _half(self, length: np.ndarray) -> np.ndarray:
        return 0.5 * np.asarray(length, dtype=float) * float(self.centre_positions)

    def to_network(
        self, x: np.ndarray, y: np.ndarray, heading: np.ndarray, length: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Dataset ``(x, y, heading [rad])`` -> network ``(x, y, angle [deg])``."""
        half = self._half(length)
        if self.direction_rad == 0.0:
            x_net = self.x_origin_m + np.asarray(x) + half * np.cos(heading)
            y_net = self.y_origin_m + np.asarray(y) + half * np.sin(heading)
            return x_net, y_net, heading_to_angle(heading)
        a = np.asarray(x) + half * np.cos(heading)
        b = np.asarray(y) + half * np.sin(heading)
        c, s = np.cos(self.direction_rad), np.sin(self.direction_rad)
        x_net = self.x_origin_m + c * a - s * b
        y_net = self.y_origin_m + s * a + c * b
        return x_net, y_net, heading_to_angle(np.asarray(heading) + self.direction_rad)

    def from_network(
        self,
        x_net: np.ndarray,
        y_net: np.ndarray,
        angle: np.ndarray,
        length: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Network ``(x, y, angle [deg])`` -> dataset ``(x, y, heading [rad])``."""
        half = self._half(length)
        if self.direction_rad == 0.0:
            heading = angle_to_heading(angle)
            x = np.asarray(x_net) - self.x_origin_m - half * np.cos(heading)
            y = np.asarray(y_net) - self.y_origin_m - half * np.sin(heading)
            return x, y, heading
        heading = angle_to_heading(
            heading_to_angle(angle_to_heading(angle) - self.direction_rad)
        )
        dx = np.asarray(x_net) - self.x_origin_m
        dy = np.asarray(y_net) - self.y_origin_m
        c, s = np.cos(self.direction_rad), np.sin(self.direction_rad)
        x = c * dx + s * dy - half * np.cos(heading)
        y = -s * dx + c * dy - half * np.sin(heading)
        return x, y, heading


def heading_to_angle(heading: np.ndarray) -> np.ndarray:
    """Heading [rad, counter-clockwise from +x/east] -> SUMO angle [deg, 0 = north,
    clockwise], in ``[0, 360)``."""
    return np.mod(90.0 - np.degrees(np.asarray(heading, dtype=float)), 360.0)


def angle_to_heading(angle: np.ndarray) -> np.ndarray:
    """SUMO angle [deg, 0 = north, clockwise] -> heading [rad] in ``(-pi, pi]``."""
    heading = np.radians(90.0 - np.asarray(angle, dtype=float))
    return np.pi - np.mod(np.pi - heading, 2.0 * np.pi)
