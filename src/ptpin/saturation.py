"""Fitting a torque command into the effort limits.

A model-based controller commands an acceleration u and applies
tau = b(q, v) + M(q) u, b being what it compensates (0, G, or C v + G +
friction). Clipping tau joint by joint can reverse a joint's acceleration
through the coupling in M. :class:`EffortLimiter` offers two remedies:

- ``"closest"`` (default): the torque inside the limits whose acceleration
  is closest to u, argmin ||M^-1 (tau - b) - u|| over the box
  |tau| <= tau_max (a bounded least-squares problem, scipy's
  ``lsq_linear``); joints whose command is feasible keep it as far as the
  coupling allows.
- ``"scale"``: the largest s in [0, 1] with |b + s M u| <= tau_max, so the
  plant gets s u: the commanded direction, shortened on every joint.

Either way the controller learns the acceleration the plant will get, and
an observer fed it (not u) does not read the missing torque as a
disturbance (anti-windup).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .dynamics import Dynamics
from .errors import ConfigurationError, UnknownNameError
from .robot import Robot

__all__ = ["EffortLimiter"]


class EffortLimiter:
    """Scale M(q) u so that b + s M u respects the URDF effort limits.

    Args:
        robot: The controller's model (its ``effort_limit``).
        method: ``"closest"`` or ``"scale"``.
        inertia: Gravity-free :class:`~ptpin.dynamics.Dynamics` giving M u
            (shared with a controller so both use the same inertia); by
            default one of its own for a single state.
    """

    METHODS = ("closest", "scale", "clip")

    def __init__(
        self, robot: Robot, method: str = "closest", *, inertia: Dynamics | None = None
    ) -> None:
        if method not in self.METHODS:
            raise UnknownNameError("saturation method", method, self.METHODS)
        self.inertia = inertia if inertia is not None else Dynamics(robot.model, gravity=False)
        if method == "closest" and self.inertia.batch is not None:
            raise ConfigurationError(
                'saturation "closest" works on one state; use "scale" for a batch'
            )
        self.method = method
        self.limit = robot.effort_limit
        self.active = bool(np.isfinite(self.limit).any())

    def set_armature(self, armature: np.ndarray) -> None:
        """Use ``armature`` in M (a controller that adds h D to its inertia keeps both in step)."""
        self.inertia.set_armature(armature)

    def exceeded(self, tau: np.ndarray) -> bool:
        """Whether some joint's |tau| is above its limit."""
        return self.active and bool((np.abs(tau) > self.limit).any())

    def inertia_times(self, q: np.ndarray, u: np.ndarray) -> np.ndarray:
        """M(q) u [N·m] (one RNEA without gravity at zero velocity)."""
        return self.inertia.rnea(q, self.inertia.zero, u)

    def fit(self, q: np.ndarray, u: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(tau_fit, u_fit): a torque inside the limits and the acceleration
        it gives, for tau = b + M u on entry (b = tau - M u)."""
        if self.method == "scale":
            fitted, s = self.scale(q, u, tau)
            if np.all(s >= 0.0):
                return fitted, s * u
        if self.method == "clip":
            return self.clip(q, u, tau)
        mu = self.inertia_times(q, u)
        bias = tau - mu
        dyn = self.inertia
        M = pin.crba(dyn.model, dyn.data, q)
        M = np.triu(M) + np.triu(M, 1).T
        Minv = np.linalg.inv(M)
        lim = np.where(np.isfinite(self.limit), self.limit, 1e12)
        from scipy.optimize import lsq_linear  # on first use: scipy.optimize is 0.5 s to import

        # BVLS is exact but stops after max_iter active-set moves (default: one per
        # joint, too few when many limits bind): allow it to finish.
        sol = lsq_linear(
            Minv, u + Minv @ bias, bounds=(-lim, lim), method="bvls", max_iter=50 * len(u)
        )
        fitted = np.clip(sol.x, -lim, lim)
        return fitted, Minv @ (fitted - bias)

    def clip(self, q: np.ndarray, u: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(tau clipped joint by joint, the acceleration it gives: u + M^-1 (tau_fit - tau))."""
        fitted = np.clip(tau, -self.limit, self.limit)
        dyn = self.inertia
        return fitted, u + dyn.aba(q, dyn.zero, fitted - tau)

    def scale(self, q: np.ndarray, u: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(tau_fit, s) with tau = b + M u on entry and tau_fit = b + s M u inside the limits.

        Works on one state or a batch (s then has shape (B, 1)). s < 0 marks
        a state whose b alone is outside the limits on some joint (e.g. Coriolis terms of a
        fast-moving arm): its tau_fit is tau clipped joint by joint, which keeps
        the sign of each joint's demand (clipping b alone would drop the
        feedback, and the deceleration with it).
        """
        mu = self.inertia_times(q, u)
        bias = tau - mu
        lim = self.limit
        with np.errstate(divide="ignore", invalid="ignore"):
            room = np.where(mu > 0, (lim - bias) / mu, np.where(mu < 0, (-lim - bias) / mu, np.inf))
        room = np.where(np.abs(bias) > lim, -1.0, room)  # b alone outside: no s >= 0 fits
        s = np.minimum(np.min(room, axis=-1, keepdims=True), 1.0)
        fitted = np.where(s >= 0.0, bias + np.maximum(s, 0.0) * mu, np.clip(tau, -lim, lim))
        return fitted, s
