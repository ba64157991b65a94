"""Cost of one closed-loop step against one bare ``pin.aba`` call, same process.

The step: PrescribedTimeController (full model compensation) + Simulator
(semi-implicit Euler, URDF damping and friction, effort saturation, logging
of every sample and of the controller's internals), Panda 7-DOF, 1 kHz.

    python benchmarks/step_cost.py [--robot panda] [--steps 3000] [--json]
"""

from __future__ import annotations

import argparse

from _common import aba_us, best_of, emit, panda_case

import ptpin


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

    step = best_of(run, 3) / args.steps * 1e6
    base = aba_us(robot)
    emit(
        {
            "benchmark": "step_cost",
            "robot": args.robot,
            "nv": robot.nv,
            "us_per_step": round(step, 2),
            "aba_us": round(base, 3),
            "ratio": round(step / base, 2),
            "target_ratio": 3.0,
        },
        args.json,
    )


if __name__ == "__main__":
    main()
