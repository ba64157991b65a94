"""Is a prescribed-time run feasible before it starts?

:func:`check_feasibility` answers for a robot, controller parameters, a
reference and a start state, per joint, with what a run needs against what
the robot has:

- Assumption A2, both halves (paper variant): |e1(0)| < eta(0) and
  |xi2(0)| = |x2(0) - alpha1(0)| < L2. The blend variant
  (:mod:`ptpin.arrival`) meets both by construction (it starts the tracked
  reference at the measured state).
- Position limits: the band the bound allows, x_c(t) +- eta_T around the
  path the controller drives (x_r = x_d + delta for the blend; for the paper,
  x_d +- eta(t)), inside the URDF limits.
- Velocity limits: for the blend, the path's speed against ``velocity_share``
  of the limit (the law itself keeps every joint below that share,
  :class:`~ptpin.controllers.PrescribedTimeParams`); for the paper, the
  path's speed plus the speed the fixed position gain adds at the path's
  error share, k_alpha |xi1(0)|, against the limit. Not the worst case the
  barrier allows
  (:class:`~ptpin.constraints.VelocityBound`: with rho at its cap that
  exceeds every URDF limit, so it would refuse every run).
- Torque budget: the torque the path demands from the controller's model,
  M(q) q'' + C(q, q') q' + G(q) + damping + friction, at most
  ``effort_share`` (default 0.9) of each finite effort limit, the rest left
  for the feedback on what the model misses. For the blend the path is x_r;
  for the paper, the error that keeps its share of the bound,
  e(t) = xi1(0) eta(t), so q'' = x_d'' + xi1(0) eta''(t).
- The paper law's start transient. Its first commands (the rho(0) gains and
  barrier terms at xi1(0), xi2(0)) ask several times the effort limits on
  almost every start (UR5, 18 mrad: ~800 N·m on a 150 N·m shoulder for
  ~0.1 s); with ``saturate`` on, the limiter cuts that and most such runs
  hold, so the torque at t = 0 is no verdict. Instead the saturated law is
  rolled out on the plant (``plant``: the model, or the arm with a payload
  the controller does not know), without disturbance, at the control step,
  until its command has stayed inside the limits for 50 ms (or t = T). It
  is refused (condition ``"torque"``: the joint whose command most exceeded
  its limit, when, that peak, ``effort_share`` of the limit) when the error
  takes more than ``room_share`` (default 1/2) of the room the start leaves
  in the funnel, |xi1| > |xi1(0)| + room_share (1 - |xi1(0)|): the rest is
  the margin for what the rollout does not see. A ``disturbance`` the run
  is known to meet (a sweep's scenario) is rolled out with it; without one
  the margin must also cover the disturbance. The rollout is the
  simulator's own step (semi-implicit Euler at the control step), so on the
  same plant and disturbance its peak command is the run's (tested).
  Measured (sweep scenarios, plant and disturbance given; the
  torque-at-t=0 rule in brackets): notebook 04's UR5 sample, 96 starts
  (half with 2 kg), refused 10 of the 10 runs that leave the bound and 0 of
  the 86 that hold [10, 68]; Panda, 48 starts of +-50 mrad with 1 or 3 kg
  and A up to 3 N·m, 14 of 14 and 1 of 34 [14, 25]. Without the disturbance
  (plant only, room_share 1/4) Panda accepts 3 that fail: the margin is then
  too small for a 3 N·m sine on a 12 N·m wrist. With ``saturate`` off
  nothing cuts a command, and the law's torque at t = 0 is checked against
  the limits.

``min_T`` is the smallest prescribed time for which every condition holds
(bisection over T in [``t_min``, ``t_max``], to 2 %; the blend's demand falls
as 1 / T^2), ``nan`` when none does (e.g. the reference itself needs more
torque than the robot has).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from .errors import ConfigurationError, GainResolutionWarning, InfeasibleError
from .joint_friction import SMOOTHING, JointFriction
from .robot import Robot, forward_dynamics
from .trajectories import ReferenceSample

__all__ = ["FeasibilityReport", "Finding", "check_feasibility", "check_payload", "check_start"]

Reference = Callable[[float], ReferenceSample]


@dataclass(frozen=True)
class Finding:
    """One condition on one joint that a run would violate.

    Attributes:
        joint: Joint name.
        condition: ``"A2 e1"``, ``"A2 xi2"``, ``"position limit"``,
            ``"velocity limit"``, ``"torque"`` or ``"payload"``
            (:func:`check_payload`).
        time: Time [s] of the largest excess.
        needed: What the run needs there (|e1|, |xi2| [rad/s], position
            [rad or m], speed, or torque [N·m or N]).
        available: What the robot or the bound allows (eta0, L2, the limit).
    """

    joint: str
    condition: str
    time: float
    needed: float
    available: float


@dataclass(frozen=True)
class FeasibilityReport:
    """The answer of :func:`check_feasibility`.

    Attributes:
        feasible: No finding at the parameters' T.
        T: The prescribed time checked [s].
        min_T: Smallest feasible T [s] (``nan`` if none in the searched range).
        findings: The violated conditions, at most one per joint and condition.
    """

    feasible: bool
    T: float
    min_T: float
    findings: tuple[Finding, ...]

    def raise_if_infeasible(self) -> None:
        """Raise :class:`~ptpin.errors.InfeasibleError` for the first finding, if any."""
        if self.feasible:
            return
        f = self.findings[0]
        more = f" (and {len(self.findings) - 1} more)" if len(self.findings) > 1 else ""
        hint = (
            f"the smallest feasible T is {self.min_T:.3g} s"
            if math.isfinite(self.min_T)
            else ("no T up to the searched maximum is feasible")
        )
        raise InfeasibleError(
            f"infeasible run at T = {self.T:g} s: joint {f.joint!r}, {f.condition}, at t = {f.time:.3g} s "
            f"needs {f.needed:.4g} where {f.available:.4g} is available{more}; {hint}",
            joint=f.joint,
            time=f.time,
            needed=f.needed,
            available=f.available,
            min_T=self.min_T,
        )


@dataclass(frozen=True)
class _Path:
    """What the controller drives: positions, velocities, accelerations (N, n) at times t,
    and the half-width of the band around it (N, n)."""

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    band: np.ndarray
    speed_margin: np.ndarray
    speed_limit: np.ndarray


def _grid(T: float, samples: int = 400) -> np.ndarray:
    return np.linspace(0.0, T, samples + 1)


def _reference_arrays(reference: Reference, t: np.ndarray) -> tuple[np.ndarray, ...]:
    refs = [reference(float(ti)) for ti in t]
    return tuple(np.array([np.asarray(getattr(r, k), dtype=float) for r in refs]) for k in "qva")


def _blend_path(ctrl: Any, reference: Reference, e0: np.ndarray, de0: np.ndarray) -> _Path:
    from .arrival import PrescribedTimeBlend

    T = ctrl.params.T
    t = _grid(T)
    qd, vd, ad = _reference_arrays(reference, t)
    blend = PrescribedTimeBlend(e0=e0, de0=de0, T=T)
    d = np.array([np.concatenate(blend.evaluate(float(ti))) for ti in t]).reshape(len(t), 3, -1)
    g = ctrl.gains
    n = len(e0)
    band = np.broadcast_to(g.eta_T, (len(t), n))
    vmax = ctrl.params.velocity_share * ctrl.robot.velocity_limit
    return _Path(t, qd + d[:, 0], vd + d[:, 1], ad + d[:, 2], band, np.zeros((len(t), n)), vmax)


def _paper_path(ctrl: Any, reference: Reference, e0: np.ndarray) -> _Path:

    p, g = ctrl.params, ctrl.gains
    T = p.T
    t = _grid(T)
    qd, vd, ad = _reference_arrays(reference, t)
    eta0, perf = _start_bound(ctrl, e0)
    eta = np.array([perf.value(float(ti)) for ti in t])
    eta_dot = np.array([perf.derivative(float(ti)) for ti in t])
    xi1 = e0 / eta0
    eta_dd = np.gradient(eta_dot, t, axis=0)
    speed = np.broadcast_to(g.k_alpha * np.abs(xi1), eta.shape)
    vmax = ctrl.robot.velocity_limit
    return _Path(t, qd + xi1 * eta, vd + xi1 * eta_dot, ad + xi1 * eta_dd, eta, speed, vmax)


def _first(
    bad: np.ndarray, t: np.ndarray, names: list[str], condition: str, need, have
) -> list[Finding]:
    """One finding per joint where ``bad`` (N, n) holds, at its worst time (largest excess)."""
    out = []
    excess = np.where(
        bad, np.abs(np.asarray(need, dtype=float) - np.asarray(have, dtype=float)), -1.0
    )
    for j in np.nonzero(bad.any(axis=0))[0]:
        k = int(np.argmax(excess[:, j]))
        out.append(Finding(names[j], condition, float(t[k]), float(need[k, j]), float(have[k, j])))
    return out


def _limits(robot: Robot, path: _Path) -> list[Finding]:
    lo, hi = robot.position_limits
    names = list(robot.joint_names)
    N = len(path.t)
    out = _first(
        path.q - path.band < lo,
        path.t,
        names,
        "position limit",
        path.q - path.band,
        np.broadcast_to(lo, (N, robot.nv)),
    )
    out += _first(
        path.q + path.band > hi,
        path.t,
        names,
        "position limit",
        path.q + path.band,
        np.broadcast_to(hi, (N, robot.nv)),
    )
    speed = np.abs(path.v) + path.speed_margin
    vmax = np.broadcast_to(path.speed_limit, speed.shape)
    return out + _first(speed > vmax, path.t, names, "velocity limit", speed, vmax)


def _torque(
    robot: Robot, path: _Path, effort_share: float, friction: JointFriction
) -> list[Finding]:
    """The torque the path asks (inverse dynamics and the controller's friction model)
    against ``effort_share`` of the effort limits."""
    model, data = robot.model, robot.model.createData()
    theta = path.q
    tau = np.empty_like(theta)
    for k in range(len(path.t)):
        q = robot.configuration(theta[k])
        tau[k] = pin.rnea(model, data, q, path.v[k], path.a[k]) + friction.torque(path.v[k])
    limit = np.broadcast_to(effort_share * robot.effort_limit, tau.shape)
    return _first(
        np.abs(tau) > limit, path.t, list(robot.joint_names), "torque", np.abs(tau), limit
    )


def _a2(ctrl: Any, e0: np.ndarray, de0: np.ndarray) -> list[Finding]:
    """Both halves of A2 for the paper's law at t = 0."""
    from .backstepping import virtual_control

    p, g = ctrl.params, ctrl.gains
    names = list(ctrl.robot.joint_names)
    eta0, perf = _start_bound(ctrl, e0)
    out = [
        Finding(names[j], "A2 e1", 0.0, float(abs(e0[j])), float(eta0[j]))
        for j in np.nonzero(np.abs(e0) >= eta0)[0]
    ]
    eta, eta_dot = perf.evaluate(0.0)
    rho = ctrl.scaling.rate(0.0, ctrl.rho_max)
    xi2 = de0 - (virtual_control(e0 / eta, rho, eta_dot, 0.0, g.k_alpha, g.c_alpha))
    bad = np.abs(xi2) >= (1.0 - p.barrier_margin) * g.L2
    return out + [
        Finding(names[j], "A2 xi2", 0.0, float(abs(xi2[j])), float(g.L2[j]))
        for j in np.nonzero(bad)[0]
    ]


def _start_bound(ctrl: Any, e0: np.ndarray) -> tuple[np.ndarray, Any]:
    """eta(0) as the controller resolves it from the start error ``e0`` (``auto_eta0``:
    :func:`~ptpin.controllers.prescribed_time.raised_eta0`) and the bound (7) from it."""
    from .controllers.prescribed_time import raised_eta0
    from .performance import PrescribedTimePerformance

    p, g = ctrl.params, ctrl.gains
    eta0 = raised_eta0(g.eta0, e0, p.eta0_margin) if p.auto_eta0 else g.eta0
    perf = PrescribedTimePerformance(
        eta0=np.maximum(eta0, g.eta_T * (1 + 1e-9)),
        eta_T=g.eta_T,
        k=g.k_eta,
        c=g.c_eta,
        T=p.T,
        m=p.m,
    )
    return eta0, perf


def _paper_start_torque(
    ctrl: Any, q0: np.ndarray, v0: np.ndarray, e0: np.ndarray, de0: np.ndarray, effort_share: float
) -> list[Finding]:
    """Without saturation (``saturate=False``): the torque law (22) commands at t = 0
    (zero observer and LTD states), with the model's M, C, G and friction, against
    ``effort_share`` of the limits; nothing cuts a command beyond them."""
    from .backstepping import control_law, virtual_control

    p, g, robot = ctrl.params, ctrl.gains, ctrl.robot
    _, perf = _start_bound(ctrl, e0)
    eta, eta_dot = perf.evaluate(0.0)
    rho = ctrl.scaling.rate(0.0, ctrl.rho_max)
    xi1 = np.clip(e0 / eta, -(1 - p.barrier_margin), 1 - p.barrier_margin)
    lim2 = (1 - p.barrier_margin) * g.L2
    xi2 = np.clip(de0 - virtual_control(xi1, rho, eta_dot, 0.0, g.k_alpha, g.c_alpha), -lim2, lim2)
    zero = np.zeros_like(e0)
    u = control_law(xi1, xi2, eta, rho, zero, zero, g.k_u, g.c_u, g.L2)
    tau = pin.rnea(robot.model, robot.model.createData(), q0, v0, u) + ctrl.friction.torque(v0)
    have = effort_share * robot.effort_limit
    names = list(robot.joint_names)
    return _first(
        (np.abs(tau) > have)[None], np.zeros(1), names, "torque", np.abs(tau)[None], have[None]
    )


#: How long [s] the law's command must stay inside the limits for the start transient
#: to count as over (the rollout then stops).
_SETTLE = 0.05


@dataclass
class _Transient:
    """What the nominal rollout of the start transient saw (:func:`_paper_transient`)."""

    peak: np.ndarray  # the law's largest |tau| per joint [N·m], before the limiter
    when: np.ndarray  # its time [s]
    used: float = 0.0  # the largest share of the room 1 - |xi1(0)| the error took
    left: bool = False  # it took more than ``room_share``


def _rollout(
    ctrl: Any, plant: Robot, reference: Reference, q0, v0, have: np.ndarray, share: float, dist=None
) -> _Transient:
    """The saturated law driving ``plant`` (with the disturbance ``dist`` tau_d(t, q, v)
    if given, entering as in the paper's (1); semi-implicit Euler at the control step) from (q0, v0) until its command has stayed inside ``have`` for
    :data:`_SETTLE` s, its error |xi1| = |e1| / eta has taken more than ``share`` of the
    room the start left, 1 - |xi1(0)|, or t = T."""
    robot, h = ctrl.robot, ctrl.dt
    model, data, pdata = robot.model, robot.model.createData(), plant.model.createData()
    fr = JointFriction(damping=plant.damping, coulomb=plant.friction, smoothing=SMOOTHING)
    q, v = np.array(q0, dtype=float), np.array(v0, dtype=float)
    out = _Transient(np.zeros(robot.nv), np.zeros(robot.nv))
    ctrl.reset(0.0, q, v, reference(0.0))
    quiet, xi0 = 0.0, None
    for k in range(round(ctrl.params.T / h)):
        t = k * h
        tau = ctrl.step(t, q, v, reference(t))
        rep = ctrl.report()
        law = np.abs(pin.rnea(model, data, q, v, rep["u"]) + ctrl.friction.torque(v))
        new = law > out.peak
        out.peak, out.when = np.where(new, law, out.peak), np.where(new, t, out.when)
        xi = np.abs(rep["e1"]) / rep["eta"]
        xi0 = xi if xi0 is None else xi0
        out.used = max(out.used, float(np.max((xi - xi0) / (1.0 - xi0))))
        if out.used > share or not np.all(np.isfinite(q)):
            out.left = True
            return out
        quiet = quiet + h if np.all(law <= have) else 0.0
        if quiet >= _SETTLE:
            return out
        tau_d = 0.0 if dist is None else np.asarray(dist(t, q, v), dtype=float)
        a = forward_dynamics(plant.model, pdata, q, v, tau - fr.torque(v) - tau_d)
        v = v + h * a
        q = pin.integrate(plant.model, q, h * v)
    return out


def _paper_transient(
    ctrl: Any, reference: Reference, q0, v0, effort_share: float, how: dict[str, Any]
) -> list[Finding]:
    """The start transient of the saturated paper law, rolled out on ``plant`` (module
    doc): one ``"torque"`` finding, on the joint whose command most exceeded its limit
    (needed: that peak; available: ``effort_share`` of the limit), when the error took
    more than ``how["room_share"]`` of the room the start left in the funnel (on
    ``how["plant"]``, under ``how["disturbance"]``)."""
    have = effort_share * ctrl.robot.effort_limit
    plant, share, dist = how["plant"] or ctrl.robot, how["room_share"], how["disturbance"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GainResolutionWarning)
        seen = _rollout(ctrl, plant, reference, q0, v0, have, share, dist)
    if not seen.left:
        return []
    j = int(np.argmax(seen.peak / have))
    return [
        Finding(
            ctrl.robot.joint_names[j], "torque", float(seen.when[j]), float(seen.peak[j]), have[j]
        )
    ]


def _findings(
    robot: Robot, params: Any, reference: Reference, q0, v0, dt: float, effort_share: float, **how
) -> list[Finding]:
    """Every finding at ``params.T``; ``how``: ``plant``, ``disturbance`` and
    ``room_share`` (the paper variant's start transient)."""
    from .controllers.prescribed_time import PrescribedTimeController

    with warnings.catch_warnings():  # a short T may warn of flat rate caps: judged below
        warnings.simplefilter("ignore", GainResolutionWarning)
        ctrl = PrescribedTimeController(robot, params, dt=dt)
    ref0 = reference(0.0)
    e0 = robot.joint_error(np.asarray(q0, dtype=float), np.asarray(ref0.q, dtype=float))
    de0 = np.asarray(v0, dtype=float) - np.asarray(ref0.v, dtype=float)
    if params.variant == "paper" and params.arrival:  # the laws act on x - x_r: zero at 0
        path, out = _blend_path(ctrl, reference, e0, de0), _a2(ctrl, 0.0 * e0, 0.0 * de0)
        if not params.saturate:
            out += _paper_start_torque(ctrl, q0, v0, 0.0 * e0, 0.0 * de0, effort_share)
    elif params.variant == "blend":
        path, out = _blend_path(ctrl, reference, e0, de0), []
    else:
        path = _paper_path(ctrl, reference, e0)
        out = _a2(ctrl, e0, de0)
        if not params.saturate:
            out += _paper_start_torque(ctrl, q0, v0, e0, de0, effort_share)
        elif not out:  # A2 met: the saturated start transient, rolled out
            out += _paper_transient(ctrl, reference, q0, v0, effort_share, how)
    return out + _limits(robot, path) + _torque(robot, path, effort_share, ctrl.friction)


def check_feasibility(
    robot: Robot,
    params: Any,
    reference: Reference,
    q0: np.ndarray,
    v0: np.ndarray | None = None,
    *,
    dt: float = 1e-3,
    effort_share: float = 0.9,
    t_min: float = 0.05,
    t_max: float = 30.0,
    plant: Robot | None = None,
    disturbance: Callable[[float, np.ndarray, np.ndarray], np.ndarray] | None = None,
    room_share: float = 0.5,
    search: bool = True,
) -> FeasibilityReport:
    """Check a prescribed-time run before it starts (module doc).

    Args:
        robot: The controller's model (its URDF limits are the ones checked).
        params: :class:`~ptpin.controllers.PrescribedTimeParams`.
        reference: The reference x_d(t).
        q0: Start configuration [nq].
        v0: Start joint velocity [nv]; default zero.
        dt: Control step [s] (the gains the controller resolves depend on it).
        effort_share: Share of each effort limit the path may use, in (0, 1].
        t_min, t_max: The range searched for ``min_T`` [s].
        plant: The robot the run drives, if it differs from the model (e.g.
            :func:`ptpin.model_error.with_payload`); the paper variant's start
            transient is rolled out on it. Default: the model.
        disturbance: tau_d(t, q, v) [N·m] the run is known to meet (a sweep's
            scenario), included in that rollout; default none.
        room_share: The share, in (0, 1], of the room the start leaves in the
            funnel (1 - |xi1(0)|) the paper variant's rolled-out start transient
            may take; the rest is left for what the rollout does not see
            (a disturbance not given, the plant's difference from ``plant``).
            Module doc.
        search: Search for ``min_T`` (False: the verdict at T only, ``min_T`` nan).

    Returns:
        The report; :meth:`FeasibilityReport.raise_if_infeasible` turns it into an
        :class:`~ptpin.errors.InfeasibleError`.
    """
    v0 = np.zeros(robot.nv) if v0 is None else np.asarray(v0, dtype=float)
    if not 0.0 < room_share <= 1.0:
        raise ConfigurationError(f"room_share must be in (0, 1], got {room_share!r}")
    how = {"plant": plant, "disturbance": disturbance, "room_share": room_share}
    found = _findings(robot, params, reference, q0, v0, dt, effort_share, **how)

    def ok(T: float) -> bool:
        return not _findings(robot, params.with_(T=T), reference, q0, v0, dt, effort_share, **how)

    if not search:
        min_T = math.nan
    elif not found:
        min_T = _bisect(ok, t_min, params.T) if ok(t_min) is False else t_min
    else:
        min_T = _bisect(ok, params.T, t_max) if ok(t_max) else math.nan
    return FeasibilityReport(feasible=not found, T=params.T, min_T=min_T, findings=tuple(found))


def _bisect(ok: Callable[[float], bool], lo: float, hi: float) -> float:
    """Smallest T in (lo, hi] with ok(T), ok(hi) True, ok(lo) False, to 2 % (geometric)."""
    while hi / lo > 1.02:
        mid = math.sqrt(lo * hi)
        lo, hi = (lo, mid) if ok(mid) else (mid, hi)
    return hi


def check_payload(
    robot: Robot, mass: float, reference: Reference, duration: float, *, samples: int = 200
) -> list[Finding]:
    """Where the robot cannot even hold a payload: the static torque G(q) of the robot
    carrying ``mass`` [kg] at its last frame (:func:`ptpin.model_error.with_payload`),
    along the reference over ``duration`` [s], against each finite effort limit. One
    finding (condition ``"payload"``) per joint, at its worst sample; no T helps these."""
    from .model_error import with_payload

    plant = with_payload(robot, mass)
    model, data = plant.model, plant.model.createData()
    t = np.linspace(0.0, duration, samples + 1)
    qd = _reference_arrays(reference, t)[0]
    g = np.array(
        [np.abs(pin.computeGeneralizedGravity(model, data, robot.configuration(x))) for x in qd]
    )
    limit = np.broadcast_to(robot.effort_limit, g.shape)
    return _first(g > limit, t, list(robot.joint_names), "payload", g, limit)


def check_start(
    robot: Robot,
    params: Any,
    e0: np.ndarray,
    de0: np.ndarray,
    *,
    dt: float = 1e-3,
    t_max: float = 30.0,
) -> FeasibilityReport:
    """The half of A2 a controller can check from the start sample alone: |xi2(0)| < L2
    (paper variant; the blend meets it by construction), with the smallest T that meets it
    (rho(0) = m / T falls with T)."""
    from .controllers.prescribed_time import PrescribedTimeController

    def xi2_findings(T: float) -> list[Finding]:
        if params.variant != "paper":
            return []
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", GainResolutionWarning)
            ctrl = PrescribedTimeController(robot, params.with_(T=T), dt=dt)
        return [f for f in _a2(ctrl, e0, de0) if f.condition == "A2 xi2"]

    found = xi2_findings(params.T)
    if not found:
        return FeasibilityReport(feasible=True, T=params.T, min_T=math.nan, findings=())
    ok = lambda T: not xi2_findings(T)  # noqa: E731
    min_T = _bisect(ok, params.T, t_max) if ok(t_max) else math.nan
    return FeasibilityReport(feasible=False, T=params.T, min_T=min_T, findings=tuple(found))
