"""PD control with gravity compensation: tau = Kp (q_d - q) + Kd (v_d - v) + G(q).

The classic joint-space regulator (Takegaki & Arimoto, 1981), here used for
tracking without feedforward. Tuning, per joint j: with J_j = M_jj(q0) the
joint's inertia at the start, Kp = J_j w^2 and Kd = 2 zeta J_j w place the
decoupled joint's poles at natural frequency w with damping ratio zeta.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from .._validation import check_real
from ..feedback import JointPDLaw
from ..registry import NAN, ControllerSpec, builder, register, tuned_values
from .joint_space import JointSpaceController

__all__ = ["PDGravityController", "PDGravityParams"]


@dataclass(frozen=True, kw_only=True)
class PDGravityParams:
    """Attributes:
    bandwidth: Natural frequency w [rad/s] of each joint's loop.
    damping_ratio: zeta.
    kp, kd: Explicit gains [N·m/rad], [N·m·s/rad] (override the tuning).
    """

    bandwidth: float = 20.0
    damping_ratio: float = 1.0
    kp: Any = None
    kd: Any = None

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "bandwidth", check_real("bandwidth", self.bandwidth, gt=0, unit="rad/s")
        )
        object.__setattr__(
            self, "damping_ratio", check_real("damping_ratio", self.damping_ratio, gt=0)
        )


class PDGravityController(JointSpaceController):
    """PD + gravity compensation for any robot of 1-DOF joints: the composition of no
    observer, :class:`~ptpin.feedback.JointPDLaw` (tuned on the start inertia), gravity
    and the clip.

    Args:
        robot: The controller's model.
        params: Gains or tuning.
        dt: Control period [s].
    """

    def __init__(self, robot, params: PDGravityParams | None = None, *, dt: float = 1e-3) -> None:
        p = params or PDGravityParams()
        law = JointPDLaw(bandwidth=p.bandwidth, damping_ratio=p.damping_ratio, kp=p.kp, kd=p.kd)
        super().__init__(robot, law=law, limit="clip", dt=dt)
        self.params = p

    def describe(self) -> dict[str, Any]:
        """Gains used, for the result's metadata."""
        return {"type": "PDGravityController", "kp": self.kp.tolist(), "kd": self.kd.tolist()}


def _tune(robot: Any, omega: float, dt: float, k_o: float, zeta: float) -> tuple:
    params = PDGravityParams(bandwidth=omega, damping_ratio=zeta)
    return PDGravityController(robot, params, dt=dt), tuned_values(
        omega, zeta, NAN, omega**2, 2.0 * zeta * omega
    )


register(
    ControllerSpec(
        name="pd-gravity", rank=2, summary="PD + gravity compensation (no model feed-forward)",
        parts={"shaping": "none", "observer": "none", "law": "pd-gravity", "governor": "off"},
        cls=PDGravityController, params=PDGravityParams,
        build=builder(PDGravityController, PDGravityParams), tune=_tune,
        default_bandwidth=20.0, compiled="joint-space",
    )
)  # fmt: skip
