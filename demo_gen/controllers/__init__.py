"""Ego controllers: simulator-independent, one family per module.

Families: ``rule`` (:mod:`demo_gen.controllers.rule`) and ``potential``
(:mod:`demo_gen.controllers.potential`), each with the styles
``aggressive``, ``evasive`` and ``passive``.

The registry maps a family name to a factory ``(style, rng, limits) -> Controller``.
A controller of your own is named ``"module:attribute"`` (an importable module)
or ``"path/to/file.py:attribute"`` (a file, imported by its path), wherever a
family name is taken (``bcirl generate --controller``,
:class:`demo_gen.batch.GenerateConfig`); the attribute is a factory that may
declare its own style names. The protocol is in :mod:`demo_gen.controllers.base`;
:func:`resolve_factory` finds a factory, :func:`controller_styles` its styles.
:mod:`demo_gen.controllers.testing` holds the fault tests' controllers, and
``examples/my_controller.py`` a minimal one.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import re
import sys
from collections.abc import Callable
from pathlib import Path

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


#: What a style name may hold (it becomes part of every episode id).
STYLE_NAME = re.compile(r"[A-Za-z0-9_.-]+")
#: Prefix of the module name under which a controller file is imported.
FILE_MODULE_PREFIX = "_bcirl_controller_"


def _unknown(name: str) -> ValueError:
    return ValueError(
        f"unknown controller {name!r} (choose from {', '.join(sorted(CONTROLLERS))}, "
        "or name your own as MODULE:ATTRIBUTE or FILE.py:ATTRIBUTE)"
    )


def _import_file(path: str) -> object:
    """The module of a controller file, imported once per process by its path."""
    file = Path(path).resolve()
    if not file.is_file():
        raise ImportError(f"no file {path}")
    digest = hashlib.sha1(str(file).encode()).hexdigest()[:16]
    module_name = FILE_MODULE_PREFIX + digest
    if module_name in sys.modules:
        return sys.modules[module_name]
    spec = importlib.util.spec_from_file_location(module_name, file)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[module_name] = module  # before it runs, as an import does
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[module_name]
        raise
    return module


def resolve_factory(name: str) -> Factory:
    """The factory of a family name, ``"module:attribute"`` or ``"file.py:attribute"``.

    Raises:
        ValueError: unknown name, a module or attribute that cannot be imported,
            or an attribute that is not callable (one line).
    """
    if name in CONTROLLERS:
        return CONTROLLERS[name]
    module_name, sep, attr = str(name).rpartition(":")
    if not sep or not module_name or not attr:
        raise _unknown(name)
    try:
        if module_name.endswith(".py"):
            module = _import_file(module_name)
        else:
            module = importlib.import_module(module_name)
        factory = getattr(module, attr)
    except Exception as exc:  # the user's module may raise anything at import
        lines = str(exc).strip().splitlines()
        detail = f"{type(exc).__name__}: {lines[0] if lines else ''}".rstrip(": ")
        raise ValueError(f"cannot import controller {name!r}: {detail}") from exc
    if not callable(factory):
        raise ValueError(
            f"controller {name!r} is not callable: it must be a factory "
            "(style, rng, limits) -> controller, e.g. a class"
        )
    return factory


def controller_styles(name: str) -> tuple[str, ...]:
    """The style names a controller (family or ``"module:attribute"``) drives.

    A built-in family drives :data:`STYLES`. A factory of your own declares its
    styles as its attribute ``styles`` (a tuple of names of letters, digits,
    ``_``, ``.`` and ``-``); one that declares none drives :data:`STYLES`.

    Raises:
        ValueError: what :func:`resolve_factory` raises, or a ``styles``
            attribute that is not a non-empty tuple of distinct such names.
    """
    factory = resolve_factory(name)
    if name in CONTROLLERS:
        return STYLES
    declared = getattr(factory, "styles", None)
    if declared is None:
        return STYLES
    if (
        isinstance(declared, str)
        or not isinstance(declared, (tuple, list))
        or not declared
        or not all(isinstance(s, str) and STYLE_NAME.fullmatch(s) for s in declared)
        or len(set(declared)) != len(declared)
    ):
        raise ValueError(
            f"controller {name!r}: styles must be a non-empty tuple of distinct "
            f"names of letters, digits, '_', '.' and '-', got {declared!r}"
        )
    return tuple(declared)


def make_controller(
    name: str, style: str, rng: np.random.Generator, limits: VehicleLimits | None = None
) -> Controller:
    """Build a controller of family ``name`` and ``style`` for one episode.

    Args:
        name: family (``rule``, ``potential``), ``"module:attribute"`` or
            ``"file.py:attribute"``.
        style: style name (one of :func:`controller_styles`; a factory of your
            own checks it).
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
    "controller_styles",
    "make_controller",
    "resolve_factory",
    "track",
]
