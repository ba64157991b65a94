"""The measurement models (ptpin.measurement: Noisy, Delayed, nested) in the compiled
loop equal the Python loop: the same noise stream, the same delay from the first step,
with a control step coarser than the physics step; and what is not compiled is named."""

from __future__ import annotations

import numpy as np
import pytest

import ptpin
from ptpin import controllers as c
from ptpin import fast
from ptpin.batch import BatchSimulator
from ptpin.measurement import Delayed, MeasurementWrapper, Noisy
from ptpin.paper import paper_disturbance
from ptpin.plant import SinusoidalDisturbance
from ptpin.tracking import make_controller

pytestmark = pytest.mark.skipif(
    not fast.available(), reason="needs g++ and cmeel-eigen (the fast extra)"
)

PANDA = ptpin.load_robot("panda")
Q0 = ptpin.start_configuration(PANDA)
DIST = SinusoidalDisturbance(np.full(7, 1.0), 0.5, 0.2)
SIGMA = {"sigma_q": 2e-3, "sigma_v": 2e-2}


def _controller(name, robot=PANDA, dt=1e-3):
    if name == "computed-torque-eso":
        return c.ComputedTorqueESOController(robot, dt=dt)
    return make_controller(name, robot, dt=dt)


def _wrap(kind, ctrl, robot=PANDA):
    noisy = lambda x: Noisy(x, robot, **SIGMA, seed=7)  # noqa: E731
    return {
        "noisy": noisy,
        "delayed-1": lambda x: Delayed(x, 1),
        "delayed-2": lambda x: Delayed(x, 2),
        "delayed-noisy": lambda x: Delayed(noisy(x), 2),
        "noisy-delayed": lambda x: noisy(Delayed(x, 1)),
    }[kind](ctrl)


def _both(make, duration, *, robot=PANDA, q0=Q0, control_dt=None, disturbance=DIST):
    """The same run in the Python and in the compiled loop (1 ms physics)."""
    ref = ptpin.default_reference(robot, q_start=q0)
    kw = {"q0": q0, "disturbance": disturbance, "control_dt": control_dt}
    r_py = ptpin.Simulator(robot, dt=1e-3, backend="python").run(make(), ref, duration, **kw)
    r_c = ptpin.Simulator(robot, dt=1e-3, backend="compiled").run(make(), ref, duration, **kw)
    assert r_c.meta["loop"] == "compiled (ptpin.fast)"
    return r_py, r_c


def _assert_equal(r_py, r_c):
    assert len(r_py) == len(r_c) > 0
    for key in ("q", "v", "ddq", "tau_cmd", "tau"):
        np.testing.assert_allclose(getattr(r_c, key), getattr(r_py, key), rtol=1e-9, atol=1e-9,
                                   err_msg=key)  # fmt: skip
    for key, value in r_c.internals.items():
        np.testing.assert_allclose(value, r_py.internals[key], rtol=1e-9, atol=1e-9, err_msg=key)
    assert r_c.meta["controller"]["measurement"] == r_py.meta["controller"]["measurement"]


@pytest.mark.usefixtures("kernel")
@pytest.mark.parametrize("measure", ["noisy", "delayed-1", "delayed-2"])
@pytest.mark.parametrize("name", ["ptc", "ptc-paper", "computed-torque-eso", "adrc"])
def test_a_measurement_model_runs_compiled_as_in_python(name, measure):
    make = lambda: _wrap(measure, _controller(name))  # noqa: E731
    assert fast.unsupported(ptpin.Simulator(PANDA), make(), None, DIST) is None
    r_py, r_c = _both(make, 0.3)
    _assert_equal(r_py, r_c)
    r_true = ptpin.Simulator(PANDA, backend="compiled").run(
        _controller(name), ptpin.default_reference(PANDA, q_start=Q0), 0.3, q0=Q0, disturbance=DIST
    )
    # the model acts: the torque differs from the one of the true state
    assert np.abs(r_c.tau_cmd - r_true.tau_cmd).max() > 1e-3


