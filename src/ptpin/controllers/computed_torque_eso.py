"""Computed torque plus a linear ESO on the residual: the ablation of the
prescribed-time controller (``/shared/spec/evaluation.md``, "The ablation").

    tau = M(q) u + C(q, v) v + G(q) + tau_f(v),
    u   = a_d + k_d e' + k_p e - z3,       e = q_d - q,

with a third-order linear ESO per joint on the acceleration channel (input
gain b0 = 1), all poles at -w_o, beta = (3 w_o, 3 w_o^2, w_o^3)
(:class:`~ptpin.observer.LinearESO`). With the model exact the plant is
q'' = u + f, f = -M(q)^-1 tau_d (the disturbance stands on the left of the
plant's equation (1)), z3 estimates f, and the error obeys
e'' + k_d e' + k_p e = z3 - f -> 0. Tuning by one closed-loop bandwidth
omega: k_p = omega^2, k_d = 2 zeta omega, w_o = k_o omega.

:class:`ADRCFeedforwardController` is the same law with ADRC's feedback on
the observer's states, u = a_d + k_d (v_d - z2) + k_p (q_d - z1) - z3, and
the same model feed-forward. The two differ only there: computed torque +
ESO feeds back the measurement (no lag, all of its noise), ADRC the
observer's filtered estimates (less noise, the observer's lag inside the
loop). The existing :class:`~ptpin.controllers.ADRCController` has neither
C v + G nor friction: its observer must estimate them.

Torques are fitted inside the model's effort limits keeping their direction
(:class:`~ptpin.saturation.EffortLimiter`, ``"scale"``; the limit
``"scale-closest"`` of :class:`~ptpin.controllers.JointSpaceController`) and
the ESO is fed the acceleration the plant then receives (anti-windup).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

from .._validation import check_real
from ..feedback import PDLaw
from ..observer import LinearESOParams
from ..registry import ControllerSpec, builder, register, tuned_values
from .joint_space import JointSpaceController

__all__ = [
    "FEEDBACKS",
    "ADRCFeedforwardController",
    "ComputedTorqueESOController",
    "ComputedTorqueESOParams",
]

#: Where the PD acts: on the measurement or on the observer's estimates.
FEEDBACKS = ("measured", "observer")


@dataclass(frozen=True, kw_only=True)
class ComputedTorqueESOParams:
    """Attributes:
    bandwidth: Closed-loop natural frequency omega [rad/s]: k_p = omega^2.
    damping_ratio: zeta: k_d = 2 zeta omega.
    observer_ratio: k_o = w_o / omega (3-5 is usual).
    friction: Compensate the URDF damping and friction too.
    saturate: Fit the torque into the model's effort limits (anti-windup).
    """

    bandwidth: float = 20.0
    damping_ratio: float = 1.0
    observer_ratio: float = 4.0
    friction: bool = True
    saturate: bool = True

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "bandwidth", check_real("bandwidth", self.bandwidth, gt=0, unit="rad/s"))
        s(self, "damping_ratio", check_real("damping_ratio", self.damping_ratio, gt=0))
        s(self, "observer_ratio", check_real("observer_ratio", self.observer_ratio, gt=0))

    @property
    def observer_bandwidth(self) -> float:
        """w_o = k_o omega [rad/s]."""
        return self.observer_ratio * self.bandwidth


class ComputedTorqueESOController(JointSpaceController):
    """Computed torque with a linear ESO cancelling the residual acceleration: the
    composition of a linear ESO at w_o, :class:`~ptpin.feedback.PDLaw` on the
    measurement, the inverse dynamics and the ``"scale-closest"`` limit.

    Args:
        robot: The controller's model.
        params: Tuning (default :class:`ComputedTorqueESOParams`).
        dt: Control period [s]; w_o dt must be below 2 (explicit Euler).
    """

    #: Where the PD acts (:data:`FEEDBACKS`): the measured state here.
    feedback: Literal["measured", "observer"] = "measured"

    def __init__(
        self, robot, params: ComputedTorqueESOParams | None = None, *, dt: float = 1e-3
    ) -> None:
        p = params or ComputedTorqueESOParams()
        self.eso_params = LinearESOParams(bandwidth=p.observer_bandwidth)
        super().__init__(
            robot, law=PDLaw(kp=p.bandwidth**2, kd=2.0 * p.damping_ratio * p.bandwidth,
                             feedback=self.feedback),
            observer=self.eso_params, limit="scale-closest" if p.saturate else "none",
            friction=p.friction, dt=dt,
        )  # fmt: skip
        self.params = p

    def describe(self) -> dict[str, Any]:
        """Gains used."""
        p = self.params
        return {
            "type": type(self).__name__,
            "feedback": self.feedback,
            "kp": self.kp,
            "kd": self.kd,
            "omega": p.bandwidth,
            "zeta": p.damping_ratio,
            "k_o": p.observer_ratio,
            "w_o": p.observer_bandwidth,
            "friction": self.compensates_friction,
        }


class ADRCFeedforwardController(ComputedTorqueESOController):
    """ADRC with model feed-forward: the PD on the ESO's z1, z2 (module doc).

    Same arguments as :class:`ComputedTorqueESOController`.
    """

    feedback: Literal["measured", "observer"] = "observer"


def _tuner(cls: type) -> Any:
    def tune(robot: Any, omega: float, dt: float, k_o: float, zeta: float) -> tuple:
        params = ComputedTorqueESOParams(bandwidth=omega, damping_ratio=zeta, observer_ratio=k_o)
        return cls(robot, params, dt=dt), tuned_values(
            omega, zeta, k_o, omega**2, 2.0 * zeta * omega
        )

    return tune


register(
    ControllerSpec(
        name="adrc-ff", rank=6, summary="ADRC with model feed-forward: PD on the ESO's z1, z2",
        parts={"shaping": "none", "observer": "eso", "law": "pd-observer", "governor": "off"},
        cls=ADRCFeedforwardController, params=ComputedTorqueESOParams,
        build=builder(ADRCFeedforwardController, ComputedTorqueESOParams),
        tune=_tuner(ADRCFeedforwardController), default_bandwidth=20.0, compiled="joint-space",
    )
)  # fmt: skip
register(
    ControllerSpec(
        name="computed-torque-eso", rank=7,
        summary="computed torque + a linear ESO on the residual (the ablation)",
        parts={"shaping": "none", "observer": "eso", "law": "pd", "governor": "off"},
        cls=ComputedTorqueESOController, params=ComputedTorqueESOParams,
        build=builder(ComputedTorqueESOController, ComputedTorqueESOParams),
        tune=_tuner(ComputedTorqueESOController), default_bandwidth=20.0,
        compiled="joint-space",
    )
)  # fmt: skip
