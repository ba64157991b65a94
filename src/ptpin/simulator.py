"""A fixed-step closed-loop simulator: the plant (:mod:`ptpin.plant`) advanced
by an integrator (:mod:`ptpin.integrators`), a controller sampled at its own
period with a zero-order hold, effort saturation, and logging."""

from __future__ import annotations

import inspect
import math
import sys
from collections.abc import Callable
from typing import Any

import numpy as np

from .controllers.base import Controller, ZeroTorque
from .errors import ConfigurationError, SimulationDivergedError
from .integrators import Integrator, get_integrator
from .joint_stops import JointStops, StopParams
from .plant import Disturbance, Plant
from .result import SimulationResult
from .robot import Robot
from .trajectories import Constant, ReferenceSample, Trajectory

__all__ = ["Simulator"]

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
        friction_smoothing: float = 0.01,
        max_velocity: float = 1e3,
        stops: bool | StopParams = True,
        plant: str = "pinocchio",
    ) -> None:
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
        if plant not in ("pinocchio", "mujoco"):
            from .errors import UnknownNameError

            raise UnknownNameError("plant", str(plant), ["pinocchio", "mujoco"])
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
    def run(
        self,
        controller: Controller | None,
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
            controller: Anything with ``reset(t, q, v)`` and
                ``step(t, q, v, ref) -> tau``; ``None`` applies zero torque.
            reference: A trajectory, or a callable t -> ReferenceSample; ``None``
                holds the start position.
            duration: Simulated time [s].
            q0: Start configuration [nq]; default the robot's ``q0``.
            v0: Start velocity [nv]; default zero.
            disturbance: tau_d(t, q, v) [N·m], entering as in the paper's (1).
            control_dt: Control period [s], an integer multiple of ``dt``.
                Default: the controller's ``dt`` attribute if it has one, else ``dt``.
            log_every: Log one control instant in this many.
            progress: ``True`` for a progress bar on stderr, or a callable
                receiving the fraction done.
            on_sample: Called as ``on_sample(t, q, q_ref)`` at every control
                instant (e.g. :meth:`ptpin.viz.Viewer.live` to watch the run).

        Returns:
            The logged :class:`SimulationResult`.

        Raises:
            ConfigurationError: Bad durations, periods, shapes or values.
            SimulationDivergedError: The state became non-finite or ran away;
                the error carries the time, the state and the result so far.
        """
        robot, model = self.robot, self.robot.model
        nq, nv = model.nq, model.nv
        duration = _positive("duration", duration, "s")
        q = self._initial("q0", robot.q0 if q0 is None else q0, nq)
        v = self._initial("v0", np.zeros(nv) if v0 is None else v0, nv)
        self._check_unit_circles(q)
        if not isinstance(log_every, int) or log_every < 1:
            raise ConfigurationError(f"log_every must be an integer >= 1, got {log_every!r}")
        ctrl_dt = self._control_period(controller, control_dt)
        ratio = round(ctrl_dt / self.dt)
        n_steps = round(duration / self.dt)
        if n_steps < 1:
            raise ConfigurationError(
                f"duration {duration} s is shorter than one step dt={self.dt} s"
            )
        n_ctrl = -(-n_steps // ratio)
        n_log = -(-n_ctrl // log_every)

        if controller is None:
            controller = ZeroTorque(nv)
        if not (
            callable(getattr(controller, "reset", None))
            and callable(getattr(controller, "step", None))
        ):
            raise ConfigurationError(
                f"controller {controller!r} must have reset(t, q, v) and step(t, q, v, ref) methods"
            )
        if reference is None:
            reference = Constant(robot.joint_positions(q) if robot.one_dof else np.zeros(nv))
        ref0 = reference(0.0)
        for key in ("q", "v", "a"):
            if np.shape(getattr(ref0, key)) != (nv,):
                raise ConfigurationError(
                    f"reference {key} must have shape ({nv},) for robot {robot.name!r}, "
                    f"got {np.shape(getattr(ref0, key))}"
                )

        meta = self._meta(ctrl_dt, duration)
        describe = getattr(controller, "describe", None)
        plant, step = self._plant(disturbance)
        log = _Log(n_log, nq, nv)
        limit = self.effort_limit
        saturate = self.saturate and bool(np.isfinite(limit).any())
        at_limit = limit * (1.0 - 1e-12)  # a command at the limit counts as saturated
        dt = self.dt
        max_velocity = self.max_velocity
        report = getattr(controller, "report", None)
        bar = _progress_bar(progress)

        if _accepts_ref(controller.reset):
            controller.reset(0.0, q.copy(), v.copy(), ref=ref0)
        else:
            controller.reset(0.0, q.copy(), v.copy())
        tau = np.zeros(nv)
        tau_cmd = tau
        sat = np.zeros(nv, dtype=bool)
        ref = ref0
        i_log = 0
        for k in range(n_steps):
            t = k * dt
            is_ctrl = k % ratio == 0
            if is_ctrl:
                ref = reference(t) if k else ref0
                tau_cmd = np.asarray(controller.step(t, q, v, ref), dtype=float)
                if on_sample is not None:
                    on_sample(t, q, ref.q)
                if saturate:
                    tau = np.clip(tau_cmd, -limit, limit)
                    sat = np.abs(tau) >= at_limit
                else:
                    tau = tau_cmd
            q_next, v_next, a = step(plant, t, q, v, tau, dt)
            if is_ctrl and (k // ratio) % log_every == 0:
                log.record(i_log, t, q, v, a, ref, tau_cmd, tau, sat, plant.last_disturbance)
                log.contact[i_log] = plant.last_contact
                if report is not None:
                    log.record_internals(i_log, report())
                i_log += 1
            # one reduction: NaN fails the comparison, and a finite v keeps q finite
            if not np.abs(v_next).max() <= max_velocity:
                if callable(describe):
                    meta["controller"] = describe()
                partial = log.result(i_log, robot, meta)
                raise SimulationDivergedError(
                    _divergence_message(robot, t + dt, q_next, v_next, self.max_velocity, t),
                    t=t + dt,
                    q=q_next,
                    v=v_next,
                    result=partial,
                )
            q, v = q_next, v_next
            if bar is not None and (k % 200 == 0 or k == n_steps - 1):
                bar((k + 1) / n_steps)
        if bar is not None:
            bar(1.0)
            if progress is True:
                sys.stderr.write("\n")
        if callable(describe):
            meta["controller"] = describe()
        return log.result(i_log, robot, meta)

    # ------------------------------------------------------------------
    def _plant(self, disturbance: Disturbance | None) -> tuple[Any, Callable[..., Any]]:
        """The plant of one run and its step function (plant, t, q, v, tau, dt)."""
        if self.plant == "mujoco":
            from .mujoco_plant import MujocoPlant

            mj = MujocoPlant(self.robot, dt=self.dt, disturbance=disturbance, stops=self.stops)
            return mj, MujocoPlant.step
        plant = Plant(
            self.robot,
            friction_smoothing=self.friction_smoothing,
            disturbance=disturbance,
            stops=self.stops,
        )
        return plant, self.integrator.step

    def _meta(self, ctrl_dt: float, duration: float) -> dict[str, Any]:
        r = self.robot
        return {
            "robot": r.name,
            "urdf": str(r.urdf_path),
            "joint_names": list(r.joint_names),
            "dt": self.dt,
            "control_dt": ctrl_dt,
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

    def _control_period(self, controller: Any, control_dt: float | None) -> float:
        own = getattr(controller, "dt", None)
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


def _accepts_ref(reset: Any) -> bool:
    """Whether a controller's reset takes the first reference sample (``ref=``)."""
    try:
        return "ref" in inspect.signature(reset).parameters
    except (TypeError, ValueError):
        return False


class _Log:
    """Preallocated buffers for one run."""

    def __init__(self, n: int, nq: int, nv: int) -> None:
        self.n, self.nv = n, nv
        self.t = np.zeros(n)
        self.q = np.zeros((n, nq))
        z = lambda: np.zeros((n, nv))  # noqa: E731
        self.v, self.ddq, self.q_ref, self.v_ref, self.a_ref = z(), z(), z(), z(), z()
        self.tau_cmd, self.tau, self.disturbance = z(), z(), z()
        self.saturated = np.zeros((n, nv), dtype=bool)
        self.contact = np.zeros((n, nv), dtype=bool)
        self.internals: dict[str, np.ndarray] = {}

    def record(self, i, t, q, v, a, ref, tau_cmd, tau, sat, dist) -> None:
        self.t[i] = t
        self.q[i] = q
        self.v[i] = v
        self.ddq[i] = a
        self.q_ref[i] = ref.q
        self.v_ref[i] = ref.v
        self.a_ref[i] = ref.a
        self.tau_cmd[i] = tau_cmd
        self.tau[i] = tau
        self.saturated[i] = sat
        self.disturbance[i] = dist

    def record_internals(self, i: int, values: dict[str, Any]) -> None:
        bufs = self.internals
        if not bufs:
            for key, val in values.items():
                shape = np.shape(val)
                bufs[key] = np.full((self.n, *shape), np.nan)
        for key, val in values.items():
            bufs[key][i] = val

    def result(self, n: int, robot: Robot, meta: dict[str, Any]) -> SimulationResult:
        q = self.q[:n].copy()
        q_ref = self.q_ref[:n].copy()
        if robot.one_dof:
            joint_pos = robot.joint_positions(q)  # vectorised over the samples
            error = robot.joint_error(q, q_ref)
        else:
            joint_pos = np.full((n, self.nv), np.nan)
            error = np.full((n, self.nv), np.nan)
        return SimulationResult(
            t=self.t[:n].copy(),
            q=q,
            v=self.v[:n].copy(),
            ddq=self.ddq[:n].copy(),
            q_ref=q_ref,
            v_ref=self.v_ref[:n].copy(),
            a_ref=self.a_ref[:n].copy(),
            tau_cmd=self.tau_cmd[:n].copy(),
            tau=self.tau[:n].copy(),
            saturated=self.saturated[:n].copy(),
            disturbance=self.disturbance[:n].copy(),
            joint_pos=joint_pos,
            error=error,
            internals={k: b[:n].copy() for k, b in self.internals.items()},
            meta=meta,
            stop_contact=self.contact[:n].copy(),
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
