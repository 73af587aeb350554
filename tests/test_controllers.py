"""Ego controllers, without a simulator: limits, gradients, manoeuvres, seeding."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from bcirl.driving.road import LANE_WIDTH_M, N_LANES, VEHICLE_LENGTH_M, VEHICLE_WIDTH_M
from demo_gen.batch import GenerateConfig
from demo_gen.controllers import (
    POTENTIAL_STYLES,
    STYLES,
    Command,
    Observation,
    Others,
    Road,
    VehicleLimits,
    VehicleState,
    apply_limits,
    controller_styles,
    make_controller,
    resolve_factory,
)
from demo_gen.controllers._geometry import follow_speed, lane_gaps
from demo_gen.controllers.potential import potential_force, potential_value

ROAD = Road(n_lanes=N_LANES, lane_width_m=LANE_WIDTH_M, course_length_m=1000.0)
HALF_LENGTH_M = VEHICLE_LENGTH_M / 2
LIMITS = VehicleLimits()
DT = 0.1


def _obs(ego_x=0.0, ego_lane=2, ego_speed=25.0, ego_y=None, cars=(), t=0.0):
    """Observation with cars given as (x, lane, speed) or (x, lane, speed, y)."""
    y = ROAD.lane_center(ego_lane) if ego_y is None else ego_y
    ego = VehicleState(
        ego_x,
        float(y),
        int(ROAD.lane_of(y)),
        ego_speed,
        0.0,
        VEHICLE_LENGTH_M,
        VEHICLE_WIDTH_M,
    )
    if not cars:
        return Observation(t, DT, ego, Others.empty(), ROAD)
    cars = [c if len(c) == 4 else (*c, float(ROAD.lane_center(c[1]))) for c in cars]
    x, lane, v, yy = (np.array(col, dtype=float) for col in zip(*cars, strict=True))
    n = len(cars)
    others = Others(
        tuple(f"veh{i:03d}" for i in range(n)),
        x,
        yy,
        lane.astype(np.int64),
        v,
        np.zeros(n),
        np.full(n, VEHICLE_LENGTH_M),
        np.full(n, VEHICLE_WIDTH_M),
    )
    return Observation(t, DT, ego, others, ROAD)


def _simulate(controller, cars, seconds, ego_lane=2, ego_speed=25.0):
    """Point-kinematics rollout: constant-speed cars in their lanes, the ego driven
    by the controller (its commands integrated as the SUMO backend applies them).

    Returns arrays over steps: ego x, ego y, and per car x.
    """
    ego_x, ego_y, v = HALF_LENGTH_M, float(ROAD.lane_center(ego_lane)), ego_speed
    cars = [list(c) for c in cars]
    xs, ys, car_xs = [], [], []
    for k in range(int(round(seconds / DT))):
        obs = _obs(ego_x, ego_lane, v, ego_y, [tuple(c) for c in cars], t=k * DT)
        cmd = apply_limits(controller.act(obs), obs, LIMITS)
        v += cmd.acceleration_mps2 * DT
        ego_x += v * DT
        ego_y += cmd.lateral_speed_mps * DT
        for c in cars:
            c[0] += c[2] * DT
        xs.append(ego_x)
        ys.append(ego_y)
        car_xs.append([c[0] for c in cars])
    return np.array(xs), np.array(ys), np.array(car_xs)


def test_apply_limits_clips_every_component():
    obs = _obs(ego_speed=29.9)
    cmd = apply_limits(Command(50.0, -9.0), obs, LIMITS)
    assert cmd.acceleration_mps2 == pytest.approx((30.0 - 29.9) / DT)
    assert cmd.lateral_speed_mps == -LIMITS.max_lateral_speed_mps
    slow = _obs(ego_speed=0.2)
    assert apply_limits(Command(-50.0, 0.0), slow, LIMITS).acceleration_mps2 == (
        pytest.approx(-2.0)
    )  # never below zero speed
    with pytest.raises(ValueError, match="non-finite"):
        apply_limits(Command(float("nan"), 0.0), obs, LIMITS)


def test_lane_gaps_find_leaders_and_followers():
    obs = _obs(
        ego_x=100.0,
        cars=[(130.0, 2, 20.0), (160.0, 2, 20.0), (90.0, 3, 22.0), (300.0, 4, 20.0)],
    )
    gaps = lane_gaps(obs)
    assert gaps.ahead_m[2] == pytest.approx(25.0)  # 130 - 2.5 - (100 + 2.5)
    assert gaps.ahead_index[2] == 0
    assert gaps.behind_m[3] == pytest.approx(5.0)  # 97.5 - 92.5
    assert gaps.behind_speed_mps[3] == 22.0
    assert np.isinf(gaps.ahead_m[0]) and np.isinf(gaps.behind_m[2])
    assert follow_speed(np.inf, 20.0, 28.0, 1.0, 2.0) == 28.0
    assert follow_speed(22.0, 20.0, 28.0, 1.0, 2.0) == pytest.approx(20.0)


@pytest.mark.parametrize("style", STYLES)
def test_potential_force_is_the_negative_gradient(style, rng):
    params = POTENTIAL_STYLES[style]
    cars = [
        (float(rng.uniform(-40, 60)), int(rng.integers(0, N_LANES)), 20.0)
        for _ in range(6)
    ]
    for _ in range(5):
        y = float(rng.uniform(0.5, ROAD.width_m - 0.5))
        obs = _obs(ego_x=0.0, ego_y=y, cars=cars)
        fx, fy = potential_force(obs, params)
        h = 1e-5
        gx = potential_value(obs, params, h, y) - potential_value(obs, params, -h, y)
        gy = potential_value(obs, params, 0.0, y + h) - potential_value(
            obs, params, 0.0, y - h
        )
        assert fx == pytest.approx(-gx / (2 * h), rel=1e-4, abs=1e-4)
        assert fy == pytest.approx(-gy / (2 * h), rel=1e-4, abs=1e-4)


@pytest.mark.parametrize("family", ["rule", "potential"])
@pytest.mark.parametrize("style", STYLES)
def test_commands_stay_within_limits_and_are_seeded(family, style, rng):
    observations = [
        _obs(
            ego_x=float(rng.uniform(0, 500)),
            ego_y=float(rng.uniform(1, 15)),
            ego_speed=float(rng.uniform(0, 30)),
            cars=[
                (float(rng.uniform(0, 600)), int(rng.integers(0, N_LANES)), 20.0)
                for _ in range(8)
            ],
        )
        for _ in range(30)
    ]
    runs = []
    for seed in (1, 1, 2):
        controller = make_controller(family, style, np.random.default_rng(seed), LIMITS)
        cmds = [controller.act(obs) for obs in observations]
        for obs, cmd in zip(observations, cmds, strict=True):
            assert abs(cmd.lateral_speed_mps) <= LIMITS.max_lateral_speed_mps + 1e-9
            assert -LIMITS.max_decel_mps2 - 1e-9 <= cmd.acceleration_mps2
            assert cmd.acceleration_mps2 <= LIMITS.max_accel_mps2 + 1e-9
            assert 0 <= obs.ego.speed_mps + cmd.acceleration_mps2 * DT <= 30.0 + 1e-9
        runs.append([(c.acceleration_mps2, c.lateral_speed_mps) for c in cmds])
    assert runs[0] == runs[1]
    assert runs[0] != runs[2]


def test_rule_aggressive_overtakes_and_cuts_in_close():
    controller = make_controller("rule", "aggressive", np.random.default_rng(0), LIMITS)
    xs, ys, car_xs = _simulate(controller, [(40.0, 2, 20.0)], seconds=20.0)
    lane = ROAD.lane_of(ys)
    assert (lane != 2).any(), "it left its lane to overtake"
    back = np.flatnonzero((lane == 2) & (xs > car_xs[:, 0]))
    assert len(back), "it returned to the lane of the car it overtook"
    k = back[0]
    gap = (xs[k] - HALF_LENGTH_M) - (car_xs[k, 0] + HALF_LENGTH_M)
    assert 0 < gap < 15.0


def test_rule_evasive_does_not_cut_in_and_passive_stays_behind():
    cars = [(40.0, 2, 20.0)]
    evasive = make_controller("rule", "evasive", np.random.default_rng(0), LIMITS)
    xs, ys, car_xs = _simulate(evasive, cars, seconds=20.0)
    lane = ROAD.lane_of(ys)
    ahead = xs > car_xs[:, 0]
    assert ahead[-1], "the evasive driver passes a slower car"
    assert not np.any(ahead & (lane == 2)), "it never returns in front of it"
    passive = make_controller("rule", "passive", np.random.default_rng(0), LIMITS)
    xs, ys, car_xs = _simulate(passive, cars, seconds=8.0)
    assert np.all(ROAD.lane_of(ys) == 2)
    gap = car_xs[:, 0] - xs - VEHICLE_LENGTH_M
    assert gap.min() > 10.0
    assert np.all(xs < car_xs[:, 0])


def test_potential_styles_keep_different_distances():
    cars = [(60.0, 2, 20.0), (120.0, 1, 20.0), (150.0, 3, 20.0)]
    closest = {}
    for style in ("aggressive", "evasive"):
        controller = make_controller(
            "potential", style, np.random.default_rng(3), LIMITS
        )
        xs, ys, car_xs = _simulate(controller, cars, seconds=25.0)
        assert np.all((ys > 0) & (ys < ROAD.width_m)), "stays on the road"
        car_ys = np.array([ROAD.lane_center(c[1]) for c in cars])
        dist = np.hypot(car_xs - xs[:, None], car_ys[None, :] - ys[:, None])
        closest[style] = dist.min()
    assert closest["aggressive"] < closest["evasive"]


def test_unknown_names_are_rejected(rng):
    with pytest.raises(ValueError, match="unknown controller"):
        make_controller("neural", "aggressive", rng)
    with pytest.raises(ValueError, match="unknown rule-based style"):
        make_controller("rule", "reckless", rng)
    with pytest.raises(ValueError, match="unknown potential-field style"):
        make_controller("potential", "reckless", rng)
    with pytest.raises(ValueError, match="cannot import"):
        make_controller("no.such.module:factory", "aggressive", rng)


# ---------------------------------------------------------------------------
# controllers of your own: "module:attribute" and "file.py:attribute"

OWN = """\
from demo_gen.controllers import Command

