"""Any controller composed with a reference shaping and a limit governor (issue 21).

A controller is a composition of four parts: reference shaping
(:mod:`ptpin.shaping`), observer (:mod:`ptpin.observer`), feedback law
(:mod:`ptpin.feedback`) and limit governor (:mod:`ptpin.governor`). The
built-in prescribed-time controller composes all four inside its own loop
(:attr:`~ptpin.controllers.PrescribedTimeParams.parts`); every joint-space
baseline composes its observer and law (with an actuation and an effort
limit) in :class:`~ptpin.controllers.JointSpaceController`. For any other
controller, a user's object with ``reset``/``step`` included, the observer and
law are what it already is, and :class:`ComposedController` adds the other two
around it:

- :func:`with_arrival` (shaping): the wrapped controller is handed the blended
  reference x_r = x_d + delta(t) instead of x_d, delta from the measured start
  state so that x_r starts at the robot and reaches x_d at T
  (:class:`~ptpin.arrival.PrescribedTimeBlend`). Its start transient is then
  the blend's, whose acceleration is ~10/sqrt(3) |e0| / T², not the feedback
  gains' response to a step of e0.
- :func:`with_governor` (governor, on the reference side): the reference the
  wrapped controller is handed is relaxed by zeta
  (:class:`~ptpin.governor.LimitGovernor`): zeta yields where |x - x_r| would
  pass ``barrier_hold`` x eta_T (a model far from the plant), keeps
  x_d + delta + zeta inside the position limits less eta_T, and is driven by
  the acceleration the controller's own effort limits removed, read from its
  report (``u_applied - u``, as the built-in ESO controllers report it; 0 for a
  controller that reports neither). The torque itself is not touched: cutting
  it outside the controller would feed its observer an input it did not
  command (measured: computed torque + ESO on Panda's wrist winds up and spins
  at 10 rad/s), so the velocity cut of the built-in governor, which acts on
  the law's acceleration inside the loop, is not available to a wrapped
  controller.

The wrapper is an ordinary :class:`~ptpin.controllers.Controller`: it runs in the
Python :class:`~ptpin.Simulator` and in a user's real-time loop alike. Around a
built-in controller the kernel runs (every baseline, ``ptc-paper``) the compiled
loop composes the same two parts step by step (kind ``composed``,
:mod:`ptpin._fast.controller_layouts`); around a user's object, or a composition
inside another, it runs in the Python loop, and the ``loop:`` line says why.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ._validation import check_real
from .controllers.base import Controller, as_controller
from .errors import ConfigurationError
from .governor import GovernorParams, LimitGovernor, NoGovernor
from .robot import Robot
from .shaping import ArrivalParams, ArrivalShaping, NoShaping
from .trajectories import ReferenceSample

__all__ = ["SWITCHES", "ComposedController", "with_arrival", "with_governor", "with_parts"]


class ComposedController(Controller):
    """A controller (any object with ``reset``/``step``) with a reference shaping and a
    limit governor around it (module doc).

    Args:
        inner: The controller: its observer and feedback law.
        shaping: :class:`~ptpin.shaping.NoShaping` or :class:`~ptpin.shaping.ArrivalShaping`.
        governor: ``None`` (off) or the governor's settings.
        robot: The controller's model: the joint errors (wrapped on continuous joints) and,
            with the governor, the dynamics and limits. ``None``: the inner controller's
            ``robot`` attribute if it has one; without a robot, the arrival needs
            nq = nv (no continuous joints) and the governor is refused.
        bandwidth: The governor's k_v and the pace omega_r / ``return_ratio`` of the
            relaxation [rad/s].
        eta_T: The error the governor's hold keeps x - x_r inside [rad] (``None``: the
            robot's default bound, :func:`~ptpin.constraints.default_bounds`).

    Raises:
        ConfigurationError: The inner object is not a controller, a batch controller, or a
            governor without a robot.
    """

    def __init__(
        self,
        inner: Any,
        *,
        shaping: NoShaping | ArrivalShaping | None = None,
        governor: GovernorParams | None = None,
        robot: Robot | None = None,
        bandwidth: float = 20.0,
        eta_T: Any = None,
    ) -> None:
        self.inner = as_controller(inner)
        if getattr(self.inner, "batch", None) is not None:
            raise ConfigurationError(
                "with_arrival / with_governor wrap a controller of one robot, got a batch "
                f"controller of {self.inner.batch} items"
            )
        robot = robot if robot is not None else getattr(inner, "robot", None)
        self.robot = robot
        self.control_dt = self.inner.control_dt
        #: The parts asked for (read by :func:`with_arrival` / :func:`with_governor`):
        #: the shaping object or None, the governor's settings or None, the loop's
        #: bandwidth omega [rad/s] and the hold's bound eta_T [rad] (None: no governor).
        self.shaping_spec = shaping
        self.governor_params = governor
        self.bandwidth = check_real("bandwidth", bandwidth, gt=0, unit="rad/s")
        self.eta_T: np.ndarray | None = None
        if governor is not None:
            if robot is None:
                raise ConfigurationError(
                    "with_governor needs the controller's robot model (robot=...): it reads the "
                    "torque back as an acceleration and keeps to the robot's limits"
                )
            from .constraints import default_bounds

            self.eta_T = (
                np.broadcast_to(default_bounds(robot)["eta_T"], (robot.nv,)).astype(float)
                if eta_T is None
                else np.broadcast_to(np.asarray(eta_T, dtype=float), (robot.nv,)).copy()
            )
        self._reads_cut = self.inner.reports
        self._started = False

    # ---- the parts ---------------------------------------------------------
    @property
    def parts(self) -> dict[str, str]:
        """Reference shaping and governor of the composition (the inner controller is the
        observer and the law)."""
        arrival = isinstance(self.shaping_spec, ArrivalShaping)
        return {
            "shaping": "arrival" if arrival else "none",
            "observer": "inner",
            "law": "inner",
            "governor": "on" if self.governor_params is not None else "off",
        }

    def _error(self, q: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
        if self.robot is not None:
            return self.robot.joint_error(q, q_ref)
        q = np.asarray(q, dtype=float)
        if q.shape != np.shape(q_ref):
            raise ConfigurationError(
                f"with_arrival without a robot needs nq = nv (configuration {q.shape[0]}, "
                f"reference {np.shape(q_ref)[0]}): pass robot= for continuous joints"
            )
        return q - q_ref

    # ---- simulator interface -------------------------------------------------
    def reset(
        self, t: float, q: np.ndarray, v: np.ndarray, ref: ReferenceSample | None = None
    ) -> None:
        """Start at t [s] in (q, v); the blend starts from the first reference sample."""
        self._t0, self._prev_t = float(t), None
        self._q0, self._v0 = np.array(q, dtype=float), np.array(v, dtype=float)
        self._started = False
        self._last: dict[str, np.ndarray] = {}
        if ref is None:
            self.inner.reset(t, q, v)
            self._inner_reset = True
            return
        self._inner_reset = False
        self._start(ref)

    def _start(self, ref: ReferenceSample) -> None:
        n = np.shape(ref.v)
        e0 = self._error(self._q0, np.asarray(ref.q, dtype=float))
        self.shaping = self.shaping_spec if self.shaping_spec is not None else NoShaping(n)
        self.shaping.reset(e0, self._v0 - ref.v)
        if self.governor_params is None:
            self.governor: LimitGovernor | NoGovernor = NoGovernor(n)
        else:
            w = np.full(n, self.bandwidth)
            self.governor = LimitGovernor(
                self.governor_params, n, bandwidth=w, eta_T=self.eta_T,
                position_limits=self.robot.position_limits,
                velocity_limit=self.robot.velocity_limit,
            )  # fmt: skip
        self._excess = np.zeros(n)
        self._started = True
        if not self._inner_reset:
            e1 = self._error(self._q0, np.asarray(ref.q, dtype=float))
            self.inner.reset(self._t0, self._q0, self._v0, self._shaped(0.0, ref, e1))

    def _shaped(self, tl: float, ref: ReferenceSample, e1: np.ndarray | None = None) -> Any:
        d, dv, da = self.shaping.offset(tl)
        gov = self.governor
        if gov.active:
            gov.relax(e1 - d, np.asarray(ref.q, dtype=float) + d)
            d, dv, da = d + gov.z, dv + gov.zv, da + gov.za
        self._offset = d
        return ReferenceSample(q=ref.q + d, v=ref.v + dv, a=ref.a + da)

    def step(self, t: float, q: np.ndarray, v: np.ndarray, ref: ReferenceSample) -> np.ndarray:
        """The inner controller's torque [N·m] for the shaped reference (governed)."""
        if not self._started:
            self._start(ref)
        tl = t - self._t0
        gov = self.governor
        if gov.active:
            if self._prev_t is not None and tl > self._prev_t:
                gov.update(self._excess, tl - self._prev_t)
            self._prev_t = tl
            e1 = self.robot.joint_error(q, ref.q)
            tau = self.inner.step(t, q, v, self._shaped(tl, ref, e1))
            self._govern()
            return tau
        return self.inner.step(t, q, v, self._shaped(tl, ref))

    def _govern(self) -> None:
        """The acceleration the inner controller's own limits removed, u_applied - u (its
        report's ``u`` and ``u_applied``, 0 if it reports neither): the relaxation's input at
        the next step."""
        rep = self.inner.report() if self._reads_cut else {}
        if "u" in rep and "u_applied" in rep:
            self._excess = np.asarray(rep["u_applied"], dtype=float) - rep["u"]
        self._last = {"eta_relaxation": np.abs(self.governor.z)}

    def report(self) -> dict[str, Any]:
        """The inner controller's report, plus the offset of the reference it was handed
        (``reference_offset`` [rad]) and, with the governor, ``eta_relaxation`` = |zeta|."""
        return {**self.inner.report(), "reference_offset": self._offset, **self._last}

    @property
    def reports(self) -> bool:
        """Always: the offset is logged."""
        return True

    def describe(self) -> dict[str, Any]:
        """The parts, the arrival time and the inner controller's description."""
        out: dict[str, Any] = {"type": "ComposedController", "parts": self.parts}
        if isinstance(self.shaping_spec, ArrivalShaping):
            out["T"] = self.shaping_spec.params.T
        if self.governor_params is not None:
            out["governor"] = {
                "bandwidth": self.bandwidth,
                "eta_T": self.eta_T.tolist(),
                **vars(self.governor_params),
            }
        return {**out, "inner": self.inner.describe()}

    def __repr__(self) -> str:
        return f"ComposedController({self.inner!r}, parts={self.parts})"


