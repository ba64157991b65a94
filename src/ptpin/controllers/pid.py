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
from ..feedback import PIDLaw
from ..registry import NAN, ControllerSpec, builder, register, tuned_values
from .joint_space import JointSpaceController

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


class PIDController(JointSpaceController):
    """Independent-joint PID with back-calculation anti-windup: the composition of no
    observer, :class:`~ptpin.feedback.PIDLaw`, the torque itself and the clip."""

    def __init__(self, robot, params: PIDParams | None = None, *, dt: float = 1e-3) -> None:
        p = params or PIDParams()
        super().__init__(robot, law=PIDLaw(bandwidth=p.bandwidth), limit="clip", dt=dt)
        self.params = p

    @property
    def ki(self) -> np.ndarray:
        """K_i per joint [N·m/(rad·s)] (after the reset)."""
        return self.law.ki

    def describe(self) -> dict[str, Any]:
        """Gains used."""
        law = self.law
        return {
            "type": "PIDController",
            "kp": law.kp.tolist(),
            "ki": law.ki.tolist(),
            "kd": law.kd.tolist(),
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
        compiled="joint-space",
    )
)  # fmt: skip
