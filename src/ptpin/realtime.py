"""A fixed-rate control loop against a robot behind a hardware-like interface.

A real robot is driven by a loop that, every period P (1 ms at 1 kHz), reads
the measured state, calls the controller and writes a torque, paced by the
wall clock. This module is that loop, written so that the same code runs
against hardware (anything implementing :class:`RobotInterface`) or against
ptpin's physics (:class:`SimulatedRobot`):

- **Pacing.** Cycle k is released at ``t0 + k P``. The runner sleeps until
  ``spin`` seconds before the release, then spins on :func:`time.perf_counter`
  for the last part, because ``time.sleep`` alone wakes up late by up to a
  scheduler tick. A cycle that finishes after its release slot is over misses
  its deadline; the runner then skips the release slots already past rather
  than firing a burst of late cycles.
- **Timing.** Every cycle's wake-up time, compute time (read to write) and
  lateness are logged; :func:`loop_timing` summarises them (period mean, std,
  99th percentile and maximum, deadline misses).
- **Safe stop.** The loop stops, and then writes a safe torque (``"damping"``:
  tau = -D v, or ``"zero"``) for ``stop_duration`` seconds, when

  * the tracking error leaves its bound (``|e| >= bound`` on any joint; the
    bound is the controller's own prescribed-performance bound eta(t) when it
    exposes one, or a fixed ``error_bound``),
  * more than ``max_deadline_misses`` deadlines are missed, or
  * the **watchdog** fires: no new command within ``watchdog_timeout`` of the
    previous one (a controller that hangs).

  :class:`SimulatedRobot` also has the watchdog a drive has: when no command
  arrives within its timeout it applies the safe torque by itself, whatever
  the loop does.

Gravity is not compensated by the safe torque: a damping stop brings the
joints to a slow, controlled motion, which is what a drive does before its
brakes engage.
"""

from __future__ import annotations

import inspect
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from .errors import ConfigurationError, UnknownNameError
from .plant import Disturbance, Plant
from .robot import Robot
from .simulator import Simulator
from .trajectories import Constant, ReferenceSample

__all__ = [
    "SAFE_STOPS",
    "STOP_REASONS",
    "LoopParams",
    "LoopResult",
    "LoopRunner",
    "LoopTiming",
    "RobotInterface",
    "SimulatedRobot",
    "loop_timing",
    "safe_torque",
]

#: The safe torques, ``"damping"`` (tau = -D v [N·m]) and ``"zero"``.
SAFE_STOPS = ("damping", "zero")
#: The reasons a loop ends.
STOP_REASONS = ("completed", "bound", "deadline", "watchdog")


@runtime_checkable
class RobotInterface(Protocol):
    """What a hardware driver offers the loop: read the state, write a torque."""

    def read_state(self) -> tuple[float, np.ndarray, np.ndarray]:
        """The robot's time t [s], configuration q [nq] and velocity v [nv]."""
        ...

    def write_torque(self, tau: np.ndarray) -> None:
        """Command the joint torques tau [N·m], size nv, held until the next write."""
        ...


def _check(name: str, value: float, ok: bool, allowed: str) -> float:
    if not ok:
        raise ConfigurationError(f"{name} must be {allowed}, got {value!r}")
    return value


def _finite_positive(name: str, value: float, unit: str) -> None:
    _check(
        name,
        value,
        isinstance(value, (int, float)) and math.isfinite(value) and value > 0,
        f"a finite number > 0 [{unit}]",
    )


def safe_torque(kind: str, v: np.ndarray, damping: float | np.ndarray) -> np.ndarray:
    """The safe-stop torque [N·m] for joint velocities v [rad/s].

    Args:
        kind: ``"damping"`` (tau = -D v) or ``"zero"``.
        v: Joint velocities [rad/s], size nv.
        damping: D [N·m·s/rad], a scalar or one per joint.
    """
    if kind == "zero":
        return np.zeros_like(np.asarray(v, dtype=float))
    if kind == "damping":
        return -np.asarray(damping, dtype=float) * np.asarray(v, dtype=float)
    raise UnknownNameError("safe stop", kind, SAFE_STOPS)