def with_arrival(controller: Any, T: float = 1.0, *, robot: Robot | None = None) -> Any:
    """``controller`` tracking the prescribed-time arrival blend, arriving at T (module doc).

    Args:
        controller: Any controller (a user's object with ``reset``/``step`` included), or a
            :class:`ComposedController` (its shaping is replaced).
        T: Arrival time [s] from the reset.
        robot: The controller's model (default its ``robot`` attribute); needed for
            continuous joints.
    """
    shaping = ArrivalShaping(ArrivalParams(T=T))
    if isinstance(controller, ComposedController):
        c = controller
        return ComposedController(
            c.inner, shaping=shaping, governor=c.governor_params, robot=c.robot,
            bandwidth=c.bandwidth, eta_T=c.eta_T,
        )  # fmt: skip
    return ComposedController(controller, shaping=shaping, robot=robot)


def with_governor(
    controller: Any,
    *,
    robot: Robot | None = None,
    bandwidth: float = 20.0,
    eta_T: Any = None,
    params: GovernorParams | None = None,
) -> Any:
    """``controller`` with the limit governor (module doc); a :class:`ComposedController`
    keeps its shaping.

    Args:
        controller: Any controller.
        robot: The controller's model (default its ``robot`` attribute).
        bandwidth: The loop's bandwidth omega [rad/s] (velocity governor, relaxation pace).
        eta_T: The hold's bound [rad] (``None``: the robot's default bound).
        params: The governor's settings (default :class:`~ptpin.governor.GovernorParams`).
    """
    params = params or GovernorParams()
    if isinstance(controller, ComposedController):
        c = controller
        return ComposedController(
            c.inner, shaping=c.shaping_spec, governor=params, robot=robot or c.robot,
            bandwidth=bandwidth, eta_T=eta_T,
        )  # fmt: skip
    return ComposedController(
        controller, governor=params, robot=robot, bandwidth=bandwidth, eta_T=eta_T
    )


