"""Joint friction that Pinocchio's ABA leaves out: URDF viscous damping and
Coulomb (dry) friction.

Per joint i, the passive torque opposing motion is

    tau_f,i(v) = d_i v_i + f_i tanh(v_i / v_s)

with d_i the URDF ``damping`` [N·m·s/rad], f_i the URDF ``friction`` [N·m]
and v_s a smoothing speed [rad/s]. The tanh is a smooth stand-in for
f_i sign(v_i): it is zero at rest, odd, bounded by f_i, and reaches 96 % of
f_i at |v| = 2 v_s. Its slope at rest, f_i / v_s, is stiff; the
semi-implicit Euler integrator treats this slope implicitly (see
:mod:`ptpin.integrators`) so any v_s is stable there, while RK4 needs
``dt`` well below the joint's inertia / (f_i / v_s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .errors import ConfigurationError

__all__ = ["SMOOTHING", "JointFriction"]

#: The plant's Coulomb smoothing speed v_s [rad/s] unless told otherwise (the
#: simulators, :class:`~ptpin.plant.Plant`, the feasibility rollout).
SMOOTHING = 0.01


@dataclass(frozen=True, kw_only=True)
class JointFriction:
    """Viscous plus smoothed Coulomb friction, per joint.

    Attributes:
        damping: Viscous coefficient per joint [N·m·s/rad], >= 0.
        coulomb: Dry friction level per joint [N·m], >= 0.
        smoothing: Speed v_s of the tanh transition [rad/s], > 0.
        active: Derived: some joint has damping or friction.
        has_coulomb: Derived: some joint has dry friction.
    """

    damping: np.ndarray
    coulomb: np.ndarray
    smoothing: float = SMOOTHING
    active: bool = field(init=False)
    has_coulomb: bool = field(init=False)

    def __post_init__(self) -> None:
        d = np.asarray(self.damping, dtype=float).copy()
        c = np.asarray(self.coulomb, dtype=float).copy()
        if d.shape != c.shape or d.ndim != 1:
            raise ConfigurationError(
                f"damping and coulomb must be 1-D of equal size, got {d.shape} and {c.shape}"
            )
        dl, cl = d.tolist(), c.tolist()  # Python floats: a plant is built for every run
        if not all(0.0 <= x < math.inf for x in dl + cl):  # False for a NaN
            raise ConfigurationError(
                f"damping and coulomb must be finite and >= 0, got {dl} and {cl}"
            )
        if not (np.isfinite(self.smoothing) and self.smoothing > 0):
            raise ConfigurationError(f"smoothing must be > 0 [rad/s], got {self.smoothing}")
        object.__setattr__(self, "damping", d)
        object.__setattr__(self, "coulomb", c)
        object.__setattr__(self, "active", any(x > 0.0 for x in dl + cl))
        object.__setattr__(self, "has_coulomb", any(x > 0.0 for x in cl))

    def torque(self, v: np.ndarray, coulomb_v: np.ndarray | None = None) -> np.ndarray:
        """Passive torque opposing the motion [N·m] at joint velocity ``v`` [rad/s].

        Args:
            v: Joint velocity [rad/s] (the viscous part, and the dry part by default).
            coulomb_v: If given, the velocity [rad/s] at which the dry part is
                evaluated instead: a controller's feed-forward of dry friction on
                a smooth reference velocity.
        """
        if not self.has_coulomb:
            return self.damping * v
        vc = v if coulomb_v is None else coulomb_v
        return self.damping * v + self.coulomb * np.tanh(vc / self.smoothing)

    def slope(self, v: np.ndarray) -> np.ndarray:
        """d torque / d v per joint [N·m·s/rad] (the diagonal of the Jacobian)."""
        if not self.has_coulomb:
            return self.damping
        th = np.tanh(v / self.smoothing)
        return self.damping + self.coulomb / self.smoothing * (1.0 - th * th)

    def sampled_armature(self, armature: np.ndarray, h: float, v: np.ndarray) -> np.ndarray:
        """armature + h D(v): the inertia a torque held for h [s] must drive.

        Over a step of a stiffly damped joint (h D >> inertia) the velocity
        change is (M + h D)^-1 (tau - b) rather than M^-1 (tau - b) (the
        stiff limit of the exact solution); a sampled-data controller that
        wants the acceleration u therefore applies (M + h D) u.
        """
        return armature + h * self.slope(v)
