"""The baselines against the behaviour their theory predicts."""

from __future__ import annotations

import numpy as np
import pytest

import ptpin
from ptpin.controllers import (
    ADRCController,
    ComputedTorqueController,
    ComputedTorqueParams,
    PDGravityController,
    PDGravityParams,
    PIDController,
)


def test_computed_torque_error_is_the_critically_damped_response():
    robot = ptpin.load_robot("double_pendulum")
    w, dt = 10.0, 1e-4
    ctrl = ComputedTorqueController(robot, ComputedTorqueParams(bandwidth=w), dt=dt)
    e0 = np.array([0.2, -0.1])
    ref = ptpin.Constant([0.5, 0.3])
    res = ptpin.Simulator(robot, dt=dt, integrator="rk4").run(ctrl, ref, 1.0, q0=ref.value + e0)
    expected = np.outer((1 + w * res.t) * np.exp(-w * res.t), e0)  # e'' + 2 w e' + w^2 e = 0
    assert np.max(np.abs(res.error - expected)) < 0.01 * np.abs(e0).max()


def test_pd_gravity_leaves_the_offset_d_over_kp_under_a_constant_disturbance():
    robot = ptpin.load_robot("single_link")
    kp = 50.0
    ctrl = PDGravityController(robot, PDGravityParams(kp=kp, kd=5.0))
    ref = ptpin.Constant([0.3])
    res = ptpin.Simulator(robot, integrator="rk4").run(
        ctrl, ref, 6.0, q0=[0.3], disturbance=lambda t, q, v: np.array([0.5])
    )
    assert res.error[-1, 0] == pytest.approx(-0.5 / kp, rel=1e-3)


def test_pid_and_adrc_remove_a_constant_disturbance():
    robot = ptpin.load_robot("single_link")
    ref = ptpin.Constant([0.3])
    push = lambda t, q, v: np.array([0.5])  # noqa: E731
    for ctrl in (PIDController(robot), ADRCController(robot)):
        res = ptpin.Simulator(robot, integrator="rk4").run(
            ctrl, ref, 6.0, q0=[0.3], disturbance=push
        )
        assert abs(res.error[-1, 0]) < 1e-4, type(ctrl).__name__


def test_pid_back_calculation_keeps_the_integral_near_the_limit():
    robot = ptpin.load_robot("single_link")  # 50 N.m limit
    ctrl = PIDController(robot)
    ref = ptpin.Constant([0.3])
    push = lambda t, q, v: np.array([80.0 if t < 2.0 else 0.0])  # noqa: E731  more than the motor can hold
    res = ptpin.Simulator(robot, integrator="rk4").run(ctrl, ref, 5.0, q0=[0.3], disturbance=push)
    assert res.saturated[res.t < 2.0].mean() > 0.5
    assert np.max(np.abs(ctrl.law.integral)) < 2 * 50.0  # the PID law keeps the state
    assert abs(res.error[-1, 0]) < 1e-2  # recovers once the push stops


def test_adrc_with_the_model_inertia_beats_independent_joints_on_a_coupled_arm():
    from ptpin.controllers import ADRCParams

    robot = ptpin.load_robot("planar_2dof")
    ref = ptpin.Sinusoid(amplitude=[0.3, 0.2], frequency=[0.3, 0.4], offset=[0.2, -0.2])
    err = {}
    for inertia in ("full", "diagonal"):
        ctrl = ADRCController(robot, ADRCParams(inertia=inertia))
        res = ptpin.Simulator(robot).run(ctrl, ref, 3.0, q0=[0.2, -0.2], v0=ref(0.0).v)
        err[inertia] = np.max(np.abs(res.error[res.t > 1.0]))
    assert err["full"] < 0.005
    assert err["full"] < err["diagonal"] < 0.2  # coupling left to the observer costs accuracy


def test_baseline_parameters_validate():
    with pytest.raises(
        ptpin.ConfigurationError, match=r"bandwidth must be finite and > 0 \[rad/s\]"
    ):
        PDGravityParams(bandwidth=-1.0)
    with pytest.raises(ptpin.ConfigurationError, match="cannot resolve the ESO bandwidth"):
        from ptpin.controllers import ADRCParams

        ADRCController(ptpin.load_robot("single_link"), ADRCParams(bandwidth=600.0))
