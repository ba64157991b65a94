"""A joint-space controller composed of parts: observer, feedback law, actuation and
effort limit (issue 21).

Every built-in baseline is one of these compositions (its own file declares
which), and a user can compose others from the same parts (e.g. computed
torque with an ESO and the closest-torque limit). Each step:

1. the observer (:mod:`ptpin.observer`: none, or a linear ESO) advances
   from the last step with the acceleration the plant then received;
2. the feedback law (:mod:`ptpin.feedback`) gives its command for
   e = x_r - x (wrapped on continuous joints), e' = v_r - v and, if it reads
   them, the observer's z1, z2; z3 is subtracted by the acceleration laws;
3. the actuation (:data:`ACTUATIONS`) makes it a torque:

   - ``"inverse-dynamics"``: tau = M u + C v + G (+ the URDF friction model,
     with the sampled-data inertia M + h D, see
     :meth:`~ptpin.joint_friction.JointFriction.sampled_armature`): one RNEA;
   - ``"inertia"``: tau = (M + h D) u, the observer left to estimate C v + G
     and friction (ADRC);
   - ``"inertia-diagonal"``: tau_j = u_j / b0_j, b0_j = 1 / M_jj(q0)
     (textbook independent-joint ADRC);
   - ``"gravity"``: tau = tau_fb + G(q) (PD + gravity);
   - ``"torque"``: tau = tau_fb (PID);

4. the effort limit (:data:`LIMITS`): ``"clip"`` joint by joint;
   ``"scale-closest"`` u shortened as a whole, and where no shortening fits the
   closest torque (:class:`~ptpin.saturation.EffortLimiter`, ``"scale"``);
   ``"closest"`` the torque inside the limits whose acceleration is closest
   to u; ``"none"``. The observer is fed the acceleration the limited torque
   gives (anti-windup).

The reference shaping and the limit governor wrap it from outside
(:func:`ptpin.with_arrival`, :func:`ptpin.with_governor`). The compiled kernel
runs the same composition from the same parts (kind ``"joint-space"``,
:mod:`ptpin._fast.controller_layouts`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pinocchio as pin

from .._validation import per_joint
from ..errors import ConfigurationError, UnknownNameError
from ..joint_friction import JointFriction
from ..observer import LinearESO, LinearESOParams, NoObserverParams
from ..saturation import EffortLimiter
from ..trajectories import ReferenceSample
from .base import Controller

__all__ = ["ACTUATIONS", "LIMITS", "JointSpaceController"]

#: How a law's command becomes a torque (module doc); the torque laws take the last two.
ACTUATIONS = ("inverse-dynamics", "inertia", "inertia-diagonal", "gravity", "torque")
#: How a torque is fitted into the effort limits (module doc).
LIMITS = ("clip", "scale-closest", "closest", "none")
_TORQUE_ACTUATIONS = ("gravity", "torque")
_OBSERVERS = (NoObserverParams, LinearESOParams)


class JointSpaceController(Controller):
    """Observer, feedback law, actuation and effort limit, composed (module doc).

    Args:
        robot: The controller's model.
        law: A law of :mod:`ptpin.feedback` (:class:`~ptpin.feedback.PDLaw`,
            :class:`~ptpin.feedback.JointPDLaw`, :class:`~ptpin.feedback.PIDLaw`); it
            belongs to this controller (the torque laws keep their gains and state).
        observer: :class:`~ptpin.observer.NoObserverParams` or
            :class:`~ptpin.observer.LinearESOParams`.
        actuation: One of :data:`ACTUATIONS`; ``None``: the law's own (its ``actuation``:
            ``"inverse-dynamics"`` for :class:`~ptpin.feedback.PDLaw`, ``"gravity"`` for
            :class:`~ptpin.feedback.JointPDLaw`, ``"torque"`` for :class:`~ptpin.feedback.PIDLaw`).
        limit: One of :data:`LIMITS`.
        friction: Compensate the URDF damping and friction (``"inverse-dynamics"``: the
            torque and the sampled-data inertia; ``"inertia"``: the inertia only).
        dt: Control period [s]; an ESO needs w_o dt < 2 (explicit Euler).

    Raises:
        ConfigurationError: A part of an unknown kind, an observer or an acceleration
            actuation with a law commanding a torque, or an ESO the step cannot resolve.
    """

    def __init__(
        self,
        robot: Any,
        *,
        law: Any,
        observer: NoObserverParams | LinearESOParams | None = None,
        actuation: str | None = None,
        limit: str = "clip",
        friction: bool = True,
        dt: float = 1e-3,
    ) -> None:
        robot.require_one_dof()
        self.robot, self.n = robot, robot.nv
        self.dt = self.control_dt = float(dt)
        self.model = robot.model.copy()  # its armature follows M + h D (module doc, 3)
        self.data = self.model.createData()
        self.effort = robot.effort_limit
        self.law = law
        self.observer_params = observer = observer or NoObserverParams()
        torque_law = getattr(law, "output", None) == "torque"
        if actuation is None:
            actuation = getattr(law, "actuation", "inverse-dynamics")
        self._check(law, observer, actuation, limit, torque_law)
        self.actuation, self.limit = actuation, limit
        self._friction = JointFriction(damping=robot.damping, coulomb=robot.friction, smoothing=0.1)
        self.compensates_friction = bool(friction) and self._friction.active
        self._armature = np.asarray(robot.model.armature, dtype=float).copy()
        method = {"scale-closest": "scale", "closest": "closest"}.get(limit, "closest")
        self._limiter = EffortLimiter(robot, method)
        if self.has_observer:  # its state before the first reset: z = 0
            self.eso = LinearESO(observer, self.n)
        self._prev: tuple[float, np.ndarray, np.ndarray] | None = None
        self._last: dict[str, np.ndarray] = {}

    def _check(self, law: Any, observer: Any, actuation: str, limit: str, torque_law: bool) -> None:
        for name, value, allowed in (
            ("actuation", actuation, ACTUATIONS),
            ("limit", limit, LIMITS),
        ):
            if value not in allowed:
                raise UnknownNameError(name, str(value), allowed)
        missing = [m for m in ("reset", "command", "settle") if not callable(getattr(law, m, None))]
        if missing:
            raise ConfigurationError(
                f"law {law!r} has no {', '.join(missing)}: a law has reset(inertia, gravity), "
                "command(t, e, v, v_r, a_r, phi1, z2, z3) and settle(t, e, command, tau), as "
                "those of ptpin.feedback (PDLaw, JointPDLaw, PIDLaw)"
            )
        for gain in ("kp", "kd"):  # PDLaw's gains: one for all joints or one per joint
            if hasattr(law, gain) and getattr(law, "output", None) != "torque":
                per_joint(f"law {gain}", getattr(law, gain), self.n, ge=0)
        if not isinstance(observer, _OBSERVERS):
            raise ConfigurationError(
                f"observer must be NoObserverParams or LinearESOParams, got {observer!r}"
            )
        if torque_law != (actuation in _TORQUE_ACTUATIONS):
            raise ConfigurationError(
                f"{type(law).__name__} commands {'a torque' if torque_law else 'an acceleration'}"
                f": actuation must be one of "
                f"{_TORQUE_ACTUATIONS if torque_law else ACTUATIONS[:3]}, got {actuation!r}"
            )
        self.has_observer = isinstance(observer, LinearESOParams)
        if self.has_observer and torque_law:
            raise ConfigurationError(
                f"an observer needs a law commanding an acceleration (the ESO's input); "
                f"{type(law).__name__} commands a torque"
            )
        if getattr(law, "reads_observer", False) and not self.has_observer:
            raise ConfigurationError("a PD on the observer's z1, z2 needs an observer (an ESO)")
        if limit in ("scale-closest", "closest") and torque_law:
            raise ConfigurationError(
                f"limit {limit!r} shortens an acceleration; {type(law).__name__} commands a "
                "torque: use 'clip' or 'none'"
            )
        if self.has_observer and observer.fastest_pole * self.dt >= 2.0:
            w_o = observer.fastest_pole
            raise ConfigurationError(
                f"control step dt={self.dt} s cannot resolve the ESO bandwidth {w_o:g} rad/s: "
                f"need dt < {2 / w_o:.3g} s (or a lower bandwidth)"
            )

    @property
    def friction(self) -> JointFriction:
        """The friction model of the URDF (damping and Coulomb friction, smoothing
        0.1 rad/s; read-only), compensated where ``compensates_friction``."""
        return self._friction

    # ---- the parts -------------------------------------------------------------
    @property
    def parts(self) -> dict[str, str]:
        """Observer, law, actuation and limit by name."""
        return {
            "observer": "eso" if self.has_observer else "none",
            "law": type(self.law).__name__,
            "actuation": self.actuation,
            "limit": self.limit,
        }

    @property
    def kp(self) -> Any:
        """The law's K_p: [1/s²] of an acceleration law, [N·m/rad] per joint of a torque law
        (tuned at the reset)."""
        return self.law.kp

    @property
    def kd(self) -> Any:
        """The law's K_d: [1/s] of an acceleration law, [N·m·s/rad] per joint of a torque law
        (tuned at the reset)."""
        return self.law.kd

    def inertia_diagonal(self, q: np.ndarray) -> np.ndarray:
        """diag M(q) [kg·m²], the per-joint inertia a joint-level tuning uses."""
        return np.diag(pin.crba(self.model, self.data, q)).copy()

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """G(q) [N·m]."""
        return pin.computeGeneralizedGravity(self.model, self.data, q)

    def clip(self, tau: np.ndarray) -> np.ndarray:
        """tau clipped to the URDF effort limits [N·m]."""
        return np.clip(tau, -self.effort, self.effort)

    # ---- simulator interface ---------------------------------------------------
    def reset(
        self, t: float, q: np.ndarray, v: np.ndarray, ref: ReferenceSample | None = None
    ) -> None:
        """Tune the law on the start inertia J = diag M(q0) (b0 = 1 / J); the ESO starts at
        the measured state, z3 = 0."""
        inertia = self.inertia_diagonal(q)
        self.b0 = 1.0 / inertia
        self.law.reset(inertia, self.gravity(q).copy())
        if self.has_observer:
            self.eso = LinearESO(self.observer_params, self.n)
            self.eso.reset(self.robot.joint_positions(q), v, np.zeros(self.n))
        self._prev = None
        self._last = {}

    def step(self, t: float, q: np.ndarray, v: np.ndarray, ref: ReferenceSample) -> np.ndarray:
        """tau [N·m] for the measured state (q, v) at time t [s] (module doc)."""
        phi1 = z2 = None
        z3 = 0.0
        if self.has_observer:
            if self._prev is not None:
                t0, phi1_0, u0 = self._prev
                self.eso.update(t0, phi1_0, u0, t - t0)
            eso = self.eso
            phi1, z2, z3 = self.robot.joint_error(q, eso.z1), eso.z2, eso.z3  # x - z1, wrapped
        e = -self.robot.joint_error(q, ref.q)
        v_r = np.asarray(ref.v)
        u = self.law.command(t, e, v, v_r, np.asarray(ref.a), phi1, z2, z3)
        tau, applied = self._limit(q, u, self._actuate(q, v, u))
        self.law.settle(t, e, u, tau)
        if self.has_observer:
            self._prev = (t, phi1, applied)
            self._last = {"u": u, "u_applied": applied, "phi1": phi1}
        return tau

    def _actuate(self, q: np.ndarray, v: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The torque [N·m] of the command u (module doc, 3)."""
        act = self.actuation
        if act == "gravity":
            return u + self.gravity(q)
        if act == "torque":
            return u
        if act == "inertia-diagonal":
            return u / self.b0
        if self.compensates_friction:
            armature = self.friction.sampled_armature(self._armature, self.dt, v)
            self._limiter.set_armature(armature)
            if act == "inertia":
                return self._limiter.inertia_times(q, u)
            self.model.armature = armature
            return pin.rnea(self.model, self.data, q, v, u) + self.friction.torque(v)
        if act == "inertia":
            return self._limiter.inertia_times(q, u)
        return pin.rnea(self.model, self.data, q, v, u)

    def _limit(self, q: np.ndarray, u: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, Any]:
        """(the torque inside the effort limits, the acceleration it gives; that only with
        an observer) (module doc, 4)."""
        lim = self.limit
        if self.actuation == "inertia-diagonal":
            if lim != "none":
                tau = self.clip(tau)
            return tau, self.b0 * tau
        if lim == "clip":
            if self.has_observer and self._limiter.exceeded(tau):
                return self._limiter.clip(q, u, tau)
            return self.clip(tau), u
        if lim == "none" or not self._limiter.exceeded(tau):
            return tau, u
        return self._limiter.fit(q, u, tau)

    def report(self) -> dict[str, np.ndarray]:
        """With an ESO: z1 [rad], z2 [rad/s], z3 [rad/s²], the law's u and the applied u
        [rad/s²] and phi1 = x - z1 [rad]; without, nothing."""
        if not self.has_observer:
            return {}
        eso = self.eso
        return {"z1": eso.z1.copy(), "z2": eso.z2.copy(), "z3": eso.z3.copy(), **self._last}

    @property
    def reports(self) -> bool:
        """Whether there is an observer to log."""
        return self.has_observer

    def describe(self) -> dict[str, Any]:
        """The type and its parts."""
        return {"type": type(self).__name__, "parts": self.parts}
