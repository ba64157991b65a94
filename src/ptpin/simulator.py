"""A fixed-step closed-loop simulator: the plant (:mod:`ptpin.plant`) advanced
by an integrator (:mod:`ptpin.integrators`), a controller sampled at its own
period with a zero-order hold, effort saturation, and logging."""

from __future__ import annotations

import functools
import io
import math
import os
import sys
from collections.abc import Callable
from typing import Any

import numpy as np

from .controllers.base import Controller, ZeroTorque, as_controller
from .errors import (
    CallbackError,
    ConfigurationError,
    ControllerError,
    PtpinError,
    SimulationDivergedError,
    UnknownNameError,
)
from .integrators import (
    RK4,
    CheckedStepper,
    Integrator,
    SemiImplicitEuler,
    Stepper,
    checked,
    get_integrator,
)
from .joint_friction import SMOOTHING
from .joint_stops import JointStops, StopParams
from .plant import Disturbance, Plant
from .result import SimulationResult
from .robot import Robot
from .trajectories import Constant, ReferenceSample, Trajectory

__all__ = ["BACKENDS", "PLANTS", "Simulator"]

#: The physics engines a :class:`Simulator` can step.
PLANTS = ("pinocchio", "mujoco")
#: The loops a :class:`Simulator` can run (its ``backend``).
BACKENDS = ("auto", "python", "compiled")

Reference = Trajectory | Callable[[float], ReferenceSample]


def _positive(name: str, value: float, unit: str) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0):
        raise ConfigurationError(f"{name} must be a finite number > 0 [{unit}], got {value}")
    return value


