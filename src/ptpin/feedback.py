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

The paper's own schedule of the barrier law (rho(t), the PTPPF (7), the
LTD (19)) stays inside :class:`~ptpin.controllers.PrescribedTimeController`
(``variant="paper"``).

Both laws are stateless: ``step`` returns the law's signals
(xi1, xi2, alpha1, u, hit1, hit2) with xi1 = (x - x_r) / eta_T and, for the PD
law, xi2 = v - v_r, alpha1 = v_r and no barrier hits, so that logs compare.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .backstepping import clip_to_barrier, weighted_control_law
from .errors import UnknownNameError

__all__ = ["FEEDBACK_LAWS", "BarrierLaw", "PDLaw", "make_law"]

#: The feedback laws a composition can use.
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

    kp: np.ndarray
    kd: np.ndarray
    eta_T: np.ndarray
    feedback: str = "measured"

    def __post_init__(self) -> None:
        if self.feedback not in PD_FEEDBACKS:
            raise UnknownNameError("PD feedback", str(self.feedback), PD_FEEDBACKS)

    def step(self, e1, offset, v, v_r, a_r, z3, phi1=None, z2=None) -> tuple:
        """As :meth:`BarrierLaw.step`; ``phi1`` = x - z1 and ``z2`` for observer feedback."""
        w = e1 - offset
        if self.feedback == "observer":
            e, ed = -(w - phi1), v_r - z2
        else:
            e, ed = -w, v_r - v
        u = a_r + self.kd * ed + self.kp * e - z3
        no = np.zeros(np.shape(w), dtype=bool)
        return w / self.eta_T, v - v_r, v_r, u, no, no


def make_law(name: str, **gains) -> BarrierLaw | PDLaw:
    """The law called ``name`` (:data:`FEEDBACK_LAWS`) with its gains."""
    if name == "barrier":
        return BarrierLaw(**gains)
    if name in ("pd", "pd-observer"):
        return PDLaw(**gains, feedback="observer" if name == "pd-observer" else "measured")
    raise UnknownNameError("feedback law", str(name), FEEDBACK_LAWS)
