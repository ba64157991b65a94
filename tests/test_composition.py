"""Controllers as compositions of parts (issue 21): ``ptc`` and ``ptc-paper`` as
composed reproduce the runs of the fused class they replaced.

``tests/data/composition_runs.npz`` holds runs made by the code before the
parts were split out (``python tests/test_composition.py`` with the old sources
first on the path writes it); the composed controllers must give the same
torques, states and internals to 1e-9.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import ptpin
from ptpin.plant import SinusoidalDisturbance
from ptpin.tracking import (
    default_initial_error,
    default_reference,
    initial_configuration,
    make_controller,
    start_configuration,
)

DATA = Path(__file__).parent / "data" / "composition_runs.npz"
FIELDS = ("q", "v", "tau_cmd")
INTERNALS = ("e1", "eta", "z3", "u", "u_applied", "xi1", "eta_relaxation")
DURATION = 1.3  # past T = 1: the loop after the arrival too
EVERY = 10  # every 10th sample is stored (the file stays small)

# (name, robot, controller, payload [kg], disturbance amplitude [N·m] or 0)
CASES = (
    ("ptc-panda-sine", "panda", "ptc", 0.0, 2.0),
    ("ptc-ur5-payload", "ur5", "ptc", 2.0, 0.0),
    ("ptc-xarm7-friction", "xarm7", "ptc", 0.0, 1.0),
    ("ptc-kinova-continuous", "kinova", "ptc", 0.5, 0.0),
    ("ptc-so101-payload", "so101", "ptc", 0.3, 0.0),
    ("paper-panda-sine", "panda", "ptc-paper", 0.0, 2.0),
    ("paper-ur5", "ur5", "ptc-paper", 0.0, 0.0),
)


def _run(case: tuple) -> ptpin.SimulationResult:
    _, robot_name, controller, payload, amp = case
    robot = ptpin.load_robot(robot_name)
    q_ref0 = start_configuration(robot)
    ref = default_reference(robot, q_start=q_ref0)
    ctrl = make_controller(controller, robot, dt=1e-3)
    e0 = default_initial_error(robot)
    q0 = initial_configuration(robot, q_ref0, e0 if controller == "ptc" else 0.2 * e0)
    plant = ptpin.with_payload(robot, payload) if payload else robot
    dist = SinusoidalDisturbance(np.full(robot.nv, amp), 3.0, 0.3) if amp else None
    sim = ptpin.Simulator(plant, dt=1e-3, backend="python")
    return sim.run(ctrl, ref, DURATION, q0=q0, disturbance=dist)


def _store() -> None:
    arrays = {}
    for case in CASES:
        res = _run(case)
        arrays.update({f"{case[0]}__{f}": getattr(res, f)[::EVERY] for f in FIELDS})
        arrays.update({f"{case[0]}__internal__{k}": res.internals[k][::EVERY] for k in INTERNALS})
    np.savez_compressed(DATA, **arrays)


@pytest.fixture(scope="module")
def stored():
    with np.load(DATA) as f:
        return {k: f[k] for k in f.files}


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_the_composed_controller_reproduces_the_fused_one(case, stored):
    res = _run(case)
    name = case[0]
    for f in FIELDS:
        want = stored[f"{name}__{f}"]
        np.testing.assert_allclose(getattr(res, f)[::EVERY], want, rtol=1e-9, atol=1e-9, err_msg=f)
    for k in INTERNALS:
        want = stored[f"{name}__internal__{k}"]
        np.testing.assert_allclose(res.internals[k][::EVERY], want, rtol=1e-9, atol=1e-9, err_msg=k)


if __name__ == "__main__":
    _store()
