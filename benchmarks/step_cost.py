"""Cost of one closed-loop step against one bare ``pin.aba`` call, same process.

The step: PrescribedTimeController (full model compensation) + simulator
(semi-implicit Euler, URDF damping and friction, effort saturation, logging
of every sample and of the controller's internals), Panda 7-DOF, 1 kHz;
through the compiled loop (``ptpin.fast``) when it can be built, and through
the Python ``Simulator`` (reported as ``python_us_per_step``).

    python benchmarks/step_cost.py [--robot panda] [--steps 3000] [--json]
"""

from __future__ import annotations

import argparse

from _common import aba_us, best_of, emit, panda_case

import ptpin
from ptpin import fast


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="panda")
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    robot, q0, ref = panda_case(args.robot)
    dt = 1e-3
    sim = ptpin.Simulator(robot, dt=dt)

    def run():
        ctrl = ptpin.PrescribedTimeController(robot, ptpin.tracking_params(robot), dt=dt)
        sim.run(ctrl, ref, args.steps * dt, q0=q0)

    python_step = best_of(run, 3) / args.steps * 1e6
    record = {"benchmark": "step_cost", "robot": args.robot, "nv": robot.nv}
    if fast.available():
        fast.build(verbose=not args.json)

        def run_compiled():
            ctrl = ptpin.PrescribedTimeController(robot, ptpin.tracking_params(robot), dt=dt)
            fast.simulate(robot, ctrl, ref, args.steps * dt, q0=q0)

        step = best_of(run_compiled, 3) / args.steps * 1e6
        record["backend"] = "compiled"
    else:
        step = python_step
        record["backend"] = "python (no compiled kernel: pip install 'ptpin[fast]' and g++)"
    base = aba_us(robot)
    record.update(
        us_per_step=round(step, 2),
        aba_us=round(base, 3),
        ratio=round(step / base, 2),
        python_us_per_step=round(python_step, 2),
        python_ratio=round(python_step / base, 2),
        target_ratio=3.0,
    )
    emit(record, args.json)


if __name__ == "__main__":
    main()
