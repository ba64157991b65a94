"""The controller interface the simulator (and a real robot loop) calls.

A controller is any object with

- ``reset(t, q, v)``: start (or restart) at time t [s] in state (q, v);
- ``step(t, q, v, ref) -> tau``: the joint torque [N·m], size nv, for the
  measured state at time t and the reference sample ``ref``
  (:class:`ptpin.trajectories.ReferenceSample`);

and, optionally, ``report() -> dict[str, ndarray]``, called after ``step``
when the simulator logs, for internal signals (errors, observer states...).
The time between calls is the control period; internal states advance with it.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from ..trajectories import ReferenceSample

__all__ = ["Controller", "ZeroTorque"]


@runtime_checkable
class Controller(Protocol):
    """What :meth:`ptpin.Simulator.run` needs of a controller."""

    def reset(self, t: float, q: np.ndarray, v: np.ndarray) -> None: ...

    def step(self, t: float, q: np.ndarray, v: np.ndarray, ref: ReferenceSample) -> np.ndarray: ...


class ZeroTorque:
    """Apply no torque (a passive robot).

    Args:
        nv: Number of joints.
    """

    def __init__(self, nv: int) -> None:
        self._tau = np.zeros(nv)

    def reset(self, t: float, q: np.ndarray, v: np.ndarray) -> None:
        """Nothing to reset."""

    def step(self, t: float, q: np.ndarray, v: np.ndarray, ref: ReferenceSample) -> np.ndarray:
        """Zero torque [N·m]."""
        return self._tau
