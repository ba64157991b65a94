"""Linear tracking differentiator (LTD), equation (19) of the paper.

The derivative of the virtual control alpha1 is not available in closed form
(it involves the unknown x2 dynamics), so the controller filters alpha1:

    d^2 alpha1_hat / dt^2 = -2 r1 d alpha1_hat / dt - r1^2 (alpha1_hat - alpha1)

a critically damped second-order filter (double pole at -r1) whose state
d alpha1_hat / dt estimates d alpha1 / dt, with a lag of about 2 / r1 [s].
It advances by explicit Euler at the control step h (stable for h r1 < 2).
"""

from __future__ import annotations

import numpy as np

__all__ = ["LinearTrackingDifferentiator"]


class LinearTrackingDifferentiator:
    """The LTD (19) for n joints.

    Args:
        r1: Filter rate per joint [1/s].
        n: Number of joints, or a shape such as (B, n) for a batch.
    """

    def __init__(self, r1: np.ndarray | float, n: int | tuple[int, ...]) -> None:
        shape = (n,) if isinstance(n, int) else tuple(n)
        self.r1 = np.broadcast_to(np.asarray(r1, dtype=float), shape).copy()
        self._r1_sq = self.r1**2
        self.n = n
        self.value = np.zeros(n)
        self.rate = np.zeros(n)

    def reset(self, value: np.ndarray, rate: np.ndarray) -> None:
        """Set alpha1_hat [rad/s] and its derivative [rad/s²]."""
        self.value = np.array(value, dtype=float).reshape(self.n)
        self.rate = np.array(rate, dtype=float).reshape(self.n)

    def update(self, target: np.ndarray, h: float) -> None:
        """Advance by h [s] towards ``target`` = alpha1 at the start of the step."""
        accel = -2.0 * self.r1 * self.rate - self._r1_sq * (self.value - target)
        self.value = self.value + h * self.rate
        self.rate = self.rate + h * accel
