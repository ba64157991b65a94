"""The simulated plant: Pinocchio's forward dynamics plus what ABA leaves out.

Equation (1) of the paper,

    M(q) q'' + C(q, q') q' + G(q) + F(q') + tau_d = tau,

with F the URDF damping and friction (:mod:`ptpin.joint_friction`) and tau_d
an external disturbance torque. Note the sign: as in (1), tau_d stands on the
left, so a positive tau_d opposes a positive command.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pinocchio as pin

from .errors import ConfigurationError
from .joint_friction import JointFriction
from .robot import Robot

__all__ = ["Disturbance", "Plant", "SinusoidalDisturbance"]

#: tau_d(t, q, v) -> torque [N·m], size nv.
Disturbance = Callable[[float, np.ndarray, np.ndarray], np.ndarray]


class SinusoidalDisturbance:
    """tau_d(t) = A sin(2 pi f t) + c per joint [N·m] (a plain function of time,
    which :mod:`ptpin.fast` can also run compiled).

    Args:
        amplitude: A per joint [N·m].
        frequency: f per joint [Hz].
        offset: c per joint [N·m].

    For a batch (:mod:`ptpin.batch`) the three may have shape (B, n).
    """

    def __init__(self, amplitude: object, frequency: object, offset: object = 0.0) -> None:
        arrays = [np.atleast_1d(np.asarray(x, dtype=float)) for x in (amplitude, frequency, offset)]
        self.amplitude, self.frequency, self.offset = (
            x.copy() for x in np.broadcast_arrays(*arrays)
        )
        self._w = 2.0 * np.pi * self.frequency
        if not all(np.all(np.isfinite(x)) for x in (self.amplitude, self._w, self.offset)):
            raise ConfigurationError(  # issue 10: a NaN here would be a NaN torque
                f"disturbance amplitude, frequency and offset must be finite, got {self!r}"
            )

    def __call__(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        return self.amplitude * np.sin(self._w * t) + self.offset

    def __repr__(self) -> str:
        return (
            f"SinusoidalDisturbance(amplitude={self.amplitude.tolist()}, "
            f"frequency={self.frequency.tolist()}, offset={self.offset.tolist()})"
        )


class Plant:
    """Forward dynamics of a robot with joint friction and a disturbance.

    Args:
        robot: The robot to simulate (its model is copied: changing it later
            does not change the plant).
        friction_smoothing: Coulomb tanh smoothing speed v_s [rad/s].
        disturbance: tau_d(t, q, v) [N·m], or ``None``.
    """

    def __init__(
        self,
        robot: Robot,
        *,
        friction_smoothing: float = 0.01,
        disturbance: Disturbance | None = None,
    ) -> None:
        self.robot = robot
        self.model = robot.model.copy()
        self.data = self.model.createData()
        self.friction = JointFriction(
            damping=robot.damping, coulomb=robot.friction, smoothing=friction_smoothing
        )
        self.disturbance = disturbance
        self._armature = np.asarray(self.model.armature, dtype=float).copy()
        # A second model whose armature carries h * d tau_f / d v, for the
        # linearly implicit treatment of friction (see acceleration()).
        self._implicit_model = self.model.copy()
        self._implicit_data = self._implicit_model.createData()
        self._implicit_h = -1.0
        self._zero = np.zeros(self.model.nv)
        self.last_disturbance = self._zero

    def disturbance_torque(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """tau_d(t, q, v) [N·m], zeros when there is none."""
        if self.disturbance is None:
            return self._zero
        d = np.asarray(self.disturbance(t, q, v), dtype=float)
        return np.broadcast_to(d, (self.model.nv,))

    def acceleration(
        self, t: float, q: np.ndarray, v: np.ndarray, tau: np.ndarray, implicit_dt: float = 0.0
    ) -> np.ndarray:
        """Joint acceleration q'' [rad/s²] under the applied torque ``tau``.

        With ``implicit_dt = h > 0`` the friction torque is linearised at v
        and taken at the end of the step, i.e. q'' solves

            (M + h D) q'' = tau - C v - G - tau_f(v) - tau_d,  D = d tau_f / d v,

        which is what one semi-implicit Euler step needs to stay stable with
        stiff friction. ABA solves it directly: h D is added to the armature.
        """
        tau_d = self.disturbance_torque(t, q, v)
        self.last_disturbance = tau_d
        rhs = tau - tau_d
        if self.friction.active:
            rhs = rhs - self.friction.torque(v)
            if implicit_dt > 0.0:
                if self.friction.has_coulomb or implicit_dt != self._implicit_h:
                    self._implicit_model.armature = (
                        self._armature + implicit_dt * self.friction.slope(v)
                    )
                    self._implicit_h = implicit_dt
                return pin.aba(self._implicit_model, self._implicit_data, q, v, rhs)
        return pin.aba(self.model, self.data, q, v, rhs)
