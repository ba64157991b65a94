"""The compiled loop equals the Python one, and stops the same way when it diverges."""

from __future__ import annotations

import numpy as np
import pytest

import ptpin
from ptpin import fast
from ptpin.paper import paper_disturbance
from ptpin.plant import SinusoidalDisturbance

pytestmark = [
    pytest.mark.skipif(not fast.available(), reason="needs g++ and cmeel-eigen (the fast extra)"),
    pytest.mark.usefixtures("kernel"),  # built once per session
]


def _both(plant, make, ref, duration, **kw):
    r_py = ptpin.Simulator(plant, dt=1e-3).run(make(), ref, duration, **kw)
    r_c = fast.simulate(plant, make(), ref, duration, **kw)
    return r_py, r_c


def _assert_equal(r_py, r_c, atol=1e-9):
    assert len(r_py) == len(r_c)
    for key in ("q", "v", "ddq", "tau_cmd", "tau", "error", "q_ref", "disturbance"):
        np.testing.assert_allclose(
            getattr(r_c, key), getattr(r_py, key), rtol=0, atol=atol, err_msg=key
        )
    assert np.array_equal(r_c.saturated, r_py.saturated)
    for key in fast.INTERNALS:
        np.testing.assert_allclose(
            r_c.internals[key], r_py.internals[key], rtol=1e-9, atol=atol, err_msg=key
        )


@pytest.mark.parametrize(
    ("name", "payload", "amp"),
    [("panda", 1.5, 1.0), ("ur5", 0.0, 0.0), ("double_pendulum_continuous", 0.0, 0.05)],
)
def test_compiled_equals_python_on_real_robots(name, payload, amp):
    robot = ptpin.load_robot(name)
    plant = ptpin.with_payload(robot, payload) if payload else robot
    q0 = ptpin.start_configuration(robot)
    ref = ptpin.default_reference(robot, q_start=q0)
    dist = SinusoidalDisturbance(np.full(robot.nv, amp), 0.5, 0.2 * amp) if amp else None
    make = lambda: ptpin.PrescribedTimeController(robot, ptpin.tracking_params(robot))  # noqa: E731
    r_py, r_c = _both(plant, make, ref, 2.0, q0=q0, disturbance=dist)
    _assert_equal(r_py, r_c)
    assert r_c.meta["backend"] == "compiled"


def test_compiled_equals_python_on_the_papers_case_and_with_dry_friction():
    rod = ptpin.load_robot("single_link")
    ref = ptpin.Sinusoid(amplitude=2.0, frequency=1 / np.pi)
    dist = SinusoidalDisturbance(0.5, 1 / (2 * np.pi), 0.2)
    assert dist(0.7, None, None) == pytest.approx(paper_disturbance(0.7, None, None))
    make = lambda: ptpin.PrescribedTimeController(rod, ptpin.PrescribedTimeParams.paper())  # noqa: E731
    _assert_equal(*_both(rod, make, ref, 3.0, q0=[0.5], v0=[1.0], disturbance=dist))
    # xArm7: URDF damping and Coulomb friction on both sides, effort scaling
    arm = ptpin.load_robot("xarm7")
    q0 = ptpin.start_configuration(arm)
    make = lambda: ptpin.PrescribedTimeController(arm, ptpin.tracking_params(arm))  # noqa: E731
    # stiff dry friction amplifies rounding (1e-16 at the start, 1e-8 by 0.9 s,
    # 1e-4 just after T where the capped gains drop), so compare the first 0.9 s
    _assert_equal(
        *_both(arm, make, ptpin.default_reference(arm, q_start=q0), 0.9, q0=q0), atol=1e-6
    )


def test_compiled_divergence_stops_with_time_state_and_log():
    rod = ptpin.load_robot("single_link")
    ref = ptpin.Sinusoid(amplitude=2.0, frequency=1 / np.pi)
    kick = SinusoidalDisturbance(0.0, 0.0, 5e3)  # far beyond the 50 N.m motor
    make = lambda: ptpin.PrescribedTimeController(rod, ptpin.PrescribedTimeParams.paper())  # noqa: E731
    with pytest.raises(ptpin.SimulationDivergedError) as py:
        ptpin.Simulator(rod, dt=1e-3, max_velocity=50.0).run(
            make(), ref, 5.0, q0=[0.5], disturbance=kick
        )
    with pytest.raises(ptpin.SimulationDivergedError, match="diverged at t = ") as c:
        fast.simulate(rod, make(), ref, 5.0, q0=[0.5], disturbance=kick, max_velocity=50.0)
    assert c.value.t == pytest.approx(py.value.t)
    assert len(c.value.result) == len(py.value.result) > 0