@dataclass(frozen=True, kw_only=True)
class LoopParams:
    """Parameters of the fixed-rate loop.

    Args:
        frequency: Loop rate [Hz]; the period is 1 / frequency.
        duration: How long to run [s] of robot time (the loop ends earlier on
            a safe stop).
        pace: Pace the loop by the wall clock; ``False`` runs cycles back to
            back (with a :class:`SimulatedRobot` on ``clock="cycle"``: as fast
            as the computer goes, same physics).
        spin: The last part of each wait spent spinning instead of sleeping [s].
        max_deadline_misses: A safe stop once more deadlines than this are missed.
        watchdog_timeout: A safe stop when two commands are further apart [s].
            Unpaced, wall-clock timing is not enforced: deadline misses (cycles
            longer than the period) are counted, and neither they nor the
            watchdog stop the loop; the bound check still does.
        error_bound: A fixed bound on |q - q_ref| [rad] per joint, used when the
            controller exposes no bound of its own (``None``: no bound check then).
        check_bound: Stop when the error leaves its bound.
        safe_stop: ``"damping"`` or ``"zero"`` (see :func:`safe_torque`).
        stop_damping: D of the damping stop [N·m·s/rad].
        stop_duration: How long the safe torque is written after a stop [s].
    """

    frequency: float = 1000.0
    duration: float = 1.0
    pace: bool = True
    spin: float = 3e-4
    max_deadline_misses: int = 10
    watchdog_timeout: float = 0.05
    error_bound: float | None = None
    check_bound: bool = True
    safe_stop: str = "damping"
    stop_damping: float = 2.0
    stop_duration: float = 0.1

    def __post_init__(self) -> None:
        for name, unit in (("frequency", "Hz"), ("duration", "s"), ("watchdog_timeout", "s")):
            _finite_positive(name, getattr(self, name), unit)
        for name, unit in (("spin", "s"), ("stop_damping", "N·m·s/rad"), ("stop_duration", "s")):
            value = getattr(self, name)
            _check(
                name,
                value,
                isinstance(value, (int, float)) and 0 <= value < math.inf,
                f"a finite number >= 0 [{unit}]",
            )
        misses = self.max_deadline_misses
        _check(
            "max_deadline_misses",
            misses,
            isinstance(misses, int) and misses >= 0,
            "an integer >= 0",
        )
        if self.error_bound is not None:
            _finite_positive("error_bound", self.error_bound, "rad")
        if self.safe_stop not in SAFE_STOPS:
            raise UnknownNameError("safe stop", self.safe_stop, SAFE_STOPS)

    @property
    def period(self) -> float:
        """The loop period [s]."""
        return 1.0 / self.frequency


@dataclass(frozen=True, kw_only=True)
class LoopTiming:
    """Timing statistics of a loop, all in seconds but the counts.

    Attributes:
        nominal_period: 1 / frequency [s].
        cycles: Control cycles run (the safe-stop phase excluded).
        period_mean: Mean time between consecutive wake-ups [s].
        period_std: Its standard deviation [s].
        period_p99: Its 99th percentile [s].
        period_max: Its maximum [s].
        lateness_p99: 99th percentile of the wake-up time after the release [s] (jitter).
        lateness_max: Maximum lateness [s].
        compute_mean: Mean time from reading the state to writing the torque [s].
        compute_max: Maximum compute time [s].
        deadline_misses: Cycles that ended after their release slot.
        skipped_slots: Release slots skipped after overruns.
    """

    nominal_period: float
    cycles: int
    period_mean: float
    period_std: float
    period_p99: float
    period_max: float
    lateness_p99: float
    lateness_max: float
    compute_mean: float
    compute_max: float
    deadline_misses: int
    skipped_slots: int

    def as_dict(self) -> dict[str, float]:
        """The statistics as a plain dict."""
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def loop_timing(
    wake: np.ndarray, release: np.ndarray, done: np.ndarray, nominal_period: float
) -> LoopTiming:
    """Summarise a loop's timing from its per-cycle wall-clock times [s].

    Args:
        wake: When each cycle woke up [s].
        release: When each cycle was due [s].
        done: When each cycle had written its torque [s].
        nominal_period: The loop period [s].
    """
    wake, release, done = (np.asarray(x, dtype=float) for x in (wake, release, done))
    period = np.diff(wake) if wake.size > 1 else np.full(1, nominal_period)
    late = wake - release
    compute = done - wake
    slots = np.rint(np.diff(release) / nominal_period) if release.size > 1 else np.zeros(0)
    q99 = (lambda x: float(np.percentile(x, 99))) if wake.size else (lambda x: math.nan)
    return LoopTiming(
        nominal_period=nominal_period,
        cycles=int(wake.size),
        period_mean=float(period.mean()),
        period_std=float(period.std()),
        period_p99=q99(period),
        period_max=float(period.max()),
        lateness_p99=q99(late),
        lateness_max=float(late.max(initial=0.0)),
        compute_mean=float(compute.mean()) if compute.size else math.nan,
        compute_max=float(compute.max(initial=0.0)),
        deadline_misses=int(np.count_nonzero(done > release + nominal_period)),
        skipped_slots=int(np.sum(np.maximum(slots - 1, 0))),
    )


