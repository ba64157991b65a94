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
- **Output stage.** No command reaches :meth:`RobotInterface.write_torque`
  unchecked: every one goes through one :class:`OutputStage`, which refuses a
  command that is not finite or not of shape (nv,) (a fault), clips it at the
  effort limits (counted per cycle; a fault instead with
  ``LoopParams(strict_limits=True)``) and, with ``rate_limit`` [N·m/s], limits
  its change per cycle to ``rate_limit x period``.
- **Watchdog.** The loop runs in a control thread; the thread that called
  :meth:`LoopRunner.run` is its watchdog. It sleeps until the deadline of the
  controller call in progress — ``watchdog_periods`` periods (default 3) after
  a ``step`` began, ``reset_timeout`` after the ``reset`` — and, if the call
  has not returned by then, takes the robot over: it writes the safe command
  itself, runs the safe stop and returns. The control thread touches the
  robot only under a lock and after checking that it has not been taken over,
  so a hung step that returns later has its result discarded, never written;
  and it checks the same deadline itself when the call returns, so a late
  result is discarded (a ``"watchdog"`` fault at that cycle) even when the
  watchdog thread did not get to run in time (a loaded machine).
  A step stuck in Python code holds the interpreter lock: the watchdog then
  gets it back within the interpreter's switch interval
  (:func:`sys.getswitchinterval`, 5 ms by default) after the deadline; a
  step stuck in a C call that never releases that lock cannot be caught by
  any thread of the process (the drive's own watchdog is the protection
  then).
- **Faults and safe stop.** On any fault — a non-finite or misshapen command,
  an effort limit exceeded under ``strict_limits``, an exception in ``reset``
  or ``step`` (or in the interface or the reference), a hung step, the error
  leaving its bound, more than ``max_deadline_misses`` deadline misses, two
  commands further apart than ``watchdog_timeout`` — the runner writes the
  safe command (:func:`safe_torque`: ``"damping"`` tau = -D v, ``"zero"``,
  or ``"gravity"`` tau = g(q) - D v, a gravity hold) for ``stop_duration``
  seconds, stops, and returns a :class:`LoopResult` whose ``fault``
  (:class:`LoopFault`) names the fault, its time, the message or exception
  and the last good state. No exception escapes :meth:`LoopRunner.run`
  after a command was written but a ``KeyboardInterrupt`` (or
  ``SystemExit``), which is re-raised after one safe command is written.

  :class:`SimulatedRobot` also has the watchdog a drive has: when no command
  arrives within its timeout it applies the safe torque by itself, whatever
  the loop does.

