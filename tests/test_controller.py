"""PrescribedTimeController: interface, parameters, A2, barriers, multi-DOF."""

from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin
import pytest

import ptpin
from ptpin.controllers import PrescribedTimeController, PrescribedTimeParams
from ptpin.observer import LinearESOParams

REF = ptpin.Sinusoid(amplitude=2.0, frequency=1 / np.pi)


def test_params_broadcast_and_validate():
    p = PrescribedTimeParams(eta_T=[0.1, 0.2], eta0=1.0)
    assert p.eta_T == (0.1, 0.2)
    with pytest.raises(ptpin.ConfigurationError, match=r"c_u must be finite and >= 2, got 1.0"):
        PrescribedTimeParams(c_u=1.0)
    with pytest.raises(ptpin.ConfigurationError, match="eta0 must exceed eta_T"):
        PrescribedTimeParams(eta0=0.3)
    with pytest.raises(
        ptpin.UnknownNameError, match="unknown compensation 'some'; valid: none, gravity, full"
    ):
        PrescribedTimeParams(compensation="some")
    with pytest.raises(ptpin.ConfigurationError, match="must be a scalar or have 1 entries"):
        PrescribedTimeController(ptpin.load_robot("single_link"), p)
    with pytest.raises(ptpin.ConfigurationError, match="gain_step must be finite and > 0 and < 2"):
        PrescribedTimeParams(gain_step=3.0)


def test_assumption_a2_is_checked_at_reset():
    robot = ptpin.load_robot("single_link")
    ctrl = PrescribedTimeController(robot, PrescribedTimeParams.paper())
    with pytest.raises(ptpin.AssumptionError, match=r"'theta': \|e1\(0\)\| = 1.6 >= eta0 = 1"):
        ctrl.reset(0.0, np.array([1.6]), np.zeros(1), REF(0.0))
    with pytest.raises(ptpin.AssumptionError):  # also through the simulator, before any step
        ptpin.Simulator(robot).run(ctrl, REF, 1.0, q0=[1.6])
    auto = PrescribedTimeController(robot, PrescribedTimeParams.paper(auto_eta0=True))
    with pytest.warns(  # the raised eta0 admits e1(0); the velocity half still starts clipped
        ptpin.GainResolutionWarning, match=r"velocity half for joint 'theta': \|xi2\(0\)\|"
    ):
        res = ptpin.Simulator(robot).run(auto, REF, 1.0, q0=[1.6])
    assert auto.eta0_used[0] == pytest.approx(1.25 * 1.6)
    assert res.internal("eta")[0, 0] == pytest.approx(2.0)
    assert np.all(np.abs(res.error[:, 0]) < res.internal("eta")[:, 0])


def test_coarse_steps_warn_or_are_refused():
    robot = ptpin.load_robot("single_link")
    with pytest.raises(
        ptpin.ConfigurationError,
        match=r"dt=0.02 s cannot resolve the fixed gain k_u \+ L2\^2 = 101",
    ):
        PrescribedTimeController(robot, PrescribedTimeParams.paper(), dt=0.02)
    with pytest.warns(
        ptpin.GainResolutionWarning, match="too coarse for the prescribed-time gains"
    ):
        PrescribedTimeController(robot, PrescribedTimeParams.paper(), dt=5e-3)
    with pytest.warns(ptpin.GainResolutionWarning, match="rho_max=1e\\+06"):
        PrescribedTimeController(robot, PrescribedTimeParams.paper(rho_max=1e6), dt=1e-3)
    ctrl = PrescribedTimeController(robot, PrescribedTimeParams.paper(), dt=1e-3)
    with pytest.raises(ptpin.ConfigurationError, match="differs from the controller's dt"):
        ptpin.Simulator(robot, dt=1e-3).run(ctrl, REF, 0.1, control_dt=2e-3)