@dataclass(frozen=True, kw_only=True)
class LoopResult:
    """What a loop did, per cycle (plain arrays, robot time and wall time).

    Attributes:
        t: Robot time at each cycle's read [s], shape (N,).
        q: Measured configuration, (N, nq).
        v: Measured velocity [rad/s], (N, nv).
        q_ref: Reference positions [rad], (N, nv).
        error: q - q_ref [rad], (N, nv).
        bound: The error bound the cycle was checked against (N, nv) [rad]
            (inf without a bound).
        tau: Torque written (N, nv) [N·m].
        wake: When each cycle woke up, wall-clock time since the start [s], (N,).
        release: When each cycle was due [s], (N,).
        done: When each cycle had written its torque [s], (N,).
        deadline_missed: (N,) bool.
        safe: (N,) bool, True in the safe-stop phase after a stop.
        reason: One of :data:`STOP_REASONS`.
        stop_time: Robot time of the stop [s] (nan when completed).
        timing: :func:`loop_timing` of the control cycles.
        params: The :class:`LoopParams` used.
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    q_ref: np.ndarray
    error: np.ndarray
    bound: np.ndarray
    tau: np.ndarray
    wake: np.ndarray
    release: np.ndarray
    done: np.ndarray
    deadline_missed: np.ndarray
    safe: np.ndarray
    reason: str
    stop_time: float
    timing: LoopTiming
    params: LoopParams = field(repr=False)

    def __len__(self) -> int:
        return int(self.t.size)


class _Pacer:
    """Release times on a fixed grid; sleep, then spin, up to each one."""

    def __init__(self, period: float, spin: float, pace: bool) -> None:
        self.period, self.spin, self.pace = period, spin, pace
        self.t0 = time.perf_counter()
        self.slot = 0

    def now(self) -> float:
        return time.perf_counter() - self.t0

    @property
    def elapsed_slots(self) -> float:
        """Loop time [s] by the slot count: slot x period."""
        return self.slot * self.period

    def wait(self) -> tuple[float, float]:
        """Wait for the current slot's release; return (release, wake) [s].

        Unpaced, a cycle is released when it wakes.
        """
        if not self.pace:
            now = self.now()
            return now, now
        release = self.slot * self.period
        remaining = release - self.now()
        if remaining > self.spin:
            time.sleep(remaining - self.spin)
        while self.now() < release:
            pass
        return release, self.now()

    def advance(self, done: float) -> None:
        """Move to the next slot, skipping the ones already past at ``done``."""
        self.slot += 1
        if self.pace:
            self.slot = max(self.slot, math.ceil(done / self.period - 1e-9))


def _reset(controller: Any, t: float, q: np.ndarray, v: np.ndarray, ref: ReferenceSample) -> None:
    try:
        takes_ref = "ref" in inspect.signature(controller.reset).parameters
    except (TypeError, ValueError):
        takes_ref = False
    if takes_ref:
        controller.reset(t, q.copy(), v.copy(), ref=ref)
    else:
        controller.reset(t, q.copy(), v.copy())


def _controller_bound(controller: Any) -> np.ndarray | None:
    """The controller's own error bound at its last step [rad], if it exposes one."""
    bound = getattr(type(controller), "last_bound", None)
    if bound is not None:
        return np.asarray(controller.last_bound, dtype=float)
    report = getattr(controller, "report", None)
    if callable(report):
        eta = report().get("eta")
        return None if eta is None else np.asarray(eta, dtype=float)
    return None


