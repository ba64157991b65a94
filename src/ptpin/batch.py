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
from .errors import ConfigurationError, UnknownNameError
from .integrators import SemiImplicitEuler
from .joint_friction import SMOOTHING
from .joint_stops import JointStops, StopParams
from .plant import Plant
from .robot import Robot
from .scores import EVALUATION_METRICS, METRIC_NAMES, SCHEMA, Scorer, finish, row
from .trajectories import ReferenceSample

__all__ = ["BACKENDS", "BatchResult", "BatchSimulator", "score_settings"]

#: The loops a simulator can run (see ``backend`` of :class:`BatchSimulator`).
BACKENDS = ("auto", "python", "compiled")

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
        scores: dict[str, np.ndarray],
        *,
        n_steps: int,
        dt: float,
        has_bound: bool,
        has_final_bound: bool,
        q: np.ndarray,
        v: np.ndarray,
    ) -> BatchResult:
        """The result from the compiled batch's running scores (the fields of
        :data:`ptpin._fast.plant_layouts.SCORES`, stacked over the items), as
        :meth:`ptpin.scores.Scorer.values` computes them from the same sums."""
        s = scores["max_e"].shape
        out = {m.name: np.full(s if m.per_joint else s[:-1], np.nan) for m in SCHEMA}
        n_after = scores["n_after"].astype(np.int64)
        after = (n_after > 0)[:, None]
        with np.errstate(invalid="ignore", divide="ignore"):
            rms = np.sqrt(scores["sum_e2"] / np.maximum(n_after, 1)[:, None])
        out["rms_e1_after_T"] = np.where(after, rms, np.nan)
        out["max_abs_e1_after_T"] = np.where(after, scores["max_e"], np.nan)
        times = np.append(np.arange(n_steps) * dt, np.inf)  # the sample times, then "never"

        def entry(last: np.ndarray) -> np.ndarray:
            k = last.astype(np.int64)
            return np.where(k < 0, 0.0, times[np.minimum(k + 1, n_steps)])

        if has_final_bound:
            out["time_to_enter_final_bound"] = entry(scores["out_final"])
        out["time_to_1mrad"] = entry(scores["out_mrad"])
        out["max_abs_tau"] = scores["max_tau"]
        out["torque_total_variation"] = scores["tv"]
        out["saturated_fraction"] = scores["sat"] / max(n_steps, 1)
        if "saturated_any_fraction" in out:
            out["saturated_any_fraction"] = scores["sat_any"] / max(n_steps, 1)
        if has_bound:
            out["bound_violations"] = scores["bound"].astype(np.int64)
        for name, key in (
            ("position_limit_violations", "position"),
            ("velocity_limit_violations", "velocity"),
            ("stop_contacts", "contacts"),
        ):
            out[name] = scores[key].astype(np.int64)  # fmt: skip
        diverged_at = scores["diverged_at"]
        dead = np.isfinite(diverged_at)
        return cls(n_steps * dt, finish(out, diverged_at=diverged_at, dead=dead), q, v)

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
            lets joints pass their limits.
        backend: ``"auto"`` (default: the compiled loop of :mod:`ptpin.fast` when
            its kernel is already built and it supports the run, see
            :func:`ptpin.fast.unsupported`; else numpy), ``"python"`` (numpy)
            or ``"compiled"`` (refuses, naming why, what it cannot run).
            Both give the same result to floating-point tolerance.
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
        friction_smoothing: float = SMOOTHING,
        stops: bool | StopParams = True,
        backend: str = "auto",
    ) -> None:
        robot.require_one_dof()
        if backend not in BACKENDS:
            raise UnknownNameError("backend", str(backend), list(BACKENDS))
        self.backend = backend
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
        q = _start_state("q0", self.robot.q0 if q0 is None else q0, (B, nq))
        v = _start_state("v0", np.zeros(nv) if v0 is None else v0, (B, nv))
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
        if self.uses_compiled(controller, reference, disturbance, log_every=log_every):
            from ._fast import loop as fast

            T, bound, _ = score_settings(controller, T)
            return fast.run_batch_loop(
                self, controller, reference, q, v, disturbance=disturbance, n_steps=n_steps,
                T=T, final_bound=bound,
            )  # fmt: skip
        run = _BatchRun(self, controller, reference, disturbance, q, T)
        controller.reset(0.0, q.copy(), v.copy(), reference(0.0))
        q, v = run.loop(q, v, n_steps, log_every)
        return run.result(n_steps, q, v)

    def uses_compiled(
        self, controller: Any, reference: Any, disturbance: Any, *, log_every: int | None = None
    ) -> bool:
        """Whether :meth:`run` takes the compiled loop for these inputs (see ``backend``).

        Raises:
            ConfigurationError: ``backend="compiled"`` and it cannot (the reason).
        """
        if self.backend == "python":
            return False
        from ._fast import loop as fast

        reason = "a log (log_every)" if log_every else None
        reason = reason or fast.unsupported(
            self, controller, reference, disturbance, need_built=self.backend == "auto"
        )
        if reason is not None and self.backend == "compiled":
            raise ConfigurationError(f"the compiled batch cannot run this: {reason}")
        return reason is None


def _start_state(name: str, value: Any, shape: tuple[int, int]) -> np.ndarray:
    """A batch's start states, (B, k) or (k,) broadcast, checked (shape, finite)."""
    arr = np.asarray(value, dtype=float)
    if arr.shape not in (shape[1:], shape):
        raise ConfigurationError(
            f"{name} must have shape ({shape[1]},) or {shape}, got {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ConfigurationError(f"{name} must be finite, got {arr.tolist()}")
    return np.array(np.broadcast_to(arr, shape), dtype=float)


def score_settings(controller: Any, T: float | None) -> tuple[float, Any, bool]:
    """(start of the "after T" scores, the final bound eta_T or ``None``, whether the
    controller reports its own e1 and bound): the prescribed-time controller's, else
    (0 or ``T``, ``None``, ``False``)."""
    from .controllers.prescribed_time import PrescribedTimeController

    ptc = isinstance(controller, PrescribedTimeController)
    if T is None:
        T = controller.params.T if ptc else 0.0
    return float(T), (controller.gains.eta_T if ptc else None), ptc


class _BatchRun:
    """One batch run: the plant, the scorer and the divergence bookkeeping."""

    def __init__(self, sim, controller, reference, disturbance, q0, T) -> None:
        self.sim, self.ctrl, self.reference = sim, controller, reference
        self.plant = sim.plant(disturbance)
        robot, B = sim.robot, sim.batch
        T, final_bound, self.reports_bound = score_settings(controller, T)  # e1, eta: the ctrl's
        self.scorer = Scorer(
            (B, robot.nv),
            T=T,
            position_limits=robot.position_limits,
            velocity_limit=robot.velocity_limit,
            final_bound=final_bound,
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
