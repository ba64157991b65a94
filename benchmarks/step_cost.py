"""Cost of one closed-loop step against one bare ``pin.aba`` call, same process.

Records (one JSON line each with ``--json``; keys ``backend``, ``controller``,
``reference``, ``us_per_step``, ``ratio`` = us_per_step / bare ``pin.aba``):

- ``compiled`` / every built-in controller (``ptpin.tracking.CONTROLLERS``) the
  kernel runs x every built-in reference (sinusoid, quintic, minimum-jerk,
  spline): controller + simulator in C++ (``ptpin.fast``, hard stops on, the
  reference sampled in Python before the run and counted in the step), when
  the kernel can be built;
- ``python`` / ``ptc``: the same through the Python ``Simulator`` (semi-implicit
  Euler, URDF damping, effort saturation, logging of every sample and of the
  controller's internals);
- ``hand-loop`` / ``computed-torque``: the loop a Pinocchio user writes by
  hand: the same reference object sampled, tau = M (a_d + Kp e + Kd e') + nle
  (``crba`` + ``nle``), ``aba``, semi-implicit Euler with ``integrate``, q and
  tau kept in preallocated arrays;
- ``python`` / ``user-computed-torque``: that same controller written as a
  user's object (``reset``/``step``) run by the Python ``Simulator`` with full
  logging, its plant's URDF damping and saturation; with ``ratio_to_hand_loop``
  (target <= 1.3);
- with ``--compositions``, ``compiled`` / ``ptc+<part>`` (sinusoid): the compiled
  ``ptc`` with one part changed (:data:`COMPOSITIONS`: the arrival off, the
  governor off, the PD law, the PD law on the observer's states, no observer, the
  PTESO matched at 50 rad/s), and ``compiled`` / ``<baseline>+arrival+governor``
  (sinusoid): every compiled baseline wrapped with the arrival and the governor
  (:func:`ptpin.composition.with_parts`, the compiled kind ``composed``).

Targets (``target_ratio``, issue 21): compiled ``ptc`` <= 2 bare ``pin.aba``,
every other compiled composition (the baselines and the ``ptc+<part>``) <= 2.5.

Panda 7-DOF, 1 kHz, the default reference of ``ptpin track`` (a sinusoid).
The cases run interleaved, best of ``--repeats`` each (a shared machine's
load moves all of them together), each timed call right after an untimed one of
the same case (``--cold``: without it; then the first compiled case after the
Python loops pays for the page faults of its log landing on the memory they
returned to the system, see docs/benchmarks.md). ``step_instructions.py``
counts the same cases' instructions (no noise).

    python benchmarks/step_cost.py [--robot panda] [--steps 3000] [--repeats 9] [--json]
        [--no-compiled]  (the Python and hand-loop records only) [--compositions] [--cold]
"""

from __future__ import annotations

import argparse

import numpy as np
import pinocchio as pin
from _common import emit, interleaved_best, panda_case

import ptpin
from ptpin import fast

KP, KD = 400.0, 40.0  # computed torque at 20 rad/s, critically damped


def _compositions() -> dict[str, dict]:
    from ptpin.observer import NoObserverParams, pteso_from_bandwidth

    return {
        "arrival-off": {"arrival": False},
        "governor-off": {"governor": False},
        "law-pd": {"law": "pd"},
        "pd-observer": {"law": "pd-observer"},
        "observer-none": {"observer": NoObserverParams()},
        "observer-pteso": {"observer": pteso_from_bandwidth(50.0, 4.0)},
    }


#: The parts changed in the ``--compositions`` cases: make_controller("ptc", **parts).
COMPOSITIONS = _compositions()
#: Largest ratio to bare ``pin.aba`` per compiled controller (others: ``TARGET_OTHER``).
TARGETS = {"ptc": 2.0}
TARGET_OTHER = 2.5


class UserComputedTorque:
    """What a user writes: computed torque with crba + nle, no ptpin base class."""

    def __init__(self, robot: ptpin.Robot) -> None:
        self.model = robot.model.copy()
        self.data = self.model.createData()

    def reset(self, t, q, v):
        pass

    def step(self, t, q, v, ref):
        M = pin.crba(self.model, self.data, q)
        b = pin.nle(self.model, self.data, q, v)
        return M @ (ref.a + KP * (ref.q - q) + KD * (ref.v - v)) + b


def hand_loop(robot, q0, ref, n: int, dt: float) -> None:
    """The computed-torque loop written by hand (see the module doc)."""
    m = robot.model.copy()
    d = m.createData()
    q, v = q0.copy(), np.zeros(robot.nv)
    log_q, log_tau = np.empty((n, robot.nq)), np.empty((n, robot.nv))
    for k in range(n):
        r = ref(k * dt)
        M = pin.crba(m, d, q)
        b = pin.nle(m, d, q, v)
        tau = M @ (r.a + KP * (r.q - q) + KD * (r.v - v)) + b
        a = pin.aba(m, d, q, v, tau)
        v = v + dt * a
        q = pin.integrate(m, q, dt * v)
        log_q[k], log_tau[k] = q, tau


def bare_aba(robot, n: int) -> None:
    """n bare ``pin.aba`` calls at the start pose (the baseline of ``ratio``)."""
    m, d = robot.model, robot.model.createData()
    q, v, tau = robot.q0.copy(), np.zeros(robot.nv), np.zeros(robot.nv)
    for _ in range(n):
        pin.aba(m, d, q, v, tau)


