"""Ego controllers: simulator-independent, one family per module.

Families: ``rule`` (:mod:`demo_gen.controllers.rule`) and ``potential``
(:mod:`demo_gen.controllers.potential`), each with the styles
``aggressive``, ``evasive`` and ``passive``.

The registry maps a family name to a factory ``(style, rng, limits) -> Controller``.
:func:`make_controller` also accepts ``"module:attribute"`` for a factory defined
elsewhere (importable in worker processes); this is the documented hook the tests
use to inject a failing controller (:mod:`demo_gen.controllers.testing`).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable

import numpy as np

from demo_gen.controllers.base import (
    Command,
    Controller,
    Observation,
    Others,
    Road,
    VehicleLimits,
    VehicleState,
    apply_limits,
    track,
)
from demo_gen.controllers.potential import (
    POTENTIAL_STYLES,
    PotentialFieldController,
    PotentialParams,
)
from demo_gen.controllers.rule import RULE_STYLES, RuleController, RuleParams

Factory = Callable[[str, np.random.Generator, VehicleLimits], Controller]

#: Styles every built-in family provides.
STYLES: tuple[str, ...] = ("aggressive", "evasive", "passive")

CONTROLLERS: dict[str, Factory] = {
    "rule": lambda style, rng, limits: RuleController(style, rng, limits),
    "potential": lambda style, rng, limits: PotentialFieldController(
        style, rng, limits
    ),
}


def resolve_factory(name: str) -> Factory:
    """The factory of a family name or ``"module:attribute"``.

    Raises:
        ValueError: unknown name or an attribute that cannot be imported.
    """
    if name in CONTROLLERS:
        return CONTROLLERS[name]
    if ":" in name:
        module, _, attr = name.partition(":")
        try:
            return getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as exc:
            raise ValueError(
                f"cannot import controller factory {name!r}: {exc}"
            ) from exc
    raise ValueError(
        f"unknown controller {name!r} (choose from {', '.join(sorted(CONTROLLERS))})"
    )


def make_controller(
    name: str, style: str, rng: np.random.Generator, limits: VehicleLimits | None = None
) -> Controller:
    """Build a controller of family ``name`` and ``style`` for one episode.

    Args:
        name: family (``rule``, ``potential``) or ``"module:attribute"``.
        style: style name.
        rng: the episode's controller generator.
        limits: the ego's limits (default :class:`VehicleLimits`).

    Raises:
        ValueError: unknown family or style.
    """
    return resolve_factory(name)(style, rng, limits or VehicleLimits())


__all__ = [
    "CONTROLLERS",
    "POTENTIAL_STYLES",
    "RULE_STYLES",
    "STYLES",
    "Command",
    "Controller",
    "Observation",
    "Others",
    "PotentialFieldController",
    "PotentialParams",
    "Road",
    "RuleController",
    "RuleParams",
    "VehicleLimits",
    "VehicleState",
    "apply_limits",
    "make_controller",
    "resolve_factory",
    "track",
]
