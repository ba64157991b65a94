"""Per-cycle cost of :class:`ptpin.realtime.LoopRunner` against the bare loop, same process.

The runner's cycle: read the state and call the controller's ``step`` in the
control thread, under the watchdog of the calling thread (which sleeps until
the step's deadline), pass the command through the output stage (shape nv,
finite, effort limit, rate limit), write it under the lock the watchdog takes
over with, log the row. The baseline is the bare loop a user writes
without any of it: ``read_state``, ``step``, ``write_torque`` in one thread,
no check, no log. Both run unpaced (``pace=False``) against the same
:class:`~ptpin.realtime.SimulatedRobot` on ``clock="cycle"`` (one physics step
per cycle), so the difference is the runner's own cost.

Records (keys ``robot``, ``controller``, ``us_per_cycle_bare``,
``us_per_cycle_runner``, ``us_per_cycle_runner_rate_limit``, ``overhead_us``
= runner - bare, ``ratio`` = runner / bare, and the same in CPU time of the
process, all threads, ``cpu_us_per_cycle_*`` and ``cpu_ratio``: steadier than
wall time on a loaded machine). Panda 7-DOF at 1 kHz, the default reference;
the cases run interleaved, best of ``--repeats``.

    python benchmarks/loop_overhead.py [--robot panda] [--cycles 1000] [--repeats 7] [--json]
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np
from _common import emit, interleaved_best, panda_case

import ptpin
from ptpin.realtime import LoopParams, LoopRunner, SimulatedRobot


def cpu_best(fns: dict, repeats: int) -> dict:
    """:func:`interleaved_best` in CPU time of the process [s] (all its threads)."""
    best = dict.fromkeys(fns, float("inf"))
    for _ in range(repeats):
        for key, fn in fns.items():
            c0 = time.process_time()
            fn()
            best[key] = min(best[key], time.process_time() - c0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="panda")
    ap.add_argument("--cycles", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    warnings.simplefilter("ignore", ptpin.GainResolutionWarning)
    robot, q0, reference = panda_case(args.robot)
    dt, n = 1e-3, args.cycles

    def controller():
        return ptpin.PrescribedTimeController(robot, ptpin.tracking_params(robot, dt=dt), dt=dt)

    def drive():
        return SimulatedRobot(ptpin.Simulator(robot, dt=dt), q0=q0, clock="cycle", period=dt)

    def bare():
        ctrl, hw = controller(), drive()
        t, q, v = hw.read_state()
        ctrl.reset(t, q, v, ref=reference(t))
        for _ in range(n):
            ref = reference(t)
            hw.write_torque(np.asarray(ctrl.step(t, q, v, ref), dtype=float))
            t, q, v = hw.read_state()

    def runner(**kw):
        params = LoopParams(frequency=1 / dt, duration=n * dt, pace=False, check_bound=False, **kw)

        def run():
            result = LoopRunner(params).run(controller(), drive(), reference)
            assert result.reason == "completed" and len(result) == n, result.fault

        return run

    cases = {"bare": bare, "runner": runner(), "rate": runner(rate_limit=1e4)}
    us = {k: v / n * 1e6 for k, v in interleaved_best(cases, args.repeats).items()}
    cpu = {k: v / n * 1e6 for k, v in cpu_best(cases, args.repeats).items()}
    emit(
        {
            "robot": robot.name,
            "controller": "ptc",
            "cycles": n,
            "us_per_cycle_bare": round(us["bare"], 2),
            "us_per_cycle_runner": round(us["runner"], 2),
            "us_per_cycle_runner_rate_limit": round(us["rate"], 2),
            "overhead_us": round(us["runner"] - us["bare"], 2),
            "ratio": round(us["runner"] / us["bare"], 3),
            "cpu_us_per_cycle_bare": round(cpu["bare"], 2),
            "cpu_us_per_cycle_runner": round(cpu["runner"], 2),
            "cpu_us_per_cycle_runner_rate_limit": round(cpu["rate"], 2),
            "cpu_ratio": round(cpu["runner"] / cpu["bare"], 3),
        },
        args.json,
    )


if __name__ == "__main__":
    main()
