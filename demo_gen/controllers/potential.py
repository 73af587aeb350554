"""Potential-field ego controllers (the paper's "Simulator Driving Task").

The ego is a point in the road frame under the potential

.. math::

    U(x, y) = -k\\,x
        + \\sum_c A\\, e^{-\\frac{(x - x_c)^2}{2\\sigma_{x}^2}
                          - \\frac{(y - y_c)^2}{2\\sigma_y^2}}
        + B\\,\\big(e^{-\\frac{y^2}{2\\sigma_r^2}}
                 + e^{-\\frac{(W - y)^2}{2\\sigma_r^2}}\\big)
        - \\sum_c C\\, e^{-\\frac{(x - x_c - d)^2}{2\\sigma_{fx}^2}
                          - \\frac{(y - y_c)^2}{2\\sigma_{fy}^2}}

a linear attractive potential toward the goal at the far end (slope ``k``), a
repulsive Gaussian for every other car ``c`` (amplitude ``A``, longitudinal
spread ``sigma_x`` -- ``sigma_x_ahead`` for cars ahead of the ego,
``sigma_x_behind`` for cars behind -- and lateral spread ``sigma_y``), a
repulsive Gaussian for each side of the road (``B``, ``sigma_r``, road width
``W``), and, for the aggressive style only, an attractive Gaussian ``d`` metres
in front of each car (``C``, ``sigma_fx``, ``sigma_fy``). All potentials are in
m^2/s, so that the force ``F = -grad U`` is a velocity [m/s].

The command follows the negative gradient within the limits: target speed
``clip(F_x, 0, v_max)`` reached with time constant ``speed_time_constant_s``
(acceleration limited), lateral speed ``clip(lateral_gain * F_y, +-v_lat_max)``.

Styles (the paper): *aggressive* weakens the repulsion of the other cars and adds
the attraction in front of each; *evasive* makes the repulsion stronger and
wider; *passive* (a third style) has a strong, long repulsion ahead, a narrow
lateral one and a lane-keeping potential ``L (1 + cos(2 pi y / b))`` (not in the
paper), so it follows the car ahead in its lane and rarely overtakes.

Variability: the parameters of each episode are drawn around the nominal ones
(``jitter``), a constant lateral bias ``N(0, bias_std_mps)`` breaks the symmetry
of a car straight ahead, and each step adds lateral noise ``N(0, noise_std_mps)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from demo_gen.controllers.base import (
    Command,
    Observation,
    VehicleLimits,
    apply_limits,
    jittered,
)

_NO_JITTER = frozenset({"jitter", "noise_std_mps", "bias_std_mps", "front_offset_m"})


@dataclass(frozen=True)
class PotentialParams:
    """Parameters of a potential-field controller (units in brackets).

    Attributes:
        goal_slope_mps: slope ``k`` of the linear goal potential [m/s]; with no
            car around the ego drives at this speed (capped by its top speed).
        car_amplitude: repulsion amplitude ``A`` of each car [m^2/s].
        sigma_x_ahead_m: longitudinal spread of the repulsion of a car ahead [m].
        sigma_x_behind_m: longitudinal spread of the repulsion of a car behind [m].
        sigma_y_m: lateral spread of a car's repulsion [m].
        road_amplitude: repulsion amplitude ``B`` of each road side [m^2/s].
        sigma_road_m: spread of a road side's repulsion [m].
        lane_amplitude: amplitude ``L`` of the lane-keeping potential
            ``L (1 + cos(2 pi y / b))`` (minimum at each lane centre, ``b`` the lane
            width) [m^2/s]; 0 (the paper's potentials) except for *passive*.
        front_amplitude: attraction amplitude ``C`` in front of each car [m^2/s]
            (0 = none).
        front_offset_m: distance ``d`` of that attraction ahead of the car's
            centre [m].
        sigma_front_x_m: its longitudinal spread [m].
        sigma_front_y_m: its lateral spread [m].
        lateral_gain: lateral speed per unit lateral force [-].
        speed_time_constant_s: time constant of the speed tracking [s].
        influence_range_m: cars farther than this along x are ignored [m].
        noise_std_mps: std of the per-step lateral noise [m/s].
        bias_std_mps: std of the per-episode constant lateral bias [m/s].
        jitter: relative spread of the per-episode parameter draw [-].
    """

    goal_slope_mps: float
    car_amplitude: float
    sigma_x_ahead_m: float
    sigma_x_behind_m: float
    sigma_y_m: float
    road_amplitude: float = 300.0
    sigma_road_m: float = 0.5
    lane_amplitude: float = 0.0
    front_amplitude: float = 0.0
    front_offset_m: float = 10.0
    sigma_front_x_m: float = 6.0
    sigma_front_y_m: float = 1.5
    lateral_gain: float = 1.0
    speed_time_constant_s: float = 0.8
    influence_range_m: float = 150.0
    noise_std_mps: float = 0.05
    bias_std_mps: float = 0.1
    jitter: float = 0.1

    def sample(self, rng: np.random.Generator) -> PotentialParams:
        """One episode's parameters: each numeric one times ``U(1-j, 1+j)``."""
        return jittered(self, rng, _NO_JITTER)


#: Nominal parameters of each style.
POTENTIAL_STYLES: dict[str, PotentialParams] = {
    "aggressive": PotentialParams(
        goal_slope_mps=30.0,
        car_amplitude=120.0,
        sigma_x_ahead_m=8.0,
        sigma_x_behind_m=4.0,
        sigma_y_m=1.6,
        front_amplitude=50.0,
        front_offset_m=12.0,
        sigma_front_x_m=4.0,
        sigma_front_y_m=2.5,
    ),
    "evasive": PotentialParams(
        goal_slope_mps=28.0,
        car_amplitude=900.0,
        sigma_x_ahead_m=30.0,
        sigma_x_behind_m=15.0,
        sigma_y_m=2.6,
    ),
    "passive": PotentialParams(
        goal_slope_mps=25.0,
        car_amplitude=600.0,
        sigma_x_ahead_m=25.0,
        sigma_x_behind_m=15.0,
        sigma_y_m=1.6,
        lane_amplitude=2.0,
        bias_std_mps=0.05,
    ),
}


def potential_value(
    obs: Observation, p: PotentialParams, x_m: float, y_m: float
) -> float:
    """The potential ``U`` [m^2/s] at ``(x_m, y_m)`` among ``obs.others``.

    :func:`potential_force` is its negative gradient at the ego's position
    (the spread ``sigma_x`` is chosen by the side of each car the point is on).
    """
    road, others = obs.road, obs.others
    width, s2 = road.width_m, p.sigma_road_m**2
    u = -p.goal_slope_mps * x_m
    u += p.road_amplitude * (
        np.exp(-(y_m**2) / (2 * s2)) + np.exp(-((width - y_m) ** 2) / (2 * s2))
    )
    if p.lane_amplitude > 0:
        u += p.lane_amplitude * (1 + np.cos(2 * np.pi * y_m / road.lane_width_m))
    if len(others):
        dx = x_m - others.x_m
        dy = y_m - others.y_m
        near = np.abs(dx) < p.influence_range_m
        dx, dy = dx[near], dy[near]
        sx = np.where(dx < 0, p.sigma_x_ahead_m, p.sigma_x_behind_m)
        u += float(
            np.sum(
                p.car_amplitude
                * np.exp(-(dx**2) / (2 * sx**2) - dy**2 / (2 * p.sigma_y_m**2))
            )
        )
        if p.front_amplitude > 0:
            u -= float(
                np.sum(
                    p.front_amplitude
                    * np.exp(
                        -((dx - p.front_offset_m) ** 2) / (2 * p.sigma_front_x_m**2)
                        - dy**2 / (2 * p.sigma_front_y_m**2)
                    )
                )
            )
    return float(u)


def potential_force(obs: Observation, p: PotentialParams) -> tuple[float, float]:
    """Force ``-grad U`` at the ego's position [m/s, m/s] (module docstring).

    Args:
        obs: the observation.
        p: the parameters.

    Returns:
        ``(F_x, F_y)``.
    """
    ego, others, road = obs.ego, obs.others, obs.road
    fx = p.goal_slope_mps
    y = ego.y_m
    width = road.width_m
    s2 = p.sigma_road_m**2
    # road sides: U = B exp(-y^2 / 2s^2) + B exp(-(W-y)^2 / 2s^2)
    gap_left = width - y
    fy = p.road_amplitude * (
        y / s2 * np.exp(-(y**2) / (2 * s2))
        - gap_left / s2 * np.exp(-(gap_left**2) / (2 * s2))
    )
    if p.lane_amplitude > 0:
        k = 2 * np.pi / road.lane_width_m
        fy += p.lane_amplitude * k * float(np.sin(k * y))
    if len(others):
        dx = ego.x_m - others.x_m  # ego relative to each car
        near = np.abs(dx) < p.influence_range_m
        if near.any():
            dx = dx[near]
            dy = y - others.y_m[near]
            sx = np.where(dx < 0, p.sigma_x_ahead_m, p.sigma_x_behind_m)
            u = p.car_amplitude * np.exp(
                -(dx**2) / (2 * sx**2) - dy**2 / (2 * p.sigma_y_m**2)
            )
            fx += float(np.sum(u * dx / sx**2))
            fy += float(np.sum(u * dy / p.sigma_y_m**2))
            if p.front_amplitude > 0:
                ddx = dx - p.front_offset_m
                w = p.front_amplitude * np.exp(
                    -(ddx**2) / (2 * p.sigma_front_x_m**2)
                    - dy**2 / (2 * p.sigma_front_y_m**2)
                )
                fx -= float(np.sum(w * ddx / p.sigma_front_x_m**2))
                fy -= float(np.sum(w * dy / p.sigma_front_y_m**2))
    return float(fx), float(fy)


class PotentialFieldController:
    """Potential-field ego controller of one style (one instance per episode).

    Args:
        style: ``aggressive``, ``evasive`` or ``passive``
            (see :data:`POTENTIAL_STYLES`).
        rng: generator for the per-episode parameters and the noise.
        limits: the ego's kinematic limits.
        params: nominal parameters (default: those of ``style``).

    Raises:
        ValueError: unknown style.
    """

    def __init__(
        self,
        style: str,
        rng: np.random.Generator,
        limits: VehicleLimits | None = None,
        params: PotentialParams | None = None,
    ) -> None:
        if params is None:
            if style not in POTENTIAL_STYLES:
                raise ValueError(f"unknown potential-field style {style!r}")
            params = POTENTIAL_STYLES[style]
        self.style = style
        self.rng = rng
        self.limits = limits or VehicleLimits()
        self.params = params.sample(rng)
        self.bias_mps = float(rng.normal(0.0, params.bias_std_mps))

    def act(self, obs: Observation) -> Command:
        """Command following the negative gradient of the potential."""
        p = self.params
        fx, fy = potential_force(obs, p)
        target_speed = min(max(fx, 0.0), self.limits.max_speed_mps)
        accel = (target_speed - obs.ego.speed_mps) / p.speed_time_constant_s
        lateral = (
            p.lateral_gain * fy
            + self.bias_mps
            + float(self.rng.normal(0.0, p.noise_std_mps))
        )
        return apply_limits(Command(accel, lateral), obs, self.limits)
