"""The three named compositions of the prescribed-time controller (:mod:`ptpin.registry`).

- ``ptc``: the default variant (the arrival blend, :data:`~ptpin.constraints.DEFAULT_VARIANT`)
  with full model compensation and bounds from the URDF
  (:func:`~ptpin.constraints.tracking_params`): the arrival, a linear ESO, the
  bandwidth-tuned barrier law and the limit governor.
- ``ptc-paper``: the paper's laws (3)-(22) (``variant="paper"``), also with full
  compensation: the PTESO (10) and barrier backstepping with the rho(t) schedule.
  Given a ``bandwidth`` omega (``compare``, ``sweep``, ``track --bandwidth``), its
  PTESO is tuned from it like every ESO (``evaluation.md``, "Observers are matched"):
  :func:`~ptpin.observer.pteso_from_bandwidth` at omega and k_o = ``observer_ratio``,
  the product of its poles after t_F (k_o omega)^3. With no bandwidth (the paper's
  fixed gains), or with an ``observer`` given, it is ``ptc-paper-section4``.
- ``ptc-paper-section4``: the same laws with the PTESO of the paper's Section 4 whatever
  the bandwidth: G = (6, 8, 2), K = 4, k3 = 5 and, kept linear after t_F, W = W_max / 4
  there (:class:`~ptpin.observer.PTESOParams`; its slowest pole 9.6 rad/s at a 1 ms
  step). It is the row ``ptc-paper`` was in ``compare`` before issue 22, kept to show
  what the Section-4 observer costs.

Both run the class :class:`~ptpin.controllers.prescribed_time.PrescribedTimeController`;
this module only declares them, so that the class does not depend on the URDF
defaults or on the registry.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import fields
from typing import Any

import numpy as np

from ..constraints import tracking_params
from ..errors import ConfigurationError
from ..observer import pteso_from_bandwidth
from ..registry import ControllerSpec, linearised_values, register
from ..robot import Robot
from .prescribed_time import PrescribedTimeController, PrescribedTimeParams

__all__: list[str] = []

#: The names of the paper's laws (``variant="paper"``).
_PAPER = ("ptc-paper", "ptc-paper-section4")
#: k_o where ``observer_ratio`` is not given: the parameters' default.
_OBSERVER_RATIO = next(
    f.default for f in fields(PrescribedTimeParams) if f.name == "observer_ratio"
)


def _fastest(bandwidth: Any) -> float | None:
    """The largest of a valid bandwidth [rad/s] (per joint: the fastest joint's, as the
    blend's ESO takes it); ``None`` where none is given or it is invalid (the parameters
    then refuse it, by its name)."""
    try:
        w = np.asarray(bandwidth if bandwidth is not None else np.nan, dtype=float)
    except (TypeError, ValueError):
        return None
    return float(np.max(w)) if w.size and np.all(np.isfinite(w) & (w > 0)) else None


def _resolve(name: str) -> Callable[..., PrescribedTimeParams]:
    """``ptc``: the default variant (:data:`~ptpin.constraints.DEFAULT_VARIANT`, the arrival
    blend) with full model compensation and bounds from the URDF
    (:func:`~ptpin.constraints.tracking_params`); ``ptc-paper``, ``ptc-paper-section4``: the
    paper's laws (3)-(22) (``variant="paper"``), also with full compensation, and their
    PTESO (module doc)."""

    def resolve(robot: Robot, dt: float, **params: Any) -> PrescribedTimeParams:
        options = {"compensation": "full", **params}
        if name in _PAPER and options.setdefault("variant", "paper") != "paper":
            raise ConfigurationError(
                f"controller {name!r} is the paper's laws (variant 'paper'), got "
                f"variant {options['variant']!r}; use controller 'ptc' for the other variants"
            )
        if name == "ptc-paper" and "observer" not in options:
            omega = _fastest(options.get("bandwidth"))
            if omega is not None:
                k_o = options.get("observer_ratio", _OBSERVER_RATIO)
                options["observer"] = pteso_from_bandwidth(omega, k_o)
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
        summary="the paper's laws (3)-(22): PTESO (poles at k_o omega after T), barrier "
        "backstepping with rho(t)",
        parts={"shaping": "none", "observer": "pteso", "law": "barrier-paper", "governor": "off"},
        cls=PrescribedTimeController, params=PrescribedTimeParams, build=_build("ptc-paper"),
        tune=_tuner("ptc-paper"), default_bandwidth=None, compiled="ptc", composes=True,
        resolve=_resolve("ptc-paper"), batch=_batch,
    )
)  # fmt: skip
register(
    ControllerSpec(
        name="ptc-paper-section4", rank=1,
        summary="the paper's laws with the PTESO of its Section 4 (after-T gain W_max / 4)",
        parts={"shaping": "none", "observer": "pteso", "law": "barrier-paper", "governor": "off"},
        cls=PrescribedTimeController, params=PrescribedTimeParams,
        build=_build("ptc-paper-section4"), tune=_tuner("ptc-paper-section4"),
        default_bandwidth=None, compiled="ptc", composes=True,
        resolve=_resolve("ptc-paper-section4"), batch=_batch,
    )
)  # fmt: skip
