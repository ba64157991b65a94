"""Many independent runs at once: B copies of a robot, one batch step at a time.

:class:`BatchSimulator` advances B states (arrays of shape (B, nq) and
(B, nv)) with the single run's integrator step
(:class:`~ptpin.integrators.SemiImplicitEuler` on a
:class:`~ptpin.plant.Plant` built with ``batch=B``: Pinocchio's
``abaInParallel`` on a ``ModelPool``, URDF damping and Coulomb friction
treated linearly implicitly as in a single run); a controller built with
``batch=B`` (:class:`~ptpin.controllers.PrescribedTimeController`) computes
B torques with ``rneaInParallel`` and the laws vectorised over (B, n). The
runs may differ in initial state, disturbance, gains (one parameter set per
item) and reference (a :class:`~ptpin.trajectories.Sinusoid` whose
parameters have shape (B, n)). A batch result matches B single runs to
floating-point tolerance (tested). Joints other than revolute, prismatic
and continuous are not supported. The URDF position limits are hard stops
(:mod:`ptpin.joint_stops`, on by default, ``stops=False`` to let joints
pass), as in a single run: an item in contact with a stop gets its own ABA
for that step, the others keep the parallel kernel; the contacts are
counted per item (``stop_contacts``).

Scores come from the streaming :class:`~ptpin.scores.Scorer` (O(B n)
memory, the names of :data:`~ptpin.scores.SCHEMA`); a full log is optional
and decimated (``log_every``). An item that diverges keeps its state at
divergence (``q_final``, ``v_final``), has ``diverged_at`` and is no longer
scored, as in :func:`ptpin.fast.simulate_batch`, which runs the same batch
compiled.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .controllers.base import Controller
from .errors import ConfigurationError
from .integrators import SemiImplicitEuler
from .joint_stops import JointStops, StopParams
from .plant import Plant
from .robot import Robot
from .scores import EVALUATION_METRICS, METRIC_NAMES, SCHEMA, Scorer, finish, row
from .trajectories import ReferenceSample

__all__ = ["BatchResult", "BatchSimulator"]

BatchDisturbance = Callable[[float, np.ndarray, np.ndarray], np.ndarray]


@dataclass
class BatchResult:
    """Per-item metrics of a batch run, and the optional log.

    Every metric of :data:`ptpin.scores.SCHEMA` is an attribute of that name:
    an array of shape (B, nv) for per-joint metrics, (B,) otherwise (``nan``
    where the backend does not compute it, see the schema's ``streaming``
    and ``compiled`` flags).

    Attributes:
        t_end: Simulated time [s].
        metrics: The metrics by name.
        q_final, v_final: Final states, (B, nq) and (B, nv) (a diverged
            item: its state at divergence).
        log: With ``log_every``: ``t`` (N,), ``q`` (N, B, nq), ``v``, ``error``,
            ``tau`` (N, B, nv) and ``stop_contact`` (N, B, nv, bool).
    """

    t_end: float
    metrics: dict[str, np.ndarray]
    q_final: np.ndarray
    v_final: np.ndarray
    log: dict[str, np.ndarray] = field(default_factory=dict)

    @classmethod
    def from_scores(
        cls,
        *,
        t_end: float,
        n_steps: int,
        bound: np.ndarray,
        limits: np.ndarray,
        max_e: np.ndarray,
        sum_e2: np.ndarray,
        n_after: np.ndarray,
        max_tau: np.ndarray,
        sat_count: np.ndarray,
        diverged_at: np.ndarray,
        q: np.ndarray,
        v: np.ndarray,
    ) -> BatchResult:
        """The result from the compiled batch's running scores, in the schema
        (what it does not compute is ``nan``; "after T" metrics are ``nan``
        for items with no sample after T)."""
        s = max_e.shape
        out = {m.name: np.full(s if m.per_joint else s[:-1], np.nan) for m in SCHEMA}
        after = (n_after > 0)[:, None]
        with np.errstate(invalid="ignore", divide="ignore"):
            out["rms_e1_after_T"] = np.where(
                after, np.sqrt(sum_e2 / np.maximum(n_after, 1)[:, None]), np.nan
            )
        out["max_abs_e1_after_T"] = np.where(after, max_e, np.nan)
        out["max_abs_tau"] = max_tau
        out["saturated_fraction"] = sat_count / max(n_steps, 1)
        out["bound_violations"] = bound
        out["position_limit_violations"] = limits
        dead = np.isfinite(diverged_at)
        return cls(t_end, finish(out, diverged_at=diverged_at, dead=dead), q, v)

    def records(self) -> list[dict[str, Any]]:
        """One plain row per item (:func:`ptpin.scores.row`: the worst joint, or the sum)."""
        n = self.q_final.shape[0]
        return [
            row({k: a[b] for k, a in self.metrics.items()}, EVALUATION_METRICS) for b in range(n)
        ]


def _metric_property(name: str) -> property:
    return property(lambda self: self.metrics[name], doc=f"The metric {name!r} (see ptpin.scores).")


for _name in METRIC_NAMES:
    setattr(BatchResult, _name, _metric_property(_name))


class BatchSimulator:
    """Simulate B copies of a robot together (semi-implicit Euler, fixed step).

    Args:
        robot: The plant.
        batch: B.
        dt: Physics and control step [s].
        saturate: Clip at the URDF effort limits.
        num_threads: Threads of the parallel kernels (default: all cores).
        max_velocity: Joint speed [rad/s] above which an item counts as diverged.
        friction_smoothing: Coulomb friction smoothing speed [rad/s].
        stops: Model the URDF position limits as hard stops, as a single
            :class:`~ptpin.simulator.Simulator` does (:mod:`ptpin.joint_stops`;
            ``True``: :class:`~ptpin.joint_stops.StopParams` defaults); ``False``
            lets joints pass their limits. The compiled batch
            (:func:`ptpin.fast.simulate_batch`) has no stops: it equals this
            one with ``stops=False``.
    """

    def __init__(
        self,
        robot: Robot,
        batch: int,
        *,
        dt: float = 1e-3,
        saturate: bool = True,
        num_threads: int | None = None,
        max_velocity: float = 1e3,
        friction_smoothing: float = 0.01,
        stops: bool | StopParams = True,
    ) -> None:
        robot.require_one_dof()
        if not (isinstance(batch, int) and batch >= 1):
            raise ConfigurationError(f"batch size must be an integer >= 1, got {batch!r}")
        if not (math.isfinite(dt) and dt > 0):
            raise ConfigurationError(f"dt must be a finite number > 0 [s], got {dt}")
        self.robot, self.batch, self.dt = robot, batch, float(dt)
        self.saturate = saturate
        self.max_velocity = float(max_velocity)
        self.num_threads = num_threads
        self.friction_smoothing = float(friction_smoothing)
        self.integrator = SemiImplicitEuler()
        self.limit = robot.effort_limit
        self.stops = (
            JointStops.for_robot(robot, self.dt, stops if isinstance(stops, StopParams) else None)
            if stops is not False
            else None
        )
        self._plant: Plant | None = None  # for integrate()

    def plant(self, disturbance: BatchDisturbance | None = None) -> Plant:
        """The batch plant this simulator steps."""
        return Plant(
            self.robot,
            friction_smoothing=self.friction_smoothing,
            disturbance=disturbance,
            batch=self.batch,
            num_threads=self.num_threads,
            stops=self.stops,
        )

    def integrate(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """``pin.integrate`` for a batch of configurations (:meth:`ptpin.plant.Plant.integrate`)."""
        if self._plant is None:
            self._plant = self.plant()
        return self._plant.integrate(q, dq)

    def run(
        self,
        controller: Controller,
        reference: Callable[[float], ReferenceSample],
        duration: float,
        *,
        q0: np.ndarray | None = None,
        v0: np.ndarray | None = None,
        disturbance: BatchDisturbance | None = None,
        T: float | None = None,
        log_every: int | None = None,
    ) -> BatchResult:
        """Run all B items for ``duration`` seconds.

        Args:
            controller: A controller built with ``batch=B`` (``reset``/``step`` on (B, ...) arrays).
            reference: t -> ReferenceSample with arrays of shape (n,) or (B, n).
            duration: Simulated time [s].
            q0: (B, nq) or (nq,) start configurations; default the robot's q0.
            v0: (B, nv) or (nv,); default zero.
            disturbance: tau_d(t, q, v) -> (B, nv) [N·m], entering as in the paper's (1).
            T: Start of the "after T" metrics [s]; default the controller's T, else 0.
            log_every: Keep a full log every this many steps (``None``: metrics only;
                the log's ``stop_contact`` (N, B, nv) says which joints pressed on a stop).
        """
        B, nv, nq = self.batch, self.robot.nv, self.robot.nq
        q = np.array(np.broadcast_to(self.robot.q0 if q0 is None else q0, (B, nq)), dtype=float)
        v = np.array(np.broadcast_to(np.zeros(nv) if v0 is None else v0, (B, nv)), dtype=float)
        if not (math.isfinite(duration) and duration > 0):
            raise ConfigurationError(f"duration must be a finite number > 0 [s], got {duration}")
        if controller.batch != B:
            raise ConfigurationError(
                f"controller must be built for a batch of {B} (batch={B}), got batch={controller.batch}"
            )
        n_steps = round(duration / self.dt)
        if n_steps < 1:
            raise ConfigurationError(
                f"duration {duration} s is shorter than one step dt={self.dt} s"
            )
        run = _BatchRun(self, controller, reference, disturbance, q, T)
        controller.reset(0.0, q.copy(), v.copy(), reference(0.0))
        q, v = run.loop(q, v, n_steps, log_every)
        return run.result(n_steps, q, v)


class _BatchRun:
    """One batch run: the plant, the scorer and the divergence bookkeeping."""

    def __init__(self, sim, controller, reference, disturbance, q0, T) -> None:
        from .controllers.prescribed_time import PrescribedTimeController

        self.sim, self.ctrl, self.reference = sim, controller, reference
        self.plant = sim.plant(disturbance)
        robot, B = sim.robot, sim.batch
        ptc = isinstance(controller, PrescribedTimeController)
        self.reports_bound = ptc  # e1 and eta of the step are the controller's
        if T is None:
            T = controller.params.T if ptc else 0.0
        self.scorer = Scorer(
            (B, robot.nv),
            T=T,
            position_limits=robot.position_limits,
            velocity_limit=robot.velocity_limit,
            final_bound=controller.gains.eta_T if ptc else None,
        )
        self.park_q = q0.copy()  # where a diverged item waits (never scored again)
        self.alive = np.ones(B, dtype=bool)
        self.diverged_at = np.full(B, np.nan)
        self.q_div = np.full_like(q0, np.nan)
        self.v_div = np.full((B, robot.nv), np.nan)
        self.logs: dict[str, list[np.ndarray]] = {
            "t": [], "q": [], "v": [], "error": [], "tau": [], "stop_contact": []
        }  # fmt: skip
        lim = sim.limit
        self.saturate = sim.saturate and bool(np.isfinite(lim).any())
        self.at_limit = lim * (1.0 - 1e-12)

    def loop(self, q, v, n_steps, log_every):
        sim, ctrl, plant, scorer, robot = (
            self.sim,
            self.ctrl,
            self.plant,
            self.scorer,
            self.sim.robot,
        )
        dt, lim, step = sim.dt, sim.limit, sim.integrator.step
        continuous = robot.has_continuous
        no_sat = np.zeros((q.shape[0], robot.nv), dtype=bool)
        for k in range(n_steps):
            t = k * dt
            ref = self.reference(t)
            tau = ctrl.step(t, q, v, ref)
            sat = no_sat
            if self.saturate:
                tau = np.clip(tau, -lim, lim)
                sat = np.abs(tau) >= self.at_limit
            if self.reports_bound:
                e, eta = ctrl.last_error, ctrl.last_bound
            else:
                e, eta = robot.joint_error(q, ref.q), None
            theta = robot.joint_positions(q) if continuous else q
            log = log_every and k % log_every == 0
            if log:
                self._log(t, q, v, e, tau)
            q1, v1, _ = step(plant, t, q, v, tau, dt)
            contact = plant.last_contact  # of this sample's state (the step's start)
            scorer.update(
                t, e, tau, theta=theta, v=v, saturated=sat, eta=eta, alive=self.alive,
                contact=contact if plant.stops is not None else None,
            )  # fmt: skip
            if log:
                self.logs["stop_contact"].append(np.array(contact, dtype=bool))
            q, v = q1, v1
            self._check(t + dt, q, v)
        return q, v

    def _log(self, t, q, v, e, tau) -> None:
        logs = self.logs
        logs["t"].append(np.array(t))
        logs["q"].append(q.copy())
        logs["v"].append(v.copy())
        logs["error"].append(np.array(e, copy=True))
        logs["tau"].append(np.array(tau, copy=True))

    def _check(self, t: float, q: np.ndarray, v: np.ndarray) -> None:
        """Items whose state ran away: record time and state, park them (in place)."""
        bad = ~(np.abs(v).max(axis=1) <= self.sim.max_velocity) & self.alive
        if bad.any():
            self.diverged_at[bad] = t
            self.alive &= ~bad
            self.q_div[bad], self.v_div[bad] = q[bad], v[bad]
            q[bad], v[bad] = self.park_q[bad], 0.0

    def result(self, n_steps: int, q: np.ndarray, v: np.ndarray) -> BatchResult:
        dead = ~self.alive
        q = np.where(dead[:, None], self.q_div, q)
        v = np.where(dead[:, None], self.v_div, v)
        log = {k: np.array(vals) for k, vals in self.logs.items()} if self.logs["t"] else {}
        metrics = self.scorer.values(self.diverged_at)
        return BatchResult(n_steps * self.sim.dt, metrics, q, v, log)