def test_unsupported_inputs_are_refused_by_name():
    robot = ptpin.load_robot("planar_2dof")
    ctrl = ptpin.PrescribedTimeController(robot, ptpin.tracking_params(robot))
    with pytest.raises(ptpin.ConfigurationError, match="Sinusoid reference"):
        fast.simulate(robot, ctrl, ptpin.Quintic([0, 0], [0.1, 0.1], 1.0), 1.0)
    with pytest.raises(ptpin.ConfigurationError, match="one PrescribedTimeController"):
        fast.simulate(robot, ptpin.ZeroTorque(2), ptpin.Sinusoid(amplitude=0.1, n=2), 1.0)
    with pytest.raises(ptpin.ConfigurationError, match="SinusoidalDisturbance"):
        fast.simulate(
            robot, ctrl, ptpin.Sinusoid(amplitude=0.1, n=2), 1.0, disturbance=lambda t, q, v: 0
        )


def test_compiled_batch_equals_the_numpy_batch():
    from ptpin.batch import BatchSimulator

    B = 6
    robot = ptpin.load_robot("panda")
    q0 = ptpin.start_configuration(robot)
    base = ptpin.default_reference(robot, q_start=q0)
    rng = np.random.default_rng(1)
    phase = base.phase + rng.uniform(-0.2, 0.2, (B, 7))
    ref = ptpin.Sinusoid(
        amplitude=base.amplitude, frequency=base.frequency, phase=phase, offset=base.offset
    )
    q0s = np.tile(q0, (B, 1)) + rng.uniform(-0.02, 0.02, (B, 7))
    dist = SinusoidalDisturbance(rng.uniform(0.0, 2.0, (B, 1)) * np.ones((1, 7)), 0.5, 0.0)
    plant = ptpin.with_payload(robot, 1.0)
    make = lambda: ptpin.PrescribedTimeController(robot, ptpin.tracking_params(robot), batch=B)  # noqa: E731
    a = BatchSimulator(plant, B).run(make(), ref, 1.5, q0=q0s, disturbance=dist)
    b = fast.simulate_batch(plant, make(), ref, 1.5, q0=q0s, disturbance=dist)
    assert np.array_equal(a.bound_violations, b.bound_violations)
    assert np.array_equal(a.position_limit_violations, b.position_limit_violations)
    for key in (
        "max_abs_e1_after_T",
        "rms_e1_after_T",
        "max_abs_tau",
        "saturated_fraction",
        "q_final",
        "v_final",
    ):
        np.testing.assert_allclose(
            getattr(b, key), getattr(a, key), rtol=1e-9, atol=1e-11, err_msg=key
        )
    assert np.all(np.isnan(b.diverged_at))


def _weak_arm(path, effort):
    """Two links in a vertical plane whose motors (``effort`` [N·m]) cannot hold them up."""
    link = (
        '<link name="{n}"><inertial><origin xyz="0.2 0 0"/><mass value="{m}"/>'
        '<inertia ixx="0.001" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>'
    )
    joint = (
        '<joint name="{n}" type="revolute"><parent link="{p}"/><child link="{c}"/>'
        '<origin xyz="{x} 0 0"/><axis xyz="0 1 0"/>'
        f'<limit lower="-3" upper="3" effort="{effort}" velocity="10"/></joint>'
    )
    path.write_text(
        '<?xml version="1.0"?><robot name="weak_arm"><link name="base"/>'
        + link.format(n="a", m=1.0)
        + link.format(n="b", m=0.5)
        + joint.format(n="j1", p="base", c="a", x=0)
        + joint.format(n="j2", p="a", c="b", x=0.4)
        + "</robot>"
    )
    return ptpin.load_robot(path)


def test_compiled_clips_the_torque_like_python_when_gravity_alone_exceeds_the_limits(tmp_path):
    import pinocchio as pin

    arm = _weak_arm(tmp_path / "weak.urdf", effort=2.0)  # gravity at q = 0: about 6.9 N.m on j1
    q0 = np.zeros(2)
    ref = ptpin.default_reference(arm, q_start=q0)
    make = lambda: ptpin.PrescribedTimeController(arm, ptpin.tracking_params(arm))  # noqa: E731
    r_py = ptpin.Simulator(arm, dt=1e-3, stops=False).run(make(), ref, 0.5, q0=q0)
    r_c = fast.simulate(arm, make(), ref, 0.5, q0=q0)
    data = arm.model.createData()
    bias = np.array([pin.rnea(arm.model, data, q, v, np.zeros(2)) for q, v in zip(r_py.q, r_py.v)])
    beyond = (np.abs(bias) > arm.effort_limit).any(axis=1)
    assert beyond.sum() > 100  # the case s < 0 of EffortLimiter.scale, many times
    # the torque clipped per joint keeps each joint's sign of demand: some joint then
    # pushes against its own bias (clipping the bias would push with it everywhere)
    assert np.any(np.sign(r_py.tau_cmd[beyond]) == -np.sign(bias[beyond]))
    for key in ("q", "v", "tau_cmd", "tau", "error"):
        np.testing.assert_allclose(getattr(r_c, key), getattr(r_py, key), rtol=0, atol=1e-9)
    # the barrier terms reach 1e6 here (the arm cannot track), so relative for these
    np.testing.assert_allclose(r_c.ddq, r_py.ddq, rtol=1e-9, atol=1e-9)
    for key in fast.INTERNALS:
        np.testing.assert_allclose(r_c.internals[key], r_py.internals[key], rtol=1e-8, atol=1e-9)