class _Log:
    def __init__(self) -> None:
        self.rows: list[tuple[Any, ...]] = []

    def add(self, *row: Any) -> None:
        self.rows.append(row)

    def column(self, i: int, dtype: Any = float) -> np.ndarray:
        return np.array([r[i] for r in self.rows], dtype=dtype)


class LoopRunner:
    """Run a controller against a :class:`RobotInterface` at a fixed rate.

    Args:
        params: The loop's :class:`LoopParams`.

    Example:
        >>> robot = ptpin.load_robot("single_link")
        >>> ctrl = ptpin.PrescribedTimeController(robot, ptpin.tracking_params(robot), dt=2e-3)
        >>> hw = SimulatedRobot(ptpin.Simulator(robot), period=2e-3)
        >>> result = LoopRunner(LoopParams(frequency=500, duration=0.3)).run(ctrl, hw, ref)
        >>> result.reason, result.timing.period_p99
    """

    def __init__(self, params: LoopParams | None = None) -> None:
        self.params = params if params is not None else LoopParams()

    def run(
        self,
        controller: Any,
        robot: RobotInterface,
        reference: Callable[[float], ReferenceSample] | None,
        *,
        joint_error: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
    ) -> LoopResult:
        """Run the loop until ``duration`` or a safe stop.

        Args:
            controller: Anything with ``reset(t, q, v)`` and ``step(t, q, v, ref) -> tau``.
            robot: The hardware (or :class:`SimulatedRobot`).
            reference: A trajectory (t -> ReferenceSample); ``None`` holds the start.
            joint_error: (q, q_ref) -> e [rad]; default ``robot.robot.joint_error``
                when the interface carries a :class:`ptpin.Robot`, else q - q_ref.

        Returns:
            The :class:`LoopResult`.
        """
        model = getattr(robot, "robot", None)
        if joint_error is None:
            joint_error = model.joint_error if isinstance(model, Robot) else np.subtract
        log, pacer = _Log(), _Pacer(self.params.period, self.params.spin, self.params.pace)
        reason, reference = self._control(controller, robot, reference, joint_error, log, pacer)
        n_control = len(log.rows)
        stop_time = math.nan if reason == "completed" else float(log.rows[-1][0])
        if reason != "completed" and n_control:
            self._safe_phase(robot, reference, joint_error, log, pacer, stop_time)
        return self._result(log, n_control, reason, stop_time)

    def _cycle(self, controller, robot, reference, joint_error, pacer, first: bool) -> tuple:
        """One control cycle: read, (reset,) step, write; the logged row."""
        release, wake = pacer.wait()
        t, q, v = robot.read_state()
        if first:
            if reference is None:
                model = getattr(robot, "robot", None)
                start = model.joint_positions(q) if isinstance(model, Robot) else q
                reference = Constant(np.array(start, dtype=float))
            _reset(controller, t, q, v, reference(t))
        ref = reference(t)
        tau = np.asarray(controller.step(t, q, v, ref), dtype=float)
        robot.write_torque(tau)
        done = pacer.now()
        e = joint_error(q, ref.q)
        bound = self._bound(controller, e)
        missed = done > release + self.params.period
        row = (t, q.copy(), v.copy(), ref.q, e, bound, tau, wake, release, done, missed, False)
        return row, reference

    def _control(self, controller, robot, reference, joint_error, log, pacer) -> tuple[str, Any]:
        p = self.params
        misses, last_write = 0, None
        while pacer.elapsed_slots < p.duration - 1e-12:
            row, reference = self._cycle(
                controller, robot, reference, joint_error, pacer, not log.rows
            )
            log.add(*row)
            done, e, bound = row[9], row[4], row[5]
            misses += bool(row[10])
            gap = 0.0 if last_write is None else done - last_write
            last_write = done
            pacer.advance(done)
            if p.pace and gap > p.watchdog_timeout:
                return "watchdog", reference
            if p.check_bound and bool(np.any(np.abs(e) >= bound)):
                return "bound", reference
            if p.pace and misses > p.max_deadline_misses:
                return "deadline", reference
        return "completed", reference

    def _bound(self, controller: Any, e: np.ndarray) -> np.ndarray:
        own = _controller_bound(controller)
        if own is not None:
            return np.broadcast_to(own, e.shape)
        fixed = self.params.error_bound
        return np.full(e.shape, math.inf if fixed is None else fixed)

    def _safe_phase(self, robot, reference, joint_error, log, pacer, stop_time: float) -> None:
        """Write the safe torque for ``stop_duration`` of robot time (wall time as a guard)."""
        p = self.params
        give_up = pacer.now() + 10.0 * p.stop_duration + 1.0
        inf = np.full(log.rows[-1][4].shape, math.inf)
        t = stop_time
        while t < stop_time + p.stop_duration and pacer.now() < give_up:
            release, wake = pacer.wait()
            t, q, v = robot.read_state()
            tau = safe_torque(p.safe_stop, v, p.stop_damping)
            robot.write_torque(tau)
            done = pacer.now()
            q_ref = reference(t).q
            e = joint_error(q, q_ref)
            log.add(t, q.copy(), v.copy(), q_ref, e, inf, tau, wake, release, done, False, True)
            pacer.advance(done)

    def _result(self, log: _Log, n_control: int, reason: str, stop_time: float) -> LoopResult:
        def stack(i: int) -> np.ndarray:
            return np.array([r[i] for r in log.rows], dtype=float)

        wake, release, done = log.column(7), log.column(8), log.column(9)
        timing = loop_timing(
            wake[:n_control], release[:n_control], done[:n_control], self.params.period
        )
        return LoopResult(
            t=log.column(0),
            q=stack(1),
            v=stack(2),
            q_ref=stack(3),
            error=stack(4),
            bound=stack(5),
            tau=stack(6),
            wake=wake,
            release=release,
            done=done,
            deadline_missed=log.column(10, bool),
            safe=log.column(11, bool),
            reason=reason,
            stop_time=stop_time,
            timing=timing,
            params=self.params,
        )


