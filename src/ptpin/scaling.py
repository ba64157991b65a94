"""Prescribed-time scaling, equations (3)-(4) of Wang, Zheng, Zhang (2025).

    sigma(t)     = T^m / (T - t)^m            on [0, T),  1 after      (3)
    sigma_dot(t) = m T^m / (T - t)^(m + 1)    on [0, T),  0 after      (4)

Every law of the controller uses the rate rho(t) = sigma_dot / sigma =
m / (T - t) on [0, T) and 0 after (Definition 1: V' <= -k V - c rho V + b
makes the origin prescribed-time stable with time T).

rho is unbounded as t -> T. A discrete-time loop cannot realise an unbounded
gain: :meth:`PrescribedTimeScaling.rate` takes an explicit cap ``rho_max``
[1/s] (see :mod:`ptpin.controllers.prescribed_time` for its default).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._validation import check_real

__all__ = ["PrescribedTimeScaling"]


@dataclass(frozen=True, kw_only=True)
class PrescribedTimeScaling:
    """The time-varying scaling sigma(t) and its rate rho(t) = sigma_dot / sigma.

    Attributes:
        T: Prescribed convergence time [s], > 0.
        m: Exponent of the scaling, > 0.
    """

    T: float = 1.0
    m: float = 4.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "T", check_real("T", self.T, gt=0, unit="s"))
        object.__setattr__(self, "m", check_real("m", self.m, gt=0))

    def sigma(self, t: float) -> float:
        """sigma(t), equation (3)."""
        return (self.T / (self.T - t)) ** self.m if t < self.T else 1.0

    def sigma_dot(self, t: float) -> float:
        """d sigma / dt [1/s], equation (4)."""
        if t >= self.T:
            return 0.0
        return self.m * self.T**self.m / (self.T - t) ** (self.m + 1)

    def rate(self, t: float, rho_max: float | np.ndarray = math.inf) -> float | np.ndarray:
        """rho(t) = sigma_dot / sigma = m / (T - t) [1/s], capped at ``rho_max``; 0 for t >= T.

        ``rho_max`` may be an array (one cap per batch item); the result then has its shape.
        """
        if isinstance(rho_max, np.ndarray):
            if t >= self.T:
                return np.zeros_like(rho_max)
            return np.minimum(self.m / (self.T - t), rho_max)
        if t >= self.T:
            return 0.0
        gap = self.T - t
        return rho_max if self.m >= rho_max * gap else self.m / gap

    def time_of_rate(self, rho: float) -> float:
        """The time [s] at which the uncapped rate reaches ``rho`` (where a cap starts to act)."""
        return max(0.0, self.T - self.m / rho)