@pytest.mark.usefixtures("kernel")
@pytest.mark.parametrize("measure", ["noisy", "delayed-noisy", "noisy-delayed"])
@pytest.mark.parametrize("name", ["ptc", "adrc"])
def test_a_coarse_control_step_with_noise_and_delay_runs_compiled_as_in_python(name, measure):
    make = lambda: _wrap(measure, _controller(name, dt=2e-3))  # noqa: E731
    r_py, r_c = _both(make, 0.3, control_dt=2e-3)
    assert r_c.t[1] == pytest.approx(2e-3)
    _assert_equal(r_py, r_c)


@pytest.mark.usefixtures("kernel")
def test_noise_on_continuous_joints_moves_along_the_unit_circle_as_in_python():
    robot = ptpin.load_robot("double_pendulum_continuous")
    assert robot.nq != robot.nv
    q0 = ptpin.start_configuration(robot)
    make = lambda: Delayed(_wrap("noisy", _controller("ptc", robot), robot), 1)  # noqa: E731
    r_py, r_c = _both(make, 0.3, robot=robot, q0=q0, disturbance=None)
    _assert_equal(r_py, r_c)


def test_the_pre_drawn_noise_is_what_measure_adds_bit_for_bit():
    noisy = Noisy(_controller("pd-gravity"), PANDA, **SIGMA, seed=3)
    dq, dv = noisy.offsets(4)
    assert dq.shape == dv.shape == (4, 7)
    noisy.restart()
    v = np.linspace(-1.0, 1.0, 7)
    for k in range(4):
        qm, vm = noisy.measure(0.0, Q0, v)
        np.testing.assert_array_equal(qm, Q0 + dq[k])  # revolute joints: integrate is +
        np.testing.assert_array_equal(vm, v + dv[k])
    assert 1e-4 < np.std(dq) < 1e-2 and 1e-3 < np.std(dv) < 1e-1  # sigma_q 2e-3, sigma_v 2e-2
    with pytest.raises(ptpin.ConfigurationError, match="noise calls must be an integer >= 0"):
        noisy.offsets(-1)


class _Quantised(MeasurementWrapper):
    def measure(self, t, q, v):
        return np.round(q, 3), v


def test_what_is_not_compiled_is_named():
    sim = ptpin.Simulator(PANDA)
    why = fast.unsupported(sim, Delayed(_Quantised(_controller("ptc")), 1), None, None)
    assert why == "the measurement model _Quantised (compiled: Noisy, Delayed)"
    batch = BatchSimulator(PANDA, 2)
    why = fast.unsupported(batch, Delayed(_controller("ptc"), 1), None, None)
    assert why == "a measurement wrapper in a batch (BatchSimulator runs none)"
    other = ptpin.load_robot("double_pendulum_continuous")
    why = fast.unsupported(sim, Noisy(_controller("ptc"), other, **SIGMA, seed=0), None, None)
    assert why is not None and "noise model's robot" in why


@pytest.mark.usefixtures("kernel")
def test_the_papers_disturbance_is_time_only_and_runs_compiled_as_in_python():
    robot = ptpin.load_robot("single_link")
    assert paper_disturbance.time_only is True
    make = lambda: Noisy(_controller("ptc", robot), robot, **SIGMA, seed=1)  # noqa: E731
    q0 = robot.configuration(np.array([0.5]))
    r_py, r_c = _both(make, 0.5, robot=robot, q0=q0, disturbance=paper_disturbance)
    _assert_equal(r_py, r_c)
    t = r_c.t
    np.testing.assert_allclose(r_c.disturbance[:, 0], 0.5 * np.sin(t) + 0.2, rtol=0, atol=1e-12)


@pytest.mark.filterwarnings("ignore::ptpin.GainResolutionWarning")  # slow-rate-4ms
@pytest.mark.parametrize("name", ["ptc", "adrc", "pid"])
def test_every_protocol_scenario_runs_compiled(name):
    from ptpin.scenarios import PROTOCOL_SCENARIOS

    robot = ptpin.load_robot("double_pendulum")
    for scenario in PROTOCOL_SCENARIOS:
        cell = scenario.build(robot, 0, lambda model, dt: _controller(name, model, dt))
        sim = ptpin.Simulator(cell.plant, dt=cell.dt)
        why = fast.unsupported(sim, cell.controller, cell.reference, cell.disturbance)
        assert why is None, (scenario.name, why)
