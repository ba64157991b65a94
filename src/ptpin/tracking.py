"""Tracking runs on any robot: default references, disturbances, controllers
by name, and one call that checks, simulates and scores (``ptpin track``)."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._validation import check_real
from .adjustments import Adjustment, adjusted
from .constraints import check_reference, default_bounds, implied_velocity_bound, tracking_params
from .errors import ConfigurationError, InfeasibleError
from .metrics import above_noise, summary
from .model_error import with_payload
from .plant import Disturbance, SinusoidalDisturbance, StepDisturbance
from .registry import names, spec
from .result import SimulationResult
from .robot import Robot
from .simulator import Simulator
from .trajectories import Sinusoid, Trajectory
from .verdict import Verdict, blend_bound, judge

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
#: compositions and the baselines, as declared when ptpin was imported. The front doors read
#: the registry itself (:func:`ptpin.registry.names`), so a controller declared later counts.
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
    robot: Robot,
    *,
    eta_T: np.ndarray | float | None = None,
    T: float = 1.0,
    adjustments: list[Adjustment] | None = None,
) -> np.ndarray:
    """The start error of the ``ptpin track`` default run per joint [rad or m]:
    ``INITIAL_ERROR_BOUNDS`` x eta_T (default the blend's :func:`~ptpin.constraints.default_bounds`),
    at most 0.2 v_max T. The blend then adds at most 1.875 e0 / T = 0.375 v_max to the
    reference's speed (at most v_max / 2, :func:`default_reference`), inside the 0.9 v_max the
    controller allows; :func:`initial_configuration` halves it further where a limit is near.
    Where the cap bites, an :class:`~ptpin.adjustments.Adjustment` goes to ``adjustments``."""
    if eta_T is None:
        eta_T = default_bounds(robot, variant="blend")["eta_T"]
    e0 = INITIAL_ERROR_BOUNDS * np.broadcast_to(np.asarray(eta_T, dtype=float), (robot.nv,))
    ran = np.minimum(e0, 0.2 * robot.velocity_limit * float(T))
    why = f"the default {INITIAL_ERROR_BOUNDS:g} eta_T, at most 0.2 x velocity limit x T (T = {float(T):.3g} s)"
    _record(adjustments, "initial error", e0, ran, why, robot)
    return ran


def _record(
    adjustments: list[Adjustment] | None,
    what: str,
    asked: Any,
    ran: Any,
    why: str,
    robot: Robot,
    unit: str | None = None,
) -> None:
    """Append an adjustment of a per-joint quantity (default unit: the joints' position
    unit) where ``ran`` differs from ``asked``."""
    if adjustments is None:
        return
    if unit is None:
        unit = "m" if all(robot.prismatic) else "rad" if not any(robot.prismatic) else "rad or m"
    found = adjusted(what, asked, ran, why, unit=unit, joints=robot.joint_names)
    if found is not None:
        adjustments.append(found)


def initial_configuration(
    robot: Robot,
    q_start: np.ndarray,
    error: float | np.ndarray,
    *,
    adjustments: list[Adjustment] | None = None,
) -> np.ndarray:
    """``q_start`` moved by ``error`` per joint with alternating signs (+, -, +, ...),
    each at most half the room to the joint's limit on that side (a short
    prismatic joint, a gripper: the start stays inside the limits) [nq]; where that
    reduces it, an :class:`~ptpin.adjustments.Adjustment` goes to ``adjustments``."""
    theta = robot.joint_positions(q_start)
    lo, hi = robot.position_limits
    sign = np.where(np.arange(robot.nv) % 2 == 0, 1.0, -1.0)
    room = np.where(sign > 0, hi - theta, theta - lo)
    e = np.abs(np.broadcast_to(np.asarray(error, dtype=float), theta.shape))
    ran = np.minimum(e, 0.5 * np.maximum(room, 0.0))
    why = "at most half the room to the position limit on the side it starts towards"
    _record(adjustments, "initial error", e, ran, why, robot)
    return robot.configuration(theta + sign * ran)


def default_reference(
    robot: Robot,
    *,
    q_start: np.ndarray | None = None,
    amplitude: float = 0.4,
    band: np.ndarray | None = None,
    frequency: float | None = None,
    adjustments: list[Adjustment] | None = None,
) -> Sinusoid:
    """A reference every joint can follow: it starts at rest at ``q_start``
    and swings q_s + s A (1 - cos(2 pi f t)) / 2 towards the side with more
    room, with A <= ``amplitude`` [rad], the band ``band`` (default 4 eta_T)
    and a margin kept from the limits, f = ``frequency`` [Hz] on every joint or, by
    default, 0.2 + 0.05 j Hz (joint j) slowed so that the peak speed is at most half
    the velocity limit. Each reduction (A below ``amplitude``, a default frequency
    slowed) goes to ``adjustments`` (:class:`~ptpin.adjustments.Adjustment`)."""
    q_start = start_configuration(robot) if q_start is None else q_start
    theta = robot.joint_positions(q_start)
    lo, hi = robot.position_limits
    band = 4.0 * default_bounds(robot)["eta_T"] if band is None else np.asarray(band, dtype=float)
    up, down = hi - theta, theta - lo
    sign = np.where(up >= down, 1.0, -1.0)
    room = np.maximum(up, down) - band - 0.05
    A = np.minimum(amplitude, np.maximum(0.5 * room, 0.0))
    A = np.where(np.isfinite(A), A, amplitude)
    why = "the position limits leave less room (half the room past the error band and 0.05)"
    _record(adjustments, "trajectory amplitude", amplitude, A, why, robot)
    if frequency is None:
        asked = 0.2 + 0.05 * np.arange(robot.nv)
        vmax = robot.velocity_limit
        with np.errstate(divide="ignore", invalid="ignore"):
            f_cap = np.where(A > 0, 0.5 * vmax / (math.pi * A), np.inf)
        freq = np.minimum(asked, f_cap)
        why = "the default frequency slowed to a peak speed of half the velocity limit"
        _record(adjustments, "trajectory frequency", asked, freq, why, robot, unit="Hz")
    else:
        freq = np.full(robot.nv, float(frequency))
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
    spec: str | None,
    robot: Robot,
    *,
    q_start: np.ndarray | None = None,
    by_position: bool = False,
    adjustments: list[Adjustment] | None = None,
) -> Trajectory:
    """A reference from a short text.

    - ``default`` (or None): :func:`default_reference`;
    - ``sine[:A[:F]]``: the default swing with amplitude A [rad] and, if given, F [Hz] on every joint;
    - ``minjerk[:A[:D]]``: minimum-jerk out by A [rad] (towards the side with
      room) and back, D [s] each way (default 0.3 rad, 2 s);
    - a path to a CSV file (``t`` and one column per joint), see :func:`ptpin.trajectories.from_csv`:
      its columns matched to the robot's joints by the header's names, or by position
      with ``by_position`` (``ptpin track --by-position``).

    What :func:`default_reference` reduces (an amplitude the limits leave no room for, a
    default frequency slowed) goes to ``adjustments``.
    """
    from pathlib import Path

    from .trajectories import MinimumJerk, from_csv

    q_start = start_configuration(robot) if q_start is None else q_start
    if spec is None or spec == "default":
        return default_reference(robot, q_start=q_start, adjustments=adjustments)
    kind = spec.split(":", 1)[0]
    if kind in ("sine", "minjerk"):
        _, vals = _split_spec(spec, "trajectory")
        amp = vals[0] if vals else (0.4 if kind == "sine" else 0.3)
        if kind == "sine":
            freq = vals[1] if len(vals) > 1 else None
            return default_reference(
                robot, q_start=q_start, amplitude=amp, frequency=freq, adjustments=adjustments
            )
        made: list[Adjustment] = []
        swing = default_reference(robot, q_start=q_start, amplitude=amp, adjustments=made)
        if adjustments is not None:  # the swing's frequency is not the move's
            adjustments.extend(a for a in made if a.what == "trajectory amplitude")
        theta = robot.joint_positions(q_start)
        out = theta + 2.0 * swing.amplitude  # the far end of the swing
        d = vals[1] if len(vals) > 1 else 2.0
        return MinimumJerk([theta, out, theta], [d, d])
    if Path(spec).suffix.lower() == ".csv" or Path(spec).is_file():
        ref = from_csv(spec, joint_names=robot.joint_names, by_position=by_position)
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
    paper's own tau = M u is ``compensation="none"``), its PTESO tuned from
    ``bandwidth`` where one is given; ``ptc-paper-section4`` the same laws with the
    Section-4 PTESO (:mod:`ptpin.controllers.ptc`). Keyword arguments go to
    the controller's parameters.

    Raises:
        UnknownNameError: ``name`` is not one of :data:`CONTROLLERS`.
        ConfigurationError: ``ptc-paper`` (or ``ptc-paper-section4``) asked for another
            variant.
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
        metrics: :func:`ptpin.metrics.summary` plus run information, the verdict's keys
            (:meth:`ptpin.verdict.Verdict.to_dict`) and ``adjustments`` (each
            :meth:`ptpin.adjustments.Adjustment.to_dict`).
        velocity_bound: The speed bound the barrier implies (prescribed-time controllers).
        verdict: Every promise of the run, held or not (:mod:`ptpin.verdict`).
        adjustments: What the run changed of what it was asked (:mod:`ptpin.adjustments`).
    """

    result: SimulationResult
    metrics: dict[str, Any]
    velocity_bound: Any = None
    extra: dict[str, Any] = field(default_factory=dict)
    verdict: Verdict | None = None
    adjustments: list[Adjustment] = field(default_factory=list)


