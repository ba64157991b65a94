"""The named controllers: one declaration each (issue 21).

A :class:`ControllerSpec` says everything the package needs to know of a
controller it offers by name: its parts (:mod:`ptpin.composition`), its class
and parameter dataclass, how to build it from keyword parameters, how to tune
it to one closed-loop bandwidth (``evaluation.md``, "Matching"), its own
default bandwidth and the compiled kernel's kind that runs it (if any).
:func:`ptpin.tracking.make_controller`, :func:`ptpin.matching.tune`,
:mod:`ptpin.evaluation` (``compare``), the compiled loop's
:func:`~ptpin._fast.controller_layouts.kind_of` and the CLI read it.

Each declaration sits in the controller's own module, registered when the
module is imported (:func:`register`). :mod:`ptpin.controllers` imports every
module of its folder, and ``import ptpin`` imports it, so the registry is full
before anything reads it, and adding a controller is one file there. The
registry itself imports no controller (no import circle through it).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from .errors import ConfigurationError, UnknownNameError

__all__ = [
    "ControllerSpec",
    "builder",
    "linearised_values",
    "names",
    "register",
    "spec",
    "specs",
    "tuned_values",
]

NAN = float("nan")


def tuned_values(omega: float, zeta: float, k_o: float, kp: float, kd: float) -> dict[str, float]:
    """The tuned values a comparison reports: omega [rad/s], zeta, k_o, kp [1/s²], kd [1/s]
    (nan where a controller has no such value)."""
    return {"omega": omega, "zeta": zeta, "k_o": k_o, "kp": kp, "kd": kd}


def linearised_values(ctrl: Any) -> dict[str, float]:
    """A prescribed-time controller's tuned values, read back from its
    linearised loop after T (the largest over joints): omega [rad/s] = its
    omega_n, zeta, k_o (its ``observer_ratio`` where the blend's linear ESO
    runs; for a PTESO (either variant) kept linear after t_F, its bandwidth there over
    the loop's, :func:`~ptpin.observer.after_t_F_bandwidth`; nan in its sign phase),
    kp [1/s²], kd [1/s]."""
    import numpy as np

    from .observer import PTESOParams, after_t_F_bandwidth

    lin = ctrl.linearised_gains()
    ko = float(ctrl.params.observer_ratio) if ctrl.params.variant == "blend" else NAN
    obs = ctrl.observer_params
    if isinstance(obs, PTESOParams):  # the paper's, or one asked for in the blend
        ko = after_t_F_bandwidth(obs, ctrl.w_max) / float(np.max(ctrl.gains.bandwidth))
    omega, zeta = float(np.max(lin.omega_n)), float(np.max(lin.zeta))
    return tuned_values(omega, zeta, ko, float(np.max(lin.kp)), float(np.max(lin.kd)))


def builder(cls: type, params: type) -> Callable[..., Any]:
    """The build ``(robot, dt, **kw) -> cls(robot, params(**kw), dt=dt)`` of a controller
    whose keyword parameters are its parameter dataclass's."""

    def build(robot: Any, dt: float, **kw: Any) -> Any:
        return cls(robot, params(**kw), dt=dt)

    return build


@dataclass(frozen=True, kw_only=True)
class ControllerSpec:
    """One named controller.

    Attributes:
        name: Its name (``ptpin track --controller``).
        rank: Its place in :func:`names` (the reference controller first).
        summary: One line for listings.
        parts: Reference shaping, observer, feedback law and governor, by name.
        cls: Its class (the compiled kernel's kind is looked up by it).
        params: Its parameter dataclass.
        build: ``(robot, dt, **params)`` -> the controller.
        tune: (robot, omega, dt, k_o, zeta) -> (controller, tuned values,
            :func:`tuned_values`) at closed-loop bandwidth omega [rad/s].
        default_bandwidth: Its own default omega [rad/s]; ``None``: its own design.
        compiled: The compiled kernel's kind that runs it
            (:data:`ptpin._fast.controller_layouts.KINDS`), ``None`` if none.
        composes: Whether it composes the arrival and the governor itself (its
            parameters ``arrival``, ``governor``); otherwise they wrap it
            (:func:`ptpin.composition.with_parts`).
        resolve: ``(robot, dt, **params)`` -> the parameter set :attr:`build` gives
            the class (what :func:`ptpin.check_feasibility` reads), ``None`` if the
            package has no check for it.
        batch: ``(robot, dt, [parameter sets])`` -> one controller of a batch of that
            many items (:mod:`ptpin.batch`), ``None`` if it has none.
    """

    name: str
    rank: int
    summary: str
    parts: Mapping[str, str]
    cls: type
    params: type
    build: Callable[..., Any]
    tune: Callable[..., tuple[Any, dict[str, float]]]
    default_bandwidth: float | None = None
    compiled: str | None = None
    composes: bool = False
    resolve: Callable[..., Any] | None = None
    batch: Callable[..., Any] | None = None

    def __post_init__(self) -> None:
        if set(self.parts) != {"shaping", "observer", "law", "governor"}:
            raise ConfigurationError(
                f"controller {self.name!r}: parts must name shaping, observer, law and "
                f"governor, got {sorted(self.parts)}"
            )
        if self.default_bandwidth is not None and not (
            math.isfinite(self.default_bandwidth) and self.default_bandwidth > 0
        ):
            raise ConfigurationError(
                f"controller {self.name!r}: default_bandwidth must be > 0 rad/s or None, "
                f"got {self.default_bandwidth!r}"
            )


_REGISTRY: dict[str, ControllerSpec] = {}


def register(s: ControllerSpec) -> ControllerSpec:
    """Declare a named controller (a module's import does it once; a second declaration
    of the same name from another class is refused)."""
    old = _REGISTRY.get(s.name)
    if old is not None and old.cls.__qualname__ != s.cls.__qualname__:
        raise ConfigurationError(
            f"controller {s.name!r} is declared twice ({old.cls.__name__}, {s.cls.__name__})"
        )
    _REGISTRY[s.name] = s
    return s


def specs() -> tuple[ControllerSpec, ...]:
    """Every declaration, in :attr:`ControllerSpec.rank` order."""
    return tuple(sorted(_REGISTRY.values(), key=lambda s: (s.rank, s.name)))


def names() -> tuple[str, ...]:
    """The controllers by name, in rank order."""
    return tuple(s.name for s in specs())


def spec(name: str) -> ControllerSpec:
    """The declaration of ``name``.

    Raises:
        UnknownNameError: No controller of that name.
    """
    if name not in _REGISTRY:
        raise UnknownNameError("controller", str(name), names())
    return _REGISTRY[name]
