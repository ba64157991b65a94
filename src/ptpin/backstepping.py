"""Backstepping with barrier Lyapunov functions, Section 3.1 of the paper.

With xi1 = e1 / eta and xi2 = x2 - alpha1, per joint:

- (13) V1 = 1/2 log(1 / (1 - xi1^2)), defined for |xi1| < 1: keeping V1
  finite keeps |e1| < eta(t).
- (16) alpha1 = -(k_alpha + c_alpha rho) xi1 + x_d' + eta' xi1.
- (20) V2 = 1/2 log(L2^2 / (L2^2 - xi2^2)), defined for |xi2| < L2.
- (22) u = -(k_u + c_u rho) xi2 - z3 + alpha1_hat' - xi1 (L2^2 - xi2^2) / (eta (1 - xi1^2))
          - xi2 (L2^2 - xi2^2).

Our reading of the last two terms of (22): the first cancels the cross term
xi1 xi2 / (eta (1 - xi1^2)) of V1', the second supplies the -xi2^2 used after
Young's inequality in the proof of Theorem 2.

The barrier terms grow without bound as |xi1| -> 1; :func:`clip_to_barrier`
keeps them finite (see the controller's documentation).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "barrier_v1",
    "barrier_v2",
    "clip_to_barrier",
    "control_law",
    "virtual_control",
    "weighted_control_law",
]


def virtual_control(xi1, rho, eta_dot, v_ref, k_alpha, c_alpha):
    """alpha1 [rad/s], equation (16)."""
    return (eta_dot - k_alpha - c_alpha * rho) * xi1 + v_ref


def control_law(xi1, xi2, eta, rho, z3, alpha1_hat_dot, k_u, c_u, L2):
    """u [rad/s²], equation (22)."""
    room = L2 * L2 - xi2 * xi2
    return (
        -(k_u + c_u * rho) * xi2
        - z3
        + alpha1_hat_dot
        - xi1 * room / (eta * (1.0 - xi1 * xi1))
        - xi2 * room
    )


def barrier_v1(xi1: np.ndarray) -> np.ndarray:
    """V1 (13); inf where |xi1| >= 1."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(np.abs(xi1) < 1, -0.5 * np.log1p(-xi1 * xi1), np.inf)


def barrier_v2(xi2: np.ndarray, L2: np.ndarray | float) -> np.ndarray:
    """V2 (20) without V1; inf where |xi2| >= L2."""
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = xi2 / L2
        return np.where(np.abs(ratio) < 1, -0.5 * np.log1p(-ratio * ratio), np.inf)


def clip_to_barrier(
    x: np.ndarray, bound: np.ndarray | float, margin: float
) -> tuple[np.ndarray, np.ndarray]:
    """Clip x into [-(1 - margin) bound, (1 - margin) bound]; also return where it was clipped."""
    lim = (1.0 - margin) * bound
    hit = np.abs(x) > lim
    if hit.any():
        return np.clip(x, -lim, lim), hit
    return x, hit  # the common case: no copy


def weighted_control_law(xi1, xi2, eta, z3, alpha1_dot, k_u, gamma, L2):
    """u [rad/s²] of the bandwidth design (:mod:`ptpin.tuning`), for V = V1 + V2 / gamma:

        u = -k_u xi2 - z3 + alpha1' - gamma xi1 (L2^2 - xi2^2) / (eta (1 - xi1^2)).

    Then V' = -k_alpha xi1^2 / (eta (1 - xi1^2)) - k_u xi2^2 / (gamma (L2^2 - xi2^2))
    + xi2 (x3 - z3) / (gamma (L2^2 - xi2^2)): the cross term xi1 xi2 / (eta (1 - xi1^2))
    of V1' cancels whatever gamma > 0, which sets the loop's stiffness instead of L2 and eta.
    """
    room = L2 * L2 - xi2 * xi2
    return -k_u * xi2 - z3 + alpha1_dot - gamma * xi1 * room / (eta * (1.0 - xi1 * xi1))
