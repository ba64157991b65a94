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

from .joint_friction import JointFriction
from .joint_stops import JointStops
from .robot import Robot, forward_dynamics, has_mimic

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
        stops: Hard stops at the position limits (:mod:`ptpin.joint_stops`), or ``None``.
    """

    def __init__(
        self,
        robot: Robot,
        *,
        friction_smoothing: float = 0.01,
        disturbance: Disturbance | None = None,
        stops: JointStops | None = None,
    ) -> None:
        self.robot = robot
        self.model = robot.model.copy()
        self.data = self.model.createData()
        self.friction = JointFriction(
            damping=robot.damping, coulomb=robot.friction, smoothing=friction_smoothing
        )
        self.disturbance = disturbance
        self.stops = stops if stops is not None and stops.active else None
        self.last_contact = np.zeros(self.model.nv, dtype=bool)
        self._stop_h = stops.dt if stops is not None else 0.0
        self._aba = forward_dynamics if has_mimic(self.model) else pin.aba  # ABA refuses mimics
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
        stop_arm = None
        if self.stops is not None:  # hard stops, beside friction (see ptpin.joint_stops)
            tau_s, stop_arm, self.last_contact = self.stops.torque_and_slope(q, v, self._stop_h)
            if self.last_contact.any():
                rhs = rhs + tau_s
            else:
                stop_arm = None
        implicit_friction = self.friction.active and implicit_dt > 0.0
        if self.friction.active:
            rhs = rhs - self.friction.torque(v)
        if not implicit_friction and stop_arm is None:
            return self._aba(self.model, self.data, q, v, rhs)
        if stop_arm is not None or self.friction.has_coulomb or implicit_dt != self._implicit_h:
            arm = self._armature if stop_arm is None else self._armature + stop_arm
            if implicit_friction:
                arm = arm + implicit_dt * self.friction.slope(v)
            self._implicit_model.armature = arm
            self._implicit_h = implicit_dt if stop_arm is None else -1.0
        return self._aba(self._implicit_model, self._implicit_data, q, v, rhs)
