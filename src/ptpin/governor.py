"""The limit governor, the last part of a controller composition (issue 21).

What a loop cannot deliver must not wind its feedback up. The governor
(:class:`LimitGovernor`) turns every cut into a relaxation zeta of the tracked
reference, x_r = x_d + delta + zeta (:class:`~ptpin.arrival.SaturationRelaxation`,
whose module :mod:`ptpin.arrival` gives the reasoning):

- velocity: the acceleration asked of the plant, u + z3, is cut to
  k_v ([-v_bar, v_bar] - v), v_bar = ``velocity_share`` x the URDF limit,
  k_v the loop's bandwidth, so that a joint nears v_bar no faster than a
  first-order lag (:meth:`LimitGovernor.govern`);
- effort: the acceleration the effort limits remove, u_applied - u, drives
  zeta (:meth:`LimitGovernor.update`);
- model error: where |x - x_r| would pass ``barrier_hold`` x eta_T, zeta takes
  up the excess (:meth:`LimitGovernor.relax`), so the law never meets its
  barrier;
- position: x_d + delta + zeta is kept inside the position limits less eta_T.

zeta returns to zero at omega_r = ``return_ratio`` x bandwidth. The bound the
user sees relaxes to eta_T + |delta| + |zeta|.

:class:`NoGovernor` is the governor switched off: zeta = 0, no cut (the
effort limits, if the controller keeps to them, still apply: they are the
actuators', not the governor's).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._validation import check_real
from .arrival import SaturationRelaxation
from .errors import ConfigurationError

__all__ = ["GOVERNORS", "GovernorParams", "LimitGovernor", "NoGovernor", "check_barrier_hold"]

#: The governor settings a composition can use.
GOVERNORS = ("off", "on")


def check_barrier_hold(value: float) -> float:
    """``barrier_hold`` checked: a share of eta_T in (0, 1), or ``math.inf`` (no hold: the
    reference is relaxed only by what the limits cut, and the law meets its own bound).

    Raises:
        ConfigurationError: Any other value (named, with the allowed range).
    """
    try:
        x = float(value)
    except (TypeError, ValueError):
        x = math.nan
    if x == math.inf:
        return x
    if not 0.0 < x < 1.0:
        raise ConfigurationError(
            f"barrier_hold must be in (0, 1) (a share of eta_T) or inf (no hold), got {value!r}"
        )
    return x


@dataclass(frozen=True, kw_only=True)
class GovernorParams:
    """Settings of the limit governor.

    Attributes:
        velocity_share: The share of each URDF velocity limit the law may drive a
            joint to, in (0, 1].
        barrier_hold: The share of eta_T beyond which the tracked reference yields,
            in (0, 1), or ``math.inf``: no hold (relaxed only by what the limits cut).
        return_ratio: omega_r / omega, the pace of zeta's return to zero, > 0
            (0.2: the way back asks 1/25 of the loop's own acceleration).
    """

    velocity_share: float = 0.9
    barrier_hold: float = 0.5
    return_ratio: float = 0.2

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "velocity_share", check_real("velocity_share", self.velocity_share, gt=0))
        if self.velocity_share > 1.0:
            raise ConfigurationError(
                f"velocity_share must be in (0, 1] (a share of the velocity limit), got {self.velocity_share!r}"
            )
        s(self, "barrier_hold", check_barrier_hold(self.barrier_hold))
        s(self, "return_ratio", check_real("return_ratio", self.return_ratio, gt=0))


class LimitGovernor:
    """The effort / velocity / position governor with bound relaxation (module doc).

    Args:
        params: Its settings.
        shape: (n,) or (B, n).
        bandwidth: The loop's bandwidth omega per joint [rad/s] (k_v, and omega_r).
        eta_T: The bound on x - x_r per joint [rad].
        position_limits: (lower, upper) per joint [rad].
        velocity_limit: URDF velocity limit per joint [rad/s].
    """

    active = True

    def __init__(
        self,
        params: GovernorParams,
        shape: tuple[int, ...],
        *,
        bandwidth: np.ndarray,
        eta_T: np.ndarray,
        position_limits: tuple[np.ndarray, np.ndarray],
        velocity_limit: np.ndarray,
    ) -> None:
        self.params = params
        self.shape = shape
        self._w_r = params.return_ratio * bandwidth
        self._hold = params.barrier_hold * eta_T
        lo, hi = position_limits
        self._band_lo, self._band_hi = lo + eta_T, hi - eta_T
        self._v_bar = params.velocity_share * velocity_limit
        self._k_v = bandwidth
        self.reset()

    def reset(self) -> None:
        """zeta = zeta' = 0."""
        w_r = self._w_r
        self.relaxation = SaturationRelaxation(kp=w_r**2, kd=2.0 * w_r, shape=self.shape)

    @property
    def z(self) -> np.ndarray:
        """zeta [rad]."""
        return self.relaxation.z

    @property
    def zv(self) -> np.ndarray:
        """zeta' [rad/s]."""
        return self.relaxation.zv

    @property
    def za(self) -> np.ndarray:
        """The loop part of zeta'' [rad/s²] (the feed-forward)."""
        return self.relaxation.za

    def relax(self, error: np.ndarray, target: np.ndarray) -> None:
        """Yield before the barrier (``error`` = x - x_d - delta [rad]) and keep
        ``target`` + zeta (``target`` = x_d + delta [rad]) inside the position band."""
        zeta = self.relaxation
        zeta.hold(error, self._hold)
        zeta.keep_inside(target, self._band_lo, self._band_hi)

    def govern(self, v: np.ndarray, u: np.ndarray, z3: np.ndarray) -> np.ndarray:
        """u [rad/s²] cut so that u + z3 stays in k_v ([-v_bar, v_bar] - v)."""
        a = u + z3
        lo = self._k_v * (-self._v_bar - v)
        hi = self._k_v * (self._v_bar - v)
        return np.clip(a, lo, hi) - z3

    def update(self, excess: np.ndarray, h: float) -> None:
        """Advance zeta by h [s] with the acceleration removed, u_applied - u [rad/s²]."""
        self.relaxation.update(excess, h)


class NoGovernor:
    """The governor off: zeta = 0, u passes unchanged."""

    active = False

    def __init__(self, shape: tuple[int, ...]) -> None:
        self._zero = np.zeros(shape)
        self.z = self.zv = self.za = self._zero

    def reset(self) -> None:
        """Nothing to reset."""

    def relax(self, error: np.ndarray, target: np.ndarray) -> None:
        """No relaxation."""

    def govern(self, v: np.ndarray, u: np.ndarray, z3: np.ndarray) -> np.ndarray:
        """u unchanged."""
        return u

    def update(self, excess: np.ndarray, h: float) -> None:
        """Nothing to advance."""
