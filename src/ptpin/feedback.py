"""Feedback laws on the model-compensated error, a part of a controller composition
(issue 21).

Each law maps the error to the tracked reference x_r = x_d + offset (the
offset from :mod:`ptpin.shaping` and :mod:`ptpin.governor`) to the commanded
acceleration u [rad/s²] of the model-compensated plant q'' = u + x3, where
z3 (an observer's estimate of x3, or 0) is subtracted:

- :class:`BarrierLaw`: backstepping with barrier Lyapunov functions on
  x - x_r, equations (13)-(22) of the paper in the bandwidth design of
  :mod:`ptpin.tuning` (no rho(t) gains; the barrier cross weight gamma sets
  the stiffness; :func:`~ptpin.backstepping.weighted_control_law`);
- :class:`PDLaw`: computed torque, u = a_r + k_d (v_r - v) + k_p (x_r - x) - z3
  (or, ``feedback="observer"``, ADRC's PD on the observer's z1, z2).

Two laws command a torque [N·m] directly, joint by joint, tuned on the start
inertia J_j = M_jj(q0) (the joint-space baselines,
:class:`~ptpin.controllers.JointSpaceController`):

- :class:`JointPDLaw`: PD + gravity's PD, tau_fb = K_p e + K_d e' with
  K_p = J w^2, K_d = 2 zeta J w (Takegaki & Arimoto, 1981);
- :class:`PIDLaw`: PID with back-calculation anti-windup (Astrom & Hagglund,
  1995), the triple pole of J s^3 + K_d s^2 + K_p s + K_i at -w.

Every law has ``command(t, e, v, v_r, a_r, phi1, z2, z3)``: the command
(acceleration [rad/s²], or torque [N·m] where ``output == "torque"``) for
e = x_r - x (wrapped), and ``settle(t, e, command, tau)`` after the effort
limit (the PID's anti-windup; a no-op for the others).

The paper's own schedule of the barrier law (rho(t), the PTPPF (7), the
LTD (19)) stays inside :class:`~ptpin.controllers.PrescribedTimeController`
(``variant="paper"``).

Both laws are stateless: ``step`` returns the law's signals
(xi1, xi2, alpha1, u, hit1, hit2) with xi1 = (x - x_r) / eta_T and, for the PD
law, xi2 = v - v_r, alpha1 = v_r and no barrier hits, so that logs compare.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ._validation import per_joint
from .backstepping import clip_to_barrier, weighted_control_law
from .errors import UnknownNameError

__all__ = ["FEEDBACK_LAWS", "BarrierLaw", "JointPDLaw", "PDLaw", "PIDLaw", "make_law"]

#: The feedback laws of the prescribed-time composition.
FEEDBACK_LAWS = ("barrier", "pd", "pd-observer")
#: Where a PD law acts.
PD_FEEDBACKS = ("measured", "observer")


@dataclass(frozen=True, kw_only=True, eq=False)
class BarrierLaw:
    """BLF backstepping on x - x_r (module doc), per joint.

    Attributes:
        k_alpha: k_alpha of (16) [1/s].
        k_u: k_u of (22) [1/s].
        L2: Barrier width on xi2 (20) [rad/s].
        cross: The barrier cross weight gamma (:mod:`ptpin.tuning`).
        eta_T: Barrier on x - x_r [rad].
        margin: Relative distance to a barrier at which the law is clipped.
    """

    k_alpha: np.ndarray
    k_u: np.ndarray
    L2: np.ndarray
    cross: np.ndarray
    eta_T: np.ndarray
    margin: float

    def step(self, e1, offset, v, v_r, a_r, z3, phi1=None, z2=None) -> tuple:
        """(xi1, xi2, alpha1, u, hit1, hit2) for e1 = x - x_d [rad] (wrapped), the
        offset of x_r [rad], v [rad/s], v_r, a_r the reference's velocity and
        acceleration and z3 [rad/s²] the disturbance estimate."""
        eta_e = self.eta_T
        xi1, hit1 = clip_to_barrier((e1 - offset) / eta_e, 1.0, self.margin)
        alpha1 = v_r - self.k_alpha * xi1
        xi2, hit2 = clip_to_barrier(v - alpha1, self.L2, self.margin)
        alpha1_dot = a_r - self.k_alpha * (v - v_r) / eta_e
        u = weighted_control_law(xi1, xi2, eta_e, z3, alpha1_dot, self.k_u, self.cross, self.L2)
        return xi1, xi2, alpha1, u, hit1, hit2


@dataclass(frozen=True, kw_only=True, eq=False)
class PDLaw:
    """Computed torque's PD on the model-compensated error (module doc).

    Attributes:
        kp: k_p = omega^2 [1/s²].
        kd: k_d = 2 zeta omega [1/s].
        eta_T: The bound the logged xi1 is scaled by [rad] (the law does not use it).
        feedback: ``"measured"`` (the PD on x, v) or ``"observer"`` (on z1, z2).
    """

    kp: Any
    kd: Any
    eta_T: Any = 1.0
    feedback: str = "measured"

    #: It commands an acceleration [rad/s²] (of the model-compensated plant), made a torque
    #: by the inverse dynamics unless a composition says otherwise.
    output = "acceleration"
    actuation = "inverse-dynamics"

    def __post_init__(self) -> None:
        if self.feedback not in PD_FEEDBACKS:
            raise UnknownNameError("PD feedback", str(self.feedback), PD_FEEDBACKS)

    @property
    def reads_observer(self) -> bool:
        """Whether it feeds back the observer's z1, z2 (``feedback="observer"``)."""
        return self.feedback == "observer"

    def reset(self, inertia: np.ndarray, gravity: np.ndarray) -> None:
        """Nothing to tune at the start."""

    def command(self, t, e, v, v_r, a_r, phi1, z2, z3) -> np.ndarray:
        """u [rad/s²] for e = x_r - x [rad] (module doc); ``phi1`` = x - z1, ``z2``
        for observer feedback, ``z3`` the disturbance estimate (0 without observer)."""
        if self.feedback == "observer":
            e, ed = e + phi1, v_r - z2
        else:
            ed = v_r - v
        return a_r + self.kd * ed + self.kp * e - z3

    def settle(self, t, e, command, tau) -> None:
        """Nothing to wind back."""

    def step(self, e1, offset, v, v_r, a_r, z3, phi1=None, z2=None) -> tuple:
        """As :meth:`BarrierLaw.step`; ``phi1`` = x - z1 and ``z2`` for observer feedback."""
        w = e1 - offset
        u = self.command(None, -w, v, v_r, a_r, phi1, z2, z3)
        no = np.zeros(np.shape(w), dtype=bool)
        return w / self.eta_T, v - v_r, v_r, u, no, no