The ``"damping"`` and ``"zero"`` stops do not compensate gravity: a damping
stop brings the joints to a slow, controlled motion, which is what a drive
does before its brakes engage; ``"gravity"`` holds the arm against gravity
with the model of the interface's :class:`ptpin.Robot`.
"""

from __future__ import annotations

import inspect
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
import pinocchio as pin

from .errors import ConfigurationError, UnknownNameError
from .plant import Disturbance
from .robot import Robot
from .simulator import Simulator
from .trajectories import Constant, ReferenceSample

__all__ = [
    "FAULTS",
    "SAFE_STOPS",
    "STOP_REASONS",
    "LoopFault",
    "LoopParams",
    "LoopResult",
    "LoopRunner",
    "LoopTiming",
    "RobotInterface",
    "SimulatedRobot",
    "loop_timing",
    "safe_torque",
]

#: The safe torques: ``"damping"`` (tau = -D v [N·m]), ``"zero"`` and ``"gravity"``
#: (tau = g(q) - D v, a gravity hold).
SAFE_STOPS = ("damping", "zero", "gravity")
#: The faults that stop a loop (:attr:`LoopFault.kind`): the error left its bound,
#: too many deadline misses, the watchdog (a hung ``reset``/``step`` or two commands
#: too far apart), a non-finite command, a command of the wrong shape, a command
#: over the effort limit under ``strict_limits``, an exception in ``step`` or in
#: ``reset``, an exception in the interface, the reference or the error function.
FAULTS = (
    "bound",
    "deadline",
    "watchdog",
    "nonfinite",
    "shape",
    "limit",
    "step_error",
    "reset_error",
    "error",
)
#: The reasons a loop ends: ``"completed"`` or one of :data:`FAULTS`.
STOP_REASONS = ("completed", *FAULTS)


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


def _per_joint(name: str, value: Any, unit: str, *, inf_ok: bool) -> float | tuple[float, ...]:
    """A scalar or a 1-D sequence of numbers > 0 (finite unless ``inf_ok``), as a float
    or a tuple of floats."""
    allowed = f"a number > 0 [{unit}]{' (inf: none)' if inf_ok else ', finite'}, or one per joint"
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        arr = np.full(1, math.nan)
    ok = (
        not isinstance(value, (bool, str))
        and arr.ndim <= 1
        and arr.size >= 1
        and bool(np.all(arr > 0))
        and (inf_ok or bool(np.all(np.isfinite(arr))))
    )
    _check(name, value, ok, allowed)
    return float(arr) if arr.ndim == 0 else tuple(float(x) for x in arr)


def _for_joints(name: str, value: float | tuple[float, ...], nv: int) -> np.ndarray:
    """A :class:`LoopParams` per-joint value as an array of nv, refused by size."""
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.size not in (1, nv):
        raise ConfigurationError(
            f"{name} has {arr.size} values; it must have one, or one per joint "
            f"(nv = {nv} for this robot)"
        )
    return np.broadcast_to(arr, (nv,)).copy()


def safe_torque(
    kind: str,
    v: np.ndarray,
    damping: float | np.ndarray,
    *,
    q: np.ndarray | None = None,
    robot: Robot | None = None,
) -> np.ndarray:
    """The safe-stop torque [N·m] for joint velocities v [rad/s].

    Args:
        kind: ``"damping"`` (tau = -D v), ``"zero"``, or ``"gravity"``
            (tau = g(q) - D v: the gravity torque of ``robot``'s model at ``q``,
            a hold against gravity, plus the damping; ``damping=0`` for a pure hold).
        v: Joint velocities [rad/s], size nv.
        damping: D [N·m·s/rad], a scalar or one per joint.
        q: Configuration [nq] (``"gravity"`` only).
        robot: The :class:`ptpin.Robot` whose model gives g(q) (``"gravity"`` only).
    """
    if kind == "zero":
        return np.zeros_like(np.asarray(v, dtype=float))
    if kind == "damping":
        return -np.asarray(damping, dtype=float) * np.asarray(v, dtype=float)
    if kind == "gravity":
        if robot is None or q is None:
            raise ConfigurationError(
                f"the 'gravity' safe stop needs the robot model and q, got robot={robot!r}, q={q!r}"
            )
        model = robot.model
        g = pin.computeGeneralizedGravity(model, model.createData(), np.asarray(q, dtype=float))
        return np.array(g) - np.asarray(damping, dtype=float) * np.asarray(v, dtype=float)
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
            longer than the period) are counted, and neither they nor this gap
            stop the loop; the bound check and the hung-step watchdog still do.
        watchdog_periods: The hung-step watchdog, a multiple (>= 1) of the
            period: a ``step`` that has not returned this long after it was
            called is a hang (fault ``"watchdog"``); the runner writes the safe
            command and stops. Default 3 (3 ms at 1 kHz). Unpaced, the limit is
            the larger of this and ``watchdog_timeout`` (:attr:`step_timeout`).
        reset_timeout: The same for the controller's ``reset``, called once
            before the first command [s] (a gain design may take milliseconds).
        error_bound: A fixed bound on |q - q_ref| [rad] per joint, used when the
            controller exposes no bound of its own (``None``: no bound check then).
        check_bound: Stop when the error leaves its bound.
        safe_stop: ``"damping"``, ``"zero"`` or ``"gravity"`` (see
            :func:`safe_torque`; ``"gravity"`` needs an interface carrying its
            :class:`ptpin.Robot` as ``.robot``, as :class:`SimulatedRobot` does).
        stop_damping: D of the damping and gravity stops [N·m·s/rad].
        stop_duration: How long the safe torque is written after a stop [s]
            (at least once).
        effort_limit: |tau| limit [N·m or N], a scalar or one per joint; ``None``
            (default): the interface's ``effort_limit`` attribute, else the URDF
            limits of its :class:`ptpin.Robot`, else none.
        strict_limits: A command over the effort limit is a fault (``"limit"``)
            instead of being clipped (the default; clipped joints are logged in
            :attr:`LoopResult.clipped`).
        rate_limit: Torque-rate limit [N·m/s], a scalar or one per joint: each
            command differs from the previous one written by at most
            ``rate_limit x period`` (the first from zero torque); limited joints
            are logged in :attr:`LoopResult.rate_limited`. ``None``: no limit.
            The safe command is not rate-limited (a stop does not wait for a ramp).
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
    watchdog_periods: float = 3.0
    reset_timeout: float = 1.0
    effort_limit: float | tuple[float, ...] | None = None
    strict_limits: bool = False
    rate_limit: float | tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        for name, unit in (
            ("frequency", "Hz"),
            ("duration", "s"),
            ("watchdog_timeout", "s"),
            ("reset_timeout", "s"),
        ):
            _finite_positive(name, getattr(self, name), unit)
        w = self.watchdog_periods
        _check(
            "watchdog_periods",
            w,
            isinstance(w, (int, float)) and not isinstance(w, bool) and 1 <= w < math.inf,
            "a finite number >= 1 [periods]",
        )
        if self.effort_limit is not None:
            limit = _per_joint("effort_limit", self.effort_limit, "N·m", inf_ok=True)
            object.__setattr__(self, "effort_limit", limit)
        if self.rate_limit is not None:
            rate = _per_joint("rate_limit", self.rate_limit, "N·m/s", inf_ok=False)
            object.__setattr__(self, "rate_limit", rate)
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

    @property
    def step_timeout(self) -> float:
        """How long a ``step`` may take before the watchdog calls it a hang [s]:
        ``watchdog_periods x period`` (unpaced, at least ``watchdog_timeout``)."""
        limit = self.watchdog_periods * self.period
        return limit if self.pace else max(limit, self.watchdog_timeout)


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
class LoopFault:
    """Why a loop stopped before its end: the report of a fault.

    Attributes:
        kind: One of :data:`FAULTS`.
        t: Robot time of the faulty cycle's read [s].
        wall: Wall-clock time of the detection since the start [s].
        cycle: Index of the faulty cycle (its row in the :class:`LoopResult`).
        message: What happened, with the values.
        exception: The exception raised (by ``step``, ``reset``, the interface
            or the reference), else ``None``.
        last_good: (t [s], q [nq], v [nv]) read by the last cycle that ended
            without a fault, or ``None`` when the first cycle faulted.
        safe_written: The safe command reached ``write_torque``; ``False`` when
            the interface refused it (``message`` then says why) or when the
            first read failed (nothing at all was written then).
    """

    kind: str
    t: float
    wall: float
    cycle: int
    message: str
    exception: BaseException | None = field(default=None, repr=False)
    last_good: tuple[float, np.ndarray, np.ndarray] | None = field(default=None, repr=False)
    safe_written: bool = True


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
        tau: Torque written (N, nv) [N·m]: what reached ``write_torque``, the
            checked command or, in the safe rows, the safe command.
        command: The controller's command before the output stage (N, nv)
            [N·m] (nan where there was none of shape nv, and in the safe rows).
        clipped: (N, nv) bool, the joints clipped at their effort limit.
        rate_limited: (N, nv) bool, the joints held back by ``rate_limit``.
        wake: When each cycle woke up, wall-clock time since the start [s], (N,).
        release: When each cycle was due [s], (N,).
        done: When each cycle had written its torque [s], (N,).
        deadline_missed: (N,) bool.
        safe: (N,) bool, True where the safe command was written: the faulty
            cycle of a fault found before its write, and the safe-stop phase.
        reason: One of :data:`STOP_REASONS` (``fault.kind``, or ``"completed"``).
        stop_time: Robot time of the stop [s] (``fault.t``; nan when completed).
        fault: The :class:`LoopFault` report, ``None`` when completed.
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
    command: np.ndarray
    clipped: np.ndarray
    rate_limited: np.ndarray
    wake: np.ndarray
    release: np.ndarray
    done: np.ndarray
    deadline_missed: np.ndarray
    safe: np.ndarray
    reason: str
    stop_time: float
    fault: LoopFault | None
    timing: LoopTiming
    params: LoopParams = field(repr=False)

    def __len__(self) -> int:
        return int(self.t.size)

    @property
    def clipped_cycles(self) -> int:
        """Cycles whose command was clipped at an effort limit on some joint."""
        return int(np.count_nonzero(self.clipped.any(axis=1))) if self.clipped.ndim == 2 else 0

    @property
    def rate_limited_cycles(self) -> int:
        """Cycles whose command was held back by the rate limit on some joint."""
        rated = self.rate_limited
        return int(np.count_nonzero(rated.any(axis=1))) if rated.ndim == 2 else 0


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


class _Fault(Exception):
    """A fault found in a cycle (internal): its kind, message, exception and command."""

    def __init__(
        self,
        kind: str,
        message: str,
        exception: BaseException | None = None,
        command: np.ndarray | None = None,
    ) -> None:
        super().__init__(message)
        self.kind, self.message, self.exception, self.command = kind, message, exception, command


def _what(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"


class _OutputStage:
    """The one path from a controller's output to ``write_torque``: shape, finiteness,
    effort limit (clip, or fault under ``strict``), torque-rate limit."""

    def __init__(
        self, nv: int, limit: np.ndarray, period: float, strict: bool, rate: np.ndarray | None
    ) -> None:
        self.nv, self.limit, self.strict = nv, limit, strict
        self.has_limit = bool(np.isfinite(limit).any())
        self.max_change = None if rate is None else rate * period  # [N·m] per cycle
        self.last = np.zeros(nv)
        self.none = np.zeros(nv, dtype=bool)
        # |tau| <= cap on every joint: finite and within the limits, in one test (a NaN
        # fails it; so does an infinity, the largest float standing for "no limit")
        self.cap = np.where(np.isfinite(limit), limit, np.finfo(float).max)

    def check(self, out: Any, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(tau to write, the command as given, clipped, rate-limited) for the
        controller's output ``out``; raises :class:`_Fault` for a command that
        cannot be written."""
        nv = self.nv
        try:
            tau = np.array(out, dtype=float)
        except (TypeError, ValueError) as exc:
            raise _Fault(
                "shape",
                f"the controller returned {type(out).__name__} at t = {t:.6g} s, "
                f"not {nv} numbers [N·m] ({exc})",
            ) from None
        if tau.shape == (nv,) and (np.abs(tau) <= self.cap).all():  # the fast path
            if self.max_change is None or (np.abs(tau - self.last) <= self.max_change).all():
                self.last = tau
                return tau, tau, self.none, self.none
        if tau.shape != (nv,):
            if nv == 1 and tau.size == 1:  # a scalar for one joint is unambiguous
                tau = tau.reshape(1)
            else:
                raise _Fault(
                    "shape",
                    f"the controller returned a torque of shape {tau.shape} at t = {t:.6g} s; "
                    f"it must have shape ({nv},), one value per joint (no broadcasting)",
                )
        if not np.isfinite(tau).all():
            raise _Fault(
                "nonfinite",
                f"the controller returned a non-finite torque at t = {t:.6g} s: "
                f"{np.array2string(tau)}",
                command=tau,
            )
        command, clipped, rated = tau, self.none, self.none
        if self.has_limit:
            over = np.abs(tau) > self.limit
            if over.any():
                if self.strict:
                    j = np.flatnonzero(over)
                    raise _Fault(
                        "limit",
                        f"the controller's torque at t = {t:.6g} s exceeds the effort limit on "
                        f"joint(s) {j.tolist()}: |tau| = {np.abs(tau[j]).tolist()} > "
                        f"{self.limit[j].tolist()} [N·m] (strict_limits=True)",
                        command=tau,
                    )
                tau, clipped = np.clip(tau, -self.limit, self.limit), over
        if self.max_change is not None:
            change = tau - self.last
            over = np.abs(change) > self.max_change
            if over.any():
                tau = self.last + np.clip(change, -self.max_change, self.max_change)
                rated = over
        self.last = tau
        return tau, command, clipped, rated

    def safe(self, tau: Any) -> tuple[np.ndarray, np.ndarray]:
        """The safe command as written: zero if not finite of shape nv; clipped at the
        effort limits (not rate-limited). Returns (tau, clipped)."""
        tau = np.asarray(tau, dtype=float).reshape(-1)
        if tau.shape != (self.nv,) or not np.isfinite(tau).all():
            tau = np.zeros(self.nv)
        clipped = self.none
        if self.has_limit:
            clipped = np.abs(tau) > self.limit
            tau = np.clip(tau, -self.limit, self.limit)
        self.last = tau
        return tau, clipped


