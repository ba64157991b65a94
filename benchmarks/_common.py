"""Shared set-up of the benchmarks: the Panda tracking case of ``ptpin track``."""

from __future__ import annotations

import json
import platform
import time
from datetime import date

import numpy as np
import pinocchio as pin

import ptpin
from ptpin.plant import SinusoidalDisturbance


def panda_case(name: str = "panda"):
    robot = ptpin.load_robot(name)
    q0 = ptpin.start_configuration(robot)
    return robot, q0, ptpin.default_reference(robot, q_start=q0)


def panda_batch_case(B: int, name: str = "panda"):
    """B Panda runs differing in reference phase and disturbance amplitude (as ``batch_cost``)."""
    robot, q0, base = panda_case(name)
    rng = np.random.default_rng(0)
    ref = ptpin.Sinusoid(
        amplitude=base.amplitude,
        frequency=base.frequency,
        phase=base.phase + rng.uniform(-0.2, 0.2, (B, robot.nv)),
        offset=base.offset,
    )
    q0s = np.tile(q0, (B, 1)) + rng.uniform(-0.02, 0.02, (B, robot.nq))
    amp = rng.uniform(0, 2, (B, 1)) * np.ones((1, robot.nv))
    return robot, ref, q0s, SinusoidalDisturbance(amp, 3.0 / (2 * np.pi), 0.0)


def best_of(fn, repeats: int = 5) -> float:
    """Smallest wall time [s] of ``repeats`` calls (the least disturbed by a noisy machine)."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def interleaved_best(fns: dict, repeats: int, warm: bool = False) -> dict:
    """Best wall time [s] of each function, the functions run in turn in every round
    (a shared machine's load then moves all of them alike, and the best of each is the
    least disturbed). With ``warm``, each timed call follows an untimed call of the same
    function, so that none pays for the state its predecessor left (the memory a Python
    loop returned to the system: the next run's log then lands on fresh pages)."""
    best = dict.fromkeys(fns, float("inf"))
    for _ in range(repeats):
        for key, fn in fns.items():
            if warm:
                fn()
            t0 = time.perf_counter()
            fn()
            best[key] = min(best[key], time.perf_counter() - t0)
    return best


def aba_us(robot, n: int = 20000) -> float:
    """One bare ``pin.aba`` call [us] at the start pose."""
    m, d = robot.model, robot.model.createData()
    q, v, tau = robot.q0.copy(), np.zeros(robot.nv), np.zeros(robot.nv)

    def loop():
        for _ in range(n):
            pin.aba(m, d, q, v, tau)

    return best_of(loop) / n * 1e6


def emit(record: dict, as_json: bool) -> None:
    record.update(
        date=str(date.today()),
        machine=platform.machine(),
        python=platform.python_version(),
        pinocchio=pin.__version__,
    )
    if as_json:
        print(json.dumps(record))
    else:
        for k, v in record.items():
            print(f"{k:>22}: {v}")