IMPORTS = []
IMPORTS.append(1)


class Steady:
    styles = ("calm", "brisk")

    def __init__(self, style, rng, limits):
        self.speed = {"calm": 20.0, "brisk": 28.0}[style]

    def act(self, obs):
        return Command(self.speed - obs.ego.speed_mps, 0.0)


def undeclared(style, rng, limits):
    return Steady("calm", rng, limits)


undeclared_styles = Steady
"""


def _own_file(tmp_path, styles: str | None = None):
    text = OWN if styles is None else OWN.replace('("calm", "brisk")', styles)
    path = tmp_path / "own.py"
    path.write_text(text)
    return path


def test_own_controller_from_a_file_declares_its_styles(tmp_path, rng):
    spec = f"{_own_file(tmp_path)}:Steady"
    assert controller_styles(spec) == ("calm", "brisk")
    controller = make_controller(spec, "brisk", rng, LIMITS)
    assert controller.act(_obs(ego_speed=25.0)).acceleration_mps2 == 3.0
    # imported once per process, however often it is named
    module = sys.modules[resolve_factory(spec).__module__]
    resolve_factory(spec)
    make_controller(spec, "calm", rng, LIMITS)
    assert module.IMPORTS == [1]
    # a factory that declares no styles drives the built-in ones
    assert controller_styles(f"{_own_file(tmp_path)}:undeclared") == STYLES
    assert controller_styles("demo_gen.controllers.testing:flaky") == STYLES
    assert controller_styles("rule") == STYLES


@pytest.mark.parametrize(
    "styles",
    ['("calm", "calm")', "()", '"calm"', '("two words",)', '("a/b",)', "(1, 2)"],
)
def test_bad_style_declarations_are_one_line(styles, tmp_path):
    spec = f"{_own_file(tmp_path, styles)}:Steady"
    with pytest.raises(ValueError, match="styles must be a non-empty tuple") as exc:
        controller_styles(spec)
    assert "\n" not in str(exc.value)


def test_a_controller_file_that_fails_to_import_is_one_line(tmp_path):
    broken = tmp_path / "broken.py"
    broken.write_text("def oops(:\n")
    with pytest.raises(ValueError, match=r"cannot import controller .*SyntaxError"):
        resolve_factory(f"{broken}:oops")
    with pytest.raises(ValueError, match="cannot import controller .*AttributeError"):
        resolve_factory(f"{_own_file(tmp_path)}:Nothing")
    with pytest.raises(
        ValueError,
        match=r"unknown style .aggressive. for .* \(choose from calm, brisk\)",
    ):
        GenerateConfig(controller=f"{_own_file(tmp_path)}:Steady")
    config = GenerateConfig(
        controller=f"{_own_file(tmp_path)}:Steady", styles=("brisk", "calm")
    )
    assert config.styles == ("brisk", "calm")
