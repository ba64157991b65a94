"""Linear active disturbance rejection control (LADRC).

Each joint is taken as q'' = f + u: a linear ESO of bandwidth w_o (Gao, ACC
2003; :class:`~ptpin.observer.LinearESO`) estimates the total disturbance f
as z3, and the commanded acceleration is

    u = a_d + Kp (q_d - z1) + Kd (v_d - z2) - z3,  Kp = w_c^2, Kd = 2 w_c.

The input gain maps u to torque. ``inertia="full"`` (default) uses the
model's M(q): tau = M(q) u, so the cross-coupling of the joints is not left
to the observer (with M + h D on stiffly damped joints, see
:meth:`~ptpin.joint_friction.JointFriction.sampled_armature`). ``inertia="diagonal"`` is textbook independent-joint ADRC:
tau_j = u_j / b0_j with b0_j = 1 / M_jj(q0); on arms with strongly coupled
joints (Panda) it loses stability at the default bandwidths, which is why
it is not the default. Tuning follows Gao's rule w_o = 3..5 w_c (here
4 w_c). Torques are fitted inside the effort limits keeping their direction
(:class:`~ptpin.saturation.EffortLimiter`) and the ESO is fed the input the
plant receives (anti-windup).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

from .._validation import check_real
from ..errors import ConfigurationError, UnknownNameError
from ..feedback import PDLaw
from ..observer import LinearESOParams
from ..registry import ControllerSpec, builder, register, tuned_values
from .joint_space import JointSpaceController

__all__ = ["ADRCController", "ADRCParams"]


@dataclass(frozen=True, kw_only=True)
class ADRCParams:
    """Attributes:
    bandwidth: Controller bandwidth w_c [rad/s].
    observer_ratio: w_o / w_c.
    inertia: ``"full"`` (tau = M(q) u) or ``"diagonal"`` (tau = u / b0).
    """

    bandwidth: float = 20.0
    observer_ratio: float = 4.0
    inertia: Literal["full", "diagonal"] = "full"

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "bandwidth", check_real("bandwidth", self.bandwidth, gt=0, unit="rad/s")
        )
        object.__setattr__(
            self, "observer_ratio", check_real("observer_ratio", self.observer_ratio, gt=0)
        )
        if self.inertia not in ("full", "diagonal"):
            raise UnknownNameError("ADRC inertia", str(self.inertia), ("full", "diagonal"))


class ADRCController(JointSpaceController):
    """Linear ADRC with a fixed-bandwidth ESO per joint: the composition of a linear ESO
    at w_o, :class:`~ptpin.feedback.PDLaw` on the observer's z1, z2, the inertia alone
    (``"inertia"``, or ``"inertia-diagonal"``) and the closest-torque limit (the clip)."""

    def __init__(self, robot, params: ADRCParams | None = None, *, dt: float = 1e-3) -> None:
        p = params or ADRCParams()
        self.eso_params = LinearESOParams(bandwidth=p.bandwidth * p.observer_ratio)
        full = p.inertia == "full"
        super().__init__(
            robot, law=PDLaw(kp=p.bandwidth**2, kd=2.0 * p.bandwidth, feedback="observer"),
            observer=self.eso_params, actuation="inertia" if full else "inertia-diagonal",
            limit="closest" if full else "clip", dt=dt,
        )  # fmt: skip
        self.params = p

    def describe(self) -> dict[str, Any]:
        """Gains used."""
        return {
            "type": "ADRCController",
            "inertia": self.params.inertia,
            "kp": self.kp,
            "kd": self.kd,
            "w_o": self.eso_params.bandwidth,
            "b0": self.b0.tolist(),
        }


def _tune(robot: Any, omega: float, dt: float, k_o: float, zeta: float) -> tuple:
    if zeta != 1.0:
        raise ConfigurationError(
            f"adrc has zeta = 1 built in (k_d = 2 omega), got zeta={zeta}; "
            "use adrc-ff or computed-torque-eso for another damping"
        )
    params = ADRCParams(bandwidth=omega, observer_ratio=k_o)
    values = tuned_values(omega, zeta, k_o, omega**2, 2.0 * zeta * omega)
    return ADRCController(robot, params, dt=dt), values


register(
    ControllerSpec(
        name="adrc", rank=5, summary="linear ADRC: tau = M(q) u, the ESO estimates the rest",
        parts={"shaping": "none", "observer": "eso", "law": "adrc", "governor": "off"},
        cls=ADRCController, params=ADRCParams, build=builder(ADRCController, ADRCParams),
        tune=_tune, default_bandwidth=20.0, compiled="joint-space",
    )
)  # fmt: skip
