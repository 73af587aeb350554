"""The road: lane centres, the grid's action table, the SUMO frame and angles."""

from __future__ import annotations

import numpy as np

from bcirl.driving.road import (
    ACTION_DLANE,
    ACTION_DX,
    ACTIONS,
    LANE_WIDTH_M,
    N_LANES,
    VEHICLE_LENGTH_M,
    RoadFrame,
    action_of_displacement,
    angle_to_heading,
    heading_to_angle,
    lane_centre_y,
)


def test_lane_centres_from_the_right_road_edge():
    y = lane_centre_y(np.arange(N_LANES))
    assert y.dtype == np.float64
    np.testing.assert_allclose(np.diff(y), LANE_WIDTH_M)
    assert y[0] == 0.5 * LANE_WIDTH_M  # lane 0 is the rightmost, y = 0 its edge
    assert lane_centre_y(2, lane_width_m=4.0) == 10.0


def test_action_table_is_the_documented_one():
    assert ACTIONS == ("forward", "brake", "left", "right", "hard_left", "hard_right")
    pairs = set(zip(ACTION_DX.tolist(), ACTION_DLANE.tolist(), strict=True))
    assert pairs == {(1, 0), (0, 0), (1, 1), (1, -1), (0, 1), (0, -1)}
    for a in range(6):
        assert action_of_displacement(ACTION_DX[a], ACTION_DLANE[a]) == a
    bad = action_of_displacement(np.array([2, -1, 1]), np.array([0, 0, 2]))
    assert bad.tolist() == [-1, -1, -1]


def test_angle_conventions() -> None:
    # east (along the road) = 90 deg, north (to the left) = 0, south = 180
    np.testing.assert_allclose(
        heading_to_angle([0.0, np.pi / 2, -np.pi / 2, np.pi]), [90.0, 0.0, 180.0, 270.0]
    )
    headings = np.linspace(-np.pi + 1e-9, np.pi, 37)
    np.testing.assert_allclose(
        angle_to_heading(heading_to_angle(headings)), headings, atol=1e-12
    )


def test_frame_maps_centre_to_front_bumper() -> None:
    frame = RoadFrame(x_origin_m=100.0, y_origin_m=-16.0)
    length = np.array([VEHICLE_LENGTH_M])  # 5 m: the bumper is 2.5 m ahead
    x_net, y_net, angle = frame.to_network(
        np.array([10.0]), np.array([4.8]), np.array([np.pi / 2]), length
    )
    # heading north: the front bumper is 2.5 m to the left of the centre
    np.testing.assert_allclose(
        [x_net[0], y_net[0], angle[0]], [110.0, -8.7, 0.0], atol=1e-12
    )
    back = frame.from_network(x_net, y_net, angle, length)
    np.testing.assert_allclose([b[0] for b in back], [10.0, 4.8, np.pi / 2])
    front = RoadFrame(centre_positions=False)  # front bumpers: the identity
    same = front.to_network(np.array([3.0]), np.array([1.0]), np.array([0.0]), length)
    np.testing.assert_allclose([v[0] for v in same], [3.0, 1.0, 90.0])
