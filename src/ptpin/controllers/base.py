"""The controller interface the simulator (and a real robot loop) calls.

A controller is a :class:`Controller`:

- ``reset(t, q, v, ref=None)``: start (or restart) at time t [s] in state
  (q, v); ``ref`` is the reference sample at t
  (:class:`ptpin.trajectories.ReferenceSample`) when the caller has it;
- ``step(t, q, v, ref) -> tau``: the joint torque [N·m], size nv (or (B, nv)
  for a batch controller), for the measured state at time t;
- ``report() -> dict[str, ndarray]``: internal signals after the last step
  (errors, observer states...), logged by the simulator; ``{}`` if none;
- ``describe() -> dict``: plain data for the result's metadata;
- ``control_dt``: the control period [s] it is designed for, or ``None``
  to run at whatever period the simulator is given;
- ``batch``: ``None`` for a controller of one robot, B for one that
  controls B copies at once (:class:`ptpin.batch.BatchSimulator`).

The time between calls is the control period; internal states advance with it.

Any object with just ``reset(t, q, v)`` and ``step(t, q, v, ref)`` works
too: :func:`as_controller` wraps it in :class:`UserController`, which also
takes the object's ``report()``, ``describe()`` and ``control_dt`` if it has
them (looked up once, when wrapped).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import numpy as np

from ..errors import ConfigurationError
from ..trajectories import ReferenceSample

__all__ = ["Controller", "UserController", "ZeroTorque", "as_controller"]


class Controller(ABC):
    """What :meth:`ptpin.Simulator.run` needs of a controller (see the module doc).

    Attributes:
        control_dt: Control period [s] the controller is designed for, or
            ``None`` (run at the simulator's period).
        batch: ``None`` (one robot) or the batch size B.
    """

    control_dt: float | None = None
    batch: int | None = None

    @abstractmethod
    def reset(
        self, t: float, q: np.ndarray, v: np.ndarray, ref: ReferenceSample | None = None
    ) -> None:
        """Start at time t [s] in state (q, v); ``ref`` is the reference at t if known."""

    @abstractmethod
    def step(self, t: float, q: np.ndarray, v: np.ndarray, ref: ReferenceSample) -> np.ndarray:
        """The torque [N·m] for the measured state at time t."""

    def report(self) -> dict[str, Any]:
        """Internal signals after the last :meth:`step` (none by default)."""
        return {}

    @property
    def reports(self) -> bool:
        """Whether :meth:`report` has anything to log (it is overridden)."""
        return type(self).report is not Controller.report

    def describe(self) -> dict[str, Any]:
        """Plain data for the result's metadata."""
        return {"type": type(self).__name__}


class UserController(Controller):
    """A :class:`Controller` around any object with ``reset(t, q, v)`` and
    ``step(t, q, v, ref)`` (the object's ``step`` is called directly); its
    optional ``report()``, ``describe()`` and ``control_dt`` [s] are used
    when present.

    Args:
        inner: The object.

    Raises:
        ConfigurationError: It lacks one of the two methods.
    """

    def __init__(self, inner: Any) -> None:
        for name in ("reset", "step"):
            if not callable(getattr(inner, name, None)):
                raise ConfigurationError(
                    f"controller {inner!r} must have reset(t, q, v) and step(t, q, v, ref) "
                    f"methods (or subclass ptpin.Controller); it has no {name}()"
                )
        self.inner = inner
        self.step = inner.step  # type: ignore[method-assign]  # no extra call per step
        self._report = getattr(inner, "report", None)
        self._describe = getattr(inner, "describe", None)
        dt = getattr(inner, "control_dt", None)
        self.control_dt = None if dt is None else float(dt)

    def reset(
        self, t: float, q: np.ndarray, v: np.ndarray, ref: ReferenceSample | None = None
    ) -> None:
        """``inner.reset(t, q, v)``."""
        self.inner.reset(t, q, v)

    def step(self, t: float, q: np.ndarray, v: np.ndarray, ref: ReferenceSample) -> np.ndarray:
        """``inner.step(t, q, v, ref)`` (replaced by the bound method itself)."""
        return self.inner.step(t, q, v, ref)  # pragma: no cover - shadowed in __init__

    def report(self) -> dict[str, Any]:
        """``inner.report()`` if it has one, else ``{}``."""
        return self._report() if callable(self._report) else {}

    @property
    def reports(self) -> bool:
        """Whether the inner object has a ``report()``."""
        return callable(self._report)

    def describe(self) -> dict[str, Any]:
        """``inner.describe()`` if it has one, else its type."""
        if callable(self._describe):
            return self._describe()
        return {"type": type(self.inner).__name__}

    def __repr__(self) -> str:
        return f"UserController({self.inner!r})"


def as_controller(obj: Any) -> Controller:
    """``obj`` if it is a :class:`Controller`, else ``UserController(obj)``."""
    return obj if isinstance(obj, Controller) else UserController(obj)


class ZeroTorque(Controller):
    """Apply no torque (a passive robot).

    Args:
        nv: Number of joints.
    """

    def __init__(self, nv: int) -> None:
        self.torque = np.zeros(nv)

    def reset(
        self, t: float, q: np.ndarray, v: np.ndarray, ref: ReferenceSample | None = None
    ) -> None:
        """Nothing to reset."""

    def step(self, t: float, q: np.ndarray, v: np.ndarray, ref: ReferenceSample) -> np.ndarray:
        """Zero torque [N·m]."""
        return self.torque
