"""The two named compositions of the prescribed-time controller (:mod:`ptpin.registry`).

- ``ptc``: the default variant (the arrival blend, :data:`~ptpin.constraints.DEFAULT_VARIANT`)
  with full model compensation and bounds from the URDF
  (:func:`~ptpin.constraints.tracking_params`): the arrival, a linear ESO, the
  bandwidth-tuned barrier law and the limit governor.
- ``ptc-paper``: the paper's laws (3)-(22) (``variant="paper"``), also with full
  compensation: the PTESO (10) and barrier backstepping with the rho(t) schedule.

Both run the class :class:`~ptpin.controllers.prescribed_time.PrescribedTimeController`;
this module only declares them, so that the class does not depend on the URDF
defaults or on the registry.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from ..constraints import tracking_params
from ..errors import ConfigurationError
from ..registry import ControllerSpec, linearised_values, register
from ..robot import Robot
from .prescribed_time import PrescribedTimeController, PrescribedTimeParams

__all__: list[str] = []


def _resolve(name: str) -> Callable[..., PrescribedTimeParams]:
    """``ptc``: the default variant (:data:`~ptpin.constraints.DEFAULT_VARIANT`, the arrival
    blend) with full model compensation and bounds from the URDF
    (:func:`~ptpin.constraints.tracking_params`); ``ptc-paper``: the paper's laws (3)-(22)
    (``variant="paper"``), also with full compensation."""

    def resolve(robot: Robot, dt: float, **params: Any) -> PrescribedTimeParams:
        options = {"compensation": "full", **params}
        if name == "ptc-paper" and options.setdefault("variant", "paper") != "paper":
            raise ConfigurationError(
                f"controller 'ptc-paper' is the paper's laws (variant 'paper'), got "
                f"variant {options['variant']!r}; use controller 'ptc' for the other variants"
            )
        return tracking_params(robot, dt=dt, **options)

    return resolve


def _build(name: str) -> Callable[..., PrescribedTimeController]:
    """The controller of :func:`_resolve`'s parameters."""

    def build(robot: Robot, dt: float, **params: Any) -> PrescribedTimeController:
        return PrescribedTimeController(robot, _resolve(name)(robot, dt, **params), dt=dt)

    return build


def _batch(robot: Robot, dt: float, params: list[PrescribedTimeParams]) -> PrescribedTimeController:
    """One controller of a batch of ``len(params)`` items (sets that differ in gains only)."""
    return PrescribedTimeController(robot, params, dt=dt, batch=len(params))


def _tuner(name: str) -> Callable[..., tuple]:
    def tune(robot: Robot, omega: float, dt: float, k_o: float, zeta: float) -> tuple:
        ctrl = _build(name)(robot, dt, bandwidth=omega, damping=zeta, observer_ratio=k_o)
        return ctrl, linearised_values(ctrl)

    return tune


register(
    ControllerSpec(
        name="ptc", rank=0,
        summary="prescribed-time controller: arrival blend, ESO, barrier law, governor",
        parts={"shaping": "arrival", "observer": "eso", "law": "barrier", "governor": "on"},
        cls=PrescribedTimeController, params=PrescribedTimeParams, build=_build("ptc"),
        tune=_tuner("ptc"), default_bandwidth=None, compiled="ptc", composes=True,
        resolve=_resolve("ptc"), batch=_batch,
    )
)  # fmt: skip
register(
    ControllerSpec(
        name="ptc-paper", rank=1,
        summary="the paper's laws (3)-(22): PTESO, barrier backstepping with rho(t)",
        parts={"shaping": "none", "observer": "pteso", "law": "barrier-paper", "governor": "off"},
        cls=PrescribedTimeController, params=PrescribedTimeParams, build=_build("ptc-paper"),
        tune=_tuner("ptc-paper"), default_bandwidth=None, compiled="ptc", composes=True,
        resolve=_resolve("ptc-paper"), batch=_batch,
    )
)  # fmt: skip
