"""Many independent runs at once: B copies of a robot, one batch step at a time.

:class:`BatchSimulator` advances B states (arrays of shape (B, nq) and
(B, nv)) with Pinocchio's ``abaInParallel`` on a ``ModelPool``; a controller
built with ``batch=B`` (:class:`~ptpin.controllers.PrescribedTimeController`)
computes B torques with ``rneaInParallel`` and the laws vectorised over
(B, n). The runs may differ in initial state, disturbance, gains (one
parameter set per item) and reference (a :class:`~ptpin.trajectories.Sinusoid`
whose parameters have shape (B, n)).

The physics is the single-run simulator's semi-implicit Euler step
(:class:`~ptpin.integrators.SemiImplicitEuler`) with the URDF damping treated
implicitly; a batch result matches B single runs to floating-point
tolerance (tested). Not supported in a batch: Coulomb friction (its implicit
slope changes the inertia per item and step), RK4, and joints other than
revolute, prismatic and continuous.

Memory stays bounded: metrics accumulate as the run goes (O(B n)); a full
log is optional and decimated (``log_every``). :func:`ptpin.fast.simulate_batch`
runs the same batch compiled, with the same scores.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .dynamics import Dynamics
from .errors import ConfigurationError
from .joint_friction import JointFriction
from .robot import Robot
from .trajectories import ReferenceSample

__all__ = ["BatchResult", "BatchSimulator"]

BatchDisturbance = Callable[[float, np.ndarray, np.ndarray], np.ndarray]


@dataclass
class BatchResult:
    """Per-item metrics of a batch run (arrays over the B items), and the optional log.

    Attributes:
        t_end: Simulated time [s].
        bound_violations: Samples with some |e1| >= eta, per item (needs a controller that reports eta).
        limit_violations: Samples with some joint outside its position limits, per item.
        max_abs_e1_after_T: (B, nv) [rad].
        rms_e1_after_T: (B, nv) [rad].
        max_abs_tau: (B, nv) [N·m].
        saturated_fraction: (B, nv).
        diverged_at: Time of divergence per item [s], ``nan`` where it did not.
        q_final, v_final: Final states, (B, nq) and (B, nv).
        log: With ``log_every``: ``t`` (N,), ``q`` (N, B, nq), ``error`` and ``tau`` (N, B, nv).
    """

    t_end: float
    bound_violations: np.ndarray
    limit_violations: np.ndarray
    max_abs_e1_after_T: np.ndarray
    rms_e1_after_T: np.ndarray
    max_abs_tau: np.ndarray
    saturated_fraction: np.ndarray
    diverged_at: np.ndarray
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
        log: dict[str, np.ndarray] | None = None,
    ) -> BatchResult:
        """The result from the running scores (error metrics are ``nan`` for diverged items,
        and for items that never reached T: no sample "after T", no score)."""
        dead = np.isfinite(diverged_at) | (np.broadcast_to(n_after, diverged_at.shape) == 0)
        max_e = np.where(dead[:, None], np.nan, max_e)
        sum_e2 = np.where(dead[:, None], np.nan, sum_e2)
        return cls(
            t_end=t_end,
            bound_violations=bound,
            limit_violations=limits,
            max_abs_e1_after_T=max_e,
            rms_e1_after_T=np.sqrt(sum_e2 / np.maximum(n_after, 1)[:, None]),
            max_abs_tau=max_tau,
            saturated_fraction=sat_count / max(n_steps, 1),
            diverged_at=diverged_at,
            q_final=q,
            v_final=v,
            log=log or {},
        )

    def records(self) -> list[dict[str, Any]]:
        """One plain-data row per item (for tables and sweeps)."""
        rows = []
        for b in range(self.bound_violations.shape[0]):
            rows.append(
                {
                    "bound_violations": int(self.bound_violations[b]),
                    "limit_violations": int(self.limit_violations[b]),
                    "max_abs_e1_after_T": float(np.max(self.max_abs_e1_after_T[b])),
                    "rms_e1_after_T": float(np.max(self.rms_e1_after_T[b])),
                    "max_abs_tau": float(np.max(self.max_abs_tau[b])),
                    "saturated_fraction": float(np.max(self.saturated_fraction[b])),
                    "diverged_at": float(self.diverged_at[b]),
                }
            )
        return rows


class BatchSimulator:
    """Simulate B copies of a robot together (semi-implicit Euler, fixed step).

    Args:
        robot: The plant.
        batch: B.
        dt: Physics and control step [s].
        saturate: Clip at the URDF effort limits.
        num_threads: Threads of the parallel kernels (default: all cores).
        max_velocity: Joint speed [rad/s] above which an item counts as diverged.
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
    ) -> None:
        robot._require_one_dof()
        friction = JointFriction(damping=robot.damping, coulomb=robot.friction)
        if friction.has_coulomb:
            raise ConfigurationError(
                f"robot {robot.name!r} has Coulomb friction; batch runs support viscous damping only "
                "(use ptpin.Simulator for this robot)"
            )
        if not (math.isfinite(dt) and dt > 0):
            raise ConfigurationError(f"dt must be a finite number > 0 [s], got {dt}")
        self.robot, self.batch, self.dt = robot, batch, float(dt)
        self.saturate = saturate
        self.max_velocity = float(max_velocity)
        self.dyn = Dynamics(robot.model, batch=batch, num_threads=num_threads)
        # semi-implicit Euler with implicit damping: (M + dt d) a = tau - b - d v
        self.dyn.set_armature(
            friction.sampled_armature(
                np.asarray(robot.model.armature, dtype=float), self.dt, np.zeros(robot.nv)
            )
        )
        self.damping = friction.damping
        self.limit = robot.effort_limit
        self._lin = robot._q_lin
        self._cos = robot._q_cos
        self._sin = robot._q_sin
        self._cont = robot.continuous

    def integrate(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """``pin.integrate`` for a batch of 1-DOF-joint configurations: q + dq on
        revolute and prismatic joints, a rotation of (cos, sin) on continuous ones."""
        if not self.robot._has_continuous:
            return q + dq
        out = np.empty_like(q)
        out[:, self._lin] = q[:, self._lin] + dq[:, ~self._cont]
        d = dq[:, self._cont]
        c, s = np.cos(d), np.sin(d)
        qc, qs = q[:, self._cos], q[:, self._sin]
        out[:, self._cos] = c * qc - s * qs
        out[:, self._sin] = s * qc + c * qs
        return out

    def run(
        self,
        controller: Any,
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
            log_every: Keep a full log every this many steps (``None``: metrics only).
        """
        B, nv, nq = self.batch, self.robot.nv, self.robot.nq
        q = np.array(np.broadcast_to(self.robot.q0 if q0 is None else q0, (B, nq)), dtype=float)
        v = np.array(np.broadcast_to(np.zeros(nv) if v0 is None else v0, (B, nv)), dtype=float)
        if not (math.isfinite(duration) and duration > 0):
            raise ConfigurationError(f"duration must be a finite number > 0 [s], got {duration}")
        if getattr(controller, "batch", None) != B:
            raise ConfigurationError(
                f"controller must be built for a batch of {B} (batch={B}), got batch={getattr(controller, 'batch', None)}"
            )
        T = float(getattr(getattr(controller, "params", None), "T", 0.0)) if T is None else float(T)
        n_steps = round(duration / self.dt)
        if n_steps < 1:
            raise ConfigurationError(
                f"duration {duration} s is shorter than one step dt={self.dt} s"
            )
        lo, hi = self.robot.position_limits
        lim = self.limit
        at_limit = lim * (1.0 - 1e-12)
        saturate = self.saturate and bool(np.isfinite(lim).any())
        dt, maxv, robot, dyn, d = self.dt, self.max_velocity, self.robot, self.dyn, self.damping
        damped = bool(np.any(d > 0))

        bound = np.zeros(B, dtype=np.int64)
        limits = np.zeros(B, dtype=np.int64)
        max_e = np.zeros((B, nv))
        sum_e2 = np.zeros((B, nv))
        n_after = 0
        max_tau = np.zeros((B, nv))
        sat_count = np.zeros((B, nv))
        diverged_at = np.full(B, np.nan)
        alive = np.ones(B, dtype=bool)
        abs_tau = np.empty((B, nv))
        logs: dict[str, list[np.ndarray]] = {"t": [], "q": [], "error": [], "tau": []}

        controller.reset(0.0, q.copy(), v.copy(), ref=reference(0.0))
        report_eta = hasattr(controller, "performance") and hasattr(controller, "_last")
        continuous = robot._has_continuous
        for k in range(n_steps):
            t = k * dt
            ref = reference(t)
            tau = controller.step(t, q, v, ref)
            if saturate:
                tau = np.clip(tau, -lim, lim)
                sat_count += np.abs(tau) >= at_limit
            rhs = tau - disturbance(t, q, v) if disturbance is not None else tau
            if damped:
                rhs = rhs - d * v
            a = dyn.aba(q, v, rhs)
            # metrics at this sample (before the step), on live items
            if report_eta:  # the prescribed-time controller has just computed e1 and eta
                e, eta = controller._last[0], controller._last[1]
                abs_e = np.abs(e)
                bound += np.any(abs_e >= eta, axis=1) & alive
            else:
                e = robot.joint_error(q, ref.q)
                abs_e = np.abs(e)
            theta = robot.joint_positions(q) if continuous else q
            limits += np.any((theta < lo) | (theta > hi), axis=1) & alive
            if t >= T:
                np.maximum(max_e, abs_e, out=max_e)
                sum_e2 += e * e
                n_after += 1
            np.maximum(max_tau, np.abs(tau, out=abs_tau), out=max_tau)
            if log_every and k % log_every == 0:
                logs["t"].append(np.array(t))
                logs["q"].append(q.copy())
                logs["error"].append(e.copy())
                logs["tau"].append(np.array(tau, copy=True))
            a *= dt
            v = v + a
            q = self.integrate(q, dt * v)
            speed = np.abs(v).max(axis=1)
            bad = ~(speed <= maxv) & alive
            if (
                bad.any()
            ):  # freeze diverged items at rest, where they started, and stop scoring them
                diverged_at[bad] = t + dt
                alive &= ~bad
                q[bad] = np.broadcast_to(self.robot.q0 if q0 is None else q0, (B, nq))[bad]
                v[bad] = 0.0
        return BatchResult.from_scores(
            t_end=n_steps * dt,
            n_steps=n_steps,
            bound=bound,
            limits=limits,
            max_e=max_e,
            sum_e2=sum_e2,
            n_after=np.full(B, n_after),
            max_tau=max_tau,
            sat_count=sat_count,
            diverged_at=diverged_at,
            q=q,
            v=v,
            log={k: np.array(vals) for k, vals in logs.items()} if log_every else {},
        )
