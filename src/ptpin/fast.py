"""The compiled closed loop: the built-in controllers and the simulator in C++.

:class:`~ptpin.simulator.Simulator` and :class:`~ptpin.batch.BatchSimulator`
run their loop here (``backend="auto"``, the default, when the kernel is
already built and supports the run; ``backend="compiled"`` to require it)
with the same arithmetic as their Python loops, on Pinocchio's C++ API, so
that a step costs a few ``pin.aba`` calls instead of some forty numpy
operations. Results equal the Python ones to floating-point tolerance
(``tests/test_fast*.py``): the same log (:class:`~ptpin.result.SimulationResult`,
with the controller's compiled internals), the same scores
(:data:`ptpin.scores.SCHEMA`, streaming metrics) and the same divergence
semantics (a single run raises
:class:`~ptpin.errors.SimulationDivergedError` with the log so far; a batch
item keeps its state at divergence and is no longer scored).

Supported (:func:`unsupported` names what is not):

- every built-in controller that :mod:`ptpin._fast.controller_layouts` packs
  (its C++ twin in ``_fast/controllers.cpp``), also wrapped with the arrival and
  the governor (:func:`~ptpin.composition.with_parts`: the composed kind); a
  user's own controller or an unsupported option runs in Python;
- the measurement models :class:`~ptpin.measurement.Noisy` and
  :class:`~ptpin.measurement.Delayed`, nested either way, in single runs (the
  noise drawn in Python by the wrapper's own stream, so runs equal the Python
  ones; a batch has no measurement wrappers); another wrapper runs in Python;
- every reference: it is sampled in Python at the control instants
  (``sample_many``, vectorised for the built-in trajectories) into a table;
- no disturbance, a sinusoidal one (:class:`~ptpin.plant.SinusoidalDisturbance`,
  :class:`~ptpin.plant.PhasedSinusoid`: parameters, per item in a batch)
  or any marked ``time_only = True`` (sampled at the physics instants, e.g.
  :class:`~ptpin.plant.StepDisturbance`); one that may read (q, v) runs in Python;
- the Pinocchio plant with semi-implicit Euler: effort saturation, URDF
  damping and Coulomb friction (also in batches), armature, the hard stops of
  :mod:`ptpin.joint_stops`, mimic joints, continuous joints; a control period
  that is a multiple of the physics step (zero-order hold), ``log_every``.
  Not compiled: RK4, the MuJoCo plant, live views (``on_sample``), batch logs.

The kernel is compiled on first use or by ``ptpin kernel build`` (under a
minute with g++) into ``$PTPIN_CACHE`` (default ``~/.cache/ptpin``) and reused;
it needs a C++17 compiler and the Eigen headers (the ``fast`` extra).
:func:`available` says whether it can be built here, :func:`is_built` whether
it is; :mod:`ptpin._fast.compiler` has the build, the cache and its key, and
:mod:`ptpin._fast.loop` the runs.

Every block of numbers that crosses into the kernel has one definition
(:mod:`ptpin._fast.schema`: ``plant_layouts``, ``controller_layouts``), and
the C entries' ctypes signatures come from one table
(:data:`ptpin._fast.compiler.SIGNATURES`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ._fast.compiler import NOT_BUILT, available, build, is_built, status
from ._fast.controller_layouts import INTERNALS as _LAW_INTERNALS
from ._fast.loop import (
    CompiledRun,
    loop_line,
    loop_notice,
    plant_step,
    run_batch_loop,
    run_loop,
    unsupported,
)
from .joint_friction import SMOOTHING
from .result import SimulationResult
from .robot import Robot

__all__ = [
    "INTERNALS",
    "NOT_BUILT",
    "CompiledRun",
    "available",
    "build",
    "is_built",
    "loop_line",
    "loop_notice",
    "plant_step",
    "run_batch_loop",
    "run_loop",
    "simulate",
    "simulate_batch",
    "status",
    "unsupported",
]

#: Internals the compiled prescribed-time law logs (the keys of its report()).
INTERNALS: tuple[str, ...] = _LAW_INTERNALS["ptc"]


def simulate(
    plant: Robot,
    controller: Any,
    reference: Any,
    duration: float,
    *,
    q0: np.ndarray | None = None,
    v0: np.ndarray | None = None,
    disturbance: Any = None,
    saturate: bool = True,
    friction_smoothing: float = SMOOTHING,
    max_velocity: float = 1e3,
    dt: float | None = None,
    control_dt: float | None = None,
    stops: Any = True,
    log_every: int = 1,
) -> SimulationResult:
    """Run the closed loop compiled: ``Simulator(plant, dt=..., saturate=...,
    stops=..., backend="compiled").run(controller, reference, duration, ...)``.

    ``dt`` (the physics step) defaults to the controller's control period;
    the other arguments mean what they mean for :class:`~ptpin.simulator.Simulator`
    and its ``run``.

    Raises:
        ConfigurationError: Something the compiled loop does not run (named).
        SimulationDivergedError: As the Python simulator, with the log so far.
    """
    from .simulator import Simulator

    if dt is None:
        dt = getattr(controller, "control_dt", None) or 1e-3
    sim = Simulator(
        plant, dt=dt, saturate=saturate, friction_smoothing=friction_smoothing,
        max_velocity=max_velocity, stops=stops, backend="compiled",
    )  # fmt: skip
    return sim.run(
        controller, reference, duration, q0=q0, v0=v0, disturbance=disturbance,
        control_dt=control_dt, log_every=log_every,
    )  # fmt: skip


def simulate_batch(
    plant: Robot,
    controller: Any,
    reference: Any,
    duration: float,
    *,
    q0: np.ndarray | None = None,
    v0: np.ndarray | None = None,
    disturbance: Any = None,
    T: float | None = None,
    saturate: bool = True,
    friction_smoothing: float = SMOOTHING,
    max_velocity: float = 1e3,
    num_threads: int | None = None,
    stops: Any = True,
) -> Any:
    """B runs at once, compiled: ``BatchSimulator(plant, B, ..., backend="compiled").run(...)``.

    The controller is built with ``batch=B``; reference and disturbance
    parameters may have shape (B, n). Items run in parallel (OpenMP, one
    item per thread at a time). Returns a :class:`~ptpin.batch.BatchResult`
    (without a log), equal to the numpy batch's.
    """
    from .batch import BatchSimulator

    sim = BatchSimulator(
        plant, controller.batch, dt=getattr(controller, "control_dt", None) or 1e-3,
        saturate=saturate, num_threads=num_threads, max_velocity=max_velocity,
        friction_smoothing=friction_smoothing, stops=stops, backend="compiled",
    )  # fmt: skip
    return sim.run(controller, reference, duration, q0=q0, v0=v0, disturbance=disturbance, T=T)
