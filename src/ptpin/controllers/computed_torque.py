"""Computed-torque control: exact feedback linearisation with the model.

tau = M(q) (a_d + Kp e + Kd e') + C(q, v) v + G(q) + tau_f(v), e = q_d - q,
computed as one ``pin.rnea(q, v, a_d + Kp e + Kd e')`` plus the URDF
friction model. With an exact model every joint's error obeys
e'' + Kd e' + Kp e = 0: Kp = w^2 and Kd = 2 zeta w place its poles.
With friction compensation on, the inertia is M + h D (the sampled-data
inverse of stiff joint damping, see
:meth:`~ptpin.joint_friction.JointFriction.sampled_armature`), as in the
prescribed-time controller's ``"full"`` mode.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from .._validation import check_real
from ..joint_friction import JointFriction
from ..registry import NAN, ControllerSpec, builder, register, tuned_values
from ..trajectories import ReferenceSample
from ._joint_space import JointSpaceBase

__all__ = ["ComputedTorqueController", "ComputedTorqueParams"]


@dataclass(frozen=True, kw_only=True)
class ComputedTorqueParams:
    """Attributes:
    bandwidth: Error-dynamics natural frequency w [rad/s].
    damping_ratio: zeta.
    friction: Compensate the URDF damping and friction too.
    """

    bandwidth: float = 20.0
    damping_ratio: float = 1.0
    friction: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "bandwidth", check_real("bandwidth", self.bandwidth, gt=0, unit="rad/s")
        )
        object.__setattr__(
            self, "damping_ratio", check_real("damping_ratio", self.damping_ratio, gt=0)
        )


class ComputedTorqueController(JointSpaceBase):
    """Computed-torque PD (inverse dynamics from Pinocchio)."""

    def __init__(
        self, robot, params: ComputedTorqueParams | None = None, *, dt: float = 1e-3
    ) -> None:
        super().__init__(robot, dt=dt)
        self.params = p = params or ComputedTorqueParams()
        self.kp = p.bandwidth**2
        self.kd = 2.0 * p.damping_ratio * p.bandwidth
        self.friction = JointFriction(damping=robot.damping, coulomb=robot.friction, smoothing=0.1)
        self._armature = np.asarray(robot.model.armature, dtype=float).copy()

    def reset(
        self, t: float, q: np.ndarray, v: np.ndarray, ref: ReferenceSample | None = None
    ) -> None:
        """Nothing to reset."""

    def step(self, t: float, q: np.ndarray, v: np.ndarray, ref: ReferenceSample) -> np.ndarray:
        """tau [N·m]."""
        e, ed = self.errors(q, v, ref)
        fr = self.friction
        use_friction = self.params.friction and fr.active
        if use_friction:
            self.model.armature = fr.sampled_armature(self._armature, self.dt, v)
        tau = pin.rnea(self.model, self.data, q, v, np.asarray(ref.a) + self.kp * e + self.kd * ed)
        if use_friction:
            tau = tau + fr.torque(v)
        return self.clip(tau)

    def describe(self) -> dict[str, Any]:
        """Gains used."""
        return {"type": "ComputedTorqueController", "kp": self.kp, "kd": self.kd}


def _tune(robot: Any, omega: float, dt: float, k_o: float, zeta: float) -> tuple:
    params = ComputedTorqueParams(bandwidth=omega, damping_ratio=zeta)
    return ComputedTorqueController(robot, params, dt=dt), tuned_values(
        omega, zeta, NAN, omega**2, 2.0 * zeta * omega
    )


register(
    ControllerSpec(
        name="computed-torque", rank=3, summary="computed torque: PD on the model-compensated error",
        parts={"shaping": "none", "observer": "none", "law": "pd", "governor": "off"},
        cls=ComputedTorqueController, params=ComputedTorqueParams,
        build=builder(ComputedTorqueController, ComputedTorqueParams), tune=_tune,
        default_bandwidth=20.0, compiled="computed-torque",
    )
)  # fmt: skip
