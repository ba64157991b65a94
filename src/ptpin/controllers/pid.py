"""Per-joint PID with anti-windup (no model).

tau = Kp e + I + Kd e', I' = Ki e + (tau_sat - tau) / T_t, e = q_d - q:
the back-calculation anti-windup of Astrom & Hagglund (PID Controllers,
1995), with tracking time T_t = sqrt(Ti Td). Tuning, per joint: with
J_j = M_jj(q0), Kd = 3 J w, Kp = 3 J w^2, Ki = J w^3 put the three poles of
J s^3 + Kd s^2 + Kp s + Ki at -w (the integral removes the static load,
gravity included, that a PD leaves).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._validation import check_real
from ..registry import NAN, ControllerSpec, builder, register, tuned_values
from ..trajectories import ReferenceSample
from ._joint_space import JointSpaceBase

__all__ = ["PIDController", "PIDParams"]


@dataclass(frozen=True, kw_only=True)
class PIDParams:
    """Attributes:
    bandwidth: w [rad/s], the triple pole of each joint's loop.
    """

    bandwidth: float = 15.0

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "bandwidth", check_real("bandwidth", self.bandwidth, gt=0, unit="rad/s")
        )


class PIDController(JointSpaceBase):
    """Independent-joint PID with back-calculation anti-windup."""

    def __init__(self, robot, params: PIDParams | None = None, *, dt: float = 1e-3) -> None:
        super().__init__(robot, dt=dt)
        self.params = params or PIDParams()

    def reset(
        self, t: float, q: np.ndarray, v: np.ndarray, ref: ReferenceSample | None = None
    ) -> None:
        """Tune on the start inertia; the integral starts at the gravity load G(q0)."""
        w = self.params.bandwidth
        J = self.inertia_diagonal(q)
        self.kd, self.kp, self.ki = 3 * J * w, 3 * J * w * w, J * w**3
        self.t_track = np.sqrt((self.kp / self.ki) * (self.kd / self.kp))
        self.integral = self.gravity(q).copy()  # bumpless start
        self._prev: tuple[float, np.ndarray, np.ndarray] | None = None

    def step(self, t: float, q: np.ndarray, v: np.ndarray, ref: ReferenceSample) -> np.ndarray:
        """tau [N·m]."""
        e, ed = self.errors(q, v, ref)
        if self._prev is not None:
            t0, e0, wind = self._prev
            self.integral = self.integral + (t - t0) * (self.ki * e0 + wind)
        raw = self.kp * e + self.integral + self.kd * ed
        tau = self.clip(raw)
        self._prev = (t, e, (tau - raw) / self.t_track)
        return tau

    def describe(self) -> dict[str, Any]:
        """Gains used."""
        return {
            "type": "PIDController",
            "kp": self.kp.tolist(),
            "ki": self.ki.tolist(),
            "kd": self.kd.tolist(),
        }


#: The PID's damping ratio: its triple pole gives k_d = sqrt(3) omega_n, zeta = sqrt(3) / 2.
PID_ZETA = math.sqrt(3.0) / 2.0


def _tune(robot: Any, omega: float, dt: float, k_o: float, zeta: float) -> tuple:
    """The triple pole at omega / sqrt(3): omega_n = omega, zeta = sqrt(3) / 2."""
    pole = omega / math.sqrt(3.0)
    values = tuned_values(omega, PID_ZETA, NAN, omega**2, 3.0 * pole) | {"ki": pole**3}
    return PIDController(robot, PIDParams(bandwidth=pole), dt=dt), values


register(
    ControllerSpec(
        name="pid", rank=4, summary="independent-joint PID with anti-windup (no model)",
        parts={"shaping": "none", "observer": "none", "law": "pid", "governor": "off"},
        cls=PIDController, params=PIDParams, build=builder(PIDController, PIDParams),
        tune=_tune, default_bandwidth=15.0 * math.sqrt(3.0),  # omega_n of PIDParams()
        compiled="pid",
    )
)  # fmt: skip