def references(robot, q0, ref, duration: float) -> dict[str, object]:
    """The built-in references of the compiled cases (each over the whole run)."""
    from ptpin.trajectories import MinimumJerk, Quintic, Spline

    theta = robot.joint_positions(q0)
    half = 0.5 * duration
    times = np.linspace(0.0, duration, 6)
    wave = theta + 0.2 * np.sin(np.outer(times, np.ones(robot.nv)) * 3.0)
    return {
        "sinusoid": ref,
        "quintic": Quintic(theta, theta + 0.2, duration=half),
        "minimum-jerk": MinimumJerk(np.array([theta, theta + 0.2, theta]), [half, half]),
        "spline": Spline(times, wave),
    }


def compiled_cases(robot, q0, ref, steps: int, dt: float) -> dict[tuple[str, str], object]:
    """("compiled", "<controller>/<reference>") for every pair the kernel runs."""
    from ptpin.tracking import CONTROLLERS, make_controller

    sim = ptpin.Simulator(robot, dt=dt, backend="compiled")
    duration = steps * dt
    out = {}
    for name in CONTROLLERS:
        for ref_name, reference in references(robot, q0, ref, duration).items():
            probe = make_controller(name, robot, dt=dt)
            if fast.unsupported(sim, probe, reference, None) is not None:
                continue

            def run(name=name, reference=reference):
                sim.run(make_controller(name, robot, dt=dt), reference, duration, q0=q0)

            out[("compiled", f"{name}/{ref_name}")] = run
    return out


def composition_cases(robot, q0, ref, steps: int, dt: float) -> dict[tuple[str, str], object]:
    """("compiled", "ptc+<part>/sinusoid") for every part of :data:`COMPOSITIONS`."""
    from ptpin.tracking import make_controller

    sim = ptpin.Simulator(robot, dt=dt, backend="compiled")
    out = {}
    for part, overrides in COMPOSITIONS.items():
        why = fast.unsupported(sim, make_controller("ptc", robot, dt=dt, **overrides), ref, None)
        if why is not None:
            raise SystemExit(f"ptc+{part} is not compiled: {why}")

        def run(overrides=overrides):
            ctrl = make_controller("ptc", robot, dt=dt, **overrides)
            sim.run(ctrl, ref, steps * dt, q0=q0)

        out[("compiled", f"ptc+{part}/sinusoid")] = run
    for name in WRAPPED:
        why = fast.unsupported(sim, _wrapped(name, robot, dt), ref, None)
        if why is not None:
            raise SystemExit(f"{name}+arrival+governor is not compiled: {why}")

        def run_wrapped(name=name):
            sim.run(_wrapped(name, robot, dt), ref, steps * dt, q0=q0)

        out[("compiled", f"{name}+arrival+governor/sinusoid")] = run_wrapped
    return out


#: The baselines the ``--compositions`` cases wrap with the arrival and the governor.
WRAPPED = ("pd-gravity", "computed-torque", "pid", "adrc", "adrc-ff", "computed-torque-eso")


def _wrapped(name: str, robot, dt: float):
    from ptpin.composition import with_parts
    from ptpin.tracking import make_controller

    return with_parts(make_controller(name, robot, dt=dt), arrival=True, governor=True)


def cases(
    robot, q0, ref, steps: int, dt: float, compiled: bool = True, compositions: bool = False
) -> dict[tuple[str, str], object]:
    sim = ptpin.Simulator(robot, dt=dt, backend="python")
    duration = steps * dt

    def python_ptc():
        ctrl = ptpin.PrescribedTimeController(robot, ptpin.tracking_params(robot), dt=dt)
        sim.run(ctrl, ref, duration, q0=q0)

    out = {
        ("hand-loop", "computed-torque"): lambda: hand_loop(robot, q0, ref, steps, dt),
        ("python", "user-computed-torque"): lambda: sim.run(
            UserComputedTorque(robot), ref, duration, q0=q0
        ),
        ("python", "ptc"): python_ptc,
    }
    if compiled and fast.available():
        out.update(compiled_cases(robot, q0, ref, steps, dt))
        if compositions:
            out.update(composition_cases(robot, q0, ref, steps, dt))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="panda")
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--json", action="store_true")
    ap.add_argument(
        "--no-compiled", action="store_true", help="skip the compiled cases (Python loops only)"
    )
    ap.add_argument(
        "--compositions",
        action="store_true",
        help="also the compiled ptc with one part changed, and the baselines with the arrival and "
        "the governor",
    )
    ap.add_argument(
        "--cold",
        action="store_true",
        help="time each case right after the previous one (no warm-up call)",
    )
    args = ap.parse_args()
    robot, q0, ref = panda_case(args.robot)
    dt = 1e-3
    compiled = not args.no_compiled
    if compiled and fast.available():
        fast.build(verbose=not args.json)
    fns = cases(robot, q0, ref, args.steps, dt, compiled, args.compositions)
    fns[("aba", "")] = lambda: bare_aba(robot, args.steps)  # in the same rounds
    best = interleaved_best(fns, args.repeats, warm=not args.cold)
    base = best.pop(("aba", "")) / args.steps * 1e6
    us = {key: best[key] / args.steps * 1e6 for key in best}
    hand = us[("hand-loop", "computed-torque")]
    for (backend, case), step in us.items():
        controller, _, reference = case.partition("/")
        record = {
            "benchmark": "step_cost",
            "backend": backend,
            "controller": controller,
            "reference": reference or "sinusoid",
            "robot": args.robot,
            "nv": robot.nv,
            "us_per_step": round(step, 2),
            "aba_us": round(base, 3),
            "ratio": round(step / base, 2),
        }
        if backend == "compiled":
            record["target_ratio"] = TARGETS.get(controller, TARGET_OTHER)
        if controller == "user-computed-torque":
            record.update(ratio_to_hand_loop=round(step / hand, 3), target_ratio_to_hand_loop=1.3)
        emit(record, args.json)


if __name__ == "__main__":
    main()
