"""Test hooks: controllers that fail, crash or dawdle on purpose (fault tests).

Pass ``controller="demo_gen.controllers.testing:flaky"`` (or ``crashing``,
``sleepy``, ``straight_ahead``, ``recording``) to :func:`demo_gen.batch.generate`
or ``bcirl generate --controller`` (controllers of your own:
:mod:`demo_gen.controllers.base`). None declares styles, so each drives the
built-in ones.
"""

from __future__ import annotations

import os
import signal
import time

import numpy as np

from demo_gen.controllers.base import Command, Observation, VehicleLimits
from demo_gen.controllers.rule import RuleController

#: Step at which a failing controller raises.
FAIL_AT_STEP = 5
#: Style whose episodes always fail under :func:`flaky`.
FAILING_STYLE = "evasive"


class InjectedFault(RuntimeError):
    """The error a :class:`RaisingController` raises."""


class RaisingController:
    """Drives like a rule-based controller, then raises at step ``fail_at_step``."""

    def __init__(
        self,
        style: str,
        rng: np.random.Generator,
        limits: VehicleLimits,
        fail_at_step: int = FAIL_AT_STEP,
    ) -> None:
        self.inner = RuleController(style, rng, limits)
        self.fail_at_step = fail_at_step
        self.steps = 0

    def act(self, obs: Observation) -> Command:
        """The rule-based command, or :class:`InjectedFault` at the failing step."""
        self.steps += 1
        if self.steps >= self.fail_at_step:
            raise InjectedFault(f"injected fault at step {self.steps}")
        return self.inner.act(obs)


def flaky(style: str, rng: np.random.Generator, limits: VehicleLimits):
    """Factory: episodes of :data:`FAILING_STYLE` raise, the others drive normally."""
    if style == FAILING_STYLE:
        return RaisingController(style, rng, limits)
    return RuleController(style, rng, limits)


class StraightAhead:
    """Drives at top speed straight along its lane, blind to the other cars."""

    def __init__(
        self, style: str, rng: np.random.Generator, limits: VehicleLimits
    ) -> None:
        self.limits = limits

    def act(self, obs: Observation) -> Command:
        """Full acceleration, no lateral motion."""
        return Command(self.limits.max_accel_mps2, 0.0)


def straight_ahead(style: str, rng: np.random.Generator, limits: VehicleLimits):
    """Factory of :class:`StraightAhead` (collides with every car in its lane)."""
    return StraightAhead(style, rng, limits)


class ProcessKiller:
    """Drives like a rule-based controller, then kills its own process (SIGKILL).

    Stands for a simulator that crashes its worker process (a segfault).
    """

    def __init__(
        self,
        style: str,
        rng: np.random.Generator,
        limits: VehicleLimits,
        fail_at_step: int = FAIL_AT_STEP,
    ) -> None:
        self.inner = RuleController(style, rng, limits)
        self.fail_at_step = fail_at_step
        self.steps = 0

    def act(self, obs: Observation) -> Command:
        """The rule-based command; at the failing step the process is killed."""
        self.steps += 1
        if self.steps >= self.fail_at_step:
            os.kill(os.getpid(), signal.SIGKILL)
        return self.inner.act(obs)


def crashing(style: str, rng: np.random.Generator, limits: VehicleLimits):
    """Factory: episodes of :data:`FAILING_STYLE` kill their worker process."""
    if style == FAILING_STYLE:
        return ProcessKiller(style, rng, limits)
    return RuleController(style, rng, limits)


#: Wall-clock time a :class:`Sleepy` controller waits at every step [s].
SLOW_STEP_S = 0.02


class Sleepy:
    """Drives like a rule-based controller, waiting :data:`SLOW_STEP_S` a step.

    Makes an episode last seconds of wall-clock time, so that a test can
    interrupt or kill a batch while its episodes run.
    """

    def __init__(
        self, style: str, rng: np.random.Generator, limits: VehicleLimits
    ) -> None:
        self.inner = RuleController(style, rng, limits)

    def act(self, obs: Observation) -> Command:
        """The rule-based command, after :data:`SLOW_STEP_S`."""
        time.sleep(SLOW_STEP_S)
        return self.inner.act(obs)


def sleepy(style: str, rng: np.random.Generator, limits: VehicleLimits):
    """Factory of :class:`Sleepy`."""
    return Sleepy(style, rng, limits)


#: The process ids that built a :func:`recording` controller, in order (in the
#: process that built it: a worker's list goes with the worker).
BUILDER_PIDS: list[int] = []


def recording(style: str, rng: np.random.Generator, limits: VehicleLimits):
    """Factory of :class:`RuleController` that records the building process's id."""
    BUILDER_PIDS.append(os.getpid())
    return RuleController(style, rng, limits)