class SimulatedRobot:
    """ptpin's physics behind a :class:`RobotInterface`, with a drive's watchdog.

    The physics is the simulator's: its plant (URDF damping and friction, the
    disturbance), its integrator and step ``dt``, and its effort saturation.
    The last torque written is held between writes (zero-order hold).

    Args:
        simulator: A :class:`ptpin.Simulator` (its robot, ``dt``, integrator,
            friction smoothing and saturation are used).
        q0: Start configuration [nq]; default the robot's ``q0``.
        v0: Start velocity [nv] [rad/s]; default zero.
        disturbance: tau_d(t, q, v) [N·m], as in :meth:`ptpin.Simulator.run`.
        clock: ``"wall"``: robot time follows the wall clock from the first
            :meth:`read_state`, and each read advances the physics to it;
            ``"cycle"``: each read after the first advances it by ``period``
            (the loop's rate then only sets how fast the run goes).
        period: The loop period [s] for ``clock="cycle"``, a multiple of ``dt``.
        watchdog_timeout: With no write for this long [s] of robot time the
            robot applies the safe torque by itself and latches
            :attr:`watchdog_tripped` (``None``: no watchdog).
        safe_stop: ``"damping"`` or ``"zero"``.
        stop_damping: D of the damping torque [N·m·s/rad].
    """

    def __init__(
        self,
        simulator: Simulator,
        *,
        q0: np.ndarray | None = None,
        v0: np.ndarray | None = None,
        disturbance: Disturbance | None = None,
        clock: str = "wall",
        period: float | None = None,
        watchdog_timeout: float | None = 0.05,
        safe_stop: str = "damping",
        stop_damping: float = 2.0,
    ) -> None:
        if clock not in ("wall", "cycle"):
            raise UnknownNameError("clock", clock, ("wall", "cycle"))
        if safe_stop not in SAFE_STOPS:
            raise UnknownNameError("safe stop", safe_stop, SAFE_STOPS)
        self.simulator = simulator
        self.robot = simulator.robot
        self.plant = Plant(
            self.robot, friction_smoothing=simulator.friction_smoothing, disturbance=disturbance
        )
        self.clock = clock
        self._steps_per_read = self._steps(period, simulator.dt) if clock == "cycle" else 0
        if watchdog_timeout is not None:
            _finite_positive("watchdog_timeout", watchdog_timeout, "s")
        self.watchdog_timeout = watchdog_timeout
        self.safe_stop, self.stop_damping = safe_stop, float(stop_damping)
        nv = self.robot.nv
        self.q = np.array(self.robot.q0 if q0 is None else q0, dtype=float).reshape(-1)
        self.v = np.zeros(nv) if v0 is None else np.array(v0, dtype=float).reshape(-1)
        if self.q.shape != (self.robot.model.nq,) or self.v.shape != (nv,):
            raise ConfigurationError(
                f"q0 and v0 must have shapes ({self.robot.model.nq},) and ({nv},), "
                f"got {self.q.shape} and {self.v.shape}"
            )
        self.tau = np.zeros(nv)
        self.t = 0.0
        self.steps = 0
        self.last_write: float | None = None
        self.watchdog_tripped = False
        self.watchdog_time = math.nan
        self._t0: float | None = None

    @staticmethod
    def _steps(period: float | None, dt: float) -> int:
        if period is None:
            raise ConfigurationError("clock='cycle' needs the loop period [s], got period=None")
        _finite_positive("period", period, "s")
        ratio = period / dt
        if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
            raise ConfigurationError(
                f"period={period} s must be an integer multiple (>= 1) of the simulator's dt={dt} s"
            )
        return round(ratio)

    def read_state(self) -> tuple[float, np.ndarray, np.ndarray]:
        """Advance the physics to now and return (t [s], q [nq], v [nv])."""
        if self._t0 is None:
            self._t0 = time.perf_counter()
            self.last_write = 0.0
        elif self.clock == "cycle":
            self._advance(self.steps + self._steps_per_read)
        else:
            self._catch_up()
        return self.t, self.q.copy(), self.v.copy()

    def _catch_up(self) -> None:
        """Wall clock: advance the physics to now under the torque held so far."""
        if self._t0 is not None:
            elapsed = time.perf_counter() - self._t0
            self._advance(int(elapsed / self.simulator.dt + 1e-9))

    def write_torque(self, tau: np.ndarray) -> None:
        """Hold tau [N·m] (clipped at the effort limits when the simulator saturates).

        After the watchdog has tripped the robot keeps its safe torque and
        ignores commands, as a drive does until it is re-enabled.
        """
        tau = np.asarray(tau, dtype=float).reshape(-1)
        if tau.shape != (self.robot.nv,) or not np.all(np.isfinite(tau)):
            raise ConfigurationError(
                f"torque must be {self.robot.nv} finite values [N·m], got {np.array2string(tau)}"
            )
        if self.simulator.saturate:
            limit = self.simulator.effort_limit
            tau = np.clip(tau, -limit, limit)
        if self.clock == "wall":
            self._catch_up()  # the new torque acts from now on, the old one until now
        self.tau = tau
        self.last_write = self.t

    def _advance(self, target_steps: int) -> None:
        dt, integrator = self.simulator.dt, self.simulator.integrator
        while self.steps < target_steps:
            tau = self.tau
            timeout = self.watchdog_timeout
            if self.watchdog_tripped or (
                timeout is not None and self.t - self.last_write > timeout + 1e-12
            ):
                if not self.watchdog_tripped:
                    self.watchdog_tripped, self.watchdog_time = True, self.t
                tau = safe_torque(self.safe_stop, self.v, self.stop_damping)
            self.q, self.v, _ = integrator.step(self.plant, self.t, self.q, self.v, tau, dt)
            self.steps += 1
            self.t = self.steps * dt
