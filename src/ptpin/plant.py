"""The simulated plant: Pinocchio's forward dynamics plus what ABA leaves out.

Equation (1) of the paper,

    M(q) q'' + C(q, q') q' + G(q) + F(q') + tau_d = tau,

with F the URDF damping and friction (:mod:`ptpin.joint_friction`) and tau_d
an external disturbance torque. Note the sign: as in (1), tau_d stands on the
left, so a positive tau_d opposes a positive command.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import partial
from typing import Any

import numpy as np
import pinocchio as pin

from .dynamics import Dynamics
from .errors import ConfigurationError
from .joint_friction import SMOOTHING, JointFriction
from .joint_stops import JointStops
from .robot import Robot, forward_dynamics, has_mimic

__all__ = ["Disturbance", "PhasedSinusoid", "Plant", "SinusoidalDisturbance", "StepDisturbance"]

#: tau_d(t, q, v) -> torque [N·m], size nv.
Disturbance = Callable[[float, np.ndarray, np.ndarray], np.ndarray]


class SinusoidalDisturbance:
    """tau_d(t) = A sin(2 pi f t) + c per joint [N·m] (a plain function of time,
    which :mod:`ptpin.fast` can also run compiled).

    Args:
        amplitude: A per joint [N·m].
        frequency: f per joint [Hz].
        offset: c per joint [N·m].

    For a batch (:mod:`ptpin.batch`) the three may have shape (B, n).
    """

    #: A function of time alone (the compiled loop may sample or parametrise it).
    time_only = True

    def __init__(self, amplitude: object, frequency: object, offset: object = 0.0) -> None:
        arrays = [np.atleast_1d(np.asarray(x, dtype=float)) for x in (amplitude, frequency, offset)]
        self.amplitude, self.frequency, self.offset = (
            x.copy() for x in np.broadcast_arrays(*arrays)
        )
        self._w = 2.0 * np.pi * self.frequency
        if not all(np.all(np.isfinite(x)) for x in (self.amplitude, self._w, self.offset)):
            raise ConfigurationError(  # issue 10: a NaN here would be a NaN torque
                f"disturbance amplitude, frequency and offset must be finite, got {self!r}"
            )

    @property
    def angular_frequency(self) -> np.ndarray:
        """2 pi f per joint [rad/s]."""
        return self._w

    def __call__(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        return self.amplitude * np.sin(self._w * t) + self.offset

    def __repr__(self) -> str:
        return (
            f"SinusoidalDisturbance(amplitude={self.amplitude.tolist()}, "
            f"frequency={self.frequency.tolist()}, offset={self.offset.tolist()})"
        )


class PhasedSinusoid:
    """tau_d(t) = A sin(w t + phi) + c per joint [N·m].

    Args:
        amplitude: A per joint [N·m].
        omega: w [rad/s].
        phase: phi per joint [rad].
        offset: c per joint [N·m].
    """

    time_only = True  # a function of time alone (ptpin.fast runs it compiled)

    def __init__(self, amplitude: Any, omega: float, phase: Any, offset: Any) -> None:
        self.amplitude = np.asarray(amplitude, dtype=float).copy()
        self.omega = float(omega)
        self.phase = np.asarray(phase, dtype=float).copy()
        self.offset = np.asarray(offset, dtype=float).copy()

    def __call__(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        return self.amplitude * np.sin(self.omega * t + self.phase) + self.offset

    def __repr__(self) -> str:
        return (
            f"PhasedSinusoid(amplitude={self.amplitude.tolist()}, omega={self.omega:g}, "
            f"phase={self.phase.tolist()}, offset={self.offset.tolist()})"
        )


class StepDisturbance:
    """tau_d(t) = A for t0 <= t < t0 + width, else 0, per joint [N·m] (a function of
    time alone): a step (``width`` None, the default: on for ever after t0) or a
    rectangular pulse of ``width`` seconds.

    Args:
        amplitude: A per joint [N·m].
        t0: Switching time [s].
        width: Duration of a pulse [s], > 0; None for a step.
    """

    #: A function of time alone (the compiled loop samples it).
    time_only = True

    def __init__(self, amplitude: object, t0: float, width: float | None = None) -> None:
        self.amplitude = np.atleast_1d(np.asarray(amplitude, dtype=float)).copy()
        self.t0 = float(t0)
        self.width = None if width is None else float(width)
        if not (np.all(np.isfinite(self.amplitude)) and np.isfinite(self.t0)):
            raise ConfigurationError(
                f"step disturbance amplitude and t0 must be finite, got {self!r}"
            )
        if self.width is not None and not (np.isfinite(self.width) and self.width > 0):
            raise ConfigurationError(
                f"pulse width must be a finite number > 0 [s] (or None for a step), got {width!r}"
            )
        self._t1 = math.inf if self.width is None else self.t0 + self.width
        self._zero = np.zeros_like(self.amplitude)

    def __call__(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        return self.amplitude if self.t0 <= t < self._t1 else self._zero

    def sample_many(self, t: np.ndarray) -> np.ndarray:
        """tau_d at many times, shape (len(t), n) [N·m]."""
        t = np.asarray(t, dtype=float)
        on = ((t >= self.t0) & (t < self._t1))[:, None]
        return np.where(on, self.amplitude, 0.0)

    def __repr__(self) -> str:
        width = "" if self.width is None else f", width={self.width:g}"
        return f"StepDisturbance(amplitude={self.amplitude.tolist()}, t0={self.t0:g}{width})"


class Plant:
    """Forward dynamics of a robot with joint friction and a disturbance, for
    one state (arrays of shape (n,)) or a batch of B states ((B, n)).

    Args:
        robot: The robot to simulate (its model is copied: changing it later
            does not change the plant).
        friction_smoothing: Coulomb tanh smoothing speed v_s [rad/s].
        disturbance: tau_d(t, q, v) [N·m] (of shape (B, nv) for a batch), or ``None``.
        batch: ``None`` for one state, else the batch size B (robots of
            1-DOF joints; dynamics through Pinocchio's parallel kernels).
        num_threads: Threads of the parallel kernels (batch only).
        stops: Hard stops at the position limits (:mod:`ptpin.joint_stops`), or
            ``None``. In a batch, the items in contact with a stop in a step
            get their own ABA for it (the stop's implicit term in their
            armature); the others keep the parallel kernel.
    """

    def __init__(
        self,
        robot: Robot,
        *,
        friction_smoothing: float = SMOOTHING,
        disturbance: Disturbance | None = None,
        batch: int | None = None,
        num_threads: int | None = None,
        stops: JointStops | None = None,
    ) -> None:
        self.robot = robot
        self.model = robot.model.copy()
        self.data = self.model.createData()
        self.friction = JointFriction(
            damping=robot.damping, coulomb=robot.friction, smoothing=friction_smoothing
        )
        self.disturbance = disturbance
        self.batch = batch
        self.armature = np.asarray(self.model.armature, dtype=float).copy()
        # A second model whose armature carries h * d tau_f / d v, for the
        # linearly implicit treatment of friction (see acceleration()).
        self.implicit_model = self.model.copy()
        self.implicit_data = self.implicit_model.createData()
        self.implicit_h = -1.0
        self.shape = (robot.nv,) if batch is None else (batch, robot.nv)
        self.zero = np.zeros(self.shape)
        self.last_disturbance = self.zero
        self._minus_damping = -self.friction.damping
        self.stops = stops if stops is not None and stops.active else None
        #: The read-only all-False mask that ``last_contact`` is while no stop acts.
        self.no_contact = np.zeros(self.shape, dtype=bool)
        self.no_contact.flags.writeable = False
        self.last_contact = self.no_contact
        self._stop_h = stops.dt if stops is not None else 0.0
        self._stop_model: pin.Model | None = None  # a batch's per-item ABA in contact
        self._stop_data: pin.Data | None = None
        # the solvers, bound once (they run every step)
        fd = forward_dynamics if has_mimic(self.model) else pin.aba  # ABA refuses mimics
        self._fd = fd
        if batch is None:
            self._aba = partial(fd, self.model, self.data)
            self._implicit_aba = partial(fd, self.implicit_model, self.implicit_data)
            self.integrate = partial(pin.integrate, self.model)  # type: ignore[method-assign]
        else:
            robot.require_one_dof()
            self._threads = num_threads
            self._pools: dict[str, Dynamics] = {}  # built on first use: a Data per item each
            self._aba = lambda q, v, tau: self._batch_dynamics("plain").aba(q, v, tau)
            self._implicit_aba = lambda q, v, tau: self._batch_dynamics("implicit").aba(q, v, tau)

    def disturbance_torque(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """tau_d(t, q, v) [N·m], zeros when there is none."""
        if self.disturbance is None:
            return self.zero
        d = np.asarray(self.disturbance(t, q, v), dtype=float)
        return np.broadcast_to(d, self.shape)

    def acceleration(
        self, t: float, q: np.ndarray, v: np.ndarray, tau: np.ndarray, implicit_dt: float = 0.0
    ) -> np.ndarray:
        """Joint acceleration q'' [rad/s²] under the applied torque ``tau``.

        With ``implicit_dt = h > 0`` the friction torque is linearised at v
        and taken at the end of the step, i.e. q'' solves

            (M + h D) q'' = tau - C v - G - tau_f(v) - tau_d,  D = d tau_f / d v,

        which is what one semi-implicit Euler step needs to stay stable with
        stiff friction. ABA solves it directly: h D is added to the armature
        (per item of a batch when D depends on v, i.e. with Coulomb friction).
        """
        rhs = tau if self.disturbance is None else self._minus_disturbance(t, q, v, tau)
        return self._with_stops(q, v, rhs, implicit_dt)

    def bound_acceleration(
        self, implicit_dt: float = 0.0
    ) -> Callable[[float, np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
        """``acceleration(t, q, v, tau, implicit_dt)`` as a function of (t, q, v, tau)
        with what stays fixed during a run looked up once: the same numbers, less work
        per call (what a simulation loop calls every step). Far from every stop, the
        stops cost one cheap test (:meth:`ptpin.joint_stops.JointStops.clear`)."""
        free = self.bound_free_acceleration(implicit_dt)
        if free is None:
            return partial(self.acceleration, implicit_dt=implicit_dt)
        stops, h_stop = self.stops, self._stop_h
        if stops is None:
            return free
        disturbed = self.disturbance is not None

        def acceleration(t: float, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
            if stops.clear(q, v, h_stop):
                return free(t, q, v, tau)
            rhs = self._minus_disturbance(t, q, v, tau) if disturbed else tau
            return self._with_stops(q, v, rhs, implicit_dt)

        return acceleration

    def bound_free_acceleration(
        self, implicit_dt: float = 0.0
    ) -> Callable[[float, np.ndarray, np.ndarray, np.ndarray], np.ndarray] | None:
        """:meth:`bound_acceleration` for states the caller knows to be clear of every
        stop (:meth:`ptpin.joint_stops.JointStops.clear` true; ``last_contact`` is set to
        no contact): the stops' test skipped. ``None`` for a batch or with Coulomb
        friction (no bound form)."""
        fr = self.friction
        if self.batch is not None or fr.has_coulomb:
            return None
        if self.disturbance is None and fr.active and implicit_dt > 0.0:
            return self._bound_damped(implicit_dt)
        stops, no_contact = self.stops, self.no_contact
        disturbed, active, implicit = self.disturbance is not None, fr.active, implicit_dt > 0.0
        minus_d, aba, implicit_aba = self._minus_damping, self._aba, self._implicit_aba
        arm = self.armature + implicit_dt * fr.damping

        def acceleration(t: float, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
            rhs = self._minus_disturbance(t, q, v, tau) if disturbed else tau
            if stops is not None:
                self.last_contact = no_contact
            if not active:
                return aba(q, v, rhs)
            damped = minus_d * v
            damped += rhs
            if not implicit:
                return aba(q, v, damped)
            if self.implicit_h != implicit_dt:
                self._set_implicit_armature(arm, implicit_dt)
            return implicit_aba(q, v, damped)

        return acceleration

    def _bound_damped(
        self, h: float
    ) -> Callable[[float, np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
        """:meth:`bound_free_acceleration` of the common case (no disturbance, damping
        treated implicitly over a step ``h`` > 0): the same operations, its tests decided
        once and ABA called on the implicit model directly."""
        fd, model, data = self._fd, self.implicit_model, self.implicit_data
        minus_d, arm = self._minus_damping, self.armature + h * self.friction.damping
        stops, no_contact = self.stops is not None, self.no_contact

        def acceleration(t: float, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
            if stops:
                self.last_contact = no_contact
            damped = minus_d * v
            damped += tau
            if self.implicit_h != h:
                self._set_implicit_armature(arm, h)
            return fd(model, data, q, v, damped)

        return acceleration

    def _minus_disturbance(
        self, t: float, q: np.ndarray, v: np.ndarray, tau: np.ndarray
    ) -> np.ndarray:
        """tau - tau_d(t, q, v), keeping tau_d as ``last_disturbance``."""
        tau_d = self.disturbance_torque(t, q, v)
        self.last_disturbance = tau_d
        return tau - tau_d

    def _with_stops(
        self, q: np.ndarray, v: np.ndarray, rhs: np.ndarray, implicit_dt: float
    ) -> np.ndarray:
        """q'' for the right-hand side ``rhs`` (tau - tau_d), the stops acting if in contact."""
        stops = self.stops  # hard stops, beside friction (see ptpin.joint_stops)
        if stops is not None and not (self.batch is None and stops.clear(q, v, self._stop_h)):
            tau_s, stop_arm, self.last_contact = stops.torque_and_slope(q, v, self._stop_h)
            if self.last_contact.any():
                if self.batch is None:
                    return self._stopped_aba(q, v, rhs + tau_s, stop_arm, implicit_dt)
                a = self._free_acceleration(q, v, rhs, implicit_dt)
                return self._stopped_items(a, q, v, rhs + tau_s, stop_arm, implicit_dt)
        elif stops is not None:
            self.last_contact = self.no_contact
        return self._free_acceleration(q, v, rhs, implicit_dt)

    def _free_acceleration(
        self, q: np.ndarray, v: np.ndarray, rhs: np.ndarray, implicit_dt: float
    ) -> np.ndarray:
        """q'' with friction (implicit for ``implicit_dt`` > 0) and no stop acting."""
        fr = self.friction
        if not fr.active:
            return self._aba(q, v, rhs)
        if fr.has_coulomb:
            rhs = rhs - fr.torque(v)
            if implicit_dt > 0.0:
                return self._coulomb_aba(q, v, rhs, implicit_dt)
            return self._aba(q, v, rhs)
        damped = self._minus_damping * v
        damped += rhs
        rhs = damped
        if implicit_dt <= 0.0:
            return self._aba(q, v, rhs)
        if implicit_dt != self.implicit_h:
            self._set_implicit_armature(self.armature + implicit_dt * fr.damping, implicit_dt)
        return self._implicit_aba(q, v, rhs)

    def _stopped_aba(
        self, q: np.ndarray, v: np.ndarray, rhs: np.ndarray, stop_arm: np.ndarray, h: float
    ) -> np.ndarray:
        """ABA for a state in contact with a stop: the stop's implicit term (and the
        friction's, with ``h`` > 0) in the armature of this step (one state only)."""
        fr, arm = self.friction, self.armature + stop_arm
        if fr.active:
            rhs = rhs - fr.torque(v)
            if h > 0.0:
                arm = arm + h * fr.slope(v)
        self.implicit_model.armature = arm
        self.implicit_h = -1.0  # the next step sets its own armature again
        return self._fd(self.implicit_model, self.implicit_data, q, v, rhs)

    def _stopped_items(
        self,
        a: np.ndarray,
        q: np.ndarray,
        v: np.ndarray,
        rhs: np.ndarray,
        stop_arm: np.ndarray,
        h: float,
    ) -> np.ndarray:
        """``a`` (the batch's q'' without stops) with the rows of the items in
        contact replaced by their own ABA, as :meth:`_stopped_aba` does for one
        state (on a model of their own: the parallel kernels keep theirs)."""
        if self._stop_model is None:
            self._stop_model = self.model.copy()
            self._stop_data = self._stop_model.createData()
        m, d, fr = self._stop_model, self._stop_data, self.friction
        for b in np.flatnonzero(self.last_contact.any(axis=1)):
            arm, r = self.armature + stop_arm[b], rhs[b]
            if fr.active:
                r = r - fr.torque(v[b])
                if h > 0.0:
                    arm = arm + h * fr.slope(v[b])
            m.armature = arm
            a[b] = self._fd(m, d, q[b], v[b], r)
        return a

    def _set_implicit_armature(self, armature: np.ndarray, h: float) -> None:
        self.implicit_model.armature = armature
        if self.batch is not None:
            self._pools.pop("implicit", None)  # rebuilt with this armature when next used
        self.implicit_h = h

    def _batch_dynamics(self, which: str) -> Dynamics:
        """The batch's parallel kernels on the plain or the implicit model (built once)."""
        dyn = self._pools.get(which)
        if dyn is None:
            model = self.model if which == "plain" else self.implicit_model
            dyn = self._pools[which] = Dynamics(model, batch=self.batch, num_threads=self._threads)
        return dyn

    def _coulomb_aba(self, q: np.ndarray, v: np.ndarray, rhs: np.ndarray, h: float) -> np.ndarray:
        """ABA with the armature + h D(v) of each state (D varies per item and step)."""
        arm = self.armature + h * self.friction.slope(v)
        m, d = self.implicit_model, self.implicit_data
        self.implicit_h = -1.0
        if self.batch is None:
            m.armature = arm
            return self._fd(m, d, q, v, rhs)
        out = np.empty(self.shape)
        for b in range(self.batch):
            m.armature = arm[b]
            out[b] = self._fd(m, d, q[b], v[b], rhs[b])
        return out

    def integrate(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """``pin.integrate(model, q, dq)``, also for a batch (B, nq) of 1-DOF-joint
        configurations: q + dq on revolute and prismatic joints, a rotation of
        (cos, sin) on continuous ones. (For one state, ``pin.integrate`` itself
        is bound here at construction.)"""
        robot = self.robot
        if not robot.has_continuous:
            return q + dq
        cont = robot.continuous
        out = np.empty_like(q)
        out[:, robot.q_linear] = q[:, robot.q_linear] + dq[:, ~cont]
        d = dq[:, cont]
        c, s = np.cos(d), np.sin(d)
        qc, qs = q[:, robot.q_cos], q[:, robot.q_sin]
        out[:, robot.q_cos] = c * qc - s * qs
        out[:, robot.q_sin] = s * qc + c * qs
        return out