#: The settings of ``--arrival`` / ``--governor``: on, off, or the controller's own (``None``).
SWITCHES = {"on": True, "off": False}


def with_parts(
    controller: Any, *, arrival: bool | None = None, governor: bool | None = None, T: float = 1.0
) -> Any:
    """``controller`` with the arrival and the governor switched as asked (``None``: as it
    is). The prescribed-time controller composes both itself (its parameters ``arrival``,
    ``governor``: rebuilt with them); any other controller is wrapped
    (:func:`with_arrival`, arriving at ``T`` [s]; :func:`with_governor` at its own
    ``params.bandwidth``). A wrapped controller cannot have a part taken away.

    Raises:
        ConfigurationError: A part asked off that a non-prescribed-time controller has, or a
            composition the prescribed-time controller refuses (the paper's law with the
            governor).
    """
    from .controllers.prescribed_time import PrescribedTimeController

    if arrival is None and governor is None:
        return controller
    if isinstance(controller, PrescribedTimeController):
        p = controller.params
        changes = {k: v for k, v in (("arrival", arrival), ("governor", governor)) if v is not None}
        if all(getattr(p, k) == v for k, v in changes.items()):
            return controller
        return PrescribedTimeController(
            controller.robot, p.with_(**changes), dt=controller.dt, reference=controller.reference
        )
    parts = controller.parts if isinstance(controller, ComposedController) else {}
    for name, value, on in (("arrival", arrival, "arrival"), ("governor", governor, "on")):
        key = "shaping" if name == "arrival" else "governor"
        if value is False and parts.get(key) == on:
            raise ConfigurationError(
                f"{type(controller.inner).__name__} is wrapped with the {name}; build it "
                f"without (not with_{name}) to switch it off"
            )
    if arrival:
        controller = with_arrival(controller, T)
    if governor:
        inner = controller.inner if isinstance(controller, ComposedController) else controller
        omega = getattr(getattr(inner, "params", None), "bandwidth", None)
        controller = with_governor(controller, bandwidth=20.0 if omega is None else float(omega))
    return controller
