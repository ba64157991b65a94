"""The parallel kernels' thread count changes no result: a batch on two threads equals
the same batch on one, numpy (Pinocchio's ``rneaInParallel`` / ``abaInParallel``) and
compiled (OpenMP over items, one reconfigured controller and plant per thread). Under
pytest-xdist the suite runs the kernels on one thread per worker (tests/conftest.py);
this is where more than one is exercised."""

from __future__ import annotations

import numpy as np
import pytest

import ptpin
from ptpin import fast
from ptpin.batch import BatchSimulator


def _case(B: int):
    robot = ptpin.load_robot("panda")
    q0 = ptpin.start_configuration(robot)
    base = ptpin.default_reference(robot, q_start=q0)
    rng = np.random.default_rng(7)
    ref = ptpin.Sinusoid(
        amplitude=base.amplitude,
        frequency=base.frequency,
        phase=np.tile(base.phase, (B, 1)) + rng.uniform(-0.2, 0.2, (B, 7)),
        offset=base.offset,
    )
    q0s = np.tile(q0, (B, 1)) + rng.uniform(-0.02, 0.02, (B, 7))
    params = [ptpin.tracking_params(robot, eta_T=e) for e in rng.uniform(0.01, 0.03, B)]
    dist = ptpin.plant.SinusoidalDisturbance(rng.uniform(0.0, 2.0, (B, 7)), 0.5, 0.0)
    return robot, ref, q0s, params, dist


def _run(backend: str, threads: int, B: int = 4):
    robot, ref, q0s, params, dist = _case(B)
    ctrl = ptpin.PrescribedTimeController(robot, params, batch=B)
    sim = BatchSimulator(robot, B, backend=backend, num_threads=threads)
    return sim.run(ctrl, ref, 0.2, q0=q0s, disturbance=dist)


def _assert_same(one, two) -> None:
    assert one.metrics.keys() == two.metrics.keys()
    for name, value in one.metrics.items():
        assert np.array_equal(value, two.metrics[name], equal_nan=True), name
    # the items differ, so an item scored in another item's place would show
    assert len(np.unique(one.metrics["rms_e1_after_T"], axis=0)) == 4


def test_the_numpy_batch_on_two_threads_gives_the_results_of_one():
    _assert_same(_run("python", 1), _run("python", 2))


@pytest.mark.skipif(not fast.available(), reason="needs g++ and cmeel-eigen (the fast extra)")
def test_the_compiled_batch_on_two_threads_gives_the_results_of_one(kernel):
    _assert_same(_run("compiled", 1), _run("compiled", 2))
