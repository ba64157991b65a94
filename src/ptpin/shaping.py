"""Reference shaping, the first part of a controller composition (issue 21).

A shaper turns the reference x_d into the reference the feedback law tracks,
x_r = x_d + delta(t), as an offset (delta, delta', delta'') per joint:

- :class:`NoShaping`: delta = 0 (x_d as given; the paper's controller);
- :class:`ArrivalShaping`: the prescribed-time arrival, the quintic blend from
  the measured start state that reaches x_d at T
  (:class:`~ptpin.arrival.PrescribedTimeBlend`; why a blend: :mod:`ptpin.arrival`).

Both are steppers: ``reset(e0, de0)`` with the start error x(0) - x_d(0) and
its rate, then ``offset(t)`` at t [s] since the start. The offset is kept
apart from x_d (not added to it) so that a law computes its error as
(x - x_d) - delta, wrapped on continuous joints, exactly as the
prescribed-time controller always has.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._validation import check_real
from .arrival import PrescribedTimeBlend
from .errors import UnknownNameError

__all__ = ["SHAPINGS", "ArrivalParams", "ArrivalShaping", "NoShaping", "make_shaping"]

#: The reference shapings a composition can use.
SHAPINGS = ("none", "arrival")


@dataclass(frozen=True, kw_only=True)
class ArrivalParams:
    """Attributes:
    T: Arrival time [s], > 0: every joint's blended reference reaches x_d at T.
    """

    T: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "T", check_real("T", self.T, gt=0, unit="s"))


class NoShaping:
    """delta = 0: the law tracks x_d as given."""

    active = False

    def __init__(self, shape: tuple[int, ...]) -> None:
        self._zero = np.zeros(shape)

    def reset(self, e0: np.ndarray, de0: np.ndarray) -> None:
        """Nothing to remember."""

    def offset(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(0, 0, 0) [rad, rad/s, rad/s²]."""
        z = self._zero
        return z, z, z


class ArrivalShaping:
    """The prescribed-time arrival: x_r = x_d + delta(t), delta from the start error,
    zero from T on (:mod:`ptpin.arrival`).

    Args:
        params: Its arrival time.
    """

    active = True

    def __init__(self, params: ArrivalParams) -> None:
        self.params = params
        self.blend: PrescribedTimeBlend | None = None

    def reset(self, e0: np.ndarray, de0: np.ndarray) -> None:
        """Start the blend from the error x(0) - x_d(0) [rad] and its rate [rad/s]."""
        self.blend = PrescribedTimeBlend(e0=e0, de0=de0, T=self.params.T)

    def offset(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(delta, delta', delta'') at t [s] since the start."""
        return self.blend.evaluate(t)


def make_shaping(
    name: str, shape: tuple[int, ...], *, T: float = 1.0
) -> NoShaping | ArrivalShaping:
    """The shaper called ``name`` (one of :data:`SHAPINGS`) for arrays of ``shape``."""
    if name == "none":
        return NoShaping(shape)
    if name == "arrival":
        return ArrivalShaping(ArrivalParams(T=T))
    raise UnknownNameError("reference shaping", str(name), SHAPINGS)
