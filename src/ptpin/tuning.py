"""Closed-loop bandwidth -> the controller's gains, and back.

After T (rho = 0, eta = eta_T constant, model compensated, observer
converged) the backstepping law linearises per joint, for small xi1 and xi2,
to e'' + k_d e' + k_p e = residual. Write

    a = k_alpha / eta_T        the position loop: xi1 = e / eta_T, alpha1 = x_d' - k_alpha xi1,
                               so xi2 = e' + a e;
    b                          the velocity loop's own gain on xi2;
    c                          the barrier cross term: the coefficient of e in xi2'
                               that the cancellation of xi1 xi2 / (eta (1 - xi1^2)) adds.

Then e' = xi2 - a e and xi2' = -b xi2 - c e, so e'' = -(a + b) e' - (a b + c) e:

    k_d = a + b,   k_p = a b + c.

The paper's law (22) has b = k_u + L2^2 and c = L2^2 / eta_T^2
(:func:`paper_linearisation`, the spec's "After T"): the bound eta_T and the
barrier width L2 set the bandwidth, a tighter bound a stiffer loop.

The bandwidth design (:func:`bandwidth_gains`) turns this round. The user
chooses omega [rad/s] and zeta; the Lyapunov function weights its xi2 barrier
by 1 / gamma (V = V1 + V2 / gamma), so the cross-term cancellation enters u
as -gamma xi1 (L2^2 - xi2^2) / (eta (1 - xi1^2)) and c = gamma L2^2 / eta_T^2,
and the -xi2 (L2^2 - xi2^2) term of (22) is dropped (b = k_u). Matching
k_d = 2 zeta omega and k_p = omega^2 with the position loop at a = r omega,
r = zeta / 2 (an outer loop three times slower than the inner one at zeta = 1,
as backstepping wants):

    k_alpha = r omega eta_T,   k_u = (2 zeta - r) omega,
    gamma   = (1 - 2 zeta r + r^2) omega^2 eta_T^2 / L2^2,

which holds whatever eta_T and L2 are: the bound no longer sets the
bandwidth. gamma >= 0 needs 1 - 0.75 zeta^2 >= 0, i.e. zeta <= 1.15.

The default bandwidth (:func:`default_bandwidth`) is the smaller of what the
control step resolves (the ESO, at ``observer_ratio`` x omega, keeps
h x its pole <= ``gain_step``) and what a stated measurement noise allows
(the acceleration the loop commands from position noise, omega^2 sigma_q,
at most ``accel_noise``): 50 rad/s at h = 1 ms, sigma_q = 1e-4 rad,
accel_noise = 0.25 rad/s².
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._validation import check_real

__all__ = [
    "DEFAULT_ACCEL_NOISE",
    "DEFAULT_NOISE_Q",
    "LinearisedGains",
    "bandwidth_gains",
    "default_bandwidth",
    "paper_linearisation",
]

#: The position-noise level [rad] the default bandwidth is stated for.
DEFAULT_NOISE_Q = 1e-4
#: The acceleration [rad/s²] that noise may command at the default bandwidth.
DEFAULT_ACCEL_NOISE = 0.25


@dataclass(frozen=True)
class LinearisedGains:
    """The loop after T as e'' + kd e' + kp e = residual, per joint.

    Attributes:
        kp: Stiffness [1/s²].
        kd: Damping [1/s].
        omega_n: Natural frequency sqrt(kp) [rad/s].
        zeta: Damping ratio kd / (2 omega_n).
    """

    kp: np.ndarray
    kd: np.ndarray

    @property
    def omega_n(self) -> np.ndarray:
        return np.sqrt(self.kp)

    @property
    def zeta(self) -> np.ndarray:
        return self.kd / (2.0 * np.sqrt(self.kp))


def paper_linearisation(k_alpha, k_u, L2, eta_T) -> LinearisedGains:
    """kp = (k_u + L2^2) k_alpha / eta_T + L2^2 / eta_T^2, kd = k_u + L2^2 + k_alpha / eta_T (law (22))."""
    a = np.asarray(k_alpha, dtype=float) / eta_T
    b = np.asarray(k_u, dtype=float) + np.asarray(L2, dtype=float) ** 2
    return LinearisedGains(kp=a * b + np.asarray(L2, dtype=float) ** 2 / eta_T**2, kd=a + b)


def bandwidth_gains(omega, zeta, eta_T, L2) -> dict[str, np.ndarray]:
    """k_alpha [rad/s], k_u [1/s] and the cross weight gamma giving the loop
    e'' + 2 zeta omega e' + omega^2 e after T (module doc); arrays per joint."""
    omega = np.asarray(omega, dtype=float)
    zeta = np.asarray(zeta, dtype=float)
    r = 0.5 * zeta
    c = (1.0 - 2.0 * zeta * r + r * r) * omega**2
    return {
        "k_alpha": r * omega * np.asarray(eta_T, dtype=float),
        "k_u": (2.0 * zeta - r) * omega,
        "cross": c * np.asarray(eta_T, dtype=float) ** 2 / np.asarray(L2, dtype=float) ** 2,
    }


def bandwidth_linearisation(omega, zeta) -> LinearisedGains:
    """kp = omega^2, kd = 2 zeta omega: what :func:`bandwidth_gains` is designed to give."""
    omega = np.asarray(omega, dtype=float)
    return LinearisedGains(kp=omega**2, kd=2.0 * np.asarray(zeta, dtype=float) * omega)


def default_bandwidth(
    dt: float,
    *,
    gain_step: float = 0.5,
    observer_ratio: float = 4.0,
    noise_q: float = DEFAULT_NOISE_Q,
    accel_noise: float = DEFAULT_ACCEL_NOISE,
) -> float:
    """min(gain_step / (observer_ratio dt), sqrt(accel_noise / noise_q)) [rad/s] (module doc)."""
    dt = check_real("dt", dt, gt=0, unit="s")
    step = check_real("gain_step", gain_step, gt=0, lt=2) / (
        check_real("observer_ratio", observer_ratio, gt=0) * dt
    )
    noise = math.sqrt(
        check_real("accel_noise", accel_noise, gt=0, unit="rad/s²")
        / check_real("noise_q", noise_q, gt=0, unit="rad")
    )
    return min(step, noise)