class Simulator:
    """Simulate a robot under a controller, at a fixed physics step.

    Args:
        robot: The plant. It may differ from the model a controller was built
            on (see :func:`ptpin.model_error.with_payload`), to study model error.
        dt: Physics step [s].
        integrator: ``"euler"`` (semi-implicit, default), ``"rk4"``, or an
            :class:`~ptpin.integrators.Integrator`.
        saturate: Clip commands at the URDF effort limits (logged per sample).
        friction_smoothing: Coulomb friction smoothing speed [rad/s].
        max_velocity: A joint speed above this [rad/s] counts as divergence.
        stops: Model the URDF position limits as hard stops
            (:mod:`ptpin.joint_stops`); ``False`` lets joints pass their limits.
            ``True`` uses :class:`~ptpin.joint_stops.StopParams` defaults.
        plant: ``"pinocchio"`` (ABA, default) or ``"mujoco"`` (the same URDF
            stepped by MuJoCo, the ``sim`` extra; see :mod:`ptpin.mujoco_plant`);
            the controller keeps its Pinocchio model either way.
        backend: ``"auto"`` (default: the compiled loop of :mod:`ptpin.fast` when its
            kernel is already built and it supports the run, see
            :func:`ptpin.fast.unsupported`; else Python), ``"python"`` or
            ``"compiled"`` (refuses, naming why, what it cannot run). Both give
            the same result to floating-point tolerance.

    Example:
        >>> robot = ptpin.load_robot("panda")
        >>> sim = ptpin.Simulator(robot, dt=1e-3)
        >>> result = sim.run(None, None, duration=1.0)
    """

    def __init__(
        self,
        robot: Robot,
        *,
        dt: float = 1e-3,
        integrator: str | Integrator = "euler",
        saturate: bool = True,
        friction_smoothing: float = SMOOTHING,
        max_velocity: float = 1e3,
        stops: bool | StopParams = True,
        plant: str = "pinocchio",
        backend: str = "auto",
    ) -> None:
        if backend not in BACKENDS:
            raise UnknownNameError("backend", str(backend), list(BACKENDS))
        self.backend = backend
        self.robot = robot
        self.dt = _positive("dt", dt, "s")
        self.integrator = get_integrator(integrator)
        self.saturate = bool(saturate)
        self.friction_smoothing = _positive("friction_smoothing", friction_smoothing, "rad/s")
        self.max_velocity = _positive("max_velocity", max_velocity, "rad/s")
        self.effort_limit = robot.effort_limit.copy()
        self.stops = (
            JointStops.for_robot(robot, self.dt, stops if isinstance(stops, StopParams) else None)
            if stops is not False
            else None
        )
        if plant not in PLANTS:
            raise UnknownNameError("plant", str(plant), list(PLANTS))
        self.plant = plant
        if plant == "mujoco":
            from .mujoco_plant import MujocoPlant

            MujocoPlant.check(robot)  # refuse early what it cannot load

    def __repr__(self) -> str:
        return (
            f"Simulator({self.robot.name!r}, dt={self.dt}, integrator={self.integrator.name!r}, "
            f"saturate={self.saturate}, stops={self.stops is not None}, plant={self.plant!r})"
        )

    # ------------------------------------------------------------------
    def _run_compiled(self, ctrl, reference, q, v, disturbance, steps, meta) -> SimulationResult:
        """The same run through the compiled loop (:func:`ptpin.fast.run_loop`)."""
        from ._fast import loop as fast

        meta["loop"] = fast.loop_line(None)
        run = fast.run_loop(
            self, ctrl, reference, q, v, disturbance=disturbance, steps=steps, meta=meta
        )
        if run.diverged is not None:
            raise self._diverged(_Diverged(*run.diverged), run.result) from None
        return run.result

    def run(
        self,
        controller: Controller | Any | None,
        reference: Reference | None,
        duration: float,
        *,
        q0: np.ndarray | None = None,
        v0: np.ndarray | None = None,
        disturbance: Disturbance | None = None,
        control_dt: float | None = None,
        log_every: int = 1,
        progress: bool | Callable[[float], None] = False,
        on_sample: Callable[[float, np.ndarray, np.ndarray], None] | None = None,
    ) -> SimulationResult:
        """Run the closed loop for ``duration`` seconds.

        Args:
            controller: A :class:`~ptpin.controllers.Controller`, or any object
                with ``reset(t, q, v)`` and ``step(t, q, v, ref) -> tau``
                (wrapped by :func:`~ptpin.controllers.base.as_controller`);
                ``None`` applies zero torque.
            reference: A trajectory, a callable t -> ReferenceSample, or ``None`` (hold the start).
            duration: Simulated time [s].
            q0: Start configuration [nq]; default the robot's ``q0``.
            v0: Start velocity [nv]; default zero.
            disturbance: tau_d(t, q, v) [N·m], entering as in the paper's (1).
            control_dt: Control period [s], an integer multiple of ``dt``.
                Default: the controller's ``control_dt`` if it has one, else ``dt``.
            log_every: Log one control instant in this many.
            progress: ``True`` for a progress bar on stderr, or a callable of the fraction done.
            on_sample: Called as ``on_sample(t, q, q_ref)`` at every control instant
                (e.g. :meth:`ptpin.viz.Viewer.live` to watch the run).

        Returns:
            The logged :class:`SimulationResult`.

        Raises:
            ConfigurationError: Bad durations, periods, shapes or values.
            SimulationDivergedError: The state became non-finite or ran away
                (with the time, the state and the result so far).
        """
        q, v = self._start_state(q0, v0)
        ctrl = ZeroTorque(self.robot.nv) if controller is None else as_controller(controller)
        ctrl_dt, ratio, n_steps = self._steps(ctrl, control_dt, duration, log_every)
        reference, ref0 = self._reference(reference, q)
        meta = self.metadata(ctrl_dt, float(duration))
        why = self.python_reason(ctrl, reference, disturbance, on_sample=on_sample)
        steps = (n_steps, ratio, log_every)
        if why is None:
            return self._run_compiled(ctrl, reference, q, v, disturbance, steps, meta)
        meta["loop"] = f"Python ({why})"
        loop = _Loop(self, ctrl, (reference, ref0), disturbance, steps, meta)
        ctrl.reset(0.0, q.copy(), v.copy(), ref0)
        return self._run_python(loop, q, v, progress, on_sample)

    def _run_python(self, loop: _Loop, q, v, progress, on_sample) -> SimulationResult:
        """``loop`` run from (q, v); a divergence or a raising callback becomes its
        typed error carrying the log so far."""
        try:
            loop.run(q, v, _progress_bar(progress), on_sample)
        except _Diverged as d:
            raise self._diverged(d, loop.result()) from None
        except _Failed as f:
            raise _callback_error(f, loop.result()) from f.__cause__
        if progress is True:
            sys.stderr.write("\n")
        return loop.result()

    def python_reason(
        self, controller: Any, reference: Any, disturbance: Any, *, on_sample: Any = None
    ) -> str | None:
        """Why :meth:`run` takes the Python loop for these inputs, or ``None`` when it
        takes the compiled one (see ``backend``).

        Raises:
            ConfigurationError: ``backend="compiled"`` and it cannot (the reason).
        """
        if self.backend == "python":
            return "backend='python'"
        from ._fast import loop as fast

        reason = fast.unsupported(
            self, controller, reference, disturbance, on_sample=on_sample,
            need_built=self.backend == "auto",
        )  # fmt: skip
        if reason is not None and self.backend == "compiled":
            raise ConfigurationError(f"the compiled loop cannot run this: {reason}")
        return reason

    def _steps(
        self, ctrl: Controller, control_dt: float | None, duration: float, log_every: int
    ) -> tuple[float, int, int]:
        """(control period [s], physics steps per control step, physics steps), checked."""
        duration = _positive("duration", duration, "s")
        if not isinstance(log_every, int) or log_every < 1:
            raise ConfigurationError(f"log_every must be an integer >= 1, got {log_every!r}")
        ctrl_dt = self._control_period(ctrl, control_dt)
        n_steps = round(duration / self.dt)
        if n_steps < 1:
            raise ConfigurationError(
                f"duration {duration} s is shorter than one step dt={self.dt} s"
            )
        return ctrl_dt, round(ctrl_dt / self.dt), n_steps

    def _start_state(self, q0: Any, v0: Any) -> tuple[np.ndarray, np.ndarray]:
        """(q0, v0) checked: sizes, finite, continuous joints on the unit circle."""
        robot = self.robot
        q = self._initial("q0", robot.q0 if q0 is None else q0, robot.nq)
        v = self._initial("v0", np.zeros(robot.nv) if v0 is None else v0, robot.nv)
        self._check_unit_circles(q)
        return q, v

    # ------------------------------------------------------------------
    def metadata(self, control_dt: float, duration: float) -> dict[str, Any]:
        """The plain-data ``meta`` of a run's result (robot, limits, steps)."""
        r = self.robot
        return {
            "robot": r.name,
            "urdf": str(r.urdf_path),
            "joint_names": list(r.joint_names),
            "dt": self.dt,
            "control_dt": control_dt,
            "duration": duration,
            "integrator": self.integrator.name,
            "saturate": self.saturate,
            "effort_limit": [float(x) for x in r.effort_limit],
            "position_lower": [float(x) for x in r.position_limits[0]],
            "position_upper": [float(x) for x in r.position_limits[1]],
            "velocity_limit": [float(x) for x in r.velocity_limit],
            "joint_units": [list(u) for u in r.joint_units],
            "plant": self.plant,
            "stops": self.stops.describe() if self.stops is not None else None,
        }

    def check_memory(self, duration: float, *, log_every: int = 1) -> None:
        """Refuse a run whose log would not fit in memory, before anything is allocated.

        Raises:
            ConfigurationError: The estimate (given in the message) exceeds half the
                machine's memory; the message suggests a ``log_every``.
        """
        n_steps = round(_positive("duration", duration, "s") / self.dt)
        _check_log_size(
            -(-n_steps // max(int(log_every), 1)), self.robot.nq, self.robot.nv, log_every
        )

    def plant_for_run(
        self, disturbance: Disturbance | None, *, max_speed: float | None = None
    ) -> tuple[Any, Stepper | CheckedStepper]:
        """A fresh plant for one run and its step at ``dt``: ``step(t, q, v, tau)`` ->
        (q_next, v_next, a0) (:meth:`ptpin.integrators.Integrator.stepper`); with
        ``max_speed`` [rad/s] it also returns whether |v_next| <= max_speed
        (:meth:`~ptpin.integrators.Integrator.checked_stepper`)."""
        dt = self.dt
        if self.plant == "mujoco":
            from .mujoco_plant import MujocoPlant

            mj = MujocoPlant(self.robot, dt=dt, disturbance=disturbance, stops=self.stops)
            if max_speed is None:
                return mj, lambda t, q, v, tau: mj.step(t, q, v, tau, dt)
            return mj, checked(lambda t, q, v, tau: mj.step(t, q, v, tau, dt), max_speed)
        plant = Plant(
            self.robot,
            friction_smoothing=self.friction_smoothing,
            disturbance=disturbance,
            stops=self.stops,
        )
        if max_speed is None:
            return plant, self.integrator.stepper(plant, dt)
        return plant, self.integrator.checked_stepper(plant, dt, max_speed)

    def saturation_level(self) -> np.ndarray | None:
        """|tau| at or above which a sample counts as saturated, or ``None`` (no saturation)."""
        limit = self.effort_limit
        if not (self.saturate and bool(np.isfinite(limit).any())):
            return None
        return limit * (1.0 - 1e-12)  # a command at the limit counts as saturated

    def _diverged(self, d: _Diverged, partial: SimulationResult) -> SimulationDivergedError:
        t = d.t
        return SimulationDivergedError(
            _divergence_message(self.robot, t, d.q, d.v, self.max_velocity, t - self.dt),
            t=t,
            q=d.q,
            v=d.v,
            result=partial,
        )

    def _reference(
        self, reference: Reference | None, q: np.ndarray
    ) -> tuple[Reference, ReferenceSample]:
        """The reference (default: hold the start) and its first sample, shape-checked."""
        robot, nv = self.robot, self.robot.nv
        if reference is None:
            reference = Constant(robot.joint_positions(q) if robot.one_dof else np.zeros(nv))
        ref0 = reference(0.0)
        for key in ("q", "v", "a"):
            if np.shape(getattr(ref0, key)) != (nv,):
                raise ConfigurationError(
                    f"reference {key} must have shape ({nv},) for robot {robot.name!r}, "
                    f"got {np.shape(getattr(ref0, key))}"
                )
        return reference, ref0

    def _control_period(self, controller: Controller, control_dt: float | None) -> float:
        own = controller.control_dt
        if control_dt is None:
            control_dt = float(own) if own is not None else self.dt
        elif own is not None and not math.isclose(float(own), control_dt, rel_tol=1e-9):
            raise ConfigurationError(
                f"control_dt={control_dt} s differs from the controller's dt={own} s; "
                "build the controller for the period it runs at"
            )
        control_dt = _positive("control_dt", control_dt, "s")
        ratio = control_dt / self.dt
        if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
            raise ConfigurationError(
                f"control_dt={control_dt} s must be an integer multiple (>= 1) of dt={self.dt} s"
            )
        return round(ratio) * self.dt

    @staticmethod
    def _initial(name: str, value: Any, size: int) -> np.ndarray:
        arr = np.array(value, dtype=float).reshape(-1)
        if arr.shape != (size,):
            raise ConfigurationError(f"{name} must have shape ({size},), got {np.shape(value)}")
        if not np.all(np.isfinite(arr)):
            raise ConfigurationError(f"{name} must be finite, got {arr.tolist()}")
        return arr

    def _check_unit_circles(self, q: np.ndarray) -> None:
        model = self.robot.model
        for jid in range(1, model.njoints):
            j = model.joints[jid]
            if j.nq == 2 and j.nv == 1:
                c, s = q[j.idx_q], q[j.idx_q + 1]
                if abs(c * c + s * s - 1.0) > 1e-6:
                    raise ConfigurationError(
                        f"q0 of continuous joint {model.names[jid]!r} must be (cos, sin) of an angle, "
                        f"got ({c}, {s}); use robot.configuration(angles)"
                    )


_F8 = np.dtype(float)


class _Diverged(Exception):
    """Raised inside the loop: the state after the step at ``t`` ran away."""

    def __init__(self, t: float, q: np.ndarray, v: np.ndarray) -> None:
        super().__init__(t)
        self.t, self.q, self.v = t, q, v


class _Failed(Exception):
    """Raised inside the loop: the user's ``what`` (reference, controller, on_sample) raised."""

    def __init__(self, what: str, t: float) -> None:
        super().__init__(what)
        self.what, self.t = what, t


class _Loop:
    """The closed loop of one run: everything the per-step code needs, bound once."""

    def __init__(self, sim, ctrl, reference, disturbance, steps, meta) -> None:
        self.sim, self.ctrl, self.meta = sim, ctrl, meta
        reference, self.ref0 = reference
        # a trajectory's own sample(), one call less per step (Trajectory.__call__ calls it)
        own_call = type(reference).__call__ is Trajectory.__call__
        self.reference = reference.sample if own_call else reference
        self.n_steps, self.ratio, log_every = steps
        robot = sim.robot
        n_ctrl = -(-self.n_steps // self.ratio)  # ceil: the control instants
        n_log = -(-n_ctrl // log_every)
        _check_log_size(n_log, robot.nq, robot.nv, log_every)
        self.every = self.ratio * log_every
        self.log = _Log(robot.nq, robot.nv, n_log, (self.every, sim.dt))
        # the arrays of ptpin's own plants and integrators are float64 (others are converted)
        self.log.trusted = type(sim.integrator) in (SemiImplicitEuler, RK4)
        self.log.disturbed = disturbance is not None
        if disturbance is not None:
            disturbance = _guard(disturbance, "disturbance", CallbackError, self.result)
        self.plant, self.step = sim.plant_for_run(disturbance, max_speed=sim.max_velocity)
        self.no_contact = getattr(self.plant, "no_contact", None)  # MuJoCo's: a new one each step
        limit = sim.effort_limit
        self.saturate = sim.saturate and bool(np.isfinite(limit).any())
        self.upper, self.lower = limit, -limit
        self.within = _within(tuple(limit.tolist()))
        self.robot, self.dt, self.shape = robot, sim.dt, (robot.nv,)

    def result(self) -> SimulationResult:
        """What was logged so far, with the controller's description in ``meta``."""
        self.meta["controller"] = self.ctrl.describe()
        return self.log.result(self.sim.robot, self.meta, self.sim.saturation_level())

    def run(self, q, v, bar, on_sample) -> None:
        """Advance ``n_steps`` physics steps from (q, v), logging as configured. Raises
        _Diverged (the state ran away) or _Failed (the reference, controller or on_sample raised)."""
        plant, log, reference, step = self.plant, self.log, self.reference, self.step
        n_steps, ratio, every, lo, hi = self.n_steps, self.ratio, self.every, self.lower, self.upper
        dt, shape, saturate, max_v = self.dt, self.shape, self.saturate, self.sim.max_velocity
        ctrl_step, report = self.ctrl.step, (self.ctrl.report if self.ctrl.reports else None)
        minimum, maximum, ndarray, f8, within = np.minimum, np.maximum, np.ndarray, _F8, self.within
        ref, robot, write, join, trusted = self.ref0, self.robot, log.write, b"".join, log.trusted
        size, disturbed, no_contact = log.record.itemsize, log.disturbed, self.no_contact
        tau = tau_cmd = np.zeros(shape)
        t, stage = 0.0, "plant"  # which user code runs (zero-cost try in Python >= 3.11)
        try:
            for k in range(n_steps):
                t = k * dt
                if k % ratio == 0:
                    stage = "reference"
                    if k:
                        ref = reference(t)
                    stage = "controller"
                    out = ctrl_step(t, q, v, ref)  # the log copies it: it may be reused
                    own = type(out) is ndarray and out.dtype is f8 and out.shape == shape
                    tau_cmd = out if own else _command(out, t, robot)
                    if on_sample is not None:
                        stage = "on_sample"
                        on_sample(t, q, ref.q)
                    stage = "plant"
                    tau = tau_cmd  # as it is unless some |tau_j| exceeds its limit (or is NaN)
                    if saturate and not within(tau_cmd.tolist()):
                        tau = minimum(maximum(tau_cmd, lo), hi)
                q_next, v_next, a, slow = step(t, q, v, tau)  # slow: |v_next| <= max_v
                if k % every == 0:  # the sample's bytes, copied now (see _Log)
                    rq, rv, ra = ref.q, ref.v, ref.a
                    row = (q, v, a, tau_cmd, rq, rv, ra)
                    try:  # float64 arrays (else converted), contiguous (else BufferError)
                        f8_ref = rq.dtype is f8 is rv.dtype is ra.dtype and trusted
                        data = join(row) if f8_ref else b""
                    except (AttributeError, BufferError, TypeError):
                        data = b""
                    # else converted, or refused naming the signal of the wrong size
                    write(data) if len(data) == size else log.convert(row)
                    if tau is not tau_cmd:  # clipped: the command applied differs
                        log.clipped[k] = tau
                    if plant.last_contact is not no_contact:  # a stop acts (or a MuJoCo plant)
                        log.contacts[k] = plant.last_contact
                    if disturbed:
                        log.disturbances.append(plant.last_disturbance)
                    if report is not None:
                        log.record_internals(report())
                if not slow and not np.abs(v_next).max() <= max_v:  # every |v_j| <= max_v
                    raise _Diverged(t + dt, q_next, v_next)
                q, v = q_next, v_next
                if bar is not None and (k % 200 == 0 or k == n_steps - 1):
                    bar((k + 1) / n_steps)
        except Exception as exc:
            if stage == "plant" or isinstance(exc, (PtpinError, _Diverged)):
                raise
            raise _Failed(stage, t) from exc
        if bar is not None:
            bar(1.0)


class _Log:
    """The samples of one run, each copied when it is taken into one buffer of
    fixed-size float64 records (q, v, ddq, tau_cmd, q_ref, v_ref, a_ref), allocated
    for the whole run before it starts and read as columns at the end: no array is
    kept alive between steps, so the loop's small arrays reuse their memory. The
    applied torque is the command but where it was clipped (``clipped``, by step),
    the stop contacts none but where a stop acted (``contacts``, by step); the
    disturbances, when one is given, are kept as arrays. The controller's internals
    in preallocated buffers."""

    def __init__(self, nq: int, nv: int, capacity: int, period: tuple[int, float]) -> None:
        self.nq, self.nv, self.capacity = nq, nv, capacity
        self.every, self.dt = period  # sample i is at step i * every, t = (i * every) * dt
        self.record = _record(nq, nv)
        # the run's records allocated at once (a write past the end zero-fills the gap), so
        # that the loop's writes never reallocate and copy the buffer (docs/benchmarks.md)
        self.buffer = io.BytesIO()
        if capacity > 0:
            self.buffer.seek(capacity * self.record.itemsize - 1)
            self.buffer.write(b"\0")
            self.buffer.seek(0)
        self.write = self.buffer.write  # the loop writes a sample's bytes: one record
        self.trusted = True  # the loop's own arrays are float64 (else each sample is converted)
        self.clipped: dict[int, np.ndarray] = {}  # step -> the torque applied, if not the command
        self.contacts: dict[int, Any] = {}  # step -> the stop contacts, where a stop acted
        self.disturbed = False  # True: the disturbances are appended to ``disturbances``
        self.disturbances: list[Any] = []
        self.internals: dict[str, np.ndarray] = {}
        self.n_internals = 0

    def convert(self, row: tuple[Any, ...]) -> None:
        """Write one sample (the arrays of ``_FLOATS`` in order) of any array-likes,
        each converted to float64, one value per joint (one per coordinate for q).

        Raises:
            ConfigurationError: A signal has the wrong number of values.
        """
        fields = self.record.fields
        parts = []
        for name, x in zip(_FLOATS, row):
            shape = fields[name][0].shape
            arr = np.ascontiguousarray(x, dtype=_F8)  # refuses what it cannot hold
            if arr.size != shape[0]:
                raise ConfigurationError(
                    f"{name} must have {shape[0]} values per sample, got shape {arr.shape}"
                )
            parts.append(arr.tobytes())
        self.write(b"".join(parts))

    def record_internals(self, values: dict[str, Any]) -> None:
        bufs, i = self.internals, self.n_internals
        if not bufs:
            for key, val in values.items():
                bufs[key] = np.full((self.capacity, *np.shape(val)), np.nan)
        for key, val in values.items():
            bufs[key][i] = val
        self.n_internals = i + 1

    def columns(self) -> dict[str, np.ndarray]:
        """Every signal logged so far, one array (samples, values) each, the time included."""
        record, cols = self.record, {}
        with self.buffer.getbuffer() as buf:
            written = self.buffer.tell() // 8  # the records written so far
            floats = np.frombuffer(buf, dtype=_F8, count=written).reshape(-1, record.itemsize // 8)
            for name in _FLOATS:
                sub, offset = record.fields[name]
                cols[name] = floats[:, offset // 8 : offset // 8 + sub.shape[0]].copy()
            del floats  # the buffer is released: the log may grow again
        n, every, nv = len(cols["q"]), self.every, self.nv
        cols["t"] = (np.arange(n) * every).astype(float) * self.dt  # as k * dt in the loop
        cols["tau"] = cols["tau_cmd"].copy()
        cols["stop_contact"] = np.zeros((n, nv), dtype=bool)
        for key, where in (("tau", self.clipped), ("stop_contact", self.contacts)):
            for k, x in where.items():
                if k % every == 0 and k // every < n:
                    cols[key][k // every] = x
        dist = self.disturbances[:n]
        cols["disturbance"] = _stack(dist, n, nv) if self.disturbed else np.zeros((n, nv))
        return cols

    def result(
        self, robot: Robot, meta: dict[str, Any], saturation_level: np.ndarray | None
    ) -> SimulationResult:
        cols = self.columns()
        n, nv = len(cols["t"]), self.nv
        if saturation_level is None:
            saturated = np.zeros((n, nv), dtype=bool)
        else:
            saturated = np.abs(cols["tau"]) >= saturation_level
        if robot.one_dof:
            joint_pos = robot.joint_positions(cols["q"])  # vectorised over the samples
            error = robot.joint_error(cols["q"], cols["q_ref"])
        else:
            joint_pos = np.full((n, nv), np.nan)
            error = np.full((n, nv), np.nan)
        return SimulationResult(
            **cols,
            saturated=saturated,
            joint_pos=joint_pos,
            error=error,
            internals={k: b[:n].copy() for k, b in self.internals.items()},
            meta=meta,
        )


#: The float64 signals of a log record, in order.
_FLOATS = ("q", "v", "ddq", "tau_cmd", "q_ref", "v_ref", "a_ref")


def _stack(arrays: list[Any], n: int, width: int) -> np.ndarray:
    """Stack n samples of ``width`` values from user code (any array-likes) as floats."""
    try:  # one pass in C; refuses what float64 cannot hold (e.g. complex)
        return np.concatenate(arrays, dtype=float).reshape(n, width)
    except (TypeError, ValueError):  # e.g. scalars or ragged samples: the general path
        return np.array(arrays, dtype=float).reshape(n, width)


@functools.lru_cache(maxsize=64)
def _record(nq: int, nv: int) -> np.dtype[Any]:
    """The packed record of one logged sample: the signals of ``_FLOATS``."""
    return np.dtype([(name, _F8, (nq if name == "q" else nv,)) for name in _FLOATS])


@functools.lru_cache(maxsize=64)
def _within(limits: tuple[float, ...]) -> Callable[[list[float]], bool]:
    """``within(tau)``, ``tau`` a list of n floats: whether every
    -limit_j <= tau[j] <= limit_j, i.e. |tau_j| <= limit_j (``False`` for a NaN), as
    one chain of float comparisons written for these limits (the loop tests each
    command: cheaper than ``all(map(le, map(abs, tau), limits))``; docs/benchmarks.md)."""
    test = " and ".join(f"-{lim!r} <= x[{j}] <= {lim!r}" for j, lim in enumerate(limits))
    namespace = {"inf": math.inf, "nan": math.nan}  # the repr of non-finite limits
    exec(f"def within(x):\n    return {test or 'True'}\n", namespace)
    return namespace["within"]


def _callback_error(f: _Failed, partial: SimulationResult) -> CallbackError:
    """The typed error of a raising user callback, with the log so far."""
    exc = f.__cause__
    cls = ControllerError if f.what == "controller" else CallbackError
    return cls(
        f"the {f.what} raised {type(exc).__name__} at t = {f.t:.6g} s: {exc}; "
        "the run up to then is kept (in the error's result)",
        what=f.what,
        t=f.t,
        result=partial,
    )


def _guard(
    fn: Callable[..., Any],
    what: str,
    cls: type[CallbackError],
    partial: Callable[[], SimulationResult],
) -> Callable[..., Any]:
    """``fn`` whose non-ptpin exceptions become ``cls`` naming ``what`` and the time,
    carrying the log so far (``partial()``) as ``.result``."""

    def call(t: float, *args: Any) -> Any:
        try:
            return fn(t, *args)
        except PtpinError:
            raise
        except Exception as exc:
            raise cls(
                f"the {what} raised {type(exc).__name__} at t = {t:.6g} s: {exc}; "
                "the run up to then is kept (in the error's result)",
                what=what,
                t=t,
                result=partial(),
            ) from exc

    return call


def _check_log_size(n_log: int, nq: int, nv: int, log_every: int) -> None:
    """Refuse a log that would not fit in memory, before allocating it."""
    per_sample = 8 * (1 + nq + 9 * nv) + nv + 8 * 12 * nv  # arrays + room for internals
    need = n_log * per_sample
    try:
        total = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        total = 16 * 2**30
    if need > total // 2:
        k = -(-need // (total // 4)) * log_every
        raise ConfigurationError(
            f"the log of this run would take about {_size(need)} ({n_log} samples x "
            f"{per_sample} bytes), more than half this machine's memory ({_size(total)}); "
            f"shorten the duration or pass log_every={k} (or more) to keep one sample in {k}"
        )


def _size(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if n < 1024 or unit == "PiB":
            return f"{n:.3g} {unit}"
        n /= 1024
    return f"{n:.3g} EiB"  # pragma: no cover


def _command(out: Any, t: float, robot: Robot) -> np.ndarray:
    """A controller's output as a fresh float array of one value per joint."""
    tau = np.array(out, dtype=float)
    return tau if tau.shape == (robot.nv,) else _one_per_joint(tau, t, robot)


def _one_per_joint(tau: np.ndarray, t: float, robot: Robot) -> np.ndarray:
    """A torque of the wrong shape: a scalar for a single joint is unambiguous and
    applied; anything else is refused (no broadcasting over joints)."""
    if robot.nv == 1 and tau.size == 1:
        return tau.reshape(1)
    raise _bad_torque(tau, t, robot)


def _bad_torque(tau: np.ndarray, t: float, robot: Robot) -> ConfigurationError:
    return ConfigurationError(
        f"the controller returned a torque of shape {tau.shape} at t = {t:.6g} s; it must "
        f"have shape ({robot.nv},), one value per joint of {robot.name!r} (no broadcasting)"
    )


def _divergence_message(
    robot: Robot, t: float, q: np.ndarray, v: np.ndarray, max_velocity: float, t_ok: float
) -> str:
    """Where and how a run diverged, per joint (nv values), for a person."""
    if robot.one_dof and np.all(np.isfinite(q)):
        pos = robot.joint_positions(q)
    else:
        pos = np.full(robot.nv, np.nan)
    units = robot.joint_units
    fast = int(np.nanargmax(np.where(np.isfinite(v), np.abs(v), np.inf)))
    rows = ", ".join(
        f"{n} {p:.4g} {u[0]} at {w:.4g} {u[1]}"
        for n, p, w, u in zip(robot.joint_names, pos, v, units)
    )
    return (
        f"simulation diverged at t = {t:.6g} s: joint {robot.joint_names[fast]!r} reached "
        f"{v[fast]:.4g} {units[fast][1]} (non-finite, or faster than max_velocity = "
        f"{max_velocity:g} rad/s or m/s); "
        f"joints: {rows}. The run up to t = {t_ok:.6g} s is kept"
    )


def _progress_bar(progress: bool | Callable[[float], None]) -> Callable[[float], None] | None:
    if callable(progress):
        return progress
    if not progress:
        return None

    def draw(fraction: float) -> None:
        width = 30
        done = round(width * fraction)
        sys.stderr.write(f"\r[{'#' * done}{'.' * (width - done)}] {100 * fraction:5.1f}%")
        sys.stderr.flush()

    return draw
