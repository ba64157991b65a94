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

import numpy as np

from .._validation import check_real
from ..errors import ConfigurationError, UnknownNameError
from ..joint_friction import JointFriction
from ..observer import LinearESO, LinearESOParams
from ..registry import ControllerSpec, builder, register, tuned_values
from ..saturation import EffortLimiter
from ..trajectories import ReferenceSample
from ._joint_space import JointSpaceBase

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


class ADRCController(JointSpaceBase):
    """Linear ADRC with a fixed-bandwidth ESO per joint."""

    def __init__(self, robot, params: ADRCParams | None = None, *, dt: float = 1e-3) -> None:
        super().__init__(robot, dt=dt)
        self.params = p = params or ADRCParams()
        w_o = p.bandwidth * p.observer_ratio
        if w_o * dt >= 2.0:
            raise ConfigurationError(
                f"control step dt={dt} s cannot resolve the ESO bandwidth {w_o:g} rad/s: need dt < {2 / w_o:.3g} s"
            )
        self.kp, self.kd = p.bandwidth**2, 2.0 * p.bandwidth
        self.eso_params = LinearESOParams(bandwidth=w_o)
        self._limiter = EffortLimiter(robot)
        self._friction = JointFriction(damping=robot.damping, coulomb=robot.friction, smoothing=0.1)
        self._armature = np.asarray(robot.model.armature, dtype=float).copy()

    @property
    def friction(self) -> JointFriction:
        """The friction model the torque compensates (URDF damping and Coulomb
        friction, smoothing 0.1 rad/s; read-only; compensated only where it is
        active)."""
        return self._friction

    def reset(
        self, t: float, q: np.ndarray, v: np.ndarray, ref: ReferenceSample | None = None
    ) -> None:
        """b0 from the start inertia; the ESO starts at the measured state."""
        self.b0 = 1.0 / self.inertia_diagonal(q)
        self.eso = LinearESO(self.eso_params, self.n)
        self.eso.reset(self.robot.joint_positions(q), v, np.zeros(self.n))
        self._prev: tuple[float, np.ndarray, np.ndarray] | None = None

    def step(self, t: float, q: np.ndarray, v: np.ndarray, ref: ReferenceSample) -> np.ndarray:
        """tau [N·m]."""
        if self._prev is not None:
            t0, phi1, u0 = self._prev
            self.eso.update(t0, phi1, u0, t - t0)
        eso, robot = self.eso, self.robot
        phi1 = robot.joint_error(q, eso.z1)
        e = phi1 - robot.joint_error(q, ref.q)  # q_d - z1, wrapped
        u = np.asarray(ref.a) + self.kp * e + self.kd * (np.asarray(ref.v) - eso.z2) - eso.z3
        if self.params.inertia == "full":
            if self.friction.active:
                self._limiter.set_armature(
                    self.friction.sampled_armature(self._armature, self.dt, v)
                )
            tau = self._limiter.inertia_times(q, u)
            if self._limiter.exceeded(tau):
                tau, u = self._limiter.fit(q, u, tau)
        else:
            tau = self.clip(u / self.b0)
            u = self.b0 * tau
        self._prev = (t, phi1, u)
        return tau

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
        tune=_tune, default_bandwidth=20.0, compiled="adrc",
    )
)  # fmt: skip
