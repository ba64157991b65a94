"""Cost per simulation-step of a batch run against Pinocchio's own parallel kernels.

B independent Panda runs (different disturbances, initial states and reference
phases), PrescribedTimeController(batch=B) built and run through the compiled
batch loop (``ptpin.fast.simulate_batch``, when it can be built; the numpy
BatchSimulator is reported as ``numpy_us_per_step``), against
``rneaInParallel`` + ``abaInParallel`` alone at the same B and thread count,
per item, in the same process; the compiled run and the kernels take turns,
best of ``--repeats`` each.

    python benchmarks/batch_cost.py [--batch 1000] [--threads N] [--steps 300] [--repeats 5] [--json]
"""

from __future__ import annotations

import argparse

import numpy as np
import pinocchio as pin
from _common import best_of, emit, interleaved_best, panda_batch_case

import ptpin
from ptpin import fast
from ptpin.batch import BatchSimulator
from ptpin.dynamics import default_threads


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="panda")
    ap.add_argument("--batch", type=int, default=1000)
    ap.add_argument("--threads", type=int, default=default_threads())
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    B, nt, steps = args.batch, args.threads, args.steps
    robot, ref, q0s, dist = panda_batch_case(B, args.robot)

    def controller():
        return ptpin.PrescribedTimeController(
            robot, ptpin.tracking_params(robot), batch=B, num_threads=nt
        )

    def run_numpy():
        sim = BatchSimulator(robot, B, num_threads=nt, backend="python")
        sim.run(controller(), ref, steps * 1e-3, q0=q0s, disturbance=dist)

    def run_compiled():
        fast.simulate_batch(
            robot, controller(), ref, steps * 1e-3, q0=q0s, disturbance=dist, num_threads=nt
        )

    pool = pin.ModelPool(robot.model, nt)
    q, v, a, tau = (q0s.copy(), *(np.zeros((B, robot.nv)) for _ in range(3)))

    def kernels():
        for _ in range(steps):
            pin.rneaInParallel(nt, pool, q.T, v.T, a.T, tau.T)
            pin.abaInParallel(nt, pool, q.T, v.T, tau.T, a.T)

    per = 1e6 / steps / B  # [s] per run -> [us] per item-step
    numpy_item = best_of(run_numpy, 2) * per
    fns = {"kernels": kernels}
    if fast.available():
        fast.build(verbose=not args.json)
        fns["compiled"] = run_compiled
    best = interleaved_best(fns, args.repeats)  # in the same rounds
    kern = best["kernels"] * per
    per_item, backend = (
        (best["compiled"] * per, "compiled") if "compiled" in best else (numpy_item, "numpy")
    )
    emit(
        {
            "benchmark": "batch_cost",
            "robot": args.robot,
            "batch": B,
            "threads": nt,
            "steps": steps,
            "backend": backend,
            "us_per_step": round(per_item, 3),
            "kernels_us": round(kern, 3),
            "ratio": round(per_item / kern, 2),
            "numpy_us_per_step": round(numpy_item, 3),
            "numpy_ratio": round(numpy_item / kern, 2),
            "target_ratio": 1.5,
        },
        args.json,
    )


if __name__ == "__main__":
    main()