class LoopRunner:
    """Run a controller against a :class:`RobotInterface` at a fixed rate.

    Every command passes the output stage (shape nv, finite, effort limit, rate
    limit) before ``write_torque``; the loop runs in a control thread watched by
    the calling thread (``watchdog_periods``); on any fault the safe command is
    written and the :class:`LoopResult` names the fault (:class:`LoopFault`) —
    see the module docstring.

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
        """Run the loop until ``duration`` or a fault, then the safe stop.

        A fault is reported, not raised: the result's ``reason`` and ``fault``
        name it. What raises: a :class:`ptpin.ConfigurationError` found before
        any torque is written (``safe_stop="gravity"`` without a model, a
        ``rate_limit`` or ``effort_limit`` whose size is not 1 or nv), and a
        ``KeyboardInterrupt`` or ``SystemExit``, re-raised once the safe command
        is written.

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
        model = model if isinstance(model, Robot) else None
        if self.params.safe_stop == "gravity" and model is None:
            raise ConfigurationError(
                "safe_stop='gravity' needs the interface to carry its ptpin.Robot as .robot "
                f"(SimulatedRobot does); {type(robot).__name__} has none"
            )
        if joint_error is None:
            joint_error = model.joint_error if model is not None else np.subtract
        return _Run(self, controller, robot, reference, joint_error, model).go()

    def bound(self, controller: Any, e: np.ndarray) -> np.ndarray:
        """The error bound [rad] a run of ``controller`` is held to at error ``e``: the
        controller's own (its ``report()``), else ``LoopParams.error_bound`` (inf: none)."""
        own = _controller_bound(controller)
        if own is not None:
            return np.broadcast_to(own, e.shape)
        fixed = self.params.error_bound
        return np.full(e.shape, math.inf if fixed is None else fixed)


