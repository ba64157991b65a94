"""Fixed-step integrators of the plant, on the robot's configuration manifold.

Configurations advance with ``pin.integrate`` (continuous joints have
nq = 2, nv = 1), velocities as plain vectors. The torque is held constant
over a step (zero-order hold). The same step advances one state (arrays of
shape (n,)) or a batch ((B, n)): the plant (:class:`~ptpin.plant.Plant`,
built with ``batch=B``) does the dynamics and the integration of either.

- ``"euler"``: semi-implicit (symplectic) Euler, order 1. v is updated
  first, then q with the new v; the joint friction is treated linearly
  implicitly (see :meth:`ptpin.plant.Plant.acceleration`), so stiff dry
  friction cannot destabilise it.
- ``"rk4"``: classical Runge-Kutta of order 4; each stage configuration is
  ``integrate(q, c h v_stage)`` and the update is the weighted tangent sum,
  which is exact RK4 on vector spaces and on the commutative SO(2) of
  continuous joints.

A run steps through :meth:`Integrator.stepper` (or
:meth:`Integrator.checked_stepper`, which also tells whether |v_next| stays
under a speed: the simulator's divergence test).

New integrators subclass :class:`Integrator` and are added with
:func:`register_integrator`.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable

import numpy as np

from .errors import UnknownNameError
from .joint_stops import CLEAR_SPEED
from .plant import Plant

__all__ = [
    "RK4",
    "CheckedStepper",
    "Integrator",
    "SemiImplicitEuler",
    "Stepper",
    "checked",
    "get_integrator",
    "register_integrator",
]

_State = tuple[np.ndarray, np.ndarray, np.ndarray]
#: One step of a run: (t, q, v, tau) -> (q_next, v_next, a0).
Stepper = Callable[[float, np.ndarray, np.ndarray, np.ndarray], _State]
_Checked = tuple[np.ndarray, np.ndarray, np.ndarray, bool]
#: A step that also tells whether |v_next| <= a speed: (t, q, v, tau) -> (q_next, v_next, a0, ok).
CheckedStepper = Callable[[float, np.ndarray, np.ndarray, np.ndarray], _Checked]


class Integrator(ABC):
    """One fixed step of the plant dynamics.

    Attributes:
        name: Registry name.
        order: Global order of accuracy.
    """

    name: str = ""
    order: int = 0

    @abstractmethod
    def step(
        self, plant: Plant, t: float, q: np.ndarray, v: np.ndarray, tau: np.ndarray, dt: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance (q, v) by ``dt`` under torque ``tau``.

        Returns:
            (q_next, v_next, a0) where a0 is the acceleration at the start of
            the step (what the simulator logs at time t).
        """

    def stepper(self, plant: Plant, dt: float) -> Stepper:
        """``step`` bound to one plant and step for a run: ``stepper(t, q, v, tau)``
        returns what ``step(plant, t, q, v, tau, dt)`` does (the built-in integrators
        look up the plant's fixed parts once, :meth:`ptpin.plant.Plant.bound_acceleration`)."""
        step = self.step
        return lambda t, q, v, tau: step(plant, t, q, v, tau, dt)

    def checked_stepper(self, plant: Plant, dt: float, max_speed: float) -> CheckedStepper:
        """:meth:`stepper` whose step also returns whether |v_next| (2-norm) <= ``max_speed``
        [rad/s] (``False`` for a NaN): what a simulation's divergence test needs.
        Semi-implicit Euler computes |v_next| anyway (for its stop test) and returns it."""
        return checked(self.stepper(plant, dt), max_speed)

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class SemiImplicitEuler(Integrator):
    """v' = v + h a(q, v);  q' = integrate(q, h v'). Order 1, symplectic."""

    name = "euler"
    order = 1

    def step(self, plant, t, q, v, tau, dt):  # type: ignore[override]
        a = plant.acceleration(t, q, v, tau, dt)
        v_next = dt * a
        v_next += v
        return plant.integrate(q, dt * v_next), v_next, a

    def stepper(self, plant: Plant, dt: float) -> Stepper:
        """``step`` bound to ``plant`` and ``dt`` (:meth:`checked_stepper` without the
        speed test)."""
        checked = self.checked_stepper(plant, dt, math.inf)
        return lambda t, q, v, tau: checked(t, q, v, tau)[:3]

    def checked_stepper(self, plant: Plant, dt: float, max_speed: float) -> CheckedStepper:
        """``step`` bound to ``plant`` and ``dt``, also telling whether |v_next| <=
        ``max_speed``. Along a run (each call given the q and v it returned last, not
        changed in place) the stops' test is skipped while a lower bound of
        :meth:`ptpin.joint_stops.JointStops.slack` stays positive: q moves by
        dt |v_next| at most per step, so the bound drops by that (rounding
        allowed for) and the exact slack is taken again only when it runs out.
        |v_next| is computed once, for the speed test and the next step's stop test."""
        acceleration, integrate = plant.bound_acceleration(dt), plant.integrate
        free, stops = plant.bound_free_acceleration(dt), plant.stops
        if free is None or stops is None:
            return _euler(acceleration, integrate, dt, max_speed)
        reach = dt * (1.0 + 1e-9)  # |dq_j| <= dt |v| in exact arithmetic; rounding allowed
        slack_of, hypot = stops.slack, math.hypot
        last, slack = None, -1.0  # the q returned last, and a lower bound of its slack
        last_v, last_speed = None, 0.0  # the v returned last, and its 2-norm

        def step(t: float, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> _Checked:
            nonlocal last, slack, last_v, last_speed
            speed = last_speed if v is last_v else hypot(*v.tolist())  # |v|
            if speed < CLEAR_SPEED:  # then clear(q, v) is slack(q) > 0 (False for NaN)
                s = slack - reach * speed - 1e-9 if q is last else -1.0
                slack = s if s > 0.0 else slack_of(q)
                a = free(t, q, v, tau) if slack > 0.0 else acceleration(t, q, v, tau)
            else:
                slack = -1.0
                a = acceleration(t, q, v, tau)
            v_next = dt * a  # the operations of step(), in its order
            v_next += v
            last = integrate(q, dt * v_next)
            last_v, last_speed = v_next, hypot(*v_next.tolist())
            return last, v_next, a, last_speed <= max_speed

        return step


def checked(step: Stepper, max_speed: float) -> CheckedStepper:
    """``step`` whose result also tells whether |v_next| (2-norm) <= ``max_speed``
    (``False`` for a NaN)."""
    hypot = math.hypot

    def checked_step(t: float, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> _Checked:
        q_next, v_next, a = step(t, q, v, tau)
        return q_next, v_next, a, hypot(*v_next.tolist()) <= max_speed

    return checked_step


def _euler(
    acceleration: Callable[..., np.ndarray], integrate: Callable, dt: float, max_speed: float
) -> CheckedStepper:
    """Semi-implicit Euler with a bound ``acceleration(t, q, v, tau)``, checked."""
    hypot = math.hypot

    def step(t: float, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> _Checked:
        a = acceleration(t, q, v, tau)  # the operations of SemiImplicitEuler.step, in order
        v_next = dt * a
        v_next += v
        return integrate(q, dt * v_next), v_next, a, hypot(*v_next.tolist()) <= max_speed

    return step


class RK4(Integrator):
    """Classical fourth-order Runge-Kutta on (q, v). Order 4."""

    name = "rk4"
    order = 4

    def step(self, plant, t, q, v, tau, dt):  # type: ignore[override]
        return _rk4(plant, plant.acceleration, t, q, v, tau, dt)

    def stepper(self, plant: Plant, dt: float) -> Stepper:
        acceleration = plant.bound_acceleration(0.0)
        return lambda t, q, v, tau: _rk4(plant, acceleration, t, q, v, tau, dt)


def _rk4(
    plant: Plant,
    acceleration: Callable[..., np.ndarray],
    t: float,
    q: np.ndarray,
    v: np.ndarray,
    tau: np.ndarray,
    dt: float,
) -> _State:
    """One RK4 step of ``plant`` with its ``acceleration(t, q, v, tau)``."""
    integrate = plant.integrate
    h2 = 0.5 * dt
    a1 = acceleration(t, q, v, tau)
    tau_d0 = plant.last_disturbance  # the disturbance at the sample, kept for the log
    v2 = v + h2 * a1
    q2 = integrate(q, h2 * v)
    a2 = acceleration(t + h2, q2, v2, tau)
    v3 = v + h2 * a2
    q3 = integrate(q, h2 * v2)
    a3 = acceleration(t + h2, q3, v3, tau)
    v4 = v + dt * a3
    q4 = integrate(q, dt * v3)
    a4 = acceleration(t + dt, q4, v4, tau)
    dq = (dt / 6.0) * (v + 2.0 * v2 + 2.0 * v3 + v4)
    v_next = v + (dt / 6.0) * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
    plant.last_disturbance = tau_d0
    return integrate(q, dq), v_next, a1


_REGISTRY: dict[str, Integrator] = {}


def register_integrator(integrator: Integrator) -> None:
    """Make ``integrator`` available by its ``name``."""
    _REGISTRY[integrator.name] = integrator


def get_integrator(integrator: str | Integrator) -> Integrator:
    """An integrator by name (``"euler"``, ``"rk4"``) or the object itself.

    Raises:
        UnknownNameError: The name is not registered; the message lists the valid ones.
    """
    if isinstance(integrator, Integrator):
        return integrator
    try:
        return _REGISTRY[integrator]
    except KeyError:
        raise UnknownNameError("integrator", str(integrator), sorted(_REGISTRY)) from None


register_integrator(SemiImplicitEuler())
register_integrator(RK4())
