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
What refuses and what only notes: the check refuses only where a promise of the
run's verdict (:mod:`ptpin.verdict`: the error bound as set, the position, velocity
and effort limits) would break. A blend run that keeps them but whose bound is
still relaxed after T (a late arrival: what a limit cut is not yet returned) is
accepted with a ``"late arrival"`` note (``FeasibilityReport.notes``; a
:class:`~ptpin.errors.LateArrivalWarning` from
:meth:`FeasibilityReport.raise_if_infeasible`) naming the T that arrives on time;
``min_T`` is that T.

- Velocity limits: for the blend with its governor, the reference's own speed
  against the limit (the arrival's speed past it the governor cuts), and
  what its governor cuts: the law keeps every joint below v_bar =
  ``velocity_share`` of the limit (:class:`~ptpin.controllers.PrescribedTimeParams`)
  by cutting the acceleration a to k_v ([-v_bar, v_bar] - v), k_v the
  bandwidth, so the path passes uncut only where |v + a / k_v| <= v_bar. A
  cut relaxes the tracked reference; the relaxation, run here in closed loop
  (``_governor``: the relaxed reference, tracked, is what the governor cuts
  next; Panda 0.4 rad at 0.8 min_T: 35.5 mrad predicted, 34.3 in the run, an
  open-loop model 63), must stay within the room the error leaves in eta_T
  (:func:`_room`) before T (else ``"velocity limit"``: the error would leave
  the bound set) and after it (else ``"arrival"``); above :data:`ARRIVED_SHARE`
  of eta_T after T (with a margin, :data:`_ARRIVAL_MARGIN`) it is a
  ``"late arrival"`` note. The old check, |v| <= v_bar alone, let the
  relaxation carry on past T at its min_T (Panda 0.1 rad, RMS error after T
  1.35 mrad against 0.055 at 1.25 min_T). Under a ``disturbance``, a - e3 instead of a: the feedback
  also supplies e3 = x3 - z3, the part of the disturbance's acceleration
  x3 = -M^-1 tau_d the observer has not yet estimated (its linear ESO run on
  it; Kinova 0.4 rad + sine, wrist: cut from 0.64 s, predicted at 0.72 s);
  for the paper, the
  path's speed plus the speed the fixed position gain adds at the path's
  error share, k_alpha |xi1(0)|, against the limit. Not the worst case the
  barrier allows
  (:class:`~ptpin.constraints.VelocityBound`: with rho at its cap that
  exceeds every URDF limit, so it would refuse every run).
- Torque budget: the torque the path demands from the controller's model,
  M(q) q'' + C(q, q') q' + G(q) + damping + friction, plus a given
  ``disturbance`` tau_d on the path, plus a stated ``disturbance_bound`` D
  (|tau| + D), at most ``effort_share`` (default 0.9) of each finite effort
  limit, the rest left for the feedback on what the model misses. For the
  blend the path is x_r, and the budget is not checked where the start's
  rollout covers [0, T] (T <= 0.25 s, saturation and governor on, no stated
  bound): what the limiter cuts is then in the rolled-out relaxation; for the paper, the error that keeps its share of the
  bound, e(t) = xi1(0) eta(t), so q'' = x_d'' + xi1(0) eta''(t).
- The blend's start, when a ``plant`` or a disturbance is given: the
  controller rolled out on the plant under the disturbance (and a stated
  bound as the constant D sign(e0), a step the observer starts without) for
  min(T, 0.25 s). The governor predicts the plant's acceleration as u + z3,
  the observer's: until it has estimated what the model does not know, the
  plant runs ahead (so100 with 0.3 kg and the sine: the gripper at 2.84 rad/s
  against 1 rad/s; Kinova with 0.5 kg: the wrist at 0.913 against 0.838;
  the rollout gives both to the digit). Refused: a joint past its velocity or
  position limit (``"velocity limit"``, ``"position limit"``), one whose error
  leaves the bound as set, |e| >= eta_T + |delta| (``"bound"``; SO-101 with
  0.2 kg and the sine: the wrist roll at 57.4 mrad against 50, as its run's
  verdict then says), and one whose relaxation, returning freely from the
  rollout's end, would pass the room after T (``"arrival"``); a late arrival
  within the room is a note.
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
(bisection over T in [``t_min``, ``t_max``], to 2 %, from the first of eight
geometric steps up to ``t_max`` that holds; the blend's demand falls as
1 / T^2), ``nan`` when none does (e.g. the reference itself needs more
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

from ._validation import per_joint
from .errors import ConfigurationError, GainResolutionWarning, InfeasibleError, LateArrivalWarning
from .joint_friction import JointFriction
from .robot import Robot
from .trajectories import ReferenceSample

__all__ = [
    "ARRIVED_SHARE",
    "FeasibilityReport",
    "Finding",
    "check_disturbance_bound",
    "check_feasibility",
    "check_payload",
    "check_start",
]

Reference = Callable[[float], ReferenceSample]


@dataclass(frozen=True)
class Finding:
    """One condition on one joint that a run would violate.

    Attributes:
        joint: Joint name.
        condition: ``"A2 e1"``, ``"A2 xi2"``, ``"position limit"``,
            ``"velocity limit"``, ``"torque"``, ``"bound"`` (the blend's start,
            rolled out, leaves the bound as set: needed |e|, available eta_T +
            |delta|), ``"arrival"`` (the blend's bound
            still relaxed from T on by more than the room the error leaves, so
            that |e| would pass eta_T after T; needed: the relaxation [rad or m],
            available: (1 - ``barrier_hold``) eta_T), ``"late arrival"`` (a note,
            no refusal: relaxed from T on by more than :data:`ARRIVED_SHARE` of
            eta_T, the available, yet within that room) or ``"payload"``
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
        feasible: No finding at the parameters' T: no promise of the run's verdict
            (:mod:`ptpin.verdict`: the bound as set, the position, velocity and effort
            limits) is predicted to break.
        T: The prescribed time checked [s].
        min_T: Smallest T [s] that is feasible *and* arrives on time (no note: the
            relaxation over by T), ``nan`` if none in the searched range.
        findings: The violated conditions, at most one per joint and condition.
        notes: What keeps the promises but is weaker than asked: ``"late arrival"``
            findings, one per joint whose bound is still relaxed after T by more than
            :data:`ARRIVED_SHARE` of eta_T (within the room the error leaves).
    """

    feasible: bool
    T: float
    min_T: float
    findings: tuple[Finding, ...]
    notes: tuple[Finding, ...] = ()

    def late_arrival(self) -> str:
        """One line on the notes ("" if none): the worst joint's relaxation after T and
        the T that arrives on time."""
        if not self.notes:
            return ""
        f = max(self.notes, key=lambda x: x.needed / x.available)
        more = f" (and {len(self.notes) - 1} more joints)" if len(self.notes) > 1 else ""
        when = (
            f"T = {self.min_T:.3g} s arrives on time (--auto-T)"
            if math.isfinite(self.min_T)
            else "a larger T arrives on time"
        )
        return (
            f"late arrival at T = {self.T:g} s: joint {f.joint!r} is predicted still relaxed "
            f"by {f.needed:.3g} after T, more than {f.available:.3g} ({ARRIVED_SHARE:.0%} of "
            f"eta_T, with a margin of {_ARRIVAL_MARGIN:g}){more}; its promises hold (the "
            f"relaxation stays within the room the error leaves) but its bound arrives "
            f"after T; {when}"
        )

    def raise_if_infeasible(self) -> None:
        """Raise :class:`~ptpin.errors.InfeasibleError` for the first finding, if any;
        a feasible run that arrives late (``notes``) warns instead
        (:class:`~ptpin.errors.LateArrivalWarning`, :meth:`late_arrival`)."""
        if self.feasible:
            if self.notes:
                warnings.warn(self.late_arrival(), LateArrivalWarning, stacklevel=2)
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
    governed: np.ndarray | None = None  # blend: |v + (a - e3) / k_v|, its governor's view
    lag: np.ndarray | None = None  # blend: e3, what the observer has not yet estimated
    checked_speed: np.ndarray | None = None  # the speed held against the limit (None: |v|)


def _grid(T: float, samples: int = 400) -> np.ndarray:
    return np.linspace(0.0, T, samples + 1)


def _reference_arrays(reference: Reference, t: np.ndarray) -> tuple[np.ndarray, ...]:
    refs = [reference(float(ti)) for ti in t]
    return tuple(np.array([np.asarray(getattr(r, k), dtype=float) for r in refs]) for k in "qva")


def _blend_path(
    ctrl: Any, reference: Reference, e0: np.ndarray, de0: np.ndarray, dist=None
) -> _Path:
    from .arrival import PrescribedTimeBlend

    T = ctrl.params.T
    t = _grid(T)
    qd, vd, ad = _reference_arrays(reference, t)
    blend = PrescribedTimeBlend(e0=e0, de0=de0, T=T)
    d = np.array([np.concatenate(blend.evaluate(float(ti))) for ti in t]).reshape(len(t), 3, -1)
    g = ctrl.gains
    n = len(e0)
    band = np.broadcast_to(g.eta_T, (len(t), n))
    v, a = vd + d[:, 1], ad + d[:, 2]
    # the governor cuts the acceleration to k_v ([-v_bar, v_bar] - v), k_v = bandwidth:
    # the path passes uncut where |v + a / k_v| <= v_bar; the feedback also supplies
    # what the observer has not yet estimated of a disturbance, e3: the governor sees
    # u + z3 = a - e3 (:func:`_governor` judges the cut)
    q = qd + d[:, 0]
    k_v = np.asarray(g.bandwidth, dtype=float)
    lag = np.zeros_like(v) if dist is None else _observer_lag(ctrl, t, q, v, dist)
    governed = np.abs(v + (a - lag) / k_v)
    # with a governor, the arrival's speed past the limit is no verdict: the governor
    # cuts it to v_bar and :func:`_governor` judges the relaxation that leaves; the
    # reference's own speed past the limit is (no relaxation can end by T)
    active = ctrl.params.governor is not False  # None: the blend's own, on
    speed = np.abs(vd) if active else None
    vmax = ctrl.robot.velocity_limit
    return _Path(t, q, v, a, band, np.zeros_like(v), vmax, governed, lag, speed)


def _governor(ctrl: Any, path: _Path, room: np.ndarray) -> tuple[list[Finding], list[Finding]]:
    """What the blend's velocity governor cuts of the path, and the relaxation it leaves.

    Where the governor's view of the path's speed, s = |v + (a - e3) / k_v|, passes
    v_bar = ``velocity_share`` x the limit, it cuts the acceleration by k_v (s - v_bar);
    the cut drives the relaxation zeta'' = -kd zeta' - kp zeta + cut
    (:class:`~ptpin.arrival.SaturationRelaxation`, at omega_r = ``return_ratio`` x bandwidth), run here
    at the control step from zeta = 0 to T, then returning freely. One finding per joint:
    ``"velocity limit"`` (needed: the peak s; available: v_bar) where |zeta| before T
    passes (1 - ``barrier_hold``) eta_T (the error would leave eta_T + |delta|, the
    bound set: the tracked reference holds it within barrier_hold eta_T), else
    ``"arrival"`` where it passes that room from T on (needed: that relaxation), else a
    ``"late arrival"`` note where it is above :data:`ARRIVED_SHARE` of eta_T from T on.
    Returns (findings, notes)."""
    from .arrival import SaturationRelaxation

    p, g, h = ctrl.params, ctrl.gains, ctrl.dt
    n = ctrl.robot.nv
    v_bar = p.velocity_share * ctrl.robot.velocity_limit
    k_v = np.broadcast_to(np.asarray(g.bandwidth, dtype=float), (n,))
    eta_T = np.broadcast_to(np.asarray(g.eta_T, dtype=float), (n,))
    excess = np.maximum(path.governed - v_bar, 0.0)
    if not np.any(excess > 0.0):
        return [], []
    fine = np.arange(0.0, p.T, h)

    def on_fine(x: np.ndarray) -> np.ndarray:
        return np.stack([np.interp(fine, path.t, x[:, j]) for j in range(n)], axis=1)

    v_f, a_f = on_fine(path.v), on_fine(path.a - (0.0 if path.lag is None else path.lag))
    w_r = p.return_ratio * k_v  # the governor's own return pace
    relax = SaturationRelaxation(kp=w_r**2, kd=2.0 * w_r, shape=(n,))
    peak = np.zeros(n)
    for v_k, a_k in zip(v_f, a_f, strict=True):
        # the relaxed reference, tracked: its speed v + zeta', its acceleration (as the
        # governor sees it, u + z3) a - e3 + zeta'' (the loop part), cut to
        # k_v ([-v_bar, v_bar] - speed); zeta takes u_applied - u
        v_r, a_r = v_k + relax.zv, a_k + relax.za
        cut = np.clip(a_r, k_v * (-v_bar - v_r), k_v * (v_bar - v_r)) - a_r
        relax.update(cut, h)
        peak = np.maximum(peak, np.abs(relax.z))
    left = _relaxation_after(relax, 0.0)
    names = list(ctrl.robot.joint_names)
    out, notes = [], []
    for j in np.nonzero(excess.any(axis=0))[0]:
        k = int(np.argmax(excess[:, j]))
        if peak[j] > room[j]:
            s_j = float(path.governed[k, j])
            out.append(Finding(names[j], "velocity limit", float(path.t[k]), s_j, float(v_bar[j])))
        elif left[j] > room[j]:
            out.append(Finding(names[j], "arrival", p.T, float(left[j]), float(room[j])))
        elif left[j] > ARRIVED_SHARE * eta_T[j] / _ARRIVAL_MARGIN:
            share = float(ARRIVED_SHARE * eta_T[j] / _ARRIVAL_MARGIN)
            notes.append(Finding(names[j], "late arrival", p.T, float(left[j]), share))
    return out, notes


def _observer_lag(ctrl: Any, t: np.ndarray, theta: np.ndarray, v: np.ndarray, dist) -> np.ndarray:
    """e3 = x3 - z3 [rad/s²] (N, n) at the times t: the part of the disturbance ``dist``
    the controller's observer (its linear ESO, :class:`~ptpin.observer.LinearESO`, start
    window included, or its PTESO, :class:`~ptpin.observer.PrescribedTimeESO`, W(t)
    included) has not yet estimated, along the path (theta, v); zero without an observer.
    The disturbance enters the plant's acceleration as x3 = -M(q)^-1 tau_d (the paper's
    (1)); the estimation error of either observer depends on x3 alone (not on u), so the
    observer is run on x1'' = x3 at the control step, x3 interpolated from the path's
    grid. It starts knowing x3(0): the step it starts without is the start's
    (:func:`_blend_start`)."""
    from .observer import LinearESO, LinearESOParams, PrescribedTimeESO, PTESOParams

    robot, h = ctrl.robot, ctrl.dt
    params = ctrl.observer_params
    if not isinstance(params, (LinearESOParams, PTESOParams)):
        return np.zeros_like(v)
    model, data = robot.model, robot.model.createData()
    x3 = np.empty_like(v)
    for k, tk in enumerate(t):
        q = robot.configuration(theta[k])
        tau_d = np.asarray(dist(float(tk), q, v[k]), dtype=float)
        x3[k] = -np.linalg.solve(pin.crba(model, data, q), np.broadcast_to(tau_d, v[k].shape))
    fine = np.arange(0.0, t[-1] + 0.5 * h, h)
    x3f = np.stack([np.interp(fine, t, x3[:, j]) for j in range(v.shape[1])], axis=1)
    if isinstance(params, PTESOParams):
        obs: Any = PrescribedTimeESO(params, v.shape[1], t_F=ctrl.t_F, w_max=ctrl.w_max)
    else:
        obs = LinearESO(params, v.shape[1])
    x1, x2, e3 = np.zeros(v.shape[1]), np.zeros(v.shape[1]), np.empty_like(x3f)
    zero = np.zeros(v.shape[1])
    obs.reset(zero, zero, x3f[0])
    for k, tk in enumerate(fine):
        e3[k] = x3f[k] - obs.z3
        obs.update(float(tk), x1 - obs.z1, zero, h)
        x2 = x2 + h * x3f[k]
        x1 = x1 + h * x2
    return np.stack([np.interp(t, fine, e3[:, j]) for j in range(v.shape[1])], axis=1)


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
    speed = np.abs(path.v) if path.checked_speed is None else path.checked_speed
    speed = speed + path.speed_margin
    vmax = np.broadcast_to(path.speed_limit, speed.shape)
    return out + _first(speed > vmax, path.t, names, "velocity limit", speed, vmax)


def _torque(
    robot: Robot,
    path: _Path,
    effort_share: float,
    friction: JointFriction,
    dist: Callable[[float, np.ndarray, np.ndarray], np.ndarray] | None = None,
    bound: np.ndarray | None = None,
) -> list[Finding]:
    """The torque the path asks (inverse dynamics and the controller's friction model),
    plus the disturbance ``dist`` tau_d(t, q, v) on the path (the plant is
    M q'' + C q' + G + tau_d = tau, so the controller must supply it) and the stated
    bound |tau_d| <= ``bound``, against ``effort_share`` of the effort limits."""
    model, data = robot.model, robot.model.createData()
    theta = path.q
    tau = np.empty_like(theta)
    for k in range(len(path.t)):
        q = robot.configuration(theta[k])
        tau[k] = pin.rnea(model, data, q, path.v[k], path.a[k]) + friction.torque(path.v[k])
        if dist is not None:
            tau[k] += np.asarray(dist(float(path.t[k]), q, path.v[k]), dtype=float)
    need = np.abs(tau) + (0.0 if bound is None else bound)
    limit = np.broadcast_to(effort_share * robot.effort_limit, tau.shape)
    return _first(need > limit, path.t, list(robot.joint_names), "torque", need, limit)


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
    model, data = robot.model, robot.model.createData()
    out = _Transient(np.zeros(robot.nv), np.zeros(robot.nv))
    quiet, xi0 = 0.0, None
    for t, q, v, _ in _closed_loop(ctrl, plant, reference, q0, v0, dist, ctrl.params.T):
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
    return out


def _closed_loop(ctrl: Any, plant: Robot, reference: Reference, q0, v0, dist, until: float):
    """The controller driving ``plant`` from (q0, v0): yields (t, q, v, tau) after each
    control step, before the plant takes it, for t < ``until`` [s]. The plant's step is
    the default simulator's (the plant of :meth:`ptpin.Simulator.plant_for_run`: the
    disturbance ``dist`` tau_d(t, q, v) entering as in the paper's (1), the plant's
    friction taken implicitly, the hard stops; semi-implicit Euler at the control step)."""
    from .integrators import get_integrator
    from .joint_stops import JointStops
    from .plant import Plant

    h = ctrl.dt
    stops = JointStops.for_robot(plant, h, None)
    plant_step = get_integrator("euler").stepper(Plant(plant, disturbance=dist, stops=stops), h)
    q, v = np.array(q0, dtype=float), np.array(v0, dtype=float)
    ctrl.reset(0.0, q, v, reference(0.0))
    for k in range(round(until / h)):
        t = k * h
        tau = ctrl.step(t, q, v, reference(t))
        yield t, q, v, tau
        q, v, _ = plant_step(t, q, v, tau)


#: A relaxation of the blend's bound up to this share of eta_T at or after T counts as
#: over by T (:func:`_blend_start`, :func:`_governor`; one that no limit has cut stays
#: at ~1e-19 rad). Before issue 23, at exactly min_T, Panda 0.1 rad kept 14 %; the
#: default ``ptpin track`` runs of Kinova with the sine and SO-101 with 0.5 kg and the
#: sine are predicted to keep 1.4 % and 1.1 % (1 % would refuse them at T = 1 s).
ARRIVED_SHARE = 0.02

#: The predicted relaxation after T must stay under ARRIVED_SHARE of eta_T divided by
#: this for the run to count as on time (no ``"late arrival"`` note; ``min_T``): the
#: prediction can run low (Kinova 0.2 rad with the sine at its min_T without it, the
#: wrist: 0.98 mrad predicted, 1.29 mrad in the run, 2.6 % of eta_T).
_ARRIVAL_MARGIN = 1.5

#: How long [s] the blend's start is rolled out on the plant (:func:`_blend_start`):
#: the observer's start window and the transient of the disturbance it has not yet
#: estimated (so100 with 0.3 kg and the sine: over its gripper's limit until 0.10 s).
_START_WINDOW = 0.25


def _blend_start(ctrl: Any, reference: Reference, q0, v0, how: dict[str, Any]) -> list[Finding]:
    """The blend's start rolled out on ``how["plant"]`` under ``how["disturbance"]``
    for min(T, :data:`_START_WINDOW`): one ``"velocity limit"`` finding per joint whose
    speed passes its URDF limit (needed: the peak |v|; available: the limit) and one
    ``"position limit"`` per joint that leaves its range. The velocity governor predicts
    the plant's acceleration as u + z3: until the observer has caught up with what the
    model does not know (a payload, a disturbance), the plant runs ahead of it. And one
    ``"arrival"`` finding per joint whose relaxation (what the governor and the limiter
    cut, :class:`~ptpin.arrival.SaturationRelaxation`) is not over by T: its largest
    |zeta| from T on, the rollout's last state returning freely (critically damped at
    omega_r) from the window's end, above (1 - ``barrier_hold``) eta_T, the room the
    error leaves (the tracked reference holds |x - x_r| within ``barrier_hold`` eta_T);
    one ``"late arrival"`` note per joint above :data:`ARRIVED_SHARE` of eta_T, within
    it. Returns (findings, notes)."""
    robot = ctrl.robot
    plant, dist = how["plant"] or robot, how["disturbance"]
    vmax, (lo, hi) = robot.velocity_limit, robot.position_limits
    n = robot.nv
    from .arrival import PrescribedTimeBlend

    peak_v, when_v = np.zeros(n), np.zeros(n)
    worst_x, when_x, at_x, limit_x = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
    ref0 = reference(0.0)
    e0 = robot.joint_error(np.asarray(q0, dtype=float), np.asarray(ref0.q, dtype=float))
    de0 = np.asarray(v0, dtype=float) - np.asarray(ref0.v, dtype=float)
    blend, track = PrescribedTimeBlend(e0=e0, de0=de0, T=ctrl.params.T), np.zeros(n)
    eta_T = np.broadcast_to(np.asarray(ctrl.gains.eta_T, dtype=float), (n,))
    relaxation, worst_e, when_e, at_e, bound_e = None, np.zeros(n), np.zeros(n), np.zeros(n), eta_T
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GainResolutionWarning)
        window = min(ctrl.params.T, _START_WINDOW)
        for t, q, v, _ in _closed_loop(ctrl, plant, reference, q0, v0, dist, window):
            if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
                track[:] = np.inf
                break
            relaxation = getattr(ctrl.governor, "relaxation", None)  # None: no governor
            zeta = 0.0 if relaxation is None else relaxation.z
            delta, e = blend.evaluate(t)[0], robot.joint_error(q, reference(t).q)
            track = np.maximum(track, np.abs(e - delta - zeta))  # |x - x_r|
            b = eta_T + np.abs(delta)  # the bound as set, the verdict's: |e| < eta_T + |delta|
            new = np.abs(e) - b > worst_e
            worst_e, when_e = np.where(new, np.abs(e) - b, worst_e), np.where(new, t, when_e)
            at_e, bound_e = np.where(new, np.abs(e), at_e), np.where(new, b, bound_e)
            speed = np.abs(v)
            new = speed > peak_v
            peak_v, when_v = np.where(new, speed, peak_v), np.where(new, t, when_v)
            x = robot.joint_positions(q)
            out_by = np.maximum(lo - x, x - hi)
            new = out_by > worst_x
            worst_x, when_x = np.where(new, out_by, worst_x), np.where(new, t, when_x)
            at_x, limit_x = np.where(new, x, at_x), np.where(new, np.where(x > hi, hi, lo), limit_x)
        left = (
            np.zeros(n)
            if relaxation is None
            else _relaxation_after(relaxation, ctrl.params.T - window)
        )
    names = list(robot.joint_names)
    room, share, T = _room(ctrl, track), ARRIVED_SHARE * eta_T / _ARRIVAL_MARGIN, ctrl.params.T
    found = [
        Finding(names[j], "arrival", float(T), float(left[j]), float(room[j]))
        for j in np.nonzero(left > room)[0]
    ]
    notes = [
        Finding(names[j], "late arrival", float(T), float(left[j]), float(share[j]))
        for j in np.nonzero((left > share) & (left <= room))[0]
    ]
    found += [
        Finding(names[j], "velocity limit", float(when_v[j]), float(peak_v[j]), float(vmax[j]))
        for j in np.nonzero(peak_v > vmax)[0]
    ]
    found += [
        Finding(names[j], "position limit", float(when_x[j]), float(at_x[j]), float(limit_x[j]))
        for j in np.nonzero(worst_x > 0.0)[0]
    ]
    found += [
        Finding(names[j], "bound", float(when_e[j]), float(at_e[j]), float(bound_e[j]))
        for j in np.nonzero(worst_e > 1e-9 * bound_e)[0]
    ]
    return found, notes, room


#: The tracking error |x - x_r| the start rollout saw, times this, is the margin the
#: relaxation must leave inside eta_T (:func:`_room`).
_TRACK_MARGIN = 2.0


def _room(ctrl: Any, track: np.ndarray | None = None) -> np.ndarray:
    """The room [rad or m] per joint the error leaves the relaxation zeta inside eta_T:
    e = delta + zeta + (x - x_r) keeps |e| <= eta_T + |delta| (the bound as set) while
    |zeta| <= eta_T - |x - x_r|. The governor holds |x - x_r| within ``barrier_hold``
    eta_T (:meth:`~ptpin.governor.LimitGovernor.relax`), so (1 - barrier_hold) eta_T is
    always room; where the start was rolled out (``track``, its largest |x - x_r|), eta_T
    less :data:`_TRACK_MARGIN` times that, if larger (the grid's UR5 refusals: rooms of
    48.2-48.7 mrad in eta_T = 50)."""
    eta_T = np.broadcast_to(np.asarray(ctrl.gains.eta_T, dtype=float), (ctrl.robot.nv,))
    least = (1.0 - ctrl.params.barrier_hold) * eta_T
    if track is None:
        return least
    return np.maximum(least, eta_T - _TRACK_MARGIN * np.asarray(track, dtype=float))


def _relaxation_after(relax: Any, wait: float) -> np.ndarray:
    """max |zeta(t)| over t >= ``wait`` [s] from now per joint, zeta returning freely from
    its state (z, zv): zeta'' = -kd zeta' - kp zeta, critically damped (kd = 2 sqrt(kp))."""
    w = np.sqrt(relax.kp)
    z0, zv0 = np.asarray(relax.z, dtype=float), np.asarray(relax.zv, dtype=float)
    tau = max(wait, 0.0) + np.linspace(0.0, 1.0, 201)[:, None] * (8.0 / w)
    z = (z0 + (zv0 + w * z0) * tau) * np.exp(-w * tau)
    return np.max(np.abs(z), axis=0)


def _with_bound(dist, bound: np.ndarray | None, e0: np.ndarray):
    """``dist`` plus the stated bound as its worst constant for the start: D sign(e0),
    a step at t = 0 (what the observer starts without) that pushes each joint the way
    the arrival moves it (tau_d enters as M q'' = tau - tau_d; the arrival moves
    against e0), adding to the speed the start asks for. ``dist`` if no bound."""
    if bound is None or not np.any(bound):
        return dist
    step = bound * np.where(e0 < 0.0, -1.0, 1.0)
    if dist is None:
        return lambda t, q, v: step
    return lambda t, q, v: np.asarray(dist(t, q, v), dtype=float) + step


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
) -> tuple[list[Finding], list[Finding]]:
    """Every finding at ``params.T``, and the notes (a late arrival, one per joint);
    ``how``: ``plant``, ``disturbance`` and ``room_share`` (the paper variant's start
    transient)."""
    from .controllers.prescribed_time import PrescribedTimeController

    with warnings.catch_warnings():  # a short T may warn of flat rate caps: judged below
        warnings.simplefilter("ignore", GainResolutionWarning)
        ctrl = PrescribedTimeController(robot, params, dt=dt)
    ref0 = reference(0.0)
    e0 = robot.joint_error(np.asarray(q0, dtype=float), np.asarray(ref0.q, dtype=float))
    de0 = np.asarray(v0, dtype=float) - np.asarray(ref0.v, dtype=float)
    given, bound = how["disturbance"], how.get("bound")
    how = {**how, "disturbance": _with_bound(given, bound, e0)}
    notes: list[Finding] = []
    torque = True  # the path's torque against effort_share of the limits
    if params.variant == "paper" and params.arrival:  # the laws act on x - x_r: zero at 0
        path, out = _blend_path(ctrl, reference, e0, de0), _a2(ctrl, 0.0 * e0, 0.0 * de0)
        if not params.saturate:
            out += _paper_start_torque(ctrl, q0, v0, 0.0 * e0, 0.0 * de0, effort_share)
        out += _limits(robot, path)
    elif params.variant == "blend":
        path, out = _blend_path(ctrl, reference, e0, de0, given), []
        room = _room(ctrl)
        if how["plant"] is not None or how["disturbance"] is not None:
            found, notes, room = _blend_start(ctrl, reference, q0, v0, how)
            out += found  # first: the URDF limit passed
            # the rollout covered [0, T] with the limiter and the governor: what the
            # limits cut is in its relaxation, judged against the room; the applied
            # torque is clipped (the effort promise); only a stated bound is not seen
            torque = not (
                params.T <= _START_WINDOW and params.saturate and params.governor is not False
                and (bound is None or not np.any(bound))
            )  # fmt: skip
        out += _limits(robot, path)
        fast = {f.joint for f in out if f.condition == "velocity limit"}
        cut, late = _governor(ctrl, path, room)
        out += [f for f in cut if f.joint not in fast]
        noted = {f.joint for f in notes} | {f.joint for f in out if f.condition == "arrival"}
        notes += [f for f in late if f.joint not in noted]
    else:
        path = _paper_path(ctrl, reference, e0)
        out = _a2(ctrl, e0, de0)
        if not params.saturate:
            out += _paper_start_torque(ctrl, q0, v0, e0, de0, effort_share)
        elif not out:  # A2 met: the saturated start transient, rolled out
            out += _paper_transient(ctrl, reference, q0, v0, effort_share, how)
        out += _limits(robot, path)
    if torque:
        out += _torque(robot, path, effort_share, ctrl.friction, given, bound)
    refused = {f.joint for f in out}
    return out, [f for f in notes if f.joint not in refused]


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
    disturbance_bound: float | np.ndarray | None = None,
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
        disturbance_bound: A bound |tau_d| <= D [N·m or N] the user states for the
            disturbance the run will meet (one value, or one per joint; each finite
            and >= 0, :func:`check_disturbance_bound`), on top of ``disturbance``:
            the path's torque plus D must fit ``effort_share`` of each limit, and
            the start is rolled out under the constant D sign(e0) (module doc).

    Returns:
        The report; :meth:`FeasibilityReport.raise_if_infeasible` turns it into an
        :class:`~ptpin.errors.InfeasibleError` (refused), or a
        :class:`~ptpin.errors.LateArrivalWarning` (accepted, its ``notes``: the bound
        still relaxed after T, within the room the error leaves).
    """
    v0 = np.zeros(robot.nv) if v0 is None else np.asarray(v0, dtype=float)
    if not 0.0 < room_share <= 1.0:
        raise ConfigurationError(f"room_share must be in (0, 1], got {room_share!r}")
    bound = None if disturbance_bound is None else check_disturbance_bound(robot, disturbance_bound)
    how = {"plant": plant, "disturbance": disturbance, "room_share": room_share, "bound": bound}
    found, notes = _findings(robot, params, reference, q0, v0, dt, effort_share, **how)

    def ok(T: float) -> bool:  # feasible and on time: min_T is the arrival's T
        f, n = _findings(robot, params.with_(T=T), reference, q0, v0, dt, effort_share, **how)
        return not (f or n)

    if not search:
        min_T = math.nan
    elif not (found or notes):
        min_T = _bisect(ok, t_min, params.T) if ok(t_min) is False else t_min
    else:
        min_T = _scan(ok, params.T, t_max)
    return FeasibilityReport(
        feasible=not found, T=params.T, min_T=min_T, findings=tuple(found), notes=tuple(notes)
    )


def check_disturbance_bound(
    robot: Robot, value: Any, *, name: str = "disturbance_bound"
) -> np.ndarray:
    """A stated disturbance bound D [N·m or N] as one value per joint (nv,).

    Args:
        robot: The robot (its joint count).
        value: One value for every joint, or one per joint.
        name: How the message names it (``"--disturbance-bound"`` on the command line).

    Raises:
        ConfigurationError: Not a number, NaN or infinite, negative, or not one value
            or ``robot.nv`` values; the message names ``name`` and the allowed range.
    """
    unit = "N·m or N"
    checked = per_joint(name, value, ge=0.0, unit=unit)  # a scalar's message shows the scalar
    return per_joint(name, checked, robot.nv, ge=0.0, unit=unit)


def _scan(ok: Callable[[float], bool], lo: float, hi: float, steps: int = 8) -> float:
    """The smallest T in (lo, hi] with ok(T) (ok(lo) False), ``nan`` if none: the first of
    ``steps`` geometric steps up to hi that is ok, then bisected down from it. Not one test
    at hi: under a disturbance ok need not hold for every T beyond the first (a longer T
    can put the disturbance's peak where the path is fastest)."""
    prev = lo
    for k in range(1, steps + 1):
        T = lo * (hi / lo) ** (k / steps)
        if ok(T):
            return _bisect(ok, prev, T)
        prev = T
    return math.nan


def _bisect(ok: Callable[[float], bool], lo: float, hi: float) -> float:
    """Smallest T in (lo, hi] with ok(T), ok(hi) True, ok(lo) False, to 2 % (geometric)."""
    while hi / lo > 1.02:
        mid = math.sqrt(lo * hi)
        lo, hi = (lo, mid) if ok(mid) else (mid, hi)
    return hi


def check_payload(
    robot: Robot,
    mass: float,
    reference: Reference,
    duration: float,
    *,
    samples: int = 200,
    frame: str | None = None,
) -> list[Finding]:
    """Where the robot cannot even hold a payload: the static torque G(q) of the robot
    carrying ``mass`` [kg] at ``frame`` (default its end effector,
    :func:`ptpin.model_error.payload_frame`; :func:`ptpin.model_error.with_payload`),
    along the reference over ``duration`` [s], against each finite effort limit. One
    finding (condition ``"payload"``) per joint, at its worst sample; no T helps these."""
    from .model_error import with_payload

    plant = with_payload(robot, mass, frame=frame)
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