class JointPDLaw:
    """PD + gravity's joint PD in torque, tuned on the start inertia (module doc).

    Args:
        bandwidth: w [rad/s] of each decoupled joint.
        damping_ratio: zeta.
        kp: Explicit K_p [N·m/rad] (per joint or one for all); ``None``: J w^2.
        kd: Explicit K_d [N·m·s/rad]; ``None``: 2 zeta J w.
    """

    output = "torque"
    actuation = "gravity"
    reads_observer = False

    def __init__(self, *, bandwidth: float, damping_ratio: float, kp: Any = None, kd: Any = None):
        self.bandwidth, self.damping_ratio = float(bandwidth), float(damping_ratio)
        self.explicit = {"kp": kp, "kd": kd}

    def reset(self, inertia: np.ndarray, gravity: np.ndarray) -> None:
        """K_p, K_d from the start inertia J = diag M(q0) [kg·m²] (or the explicit gains)."""
        n, w, z = len(inertia), self.bandwidth, self.damping_ratio
        kp, kd = self.explicit["kp"], self.explicit["kd"]
        self.kp = per_joint("kp", kp, n, ge=0) if kp is not None else inertia * w * w
        self.kd = per_joint("kd", kd, n, ge=0) if kd is not None else 2.0 * z * inertia * w

    def command(self, t, e, v, v_r, a_r, phi1, z2, z3) -> np.ndarray:
        """K_p e + K_d (v_r - v) [N·m]."""
        return self.kp * e + self.kd * (v_r - v)

    def settle(self, t, e, command, tau) -> None:
        """Nothing to wind back."""


class PIDLaw:
    """PID in torque with back-calculation anti-windup (module doc):
    tau = K_p e + I + K_d e', I' = K_i e + (tau_sat - tau) / T_t, T_t = sqrt(T_i T_d);
    K_d = 3 J w, K_p = 3 J w^2, K_i = J w^3 on the start inertia, and I starts at the
    start's gravity load G(q0) (bumpless).

    Args:
        bandwidth: w [rad/s], the triple pole of each joint's loop.
    """

    output = "torque"
    actuation = "torque"
    reads_observer = False

    def __init__(self, *, bandwidth: float) -> None:
        self.bandwidth = float(bandwidth)

    def reset(self, inertia: np.ndarray, gravity: np.ndarray) -> None:
        """The gains from J = diag M(q0) [kg·m²]; I = G(q0) [N·m]."""
        w, J = self.bandwidth, inertia
        self.kd, self.kp, self.ki = 3 * J * w, 3 * J * w * w, J * w**3
        self.t_track = np.sqrt((self.kp / self.ki) * (self.kd / self.kp))
        self.integral = np.array(gravity, dtype=float)
        self._prev: tuple[float, np.ndarray, np.ndarray] | None = None

    def command(self, t, e, v, v_r, a_r, phi1, z2, z3) -> np.ndarray:
        """The raw torque [N·m], the integral advanced from the last step."""
        if self._prev is not None:
            t0, e0, wind = self._prev
            self.integral = self.integral + (t - t0) * (self.ki * e0 + wind)
        return self.kp * e + self.integral + self.kd * (v_r - v)

    def settle(self, t, e, command, tau) -> None:
        """Keep e and the wind-back (tau - raw) / T_t for the next step."""
        self._prev = (t, e, (tau - command) / self.t_track)


def make_law(name: str, **gains) -> BarrierLaw | PDLaw:
    """The law called ``name`` (:data:`FEEDBACK_LAWS`) with its gains."""
    if name == "barrier":
        return BarrierLaw(**gains)
    if name in ("pd", "pd-observer"):
        return PDLaw(**gains, feedback="observer" if name == "pd-observer" else "measured")
    raise UnknownNameError("feedback law", str(name), FEEDBACK_LAWS)
