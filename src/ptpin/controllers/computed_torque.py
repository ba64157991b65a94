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

from .._validation import check_real
from ..feedback import PDLaw
from ..registry import NAN, ControllerSpec, builder, register, tuned_values
from .joint_space import JointSpaceController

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


class ComputedTorqueController(JointSpaceController):
    """Computed-torque PD (inverse dynamics from Pinocchio): the composition of no
    observer, :class:`~ptpin.feedback.PDLaw`, the inverse dynamics and the clip.

    Args:
        robot: The controller's model.
        params: Tuning (default :class:`ComputedTorqueParams`).
        dt: Control period [s].
    """

    def __init__(
        self, robot, params: ComputedTorqueParams | None = None, *, dt: float = 1e-3
    ) -> None:
        p = params or ComputedTorqueParams()
        law = PDLaw(kp=p.bandwidth**2, kd=2.0 * p.damping_ratio * p.bandwidth)
        super().__init__(robot, law=law, limit="clip", friction=p.friction, dt=dt)
        self.params = p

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
        default_bandwidth=20.0, compiled="joint-space",
    )
)  # fmt: skip
