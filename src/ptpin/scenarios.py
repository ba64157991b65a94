"""The seeded scenarios of the fair-comparison protocol, as data
(``/shared/spec/evaluation.md``, "Scenarios").

A :class:`Scenario` says what changes from the nominal run; given a robot, a
seed and a controller factory, :meth:`Scenario.build` makes one
:class:`Cell`: plant, the controller's model, reference, disturbance, start
state, control period and the controller behind its measurement model.

Per seed (:class:`Draws`, from ``numpy.random.default_rng(seed)``, always in
this order and whatever the scenario, so that every controller and every
scenario meets the same numbers for the same seed: common random numbers):

1. per joint u_e ~ U(-1, 1): initial error e(0) = e0 u_e, plus, where the
   scenario sets ``initial_offset``, offset x (+1, -1, +1, ...) (e = q_d - q);
2. per joint a ~ U(0.5, 1.5): disturbance amplitude factor;
3. per joint phi ~ U(0, 2 pi): disturbance phase [rad];
4. one integer: the seed of the measurement-noise stream.

The disturbance is tau_d = a A sin(pi t + phi) + 0.4 a A per joint [N·m],
A = :func:`~ptpin.tracking.default_disturbance_amplitude` (it stands on the
left of the plant's equation (1)).

The scenarios where a barrier should matter (``evaluation.md``, "Where the
barrier should matter"): ``step-disturbance`` (a step of a A per joint at
:data:`EVENT_TIME` = T + 0.5 s), ``impulse`` (a 20 ms pulse of 5 a A per
joint then) and ``low-bandwidth`` (every tunable controller at 10 rad/s,
the sinusoidal disturbance and the 20 % payload together); the step's and
the pulse's amplitude carry the seed's factor a like the sinusoid's.
``tight-bound`` is ``disturbance`` with eta_T set to ``bound_scale`` (1.5) x the
max error after T that computed torque + ESO at the comparison's bandwidth
leaves under ``disturbance`` (the worst joint, the max over the seeds): a
comparison calibrates it once per robot (:func:`ptpin.evaluation.evaluate`)
and runs the scenario with the resolved bound in ``eta_T``.

Departures from the protocol's table, stated: ``initial-error`` adds the
alternating 0.1 rad to the per-seed U(+-0.02) draw (set ``e0=0`` for the
literal, seed-independent start). ``mujoco-plant`` (:data:`MUJOCO_PLANT`,
the same robot stepped by MuJoCo through ``Simulator(plant="mujoco")``) is in
:data:`SCENARIOS` where the ``mujoco`` package is installed (the ``sim``
extra); otherwise it is left out and :data:`SKIPPED` says so in one line.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ._validation import check_real
from .errors import ConfigurationError, UnknownNameError
from .measurement import Delayed, Noisy
from .model_error import gravity_effort_limits, with_effort_limits, with_payload
from .plant import PhasedSinusoid, StepDisturbance
from .result import SimulationResult
from .robot import Robot
from .simulator import Simulator
from .tracking import default_disturbance_amplitude, default_reference, start_configuration
from .trajectories import Sinusoid, Trajectory

__all__ = [
    "CALIBRATION",
    "MUJOCO_PLANT",
    "PROTOCOL_SCENARIOS",
    "SCENARIOS",
    "SKIPPED",
    "Cell",
    "ControllerFactory",
    "Draws",
    "PhasedSinusoid",
    "Scenario",
    "default_scenarios",
    "get_scenario",
    "without_friction",
]

#: (the controller's model, control period [s]) -> a controller.
ControllerFactory = Callable[[Robot, float], Any]

#: Disturbance frequency [rad/s] of the protocol: sin(pi t + phi).
DISTURBANCE_OMEGA = math.pi

#: When the step and impulse scenarios' disturbance starts [s]: T + 0.5 s, T = 1 s.
EVENT_TIME = 1.5


@dataclass(frozen=True)
class Draws:
    """The random numbers of one seed (module doc).

    Attributes:
        unit_error: u_e per joint, in [-1, 1].
        amplitude: Disturbance amplitude factor per joint, in [0.5, 1.5].
        phase: Disturbance phase per joint [rad], in [0, 2 pi].
        noise_seed: Seed of the measurement-noise stream.
    """

    unit_error: np.ndarray
    amplitude: np.ndarray
    phase: np.ndarray
    noise_seed: int

    @classmethod
    def of(cls, seed: int, nv: int) -> Draws:
        """The draws of ``seed`` for a robot of ``nv`` joints."""
        if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
            raise ConfigurationError(f"scenario seed must be an integer >= 0, got {seed!r}")
        rng = np.random.default_rng(int(seed))
        unit = rng.uniform(-1.0, 1.0, nv)
        amp = rng.uniform(0.5, 1.5, nv)
        phase = rng.uniform(0.0, 2.0 * math.pi, nv)
        return cls(unit, amp, phase, int(rng.integers(2**31)))


@dataclass(frozen=True)
class Cell:
    """One run set up: plain data, and :meth:`run` to simulate it.

    Attributes:
        scenario: The scenario's name.
        seed: The seed.
        plant: The simulated robot.
        model: The controller's model.
        reference: The reference trajectory.
        disturbance: tau_d(t, q, v) or None.
        q0: Start configuration [nq].
        dt: Physics step [s].
        control_dt: Control period [s].
        duration: Simulated time [s].
        controller: The controller behind its measurement model.
        plant_engine: ``"pinocchio"`` or ``"mujoco"``.
    """

    scenario: str
    seed: int
    plant: Robot
    model: Robot
    reference: Trajectory
    disturbance: Any
    q0: np.ndarray
    dt: float
    control_dt: float
    duration: float
    controller: Any
    plant_engine: str = "pinocchio"

    def run(self) -> SimulationResult:
        """Simulate the cell (raises SimulationDivergedError if it diverges)."""
        sim = Simulator(self.plant, dt=self.dt, plant=self.plant_engine)
        return sim.run(
            self.controller,
            self.reference,
            self.duration,
            q0=self.q0,
            disturbance=self.disturbance,
            control_dt=self.control_dt,
        )


def without_friction(robot: Robot) -> Robot:
    """The robot with no URDF damping or friction (a model that does not know them)."""
    model = robot.model.copy()
    model.damping = np.zeros(model.nv)
    model.friction = np.zeros(model.nv)
    return dataclasses.replace(robot, name=f"{robot.name}-frictionless", model=model)


def _faster(ref: Sinusoid, speedup: float) -> Sinusoid:
    if speedup == 1.0:
        return ref
    return Sinusoid(
        amplitude=ref.amplitude,
        frequency=np.asarray(ref.frequency) * speedup,
        phase=ref.phase,
        offset=ref.offset,
    )


@dataclass(frozen=True, kw_only=True)
class Scenario:
    """What changes from the nominal run (module doc for the seeded draws).

    Attributes:
        name: Scenario name.
        disturbance: Apply the protocol's seeded sinusoidal disturbance.
        payload_fraction: Payload at the end effector (plant only), as a
            fraction of the robot's mass.
        speedup: Time scaling of the default reference (2 = twice as fast).
        gravity_margin: If set, effort limits of plant and model = (1 + margin)
            x max |G(q_d(t))| + 5 % of the URDF limit (:func:`~ptpin.model_error.gravity_effort_limits`).
        sigma_q: Position measurement noise [rad].
        sigma_v: Velocity measurement noise [rad/s].
        control_dt: Control period [s]; None: the physics step.
        latency: Measurement delay in control steps.
        e0: Half-width of the per-seed initial error U(+-e0) [rad].
        initial_offset: Initial error added with alternating sign [rad].
        friction_error: The controller's model has no URDF damping or friction.
        plant: ``"pinocchio"`` or ``"mujoco"`` (needs a Simulator that has it).
        step: A torque step of this many times the protocol's amplitude a A per
            joint (the seeded a, module doc) from ``event_time`` on; 0: none.
        pulse: A rectangular torque pulse of this many times a A per joint,
            ``pulse_width`` long, at ``event_time``; 0: none.
        pulse_width: The pulse's duration [s].
        event_time: When the step or pulse starts [s]: T + 0.5 s of the
            comparison's T = 1 s by default.
        bandwidth: Every tunable controller runs at this omega [rad/s] in this
            scenario, whatever the comparison's matching; None: the matched one.
        bound_scale: The final bound eta_T of this scenario is this many times the
            max error after T of the calibration (module doc); None: the default eta_T.
        eta_T: The resolved final bound [rad] of a ``bound_scale`` scenario (set by
            the comparison's calibration; every prescribed-time controller runs
            with it and every run is scored against it); None: not resolved.
    """

    name: str
    disturbance: bool = False
    payload_fraction: float = 0.0
    speedup: float = 1.0
    gravity_margin: float | None = None
    sigma_q: float = 0.0
    sigma_v: float = 0.0
    control_dt: float | None = None
    latency: int = 0
    e0: float = 0.02
    initial_offset: float = 0.0
    friction_error: bool = False
    plant: str = "pinocchio"
    step: float = 0.0
    pulse: float = 0.0
    pulse_width: float = 0.02
    event_time: float = EVENT_TIME
    bandwidth: float | None = None
    bound_scale: float | None = None
    eta_T: float | None = None

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "payload_fraction", check_real("payload_fraction", self.payload_fraction, ge=0))
        s(self, "speedup", check_real("speedup", self.speedup, gt=0))
        if self.gravity_margin is not None:
            s(self, "gravity_margin", check_real("gravity_margin", self.gravity_margin, ge=0))
        s(self, "sigma_q", check_real("sigma_q", self.sigma_q, ge=0, unit="rad"))
        s(self, "sigma_v", check_real("sigma_v", self.sigma_v, ge=0, unit="rad/s"))
        if self.control_dt is not None:
            s(self, "control_dt", check_real("control_dt", self.control_dt, gt=0, unit="s"))
        if not isinstance(self.latency, int) or isinstance(self.latency, bool) or self.latency < 0:
            raise ConfigurationError(
                f"latency must be an integer >= 0 [steps], got {self.latency!r}"
            )
        s(self, "e0", check_real("e0", self.e0, ge=0, unit="rad"))
        s(
            self,
            "initial_offset",
            check_real("initial_offset", self.initial_offset, ge=0, unit="rad"),
        )
        if self.plant not in ("pinocchio", "mujoco"):
            raise UnknownNameError("plant", str(self.plant), ("pinocchio", "mujoco"))
        s(self, "step", check_real("step", self.step, ge=0))
        s(self, "pulse", check_real("pulse", self.pulse, ge=0))
        s(self, "pulse_width", check_real("pulse_width", self.pulse_width, gt=0, unit="s"))
        s(self, "event_time", check_real("event_time", self.event_time, ge=0, unit="s"))
        if self.bandwidth is not None:
            s(self, "bandwidth", check_real("bandwidth", self.bandwidth, gt=0, unit="rad/s"))
        if self.bound_scale is not None:
            s(self, "bound_scale", check_real("bound_scale", self.bound_scale, gt=0))
        if self.eta_T is not None:
            s(self, "eta_T", check_real("eta_T", self.eta_T, gt=0, unit="rad"))
        kinds = [k for k in ("disturbance", "step", "pulse") if getattr(self, k)]
        if len(kinds) > 1:
            raise ConfigurationError(
                f"scenario {self.name!r}: one disturbance at a time (disturbance, step or "
                f"pulse), got {', '.join(kinds)}"
            )

    def with_(self, **changes: Any) -> Scenario:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def initial_error(self, draws: Draws) -> np.ndarray:
        """e(0) = q_d(0) - q(0) per joint [rad]."""
        signs = np.where(np.arange(draws.unit_error.size) % 2 == 0, 1.0, -1.0)
        return self.e0 * draws.unit_error + self.initial_offset * signs

    def robots(self, robot: Robot, reference: Trajectory, duration: float) -> tuple[Robot, Robot]:
        """(plant, the controller's model) for this scenario."""
        model = robot
        if self.gravity_margin is not None:
            limits = gravity_effort_limits(robot, reference, duration, self.gravity_margin)
            model = with_effort_limits(robot, limits)
        plant = model
        if self.payload_fraction:
            plant = with_payload(plant, self.payload_fraction * robot.total_mass)
        if self.friction_error:
            model = without_friction(model)
        return plant, model

    def disturbance_of(self, robot: Robot, draws: Draws) -> PhasedSinusoid | StepDisturbance | None:
        """The seeded disturbance, or None."""
        amp = default_disturbance_amplitude(robot) * draws.amplitude
        if self.step:
            return StepDisturbance(self.step * amp, self.event_time)
        if self.pulse:
            return StepDisturbance(self.pulse * amp, self.event_time, self.pulse_width)
        if not self.disturbance:
            return None
        return PhasedSinusoid(amp, DISTURBANCE_OMEGA, draws.phase, 0.4 * amp)

    def build(
        self,
        robot: Robot,
        seed: int,
        factory: ControllerFactory,
        *,
        dt: float = 1e-3,
        duration: float = 5.0,
    ) -> Cell:
        """The cell of this scenario for ``robot``, ``seed`` and a controller factory."""
        draws = Draws.of(seed, robot.nv)
        q_start = start_configuration(robot)
        reference = _faster(default_reference(robot, q_start=q_start), self.speedup)
        plant, model = self.robots(robot, reference, duration)
        theta0 = np.asarray(reference(0.0).q) - self.initial_error(draws)
        control_dt = dt if self.control_dt is None else self.control_dt
        controller = factory(model, control_dt)
        if self.sigma_q or self.sigma_v:
            controller = Noisy(
                controller, model, sigma_q=self.sigma_q, sigma_v=self.sigma_v, seed=draws.noise_seed
            )
        if self.latency:
            controller = Delayed(controller, self.latency)
        return Cell(
            scenario=self.name,
            seed=int(seed),
            plant=plant,
            model=model,
            reference=reference,
            disturbance=self.disturbance_of(robot, draws),
            q0=robot.configuration(theta0),
            dt=dt,
            control_dt=control_dt,
            duration=duration,
            controller=controller,
            plant_engine=self.plant,
        )


#: The protocol's scenarios, in its order.
PROTOCOL_SCENARIOS: tuple[Scenario, ...] = (
    Scenario(name="nominal"),
    Scenario(name="disturbance", disturbance=True),
    Scenario(name="payload", payload_fraction=0.2),
    Scenario(name="effort-limited", speedup=2.0, gravity_margin=0.2),
    Scenario(name="noise", sigma_q=1e-4, sigma_v=1e-3),
    Scenario(name="slow-rate-2ms", control_dt=2e-3),
    Scenario(name="slow-rate-4ms", control_dt=4e-3),
    Scenario(name="latency-1", latency=1),
    Scenario(name="latency-2", latency=2),
    Scenario(name="initial-error", initial_offset=0.1),
    Scenario(name="friction-error", friction_error=True),
    Scenario(name="step-disturbance", step=1.0),
    Scenario(name="impulse", pulse=5.0, pulse_width=0.02),
    Scenario(name="tight-bound", disturbance=True, bound_scale=1.5),
    Scenario(name="low-bandwidth", disturbance=True, payload_fraction=0.2, bandwidth=10.0),
)
#: The scenario a ``bound_scale`` calibration runs, and the controller it runs
#: (``evaluation.md``: computed torque + ESO at the same bandwidth).
CALIBRATION = ("disturbance", "computed-torque-eso")

#: The same robot simulated by MuJoCo (needs ``Simulator(plant="mujoco")``).
MUJOCO_PLANT = Scenario(name="mujoco-plant", plant="mujoco")


def default_scenarios(mujoco: bool) -> tuple[tuple[Scenario, ...], tuple[str, ...]]:
    """(the scenarios a full comparison runs, one-line notes on those left out):
    :data:`PROTOCOL_SCENARIOS`, then :data:`MUJOCO_PLANT` if ``mujoco`` (installed)."""
    if mujoco:
        return (*PROTOCOL_SCENARIOS, MUJOCO_PLANT), ()
    note = "mujoco-plant: skipped, the mujoco package is not installed (pip install 'ptpin[sim]')"
    return PROTOCOL_SCENARIOS, (note,)


#: The scenarios of a full comparison, and why any of the protocol's is left out.
SCENARIOS, SKIPPED = default_scenarios(importlib.util.find_spec("mujoco") is not None)


def get_scenario(name: str) -> Scenario:
    """A scenario of :data:`PROTOCOL_SCENARIOS` or :data:`MUJOCO_PLANT` by name."""
    known = (*PROTOCOL_SCENARIOS, MUJOCO_PLANT)
    for sc in known:
        if sc.name == name:
            return sc
    raise UnknownNameError("scenario", name, [s.name for s in known])