def run_tracking(
    robot: Robot,
    *,
    controller: str | Any = "ptc",
    reference: Trajectory | None = None,
    duration: float = 5.0,
    dt: float = 1e-3,
    disturbance: Disturbance | str | None = None,
    payload: float = 0.0,
    payload_frame: str | None = None,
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
    adjustments: Sequence[Adjustment] = (),
    disturbance_bound: float | np.ndarray | None = None,
    q0: np.ndarray | None = None,
) -> TrackingRun:
    """Check, simulate and score one tracking run.

    Args:
        robot: The controller's model; ``plant`` (default ``robot``) plus ``payload`` [kg]
            at ``payload_frame`` (default the end effector,
            :func:`ptpin.model_error.payload_frame`; unknown to the controller) is what is
            simulated. The metrics name the frame (``payload_frame``).
        controller: A name from :data:`CONTROLLERS` (``controller_params`` its keyword
            arguments) or a controller object.
        reference: Default :func:`default_reference`; ``initial_error`` [rad or m] per joint,
            alternating signs (:func:`initial_configuration`), starts the robot off it
            (``None``: :func:`default_initial_error`, as ``ptpin track`` does); ``q0`` [nq],
            if given, is the start configuration instead (a sweep's, :mod:`ptpin.sweep`).
        duration, dt: Simulated time and control (= physics) step [s]; ``log_every``: decimation.
        disturbance: A tau_d function or a :func:`parse_disturbance` text.
        saturate, stops, engine: Effort saturation, hard stops (:mod:`ptpin.joint_stops`) and
            the plant's engine (``"pinocchio"`` or ``"mujoco"``, :mod:`ptpin.mujoco_plant`).
        check, auto_T: Refuse what leaves the limits or is infeasible (:func:`ptpin.check_feasibility`,
            a payload beyond the effort limits); use the smallest feasible T, not the given.
        disturbance_bound: A bound |tau_d| <= D [N·m or N] (one value or one per joint) on
            the disturbance the real robot meets, for the feasibility check (on top of
            ``disturbance``, which is what is simulated).
        progress, on_sample, compiled: Progress bar and live view (:meth:`ptpin.Simulator.run`);
            require the compiled loop (:mod:`ptpin.fast`; by default it runs when its kernel is
            built and it supports the run, see ``Simulator(backend=...)``).
        adjustments: What was reduced before the call (:func:`parse_trajectory`'s), kept with
            what the run reduces itself (the default reference, the initial error, ``auto_T``'s
            T) in ``TrackingRun.adjustments`` and ``metrics["adjustments"]``.

    Every controller, a name or an object, is scored the same: against eta_T + |delta(t)|
    of the prescribed-time controller (its own for ``ptc``, the default one's otherwise;
    :mod:`ptpin.verdict`), with every promise in ``TrackingRun.verdict``.

    Raises:
        ReferenceLimitError, InfeasibleError: Refused before the run (``check``)."""
    made = list(adjustments)
    if disturbance_bound is not None:
        from .feasibility import check_disturbance_bound

        disturbance_bound = check_disturbance_bound(robot, disturbance_bound)
    error = initial_error if q0 is None else 0.0  # a q0 given: no error of its own
    reference, start = _start_state(robot, reference, error, controller, controller_params, made)
    q0 = start if q0 is None else np.asarray(q0, dtype=float)
    frame = _payload_frame(plant or robot, payload, payload_frame)
    if payload and check:
        _check_payload(plant or robot, payload, reference, duration, frame)
    if isinstance(disturbance, str):
        disturbance = parse_disturbance(disturbance, robot)
    sim_robot = with_payload(plant or robot, payload, frame=frame) if payload else (plant or robot)
    checks = dict(dt=dt, duration=duration, log_every=log_every, check=check, auto_T=auto_T)
    checks["adjustments"] = made
    world = {"plant": sim_robot, "disturbance": disturbance}  # what feasibility rolls out on
    world["disturbance_bound"] = disturbance_bound
    ctrl = _checked_controller(robot, controller, controller_params, reference, q0, world, **checks)
    backend = "compiled" if compiled else "auto"
    sim = Simulator(sim_robot, dt=dt, saturate=saturate, stops=stops, plant=engine, backend=backend)
    run = dict(q0=q0, disturbance=disturbance, log_every=log_every, on_sample=on_sample)
    result = sim.run(ctrl, reference, duration, progress=progress, **run)
    name = controller if isinstance(controller, str) else type(ctrl).__name__
    run_info = dict(duration=duration, dt=dt, payload=payload, adjustments=made)
    run = _scored(robot, ctrl, name, reference, result, **run_info)
    run.metrics["payload_frame"] = frame
    return run


