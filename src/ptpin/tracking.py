"""Tracking runs on any robot: default references, disturbances, controllers
by name, and one call that checks, simulates and scores (``ptpin track``)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._validation import check_real
from .constraints import check_reference, default_bounds, implied_velocity_bound
from .errors import ConfigurationError, InfeasibleError
from .metrics import summary
from .model_error import with_payload
from .plant import Disturbance, SinusoidalDisturbance, StepDisturbance
from .registry import names, spec
from .result import SimulationResult
from .robot import Robot
from .simulator import Simulator
from .trajectories import Sinusoid, Trajectory

__all__ = [
    "CONTROLLERS",
    "DEFAULT_INITIAL_ERROR",
    "INITIAL_ERROR_BOUNDS",
    "TrackingRun",
    "default_disturbance_amplitude",
    "default_initial_error",
    "default_reference",
    "initial_configuration",
    "make_controller",
    "parse_disturbance",
    "parse_trajectory",
    "run_tracking",
    "start_configuration",
]

#: Controllers by name (:mod:`ptpin.registry`, in rank order): the prescribed-time one in two
#: compositions and the baselines.
CONTROLLERS = names()


def start_configuration(robot: Robot) -> np.ndarray:
    """The robot's start pose (SRDF or neutral), moved inside any position limit
    it is on or near: by the default error band 4 eta_T plus 0.02 (so that
    q_d +- eta(0) starts inside the limits), at least 10 % of the range, at
    most half of it [nq]."""
    theta = robot.joint_positions(robot.q0)
    lo, hi = robot.position_limits
    span = hi - lo
    band = 4.0 * default_bounds(robot)["eta_T"] + 0.02
    margin = np.where(np.isfinite(span), np.minimum(np.maximum(0.1 * span, band), 0.5 * span), 0.0)
    theta = np.where(np.isfinite(lo), np.maximum(theta, lo + margin), theta)
    theta = np.where(np.isfinite(hi), np.minimum(theta, hi - margin), theta)
    return robot.configuration(theta)


#: A fixed start error [rad or m] (the benchmarks' cases; ``ptpin track`` uses
#: :func:`default_initial_error`).
DEFAULT_INITIAL_ERROR = 0.05
#: The default start error in units of eta_T: well outside the final bound, so that the
#: arrival at T shows (the error enters eta_T at ~0.7 T, :mod:`ptpin.arrival`).
INITIAL_ERROR_BOUNDS = 5.0


def default_initial_error(
    robot: Robot, *, eta_T: np.ndarray | float | None = None, T: float = 1.0
) -> np.ndarray:
    """The start error of the ``ptpin track`` default run per joint [rad or m]:
    ``INITIAL_ERROR_BOUNDS`` x eta_T (default the blend's :func:`~ptpin.constraints.default_bounds`),
    at most 0.2 v_max T. The blend then adds at most 1.875 e0 / T = 0.375 v_max to the
    reference's speed (at most v_max / 2, :func:`default_reference`), inside the 0.9 v_max the
    controller allows; :func:`initial_configuration` halves it further where a limit is near."""
    if eta_T is None:
        eta_T = default_bounds(robot, variant="blend")["eta_T"]
    e0 = INITIAL_ERROR_BOUNDS * np.broadcast_to(np.asarray(eta_T, dtype=float), (robot.nv,))
    return np.minimum(e0, 0.2 * robot.velocity_limit * float(T))


def initial_configuration(
    robot: Robot, q_start: np.ndarray, error: float | np.ndarray
) -> np.ndarray:
    """``q_start`` moved by ``error`` per joint with alternating signs (+, -, +, ...),
    each at most half the room to the joint's limit on that side (a short
    prismatic joint, a gripper: the start stays inside the limits) [nq]."""
    theta = robot.joint_positions(q_start)
    lo, hi = robot.position_limits
    sign = np.where(np.arange(robot.nv) % 2 == 0, 1.0, -1.0)
    room = np.where(sign > 0, hi - theta, theta - lo)
    e = np.abs(np.broadcast_to(np.asarray(error, dtype=float), theta.shape))
    e = np.minimum(e, 0.5 * np.maximum(room, 0.0))
    return robot.configuration(theta + sign * e)


def default_reference(
    robot: Robot,
    *,
    q_start: np.ndarray | None = None,
    amplitude: float = 0.4,
    band: np.ndarray | None = None,
) -> Sinusoid:
    """A reference every joint can follow: it starts at rest at ``q_start``
    and swings q_s + s A (1 - cos(2 pi f t)) / 2 towards the side with more
    room, with A <= ``amplitude`` [rad], the band ``band`` (default 4 eta_T)
    and a margin kept from the limits, f = 0.2 + 0.05 j Hz (joint j) slowed
    so that the peak speed is at most half the velocity limit."""
    q_start = start_configuration(robot) if q_start is None else q_start
    theta = robot.joint_positions(q_start)
    lo, hi = robot.position_limits
    band = 4.0 * default_bounds(robot)["eta_T"] if band is None else np.asarray(band, dtype=float)
    up, down = hi - theta, theta - lo
    sign = np.where(up >= down, 1.0, -1.0)
    room = np.maximum(up, down) - band - 0.05
    A = np.minimum(amplitude, np.maximum(0.5 * room, 0.0))
    A = np.where(np.isfinite(A), A, amplitude)
    freq = 0.2 + 0.05 * np.arange(robot.nv)
    vmax = robot.velocity_limit
    with np.errstate(divide="ignore", invalid="ignore"):
        f_cap = np.where(A > 0, 0.5 * vmax / (math.pi * A), np.inf)
    freq = np.minimum(freq, f_cap)
    return Sinusoid(
        amplitude=sign * A / 2, frequency=freq, phase=-math.pi / 2, offset=theta + sign * A / 2
    )


def _split_spec(spec: str, what: str) -> tuple[str, list[float]]:
    """``"kind:1:2"`` -> ("kind", [1.0, 2.0]), or a ConfigurationError naming ``what``."""
    kind, *fields = spec.split(":")
    try:
        vals = [float(x) for x in fields]
    except ValueError:
        raise ConfigurationError(
            f"{what} {spec!r}: fields after the kind must be numbers"
        ) from None
    if not all(math.isfinite(x) for x in vals):
        raise ConfigurationError(f"{what} {spec!r}: fields after the kind must be finite numbers")
    return kind, vals


def default_disturbance_amplitude(robot: Robot) -> np.ndarray:
    """Per joint, min(5 % of the effort limit, M_jj(q0) x 10 rad/s²) [N·m].

    The second term scales the disturbance with the joint's own inertia, so
    that a light wrist is not given the torque a shoulder could absorb (a
    torque that would accelerate the joint by 10 rad/s² if nothing resisted
    it; the paper's 0.5 sin t + 0.2 N·m on its rod is about 6 rad/s²).
    """
    import pinocchio as pin

    M = pin.crba(robot.model, robot.model.createData(), start_configuration(robot))
    inertial = 10.0 * np.diag(M)
    eff = robot.effort_limit
    return np.minimum(np.where(np.isfinite(eff), 0.05 * eff, np.inf), inertial)


def parse_disturbance(spec: str | None, robot: Robot) -> Disturbance | None:
    """A disturbance tau_d(t, q, v) from a short text.

    - ``none``: no disturbance;
    - ``sine[:A[:F]]``: A sin(2 pi F t) + 0.4 A per joint, A [N·m] (default
      :func:`default_disturbance_amplitude`), F [Hz] (default 0.5; joint j
      at F (1 + 0.1 j));
    - ``step[:A[:T0]]``: A from T0 [s] on (default T0 = 2);
    - ``paper``: 0.5 sin(t) + 0.2 on every joint.

    Raises:
        ConfigurationError: An unknown form or non-numeric field (lists the forms).
    """
    if spec is None or spec == "none":
        return None
    kind, vals = _split_spec(spec, "disturbance")
    n = robot.nv
    default_a = default_disturbance_amplitude(robot)
    if kind == "sine":
        amp = np.full(n, vals[0]) if vals else default_a
        freq = (vals[1] if len(vals) > 1 else 0.5) * (1.0 + 0.1 * np.arange(n))
        return SinusoidalDisturbance(amp, freq, 0.4 * amp)
    if kind == "step":
        amp = np.full(n, vals[0]) if vals else default_a
        t0 = vals[1] if len(vals) > 1 else 2.0
        return StepDisturbance(amp, t0)
    if kind == "paper":
        return SinusoidalDisturbance(np.full(n, 0.5), 1.0 / (2.0 * math.pi), 0.2)
    raise ConfigurationError(
        f"unknown disturbance {spec!r}; valid forms: none, sine[:A[:F]], step[:A[:T0]], paper"
    )


def parse_trajectory(
    spec: str | None, robot: Robot, *, q_start: np.ndarray | None = None
) -> Trajectory:
    """A reference from a short text.

    - ``default`` (or None): :func:`default_reference`;
    - ``sine[:A[:F]]``: the default swing with amplitude A [rad] and, if given, F [Hz] on every joint;
    - ``minjerk[:A[:D]]``: minimum-jerk out by A [rad] (towards the side with
      room) and back, D [s] each way (default 0.3 rad, 2 s);
    - a path to a CSV file (``t`` and one column per joint), see :func:`ptpin.trajectories.from_csv`.
    """
    from pathlib import Path

    from .trajectories import MinimumJerk, from_csv

    q_start = start_configuration(robot) if q_start is None else q_start
    if spec is None or spec == "default":
        return default_reference(robot, q_start=q_start)
    kind = spec.split(":", 1)[0]
    if kind in ("sine", "minjerk"):
        _, vals = _split_spec(spec, "trajectory")
        amp = vals[0] if vals else (0.4 if kind == "sine" else 0.3)
        if kind == "sine":
            ref = default_reference(robot, q_start=q_start, amplitude=amp)
            if len(vals) > 1:
                ref = Sinusoid(
                    amplitude=ref.amplitude, frequency=vals[1], phase=ref.phase, offset=ref.offset
                )
            return ref
        swing = default_reference(robot, q_start=q_start, amplitude=amp)
        theta = robot.joint_positions(q_start)
        out = theta + 2.0 * swing.amplitude  # the far end of the swing
        d = vals[1] if len(vals) > 1 else 2.0
        return MinimumJerk([theta, out, theta], [d, d])
    if Path(spec).suffix.lower() == ".csv" or Path(spec).is_file():
        ref = from_csv(spec, joint_names=robot.joint_names)
        if ref.n != robot.nv:
            raise ConfigurationError(
                f"trajectory file {spec!r} has {ref.n} joint columns, robot {robot.name!r} has {robot.nv}"
            )
        return ref
    raise ConfigurationError(
        f"unknown trajectory {spec!r}; valid: default, sine[:A[:F]], minjerk[:A[:D]], or a CSV file path"
    )


def make_controller(
    name: str,
    robot: Robot,
    *,
    dt: float = 1e-3,
    arrival: bool | None = None,
    governor: bool | None = None,
    **params: Any,
) -> Any:
    """A controller by name (see :data:`CONTROLLERS`), tuned for ``robot``: its
    declaration's build (:mod:`ptpin.registry`).

    ``arrival`` and ``governor`` switch those parts on or off (``None``: the controller's
    own, :attr:`~ptpin.registry.ControllerSpec.parts`): the prescribed-time controller
    composes them itself; any other is wrapped (:func:`ptpin.composition.with_parts`; the
    arrival at ``T`` = ``params.pop("T", 1.0)`` [s]).

    ``ptc`` is the prescribed-time controller users get: the default variant
    (:data:`~ptpin.constraints.DEFAULT_VARIANT`, the arrival blend) with full
    model compensation and bounds from the URDF
    (:func:`~ptpin.constraints.tracking_params`); ``ptc-paper`` the paper's
    laws (3)-(22) (``variant="paper"``), also with full compensation (the
    paper's own tau = M u is ``compensation="none"``). Keyword arguments go to
    the controller's parameters.

    Raises:
        UnknownNameError: ``name`` is not one of :data:`CONTROLLERS`.
        ConfigurationError: ``ptc-paper`` asked for another variant.
    """
    dt = check_real("dt", dt, gt=0, unit="s")
    s = spec(name)
    if s.composes:
        switched = {
            k: v for k, v in (("arrival", arrival), ("governor", governor)) if v is not None
        }
        return s.build(robot, dt, **switched, **params)
    from .composition import with_parts

    T = params.pop("T", 1.0)
    return with_parts(s.build(robot, dt, **params), arrival=arrival, governor=governor, T=T)


@dataclass
class TrackingRun:
    """One tracking run and its scores.

    Attributes:
        result: The logged simulation.
        metrics: :func:`ptpin.metrics.summary` plus run information.
        velocity_bound: The speed bound the barrier implies (prescribed-time controllers).
    """

    result: SimulationResult
    metrics: dict[str, Any]
    velocity_bound: Any = None
    extra: dict[str, Any] = field(default_factory=dict)


def run_tracking(
    robot: Robot,
    *,
    controller: str | Any = "ptc",
    reference: Trajectory | None = None,
    duration: float = 5.0,
    dt: float = 1e-3,
    disturbance: Disturbance | str | None = None,
    payload: float = 0.0,
    plant: Robot | None = None,
    saturate: bool = True,
    log_every: int = 1,
    progress: bool | Callable[[float], None] = False,
    check: bool = True,
    on_sample: Callable[[float, np.ndarray, np.ndarray], None] | None = None,
    compiled: bool = False,
    initial_error: float | np.ndarray | None = 0.0,
    controller_params: dict[str, Any] | None = None,
    auto_T: bool = False,
    stops: bool = True,
    engine: str = "pinocchio",
) -> TrackingRun:
    """Check, simulate and score one tracking run.

    Args:
        robot: The controller's model; ``plant`` (default ``robot``) plus ``payload`` [kg]
            at the end effector (unknown to the controller) is what is simulated.
        controller: A name from :data:`CONTROLLERS` (``controller_params`` its keyword
            arguments) or a controller object.
        reference: Default :func:`default_reference`; ``initial_error`` [rad or m] per joint,
            alternating signs (:func:`initial_configuration`), starts the robot off it
            (``None``: :func:`default_initial_error`, as ``ptpin track`` does).
        duration, dt: Simulated time and control (= physics) step [s]; ``log_every``: decimation.
        disturbance: A tau_d function or a :func:`parse_disturbance` text.
        saturate, stops, engine: Effort saturation, hard stops (:mod:`ptpin.joint_stops`) and
            the plant's engine (``"pinocchio"`` or ``"mujoco"``, :mod:`ptpin.mujoco_plant`).
        check, auto_T: Refuse what leaves the limits or is infeasible (:func:`ptpin.check_feasibility`,
            a payload beyond the effort limits); use the smallest feasible T, not the given.
        progress, on_sample, compiled: Progress bar and live view (:meth:`ptpin.Simulator.run`);
            require the compiled loop (:mod:`ptpin.fast`; by default it runs when its kernel is
            built and it supports the run, see ``Simulator(backend=...)``).

    Raises:
        ReferenceLimitError, InfeasibleError: Refused before the run (``check``)."""
    reference, q0 = _start_state(robot, reference, initial_error, controller, controller_params)
    if payload and check:
        _check_payload(plant or robot, payload, reference, duration)
    if isinstance(disturbance, str):
        disturbance = parse_disturbance(disturbance, robot)
    sim_robot = with_payload(plant or robot, payload) if payload else (plant or robot)
    checks = dict(dt=dt, duration=duration, log_every=log_every, check=check, auto_T=auto_T)
    world = {"plant": sim_robot, "disturbance": disturbance}  # what feasibility rolls out on
    ctrl = _checked_controller(robot, controller, controller_params, reference, q0, world, **checks)
    backend = "compiled" if compiled else "auto"
    sim = Simulator(sim_robot, dt=dt, saturate=saturate, stops=stops, plant=engine, backend=backend)
    run = dict(q0=q0, disturbance=disturbance, log_every=log_every, on_sample=on_sample)
    result = sim.run(ctrl, reference, duration, progress=progress, **run)
    name = controller if isinstance(controller, str) else type(ctrl).__name__
    return _scored(robot, ctrl, name, reference, result, duration=duration, dt=dt, payload=payload)


def _checked_controller(
    robot, controller, params, reference, q0, world, *, dt, duration, log_every, check, auto_T
) -> Any:
    """The run's controller, after every check that can refuse the run before it starts:
    sizes, memory, the reference and its error band in the limits, feasibility (on the
    ``world`` the run drives: ``plant`` and ``disturbance``)."""
    params = dict(params or {})
    ctrl, feasibility = _controller(
        controller, robot, dt, params, reference, q0, check, auto_T, world=world
    )
    if reference.n != robot.nv:
        msg = f"reference drives {reference.n} joints, robot {robot.name!r} has {robot.nv}"
        raise ConfigurationError(msg)
    Simulator(robot, dt=dt).check_memory(duration, log_every=log_every)  # before any allocation
    if check:
        check_reference(robot, reference, duration, eta=_error_band(ctrl, robot, q0, reference))
        if feasibility is not None:  # after the reference: the simpler refusal first
            feasibility.raise_if_infeasible()
    return ctrl


def _start_state(robot, reference, initial_error, controller, params) -> tuple[Any, np.ndarray]:
    """(the reference, default :func:`default_reference`; the start configuration)."""
    q_ref0 = start_configuration(robot)
    reference = reference if reference is not None else default_reference(robot, q_start=q_ref0)
    if initial_error is None:
        initial_error = _default_error(robot, controller, params)
    return reference, initial_configuration(robot, q_ref0, initial_error)


def _default_error(robot: Robot, controller: Any, params: dict[str, Any] | None) -> np.ndarray:
    """:func:`default_initial_error` for the run's eta_T and T (the prescribed-time
    controller's, as given or its defaults)."""
    params = params or {}
    if _ptc(controller):
        return default_initial_error(
            robot, eta_T=controller.gains.eta_T, T=float(controller.params.T)
        )
    return default_initial_error(robot, eta_T=params.get("eta_T"), T=params.get("T", 1.0))


def _check_payload(robot: Robot, mass: float, reference: Trajectory, duration: float) -> None:
    """Refuse a payload the joints cannot even hold (:func:`ptpin.feasibility.check_payload`)."""
    from .feasibility import check_payload

    found = check_payload(robot, mass, reference, duration)
    if not found:
        return
    f = max(found, key=lambda x: x.needed / x.available)
    raise InfeasibleError(
        f"payload {mass:g} kg is beyond the effort limits: joint {f.joint!r} must hold a static "
        f"torque G(q) = {f.needed:.4g} at t = {f.time:.3g} s of the reference against its limit "
        f"{f.available:.4g} (N·m or N){f' (and {len(found) - 1} more joints)' if len(found) > 1 else ''}; "
        "no T makes it feasible: lighten the payload",
        joint=f.joint,
        time=f.time,
        needed=f.needed,
        available=f.available,
    )


def _ptc(ctrl: Any) -> bool:
    from .controllers.prescribed_time import PrescribedTimeController

    return isinstance(ctrl, PrescribedTimeController)


def _error_band(ctrl: Any, robot: Robot, q0: np.ndarray, reference: Trajectory) -> Any:
    """The widest error the prescribed-time controller allows from this start,
    max(eta0 as the controller resolves it (``auto_eta0``), eta_T), or ``None``
    for other controllers."""
    if not _ptc(ctrl):
        return None
    if ctrl.params.variant == "blend":  # the bound is about the blended reference: eta_T wide
        return np.broadcast_to(np.asarray(ctrl.gains.eta_T, dtype=float), (robot.nv,))
    ctrl.reset(0.0, q0.copy(), np.zeros(robot.nv), reference(0.0))  # the run resets it again
    return np.maximum(ctrl.eta0_used, ctrl.gains.eta_T)


def _scored(robot, ctrl, name, reference, result, *, duration, dt, payload) -> TrackingRun:
    """The run's metrics (:func:`ptpin.metrics.summary`) plus run information."""
    ptc = _ptc(ctrl)
    T = float(ctrl.params.T) if ptc else 1.0
    eta_T = ctrl.gains.eta_T if ptc else None
    metrics = summary(result, T, eta_T)
    metrics.update(
        {
            "robot": robot.name,
            "controller": name,
            "duration": duration,
            "dt": dt,
            "payload_kg": payload,
            "T": T,
        }
    )
    vb = None
    if ptc:
        vb = implied_velocity_bound(ctrl, reference, duration)
        metrics["velocity_bound_after_T"] = vb.after_T.tolist()
        metrics["velocity_bound_before_T"] = vb.before_T.tolist()
    metrics.update(_limit_metrics(result, robot, ctrl))
    metrics["max_abs_velocity"] = np.max(np.abs(result.v), axis=0).tolist()
    metrics["velocity_limit"] = robot.velocity_limit.tolist()
    return TrackingRun(result=result, metrics=metrics, velocity_bound=vb)


def _controller(
    controller: str | Any,
    robot: Robot,
    dt: float,
    params: dict[str, Any],
    reference: Trajectory,
    q0: np.ndarray,
    check: bool,
    auto_T: bool,
    *,
    world: dict[str, Any] | None = None,
) -> tuple[Any, Any]:
    """The controller by name (or as given) and, for the prescribed-time controller,
    its feasibility report (:func:`ptpin.check_feasibility`; ``None`` otherwise)."""
    from .controllers import PrescribedTimeController
    from .feasibility import check_feasibility

    ctrl = (
        make_controller(controller, robot, dt=dt, **params)
        if isinstance(controller, str)
        else controller
    )
    if not isinstance(ctrl, PrescribedTimeController) or ctrl.batch is not None:
        return ctrl, None
    if not (check or auto_T):
        return ctrl, None
    world = world or {}
    report = check_feasibility(robot, ctrl.params, reference, q0, dt=dt, **world)
    if auto_T and isinstance(controller, str) and math.isfinite(report.min_T):
        ctrl = make_controller(controller, robot, dt=dt, **{**params, "T": report.min_T})
        report = check_feasibility(robot, ctrl.params, reference, q0, dt=dt, **world)
    return ctrl, report


def _limit_metrics(result: SimulationResult, robot: Robot, ctrl: Any) -> dict[str, Any]:
    """diverged, position and velocity limit violations, the bound's relaxation,
    peak feedback torque per joint, and what the prescribed-time controller used."""
    from .metrics import (
        eta_relaxation_max,
        limit_violations,
        max_abs_feedback_torque,
        unrelaxed_bound_violations,
        velocity_limit_violations,
    )

    finite = bool(np.all(np.isfinite(result.q)) and np.all(np.isfinite(result.v)))
    out: dict[str, Any] = {
        "diverged": not finite,
        "position_limit_violations": limit_violations(result),
        "velocity_limit_violations": velocity_limit_violations(result),
        "eta_relaxation_max": eta_relaxation_max(result),
        "unrelaxed_bound_violations": unrelaxed_bound_violations(result),
        "max_abs_feedback_torque": max_abs_feedback_torque(result, robot).tolist(),
    }
    from .controllers import PrescribedTimeController

    if isinstance(ctrl, PrescribedTimeController):
        gains = ctrl.gains
        out["eta_T"] = np.ravel(gains.eta_T).tolist()
        out["bandwidth"] = np.ravel(gains.bandwidth).tolist()
        out["variant"] = ctrl.params.variant
    return out