class _Abandoned(Exception):
    """The control thread was taken over by the watchdog: it stops touching the robot."""


class _Run:
    """One run of a :class:`LoopRunner`: its log, pacer, output stage and fault.

    The control loop runs in its own thread; the thread that called
    :meth:`LoopRunner.run` is the watchdog. It sleeps until the deadline of the
    controller call in progress (``watch``) and, if the call has not returned by
    then, takes the robot over (``tripped``, under ``lock``): it writes the safe
    command and runs the safe stop. The control thread touches the robot only
    under ``lock`` and after checking ``tripped``, so a call that returns after
    the deadline has its result discarded and the thread ends; a call that
    returned after its deadline before the watchdog ran is a ``"watchdog"`` fault
    of the control thread's own (:meth:`_call`), its result discarded alike.
    """

    def __init__(self, runner, controller, robot, reference, joint_error, model) -> None:
        self.runner, self.p = runner, runner.params
        self.controller, self.robot, self.reference = controller, robot, reference
        self.joint_error, self.model = joint_error, model
        self.log, self.pacer = _Log(), _Pacer(self.p.period, self.p.spin, self.p.pace)
        self.stage: _OutputStage | None = None
        self.state: tuple[float, np.ndarray, np.ndarray] | None = None  # the freshest read
        self.times = (math.nan, math.nan)  # (release, wake) of the current cycle [s]
        self.last_good: tuple[float, np.ndarray, np.ndarray] | None = None
        self.fault: _Fault | None = None
        self.fault_at: tuple[float, float, int] = (math.nan, math.nan, -1)  # t, wall, cycle
        self.safe_error: str | None = None
        self.late_fault: _Fault | None = None  # found after a cycle's write
        self.lock = threading.Lock()
        self.tripped = False
        self.watch: tuple[float, float, str, float] | None = None  # start, timeout, what, t
        self.done = threading.Event()
        self.reason = "completed"
        self.error: BaseException | None = None

    def go(self) -> LoopResult:
        thread = threading.Thread(target=self._control_thread, name="ptpin-control", daemon=True)
        try:
            thread.start()
            self._watchdog()
            if self.error is not None:  # a refused configuration, or Ctrl-C in the control thread
                raise self.error
            if self.reason != "completed":
                self._safe_phase()
        except BaseException:  # KeyboardInterrupt, SystemExit, a refused configuration
            with self.lock:
                self.tripped = True
                if self.state is not None and self.stage is not None:
                    self._write(self._safe_command(*self.state[1:])[0])
            raise
        if not self.tripped:
            thread.join()
        return self._result(self.reason)

    # --- the watchdog (the calling thread) ----------------------------------
    def _watchdog(self) -> None:
        """Sleep until the control thread ends or a controller call overruns its deadline."""
        pacer, done = self.pacer, self.done
        idle = self.p.step_timeout
        while True:
            watch = self.watch
            wait = idle if watch is None else max(watch[0] + watch[1] - pacer.now(), 0.0)
            if done.wait(wait):
                return
            with self.lock:
                watch = self.watch
                if watch is None or pacer.now() - watch[0] < watch[1] or self.done.is_set():
                    continue
                self.tripped = True  # from here the control thread never touches the robot
                self._on_fault(self._hang(watch), len(self.log.rows))
            self.reason = "watchdog"
            return

    def _hang(self, watch: tuple[float, float, str, float]) -> _Fault:
        """The ``"watchdog"`` fault of the controller call ``watch`` past its deadline."""
        _, timeout, what, t = watch
        periods = f" ({self.p.watchdog_periods:g} periods)" if what == "step" else ""
        return _Fault(
            "watchdog",
            f"the controller's {what} called at t = {t:.6g} s did not return within "
            f"{timeout * 1e3:.3g} ms{periods}; its result, if any, is discarded",
        )

    # --- the control thread ------------------------------------------------
    def _control_thread(self) -> None:
        try:
            self.reason = self._control()
        except _Abandoned:
            pass
        except BaseException as exc:  # handed to the calling thread
            self.error = exc
        finally:
            self.done.set()

    def _control(self) -> str:
        p, log, pacer = self.p, self.log, self.pacer
        misses, last_write = 0, None
        while pacer.elapsed_slots < p.duration - 1e-12:
            cycle = len(log.rows)
            try:
                row = self._cycle(first=not log.rows)
            except _Fault as fault:
                with self.lock:
                    if self.tripped:
                        raise _Abandoned from None
                    self._on_fault(fault, cycle)
                return fault.kind
            log.add(*row)
            t, done, e, bound = row[0], row[9], row[4], row[5]
            misses += bool(row[10])
            gap = 0.0 if last_write is None else done - last_write
            last_write = done
            pacer.advance(done)
            stop = self.late_fault
            if stop is not None:
                pass
            elif p.pace and gap > p.watchdog_timeout:
                stop = _Fault(
                    "watchdog",
                    f"two commands {gap * 1e3:.3g} ms apart at t = {t:.6g} s "
                    f"(watchdog_timeout = {p.watchdog_timeout * 1e3:.3g} ms)",
                )
            elif p.check_bound and bool(np.any(np.abs(e) >= bound)):
                j = np.flatnonzero(np.abs(e) >= bound)
                stop = _Fault(
                    "bound",
                    f"the error left its bound at t = {t:.6g} s on joint(s) {j.tolist()}: "
                    f"|e| = {np.abs(e[j]).tolist()} >= {np.asarray(bound)[j].tolist()} [rad]",
                )
            elif p.pace and misses > p.max_deadline_misses:
                stop = _Fault(
                    "deadline",
                    f"{misses} deadlines missed by t = {t:.6g} s "
                    f"(max_deadline_misses = {p.max_deadline_misses})",
                )
            if stop is not None:
                self.fault, self.fault_at = stop, (t, pacer.now(), cycle)
                return stop.kind
            self.last_good = (t, row[1], row[2])
        return "completed"

    def _cycle(self, first: bool) -> tuple:
        """One control cycle: read, (reset,) step, check, write; the logged row."""
        p, robot, pacer, lock = self.p, self.robot, self.pacer, self.lock
        self.times = release, wake = pacer.wait()
        with lock:
            if self.tripped:
                raise _Abandoned
            try:
                t, q, v = robot.read_state()
            except Exception as exc:
                raise _Fault("error", f"read_state raised {_what(exc)}", exc) from None
            self.state = (t, q, v)
        if first:
            self._start(t, q, v)
        ref = self._reference_at(t)
        out = self._call("step", self.controller.step, (t, q, v, ref), p.step_timeout, t)
        tau, command, clipped, rated = self.stage.check(out, t)
        with lock:
            if self.tripped:
                raise _Abandoned
            try:
                robot.write_torque(tau)
            except Exception as exc:
                raise _Fault("error", f"write_torque raised {_what(exc)}", exc, command) from None
        done = pacer.now()
        try:
            e = self.joint_error(q, ref.q)
            bound = self.runner.bound(self.controller, e)
        except Exception as exc:  # after the write: the row is logged, the stop follows
            self.late_fault = _Fault("error", f"the joint error or bound raised {_what(exc)}", exc)
            e, bound = np.full(tau.shape, math.nan), np.full(tau.shape, math.inf)
        missed = done > release + p.period
        return (
            t, q.copy(), v.copy(), ref.q, e, bound, tau,
            wake, release, done, missed, False, command, clipped, rated,
        )  # fmt: skip

    def _reference_at(self, t: float) -> Any:
        """The reference sample at t; a reference that raises is an ``"error"`` fault."""
        try:
            return self.reference(t)
        except Exception as exc:
            raise _Fault(
                "error", f"the reference raised at t = {t:.6g} s: {_what(exc)}", exc
            ) from None

    def _start(self, t: float, q: np.ndarray, v: np.ndarray) -> None:
        """The first read: the output stage for nv joints, the reference, the reset."""
        p, nv = self.p, int(np.asarray(v).size)
        limit = p.effort_limit
        if limit is None:
            limit = getattr(self.robot, "effort_limit", None)
        if limit is None and self.model is not None:
            limit = self.model.effort_limit
        limit = np.full(nv, math.inf) if limit is None else _for_joints("effort_limit", limit, nv)
        rate = None if p.rate_limit is None else _for_joints("rate_limit", p.rate_limit, nv)
        self.stage = _OutputStage(nv, limit, p.period, p.strict_limits, rate)
        if self.reference is None:
            start = self.model.joint_positions(q) if self.model is not None else q
            self.reference = Constant(np.array(start, dtype=float))
        ref = self._reference_at(t)
        self._call("reset", _reset, (self.controller, t, q, v, ref), p.reset_timeout, t)

    def _call(
        self, what: str, fn: Callable[..., Any], args: tuple, timeout: float, t: float
    ) -> Any:
        """fn(*args) under the watchdog's eye: a fault if it raises; abandoned if the
        watchdog took over before it returned; a ``"watchdog"`` fault if it returned after
        its deadline before the watchdog thread got to run (a loaded machine): a late
        result is never written, whichever thread sees the deadline pass."""
        self.watch = watch = (self.pacer.now(), timeout, what, t)
        try:
            out = fn(*args)
        except BaseException as exc:
            out, error = None, exc
        else:
            error = None
        returned = self.pacer.now()
        with self.lock:
            self.watch = None
            if self.tripped:  # too late: the watchdog wrote the safe command
                raise _Abandoned
        if returned - watch[0] >= timeout:  # the watchdog's own test, when the call returned
            raise self._hang(watch) from None
        if error is not None:
            raise _Fault(
                f"{what}_error",
                f"the controller's {what} raised at t = {t:.6g} s: {_what(error)}",
                error,
            ) from None
        return out

    # --- faults and the safe stop ------------------------------------------
    def _safe_command(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = self.p
        try:
            tau = safe_torque(p.safe_stop, v, p.stop_damping, q=q, robot=self.model)
        except Exception:  # a model that cannot evaluate q: no torque rather than none written
            tau = np.zeros(self.stage.nv)
        return self.stage.safe(tau)

    def _write(self, tau: np.ndarray) -> bool:
        try:
            self.robot.write_torque(tau)
        except Exception as exc:
            self.safe_error = f"; the safe command was refused: write_torque raised {_what(exc)}"
            return False
        return True

    def _row_state(self, t: float, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """q_ref and e for a safe row (nan if the reference or the error function fails)."""
        try:
            q_ref = np.asarray(self.reference(t).q, dtype=float)
            return q_ref, np.asarray(self.joint_error(q, q_ref), dtype=float)
        except Exception:
            nan = np.full(self.stage.nv, math.nan)
            return nan, nan

    def _on_fault(self, fault: _Fault, cycle: int) -> None:
        """A fault before the cycle's write: the safe command instead, logged as a safe row
        (called under ``lock``)."""
        self.fault, self.fault_at = fault, (math.nan, self.pacer.now(), cycle)
        if self.state is None or self.stage is None:  # the first read failed: nothing written
            return
        t, q, v = self.state
        self.fault_at = (t, self.fault_at[1], cycle)
        tau, clipped = self._safe_command(q, v)
        self._write(tau)
        done = self.pacer.now()
        release, wake = self.times
        nan = np.full(self.stage.nv, math.nan)
        command = nan if fault.command is None else fault.command
        q_ref, e = self._row_state(t, q)
        inf = np.full(self.stage.nv, math.inf)
        self.log.add(
            t, q.copy(), v.copy(), q_ref, e, inf, tau,
            wake, release, done, done > release + self.p.period, True, command, clipped, self.stage.none,
        )  # fmt: skip
        self.pacer.advance(done)

    def _safe_phase(self) -> None:
        """Write the safe command for ``stop_duration`` of robot time (at least once; wall
        time as a guard)."""
        p, pacer, stage = self.p, self.pacer, self.stage
        if self.state is None or stage is None:
            return
        stop_time = self.fault_at[0]
        give_up = pacer.now() + 10.0 * p.stop_duration + 1.0
        nan, inf = np.full(stage.nv, math.nan), np.full(stage.nv, math.inf)
        t = stop_time
        first = not self.log.rows[-1][11]  # no safe command written yet (a stop after a write)
        while first or (t < stop_time + p.stop_duration and pacer.now() < give_up):
            first = False
            release, wake = pacer.wait()
            try:
                t, q, v = self.robot.read_state()
            except Exception as exc:  # no fresh state: the last one's safe command again
                self.safe_error = f"; read_state raised {_what(exc)} in the safe stop"
                t, q, v = self.state
                self._write(self._safe_command(q, v)[0])
                return
            self.state = (t, q, v)
            tau, clipped = self._safe_command(q, v)
            if not self._write(tau):
                return
            done = pacer.now()
            q_ref, e = self._row_state(t, q)
            self.log.add(
                t, q.copy(), v.copy(), q_ref, e, inf, tau,
                wake, release, done, False, True, nan, clipped, stage.none,
            )  # fmt: skip
            pacer.advance(done)

    def _result(self, reason: str) -> LoopResult:
        log = self.log
        rows = log.rows

        def stack(i: int) -> np.ndarray:
            return np.array([r[i] for r in rows], dtype=float)

        safe = log.column(11, bool)
        n_control = int(np.argmax(safe)) if safe.any() else len(rows)
        wake, release, done = log.column(7), log.column(8), log.column(9)
        timing = loop_timing(wake[:n_control], release[:n_control], done[:n_control], self.p.period)
        fault = None
        if self.fault is not None:
            f, (t, wall, cycle) = self.fault, self.fault_at
            fault = LoopFault(
                kind=f.kind,
                t=float(t),
                wall=float(wall),
                cycle=cycle,
                message=f.message + (self.safe_error or ""),
                exception=f.exception,
                last_good=self.last_good,
                safe_written=self.safe_error is None and self.stage is not None,
            )
        return LoopResult(
            t=log.column(0),
            q=stack(1),
            v=stack(2),
            q_ref=stack(3),
            error=stack(4),
            bound=stack(5),
            tau=stack(6),
            command=stack(12),
            clipped=log.column(13, bool),
            rate_limited=log.column(14, bool),
            wake=wake,
            release=release,
            done=done,
            deadline_missed=log.column(10, bool),
            safe=safe,
            reason=reason,
            stop_time=math.nan if fault is None else fault.t,
            fault=fault,
            timing=timing,
            params=self.p,
        )


class SimulatedRobot:
    """ptpin's physics behind a :class:`RobotInterface`, with a drive's watchdog.

    The physics is the simulator's (:meth:`ptpin.Simulator.plant_for_run`): its
    plant, Pinocchio's or MuJoCo's (``Simulator(robot, plant="mujoco")``), with
    URDF damping and friction, joint stops, the disturbance, its integrator and
    step ``dt``, and its effort saturation. The last torque written is held
    between writes (zero-order hold). :attr:`effort_limit` (the URDF's) is what
    :class:`LoopRunner` checks commands against.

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
        safe_stop: ``"damping"``, ``"zero"`` or ``"gravity"`` (:func:`safe_torque`).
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
        self.effort_limit = simulator.effort_limit.copy()
        self.plant, self._step = simulator.plant_for_run(disturbance)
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
        dt, step = self.simulator.dt, self._step
        while self.steps < target_steps:
            tau = self.tau
            timeout = self.watchdog_timeout
            if self.watchdog_tripped or (
                timeout is not None and self.t - self.last_write > timeout + 1e-12
            ):
                if not self.watchdog_tripped:
                    self.watchdog_tripped, self.watchdog_time = True, self.t
                tau = safe_torque(
                    self.safe_stop, self.v, self.stop_damping, q=self.q, robot=self.robot
                )
            self.q, self.v, _ = step(self.t, self.q, self.v, tau)
            self.steps += 1
            self.t = self.steps * dt
