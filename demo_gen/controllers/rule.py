"""Rule-based ego controllers: aggressive, evasive and passive.

Each controller is a small state machine over the lane gaps of
:func:`demo_gen.controllers._geometry.lane_gaps`; it picks a target lane and a
target speed and tracks them with :func:`demo_gen.controllers.base.track`.

Variability (the paper's 0.95 action success): each episode draws its
parameters around the nominal values (``jitter``, a relative spread), and at
each step the controller repeats its previous command with probability
``slip_probability`` instead of computing a new one.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from demo_gen.controllers._geometry import follow_speed, lane_gaps
from demo_gen.controllers.base import (
    Command,
    Observation,
    VehicleLimits,
    jittered,
    track,
)

#: Parameters that are never jittered (probabilities, counts).
_NO_JITTER = frozenset({"slip_probability", "jitter", "return_after_pass"})

# Constants of every style (the per-style ones are :data:`RULE_STYLES`).
#: A leader is slow when it drives below the desired speed minus this [m/s].
SLOW_LEADER_MARGIN_MPS = 1.0
#: A lane offers more room with this much more gap ahead than the own one [m].
MORE_ROOM_MARGIN_M = 10.0
#: Gaps ahead are capped at this to rank the overtaking sides [m].
RANKING_GAP_CAP_M = 1e6
#: The ego is settled in its target lane within this lateral offset [m]
#: (plus its ``side_clearance_m``); it decides only when settled.
SETTLED_OFFSET_M = 0.4
#: Evasive lane choice: weight of the gap behind in a lane's clearance [-].
BEHIND_CLEARANCE_WEIGHT = 1.5
#: Time constant of the lateral tracking [s].
LATERAL_TIME_CONSTANT_S = 0.6
#: A vehicle is alongside within this many ego lengths along x ...
ALONGSIDE_EGO_LENGTHS = 2.0
#: ... plus this [m].
ALONGSIDE_MARGIN_M = 10.0


@dataclass(frozen=True)
class RuleParams:
    """Parameters of a rule-based controller (units in brackets).

    Attributes:
        desired_speed_mps: cruising speed [m/s] (capped by the ego's top speed).
        headway_s: time headway kept behind a leader [s].
        standstill_gap_m: gap kept behind a stopped leader [m].
        lookahead_m: a slower leader closer than this (bumper to bumper) starts an
            overtaking manoeuvre [m].
        accept_ahead_m: smallest gap ahead in the lane moved into [m].
        accept_behind_m: smallest gap behind in the lane moved into [m].
        cut_in_gap_m: after passing, the ego returns in front of the overtaken
            car once its rear is this far ahead of the car's front [m].
        return_after_pass: whether the ego returns to its original lane after an
            overtaking (aggressive: yes, cutting in; evasive/passive: no).
        patience_s: time stuck behind a slower leader before overtaking [s]
            (0 = at once).
        lateral_speed_mps: lateral speed of a lane change [m/s].
        clearance_window_m: evasive lane choice: longitudinal range ahead of the
            ego whose vehicles count for a lane's clearance [m] (0 = off).
        lane_switch_margin_m: evasive lane choice: a lane must offer this much more
            clearance than the current one to be chosen [m].
        drop_back_after_s: stuck behind a slower leader this long with no lane
            to move into, the ego slows down to open a gap beside it [s]
            (0 = never; aggressive only).
        drop_back_mps: how much slower than the leader it then drives [m/s].
        side_bonus_m: evasive lane choice: a car in a neighbour lane counts as
            this much farther than one in the lane itself [m].
        lane_cost_m: evasive lane choice: clearance given up per lane crossed [m].
        side_clearance_m: evasive lateral shift away from a vehicle alongside in a
            neighbouring lane [m] (0 = none).
        slip_probability: probability of repeating the previous command [-].
        jitter: relative spread of the per-episode parameter draw [-]
            (each jittered parameter is multiplied by ``U(1 - jitter, 1 + jitter)``).
    """

    desired_speed_mps: float
    headway_s: float
    standstill_gap_m: float
    lookahead_m: float
    accept_ahead_m: float
    accept_behind_m: float
    cut_in_gap_m: float
    return_after_pass: bool
    patience_s: float
    lateral_speed_mps: float
    clearance_window_m: float = 0.0
    lane_switch_margin_m: float = 10.0
    drop_back_after_s: float = 0.0
    drop_back_mps: float = 3.0
    side_bonus_m: float = 20.0
    lane_cost_m: float = 3.0
    side_clearance_m: float = 0.0
    slip_probability: float = 0.05
    jitter: float = 0.1

    def sample(self, rng: np.random.Generator) -> RuleParams:
        """One episode's parameters: each numeric one times ``U(1-j, 1+j)``."""
        return jittered(self, rng, _NO_JITTER)


#: Nominal parameters of each style.
RULE_STYLES: dict[str, RuleParams] = {
    # fast, short headway, small accepted gaps, cuts in close in front of the
    # car it overtook
    "aggressive": RuleParams(
        desired_speed_mps=30.0,
        headway_s=0.6,
        standstill_gap_m=2.0,
        lookahead_m=45.0,
        accept_ahead_m=6.0,
        accept_behind_m=3.0,
        cut_in_gap_m=1.0,
        return_after_pass=True,
        patience_s=0.0,
        lateral_speed_mps=2.5,
        drop_back_after_s=1.5,
    ),
    # keeps as far from the others as it can: picks early the lane with the most
    # clearance, large accepted gaps, never returns in front of a car
    "evasive": RuleParams(
        desired_speed_mps=27.0,
        headway_s=2.0,
        standstill_gap_m=8.0,
        lookahead_m=120.0,
        accept_ahead_m=35.0,
        accept_behind_m=25.0,
        cut_in_gap_m=30.0,
        return_after_pass=False,
        patience_s=0.0,
        lateral_speed_mps=1.5,
        clearance_window_m=150.0,
        lane_switch_margin_m=15.0,
        side_clearance_m=0.5,
    ),
    # keeps its lane and follows; overtakes only after a long wait, never returns
    "passive": RuleParams(
        desired_speed_mps=25.0,
        headway_s=1.8,
        standstill_gap_m=5.0,
        lookahead_m=40.0,
        accept_ahead_m=40.0,
        accept_behind_m=30.0,
        cut_in_gap_m=30.0,
        return_after_pass=False,
        patience_s=12.0,
        lateral_speed_mps=1.0,
    ),
}


class RuleController:
    """Rule-based ego controller of one style (one instance per episode).

    Args:
        style: ``aggressive``, ``evasive`` or ``passive`` (see :data:`RULE_STYLES`).
        rng: generator for the per-episode parameters and the slips.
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
        params: RuleParams | None = None,
    ) -> None:
        if params is None:
            if style not in RULE_STYLES:
                raise ValueError(f"unknown rule-based style {style!r}")
            params = RULE_STYLES[style]
        self.style = style
        self.rng = rng
        self.limits = limits or VehicleLimits()
        self.params = params.sample(rng)
        self._limits = replace(
            self.limits,
            max_lateral_speed_mps=min(
                self.params.lateral_speed_mps, self.limits.max_lateral_speed_mps
            ),
        )
        self._target_lane: int | None = None
        self._return_lane: int | None = None
        self._passing_id: str | None = None
        self._stuck_s = 0.0
        self._last: Command | None = None

    # -- decisions ----------------------------------------------------------------

    def _safe(self, gaps, lane: int, ahead_m: float, behind_m: float) -> bool:
        return bool(gaps.ahead_m[lane] >= ahead_m and gaps.behind_m[lane] >= behind_m)

    def _choose_lane(self, obs: Observation, gaps, lane: int) -> int:
        p, road = self.params, obs.road
        leader_slow = (
            gaps.ahead_m[lane] < p.lookahead_m
            and gaps.ahead_speed_mps[lane]
            < p.desired_speed_mps - SLOW_LEADER_MARGIN_MPS
        )
        if self._passing_id is not None:
            chosen = self._continue_pass(obs, gaps, lane)
            if chosen != lane or not leader_slow:
                return chosen
            # blocked in the passing lane: give the pass up, decide afresh
            self._passing_id = self._return_lane = None
        self._stuck_s = self._stuck_s + obs.dt_s if leader_slow else 0.0
        if p.clearance_window_m > 0:
            best = self._clearest_lane(obs, gaps, lane)
            if best != lane:
                return best
        if leader_slow and self._stuck_s >= p.patience_s:
            better = gaps.ahead_m > gaps.ahead_m[lane] + MORE_ROOM_MARGIN_M
            cands = [c for c in (lane + 1, lane - 1) if 0 <= c < road.n_lanes]
            # the side with more room ahead first; the left one on a tie
            cands.sort(key=lambda c: -min(gaps.ahead_m[c], RANKING_GAP_CAP_M))
            for cand in cands:
                beyond = cand + (cand - lane)
                # a lane with room ahead, or one on the way to such a lane
                leads_on = better[cand] or (
                    0 <= beyond < road.n_lanes and better[beyond]
                )
                if leads_on and self._safe(
                    gaps, cand, p.accept_ahead_m, p.accept_behind_m
                ):
                    if p.return_after_pass and gaps.ahead_index[lane] >= 0:
                        j = int(gaps.ahead_index[lane])
                        self._passing_id = obs.others.vehicle_ids[j]
                        self._return_lane = lane
                    self._stuck_s = 0.0
                    return cand
        return lane

    def _continue_pass(self, obs: Observation, gaps, lane: int) -> int:
        p, others = self.params, obs.others
        ids = others.vehicle_ids
        if self._passing_id not in ids:
            self._passing_id = self._return_lane = None
            return lane
        j = ids.index(self._passing_id)
        margin = (obs.ego.x_m - obs.ego.length_m / 2) - (
            others.x_m[j] + others.length_m[j] / 2
        )
        ret = self._return_lane
        if margin >= p.cut_in_gap_m and ret is not None:
            if gaps.ahead_m[ret] >= p.accept_ahead_m:
                self._passing_id = self._return_lane = None
                return ret
        return lane

    def _clearest_lane(self, obs: Observation, gaps, lane: int) -> int:
        """Evasive: the next lane toward the lane with clearly the most clearance.

        A lane's clearance is the smaller of its own (gap ahead,
        :data:`BEHIND_CLEARANCE_WEIGHT` x gap behind, capped at
        ``clearance_window_m``) and that of its neighbour lanes plus
        ``side_bonus_m`` (a car alongside also counts); each lane to cross costs
        ``lane_cost_m``. The move happens only if the next lane is safe to enter.
        """
        p, n_lanes = self.params, obs.road.n_lanes
        window = p.clearance_window_m
        own = np.minimum(
            np.minimum(gaps.ahead_m, window),
            BEHIND_CLEARANCE_WEIGHT * np.minimum(gaps.behind_m, window),
        )
        padded = np.concatenate([[window], own, [window]])
        side = np.minimum(padded[:-2], padded[2:]) + p.side_bonus_m
        clearance = np.minimum(own, side)
        score = clearance - p.lane_cost_m * np.abs(np.arange(n_lanes) - lane)
        best = int(np.argmax(score))
        if best == lane or clearance[best] < clearance[lane] + p.lane_switch_margin_m:
            return lane
        step = lane + int(np.sign(best - lane))
        if self._safe(gaps, step, p.accept_ahead_m, p.accept_behind_m):
            return step
        return lane

    # -- the step -------------------------------------------------------------------

    def act(self, obs: Observation) -> Command:
        """Command for this step (see the module docstring)."""
        p, road, ego = self.params, obs.road, obs.ego
        if self._last is not None and self.rng.random() < p.slip_probability:
            return self._last
        gaps = lane_gaps(obs)
        lane = int(road.lane_of(ego.y_m))
        if self._target_lane is None:
            self._target_lane = lane
        offset = abs(ego.y_m - float(road.lane_center(self._target_lane)))
        settled = offset < SETTLED_OFFSET_M + p.side_clearance_m
        if settled:  # decide only once the last lane change is done
            self._target_lane = self._choose_lane(obs, gaps, self._target_lane)
        target = self._target_lane
        # follow the nearest leader of the lanes the ego occupies or enters
        lanes = {lane, target}
        speed = min(p.desired_speed_mps, self.limits.max_speed_mps)
        for k in lanes:
            speed = min(
                speed,
                follow_speed(
                    gaps.ahead_m[k],
                    gaps.ahead_speed_mps[k],
                    speed,
                    p.headway_s,
                    p.standstill_gap_m,
                ),
            )
        if (
            p.drop_back_after_s > 0
            and target == lane
            and self._stuck_s > p.drop_back_after_s
        ):
            speed = min(speed, gaps.ahead_speed_mps[lane] - p.drop_back_mps)
        target_y = float(road.lane_center(target))
        if p.side_clearance_m > 0 and len(obs.others):
            target_y += self._side_shift(obs, target)
        cmd = track(
            obs,
            speed,
            target_y,
            self._limits,
            lateral_time_constant_s=LATERAL_TIME_CONSTANT_S,
        )
        self._last = cmd
        return cmd

    def _side_shift(self, obs: Observation, lane: int) -> float:
        """Lateral shift [m] away from vehicles alongside in neighbouring lanes."""
        others, ego, road = obs.others, obs.ego, obs.road
        near = (
            np.abs(others.x_m - ego.x_m)
            < ALONGSIDE_EGO_LENGTHS * ego.length_m + ALONGSIDE_MARGIN_M
        )
        shift = 0.0
        if np.any(near & (others.lane == lane + 1)):
            shift -= self.params.side_clearance_m
        if np.any(near & (others.lane == lane - 1)):
            shift += self.params.side_clearance_m
        half = road.lane_width_m / 2 - ego.width_m / 2
        return float(np.clip(shift, -half, half))