def test_torque_modes_match_pinocchio_terms():
    robot = ptpin.load_robot("planar_2dof")
    q, v, u = np.array([0.3, -0.5]), np.array([0.7, -1.1]), np.array([2.0, -3.0])
    data = robot.model.createData()
    M = pin.crba(robot.model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    G = pin.computeGeneralizedGravity(robot.model, data, q)
    C = pin.computeCoriolisMatrix(robot.model, data, q, v)
    vs, h = 0.1, 1e-3  # the controller's friction smoothing and control step
    fric = robot.damping * v + robot.friction * np.tanh(v / vs)
    slope = robot.damping + robot.friction / vs * (1 - np.tanh(v / vs) ** 2)
    sampled = M + np.diag(h * slope)  # sampled-data inertia of the "full" mode
    expected = {"none": M @ u, "gravity": M @ u + G, "full": sampled @ u + C @ v + G + fric}
    for mode, tau in expected.items():
        ctrl = PrescribedTimeController(robot, PrescribedTimeParams(compensation=mode))
        assert ctrl._torque(q, v, u) == pytest.approx(tau, rel=1e-10, abs=1e-12)


def test_barrier_crossing_does_not_produce_nan_and_is_logged():
    robot = ptpin.load_robot("single_link")
    ctrl = PrescribedTimeController(robot, PrescribedTimeParams.paper(compensation="full"))
    push = lambda t, q, v: np.array([60.0 if 3.0 <= t < 3.3 else 0.0])  # > 50 N.m effort limit  # noqa: E731
    res = ptpin.Simulator(robot, integrator="rk4").run(
        ctrl, REF, 6.0, q0=[0.5], v0=[1.0], disturbance=push
    )
    assert np.all(np.isfinite(res.tau_cmd)) and np.all(np.isfinite(res.internal("u")))
    clipped = res.internal("xi1_clipped")[:, 0] > 0
    assert clipped.any() and ctrl.barrier_events >= clipped.sum()
    assert res.t[clipped].min() >= 3.0
    late = res.t > 5.5
    assert np.all(np.abs(res.error[late, 0]) < res.internal("eta")[late, 0])  # recovered


@pytest.mark.parametrize("mode", ["none", "gravity", "full"])
def test_effort_limiter_fits_torques_inside_the_limits(mode):
    robot = ptpin.load_robot("planar_2dof")
    ctrl = PrescribedTimeController(robot, PrescribedTimeParams(compensation=mode))
    q, v = np.array([0.3, -0.5]), np.array([0.4, -0.2])
    u = np.array([400.0, -300.0])  # far beyond what 40 / 20 N.m can give
    tau = ctrl._torque(q, v, u)
    limiter = ctrl._limiter  # carries the controller's inertia (M + h D in "full" mode)
    scaled, s = limiter.scale(q, u, tau)
    assert np.all(np.abs(scaled) <= robot.effort_limit + 1e-9) and 0 < s < 1
    assert np.max(np.abs(scaled) / robot.effort_limit) == pytest.approx(1.0)
    assert ctrl._torque(q, v, s * u) == pytest.approx(scaled)  # direction kept
    limiter.method = "closest"
    closest, u_fit = limiter.fit(q, u, tau)
    assert np.all(np.abs(closest) <= robot.effort_limit + 1e-9)
    assert ctrl._torque(q, v, u_fit) == pytest.approx(closest)  # the plant realises u_fit
    assert np.linalg.norm(u_fit - u) <= np.linalg.norm(s * u - u) + 1e-9
    # no torque in a grid over the box gets closer to u
    best = min(
        np.linalg.norm(ctrl._input_of(q, v, np.array([a, b])) - u)
        for a in np.linspace(-40, 40, 41)
        for b in np.linspace(-20, 20, 41)
    )
    assert np.linalg.norm(u_fit - u) <= best + 1e-9


def test_effort_scale_never_leaves_a_joint_whose_bias_alone_is_past_its_limit():
    """b alone beyond joint 0's limit, M u pulling it back a little: no s >= 0 fits, so the
    fallback (each joint clipped, sign kept) must be taken; before, s came out >= 0 and
    joint 0 was left at 1.1 x its limit."""
    robot = ptpin.load_robot("planar_2dof")
    ctrl = PrescribedTimeController(robot, PrescribedTimeParams(compensation="gravity"))
    limiter, lim = ctrl._limiter, robot.effort_limit
    q = np.array([0.3, -0.5])
    u = np.array([-1.0, 0.5])
    mu = limiter.inertia_times(q, u)
    bias = np.array([1.2 * lim[0], 0.0])
    u = u * (0.1 * lim[0] / abs(mu[0]))  # |M u| on joint 0: a tenth of its limit, inward
    tau = bias + limiter.inertia_times(q, u)
    fitted, s = limiter.scale(q, u, tau)
    assert float(np.squeeze(s)) < 0.0
    assert np.all(np.abs(fitted) <= lim + 1e-12)
    assert fitted == pytest.approx(np.clip(tau, -lim, lim))


def test_linear_eso_option_and_per_joint_gains_on_two_joints():
    robot = ptpin.load_robot("planar_2dof")
    params = PrescribedTimeParams(
        compensation="gravity",
        eta0=[0.5, 0.6],
        eta_T=[0.05, 0.08],
        observer=LinearESOParams(bandwidth=60.0),
    )
    ctrl = PrescribedTimeController(robot, params)
    ref = ptpin.Sinusoid(amplitude=[0.5, 0.4], frequency=[0.3, 0.5], offset=[0.2, -0.3])
    res = ptpin.Simulator(robot).run(ctrl, ref, 3.0, q0=[0.0, -0.1])
    eta = res.internal("eta")
    assert eta.shape == (len(res), 2)
    assert eta[-1] == pytest.approx([0.05, 0.08])
    assert np.all(np.abs(res.error) < eta)
    assert np.abs(res.error[res.t > 1.0]).max(axis=0) == pytest.approx([0, 0], abs=0.02)


def test_time_origin_is_the_reset_time():
    robot = ptpin.load_robot("single_link")
    ctrl = PrescribedTimeController(robot, PrescribedTimeParams.paper(compensation="full"))
    q = lambda t: REF(t).q  # noqa: E731
    ctrl.reset(5.0, q(5.0), np.zeros(1), REF(5.0))
    ctrl.step(5.0, q(5.0), np.zeros(1), REF(5.0))
    assert ctrl.report()["rho"] == pytest.approx(4.0)  # m / T at the start
    with pytest.warns(
        ptpin.GainResolutionWarning, match="called every 0.5 s but was designed for dt=0.001"
    ):
        ctrl.step(5.5, q(5.5), np.zeros(1), REF(5.5))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # warned once only
        ctrl.step(5.5005, q(5.5005), np.zeros(1), REF(5.5005))
    assert ctrl.report()["rho"] == pytest.approx(4.0 / (1.0 - 0.5005))


def test_public_gains_friction_saturation_and_last_step():
    from dataclasses import fields

    from ptpin.controllers.prescribed_time import JOINT_PARAMETERS, SHARED_PARAMETERS

    names = {f.name for f in fields(PrescribedTimeParams)}
    assert set(JOINT_PARAMETERS) | set(SHARED_PARAMETERS) == names
    assert {"eta0", "eta_T", "L2", "k_u", "r1"} <= set(JOINT_PARAMETERS)
    robot = ptpin.load_robot("double_pendulum")
    p = PrescribedTimeParams(eta_T=[0.1, 0.2], L2=[5.0, 6.0], saturate=False)
    ctrl = PrescribedTimeController(robot, p)
    g = ctrl.gains
    assert [f.name for f in fields(g)] == [*JOINT_PARAMETERS, "cross", "rho_max", "w_max", "t_F"]
    assert g.eta_T.tolist() == [0.1, 0.2] and g.L2.tolist() == [5.0, 6.0]
    assert g.k_u.shape == (2,) and g.rho_max == ctrl.rho_max and g.t_F == p.T
    with pytest.raises(ValueError, match="read-only"):
        g.L2[0] = 1.0
    assert isinstance(ctrl.friction, ptpin.joint_friction.JointFriction)
    assert ctrl.saturates is False
    ctrl.reset(0.0, np.array([0.05, -0.05]), np.zeros(2))
    ref = ptpin.Sinusoid(amplitude=0.0, frequency=1.0)(0.0)
    ctrl.step(0.0, np.array([0.05, -0.05]), np.zeros(2), ref)
    rep = ctrl.report()
    assert ctrl.last_error == pytest.approx(rep["e1"]) and ctrl.last_error[0] == pytest.approx(0.05)
    assert ctrl.last_bound == pytest.approx(rep["eta"]) and ctrl.last_bound[1] == pytest.approx(1.0)
    batch = PrescribedTimeController(robot, [p, p.with_(eta_T=0.3)])
    assert batch.gains.eta_T.shape == (2, 2) and batch.gains.eta_T[1].tolist() == [0.3, 0.3]
