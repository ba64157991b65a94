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
(:class:`~ptpin.saturation.EffortLimiter`, ``"scale"``) and the ESO is fed
the acceleration the plant then receives (anti-windup).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import pinocchio as pin

from .._validation import check_real
from ..errors import ConfigurationError
from ..joint_friction import JointFriction
from ..observer import LinearESO, LinearESOParams
from ..registry import ControllerSpec, builder, register, tuned_values
from ..saturation import EffortLimiter
from ..trajectories import ReferenceSample
from ._joint_space import JointSpaceBase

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


class ComputedTorqueESOController(JointSpaceBase):
    """Computed torque with a linear ESO cancelling the residual acceleration.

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
        super().__init__(robot, dt=dt)
        self.params = p = params or ComputedTorqueESOParams()
        w_o = p.observer_bandwidth
        if w_o * self.dt >= 2.0:
            raise ConfigurationError(
                f"control step dt={self.dt} s cannot resolve the ESO bandwidth {w_o:g} rad/s: "
                f"need dt < {2 / w_o:.3g} s (or a lower bandwidth)"
            )
        self.control_dt = self.dt
        self.kp = p.bandwidth**2
        self.kd = 2.0 * p.damping_ratio * p.bandwidth
        self.eso_params = LinearESOParams(bandwidth=w_o)
        self._limiter = EffortLimiter(robot, "scale")
        self._friction = JointFriction(damping=robot.damping, coulomb=robot.friction, smoothing=0.1)
        self._use_friction = p.friction and self.friction.active
        self._armature = np.asarray(robot.model.armature, dtype=float).copy()
        self.eso = LinearESO(self.eso_params, self.n)
        self._prev: tuple[float, np.ndarray, np.ndarray] | None = None
        self._last: dict[str, np.ndarray] = {}

    @property
    def friction(self) -> JointFriction:
        """The friction model the torque compensates (URDF damping and Coulomb
        friction, smoothing 0.1 rad/s; read-only; compensated only where it is
        active and ``params.friction``)."""
        return self._friction

    def reset(
        self, t: float, q: np.ndarray, v: np.ndarray, ref: ReferenceSample | None = None
    ) -> None:
        """The ESO starts at the measured state with z3 = 0."""
        self.eso = LinearESO(self.eso_params, self.n)
        self.eso.reset(self.robot.joint_positions(q), v, np.zeros(self.n))
        self._prev = None
        self._last = {}

    def step(self, t: float, q: np.ndarray, v: np.ndarray, ref: ReferenceSample) -> np.ndarray:
        """tau [N·m] for the measured state (q, v) at time t [s]."""
        if self._prev is not None:
            t0, phi1_0, u0 = self._prev
            self.eso.update(t0, phi1_0, u0, t - t0)
        eso = self.eso
        phi1 = self.robot.joint_error(q, eso.z1)  # x1 - z1, wrapped
        e, ed = self.errors(q, v, ref)
        if self.feedback == "observer":
            e, ed = e + phi1, np.asarray(ref.v) - eso.z2  # q_d - z1, v_d - z2
        u = np.asarray(ref.a) + self.kd * ed + self.kp * e - eso.z3
        tau, u_applied = self._torque(q, v, u)
        self._prev = (t, phi1, u_applied)
        self._last = {"u": u, "u_applied": u_applied, "phi1": phi1}
        return tau

    def _torque(self, q: np.ndarray, v: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(tau, the acceleration the plant gets): M u + C v + G (+ tau_f), fitted to the limits."""
        if self._use_friction:
            armature = self.friction.sampled_armature(self._armature, self.dt, v)
            self.model.armature = armature
            self._limiter.set_armature(armature)
        tau = pin.rnea(self.model, self.data, q, v, u)
        if self._use_friction:
            tau = tau + self.friction.torque(v)
        if self.params.saturate and self._limiter.exceeded(tau):
            return self._limiter.fit(q, u, tau)
        return tau, u

    def report(self) -> dict[str, np.ndarray]:
        """Observer states z1 [rad], z2 [rad/s], z3 [rad/s²], the law's u and the applied u [rad/s²]."""
        eso = self.eso
        return {"z1": eso.z1.copy(), "z2": eso.z2.copy(), "z3": eso.z3.copy(), **self._last}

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
            "friction": self._use_friction,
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
        tune=_tuner(ADRCFeedforwardController), default_bandwidth=20.0, compiled="adrc-ff",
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
        compiled="computed-torque-eso",
    )
)  # fmt: skip