def _payload_frame(robot: Robot, payload: float, frame: str | None) -> str | None:
    """The frame the payload hangs from (:func:`ptpin.model_error.payload_frame`), checked
    before the run; None without a payload and without a frame asked for."""
    from .model_error import payload_frame

    return payload_frame(robot, frame) if payload or frame is not None else None


def _checked_controller(
    robot,
    controller,
    params,
    reference,
    q0,
    world,
    *,
    dt,
    duration,
    log_every,
    check,
    auto_T,
    adjustments=None,
) -> Any:
    """The run's controller, after every check that can refuse the run before it starts:
    sizes, memory, the reference and its error band in the limits, feasibility (on the
    ``world`` the run drives: ``plant`` and ``disturbance``)."""
    params = dict(params or {})
    ctrl, feasibility = _controller(
        controller,
        robot,
        dt,
        params,
        reference,
        q0,
        check,
        auto_T,
        world=world,
        adjustments=adjustments,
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


def _start_state(
    robot, reference, initial_error, controller, params, made=None
) -> tuple[Any, np.ndarray]:
    """(the reference, default :func:`default_reference`; the start configuration);
    what they reduce goes to ``made``."""
    q_ref0 = start_configuration(robot)
    if reference is None:
        reference = default_reference(robot, q_start=q_ref0, adjustments=made)
    if initial_error is None:
        initial_error = _default_error(robot, controller, params, made)
    return reference, initial_configuration(robot, q_ref0, initial_error, adjustments=made)


def _default_error(
    robot: Robot, controller: Any, params: dict[str, Any] | None, made=None
) -> np.ndarray:
    """:func:`default_initial_error` for the run's eta_T and T (the prescribed-time
    controller's, as given or its defaults)."""
    params = params or {}
    if _ptc(controller):
        return default_initial_error(
            robot, eta_T=controller.gains.eta_T, T=float(controller.params.T), adjustments=made
        )
    eta_T, T = params.get("eta_T"), params.get("T", 1.0)
    return default_initial_error(robot, eta_T=eta_T, T=T, adjustments=made)


def _check_payload(
    robot: Robot, mass: float, reference: Trajectory, duration: float, frame: str | None = None
) -> None:
    """Refuse a payload the joints cannot even hold (:func:`ptpin.feasibility.check_payload`)."""
    from .feasibility import check_payload

    found = check_payload(robot, mass, reference, duration, frame=frame)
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


def _scored(
    robot, ctrl, name, reference, result, *, duration, dt, payload, adjustments=()
) -> TrackingRun:
    """The run's metrics (:func:`ptpin.metrics.summary`) plus run information, its
    verdict (:func:`ptpin.verdict.judge`) and what it changed of what it was asked."""
    ptc = _ptc(ctrl)
    if ptc:
        T, eta_T, bound = float(ctrl.params.T), ctrl.gains.eta_T, None
    else:  # the bound the prescribed-time controller would set, from this run's start
        p = tracking_params(robot, dt=dt)
        T, eta_T = float(p.T), np.asarray(p.eta_T, dtype=float)
        bound = blend_bound(result, eta_T, T)
    metrics = summary(result, T, eta_T, eta=bound)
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
    verdict = _verdict(result, metrics, T, eta_T, bound)
    metrics.update(verdict.to_dict())
    # outside the bound set (no relaxation: the bound scored, also for the paper's laws)
    metrics["unrelaxed_bound_violations"] = verdict["bound"].samples
    metrics["adjustments"] = [a.to_dict() for a in adjustments]
    return TrackingRun(
        result=result,
        metrics=metrics,
        velocity_bound=vb,
        verdict=verdict,
        adjustments=list(adjustments),
    )


def _verdict(result, metrics, T, eta_T, bound) -> Verdict:
    """Every promise of the run: against ``bound`` (another controller's run) or the
    prescribed-time controller's own logged eta less its relaxation (the bound set)."""
    eta_T = np.ravel(np.asarray(eta_T, dtype=float))
    span = f"{eta_T.min():.3g}" if np.ptp(eta_T) == 0 else f"{eta_T.min():.3g}..{eta_T.max():.3g}"
    if bound is not None:
        note = (
            f"eta_T + |delta(t)| of the prescribed-time controller, eta_T = {span}, T = {T:.3g} s"
        )
    else:
        eta = result.internals.get("eta", np.full(result.error.shape, np.inf))
        relax = result.internals.get("eta_relaxation")
        bound = eta - relax if relax is not None else eta
        note = ""
        if above_noise(metrics["eta_relaxation_max"], float(np.min(eta_T))):
            note = (
                f"the bound set, before the controller's relaxation: RELAXED by up to "
                f"{metrics['eta_relaxation_max']:.3g}, outside even that in "
                f"{metrics['bound_violations']} samples"
            )
    return judge(result, bound=bound, T=T, diverged=bool(metrics["diverged"]), note=note)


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
    adjustments: list[Adjustment] | None = None,
) -> tuple[Any, Any]:
    """The controller by name (or as given) and, for the prescribed-time controller,
    its feasibility report (:func:`ptpin.check_feasibility`; ``None`` otherwise); a T
    that ``auto_T`` changed goes to ``adjustments``."""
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
        asked_T = float(ctrl.params.T)
        ctrl = make_controller(controller, robot, dt=dt, **{**params, "T": report.min_T})
        why = "auto_T: the smallest T check_feasibility accepts"
        found = adjusted("T", asked_T, float(ctrl.params.T), why, unit="s")
        if found is not None and adjustments is not None:
            adjustments.append(found)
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
        velocity_limit_violations_per_joint,
    )

    finite = bool(np.all(np.isfinite(result.q)) and np.all(np.isfinite(result.v)))
    out: dict[str, Any] = {
        "diverged": not finite,
        "position_limit_violations": limit_violations(result),
        "velocity_limit_violations": velocity_limit_violations(result),
        "velocity_limit_violations_per_joint": velocity_limit_violations_per_joint(result),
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
