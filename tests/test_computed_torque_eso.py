"""Computed torque + ESO and ADRC with model feed-forward against their linear theory."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import ptpin
from conftest import without_damping
from ptpin.controllers.computed_torque_eso import (
    ADRCFeedforwardController,
    ComputedTorqueESOController,
    ComputedTorqueESOParams,
)
from ptpin.errors import ConfigurationError
from ptpin.model_error import with_effort_limits


@pytest.fixture(scope="module")
def pendulum() -> ptpin.Robot:
    return ptpin.load_robot("double_pendulum")


@pytest.mark.parametrize("cls", [ComputedTorqueESOController, ADRCFeedforwardController])
def test_exact_model_gives_the_critically_damped_error(pendulum, cls):
    w, dt = 10.0, 1e-4
    ctrl = cls(pendulum, ComputedTorqueESOParams(bandwidth=w, observer_ratio=4.0), dt=dt)
    e0 = np.array([0.2, -0.1])
    ref = ptpin.Constant([0.5, 0.3])
    res = ptpin.Simulator(pendulum, dt=dt, integrator="rk4").run(ctrl, ref, 1.0, q0=ref.value - e0)
    # e = q_d - q obeys e'' + 2 w e' + w^2 e = 0 when z3 = f = 0: e(t) = e0 (1 + w t) exp(-w t)
    expected = np.outer((1 + w * res.t) * np.exp(-w * res.t), e0)
    assert np.max(np.abs(-res.error - expected)) < 0.01 * np.abs(e0).max()


def test_z3_converges_to_minus_inverse_inertia_times_the_disturbance(pendulum):
    # no joint damping: with it, a sampled loop sees (M + h D)^-1 (joint_friction.sampled_armature)
    pendulum = without_damping(pendulum)
    w, dt = 20.0, 1e-3
    ctrl = ComputedTorqueESOController(pendulum, ComputedTorqueESOParams(bandwidth=w), dt=dt)
    tau_d = np.array([0.03, -0.02])
    ref = ptpin.Constant([0.5, 0.3])
    res = ptpin.Simulator(pendulum, dt=dt).run(
        ctrl, ref, 3.0, q0=ref.value, disturbance=lambda t, q, v: tau_d
    )
    # plant: M q'' + C v + G + tau_d = tau = M u + C v + G  ->  q'' = u - M^-1 tau_d
    M = pin.crba(pendulum.model, pendulum.model.createData(), res.q[-1])
    M = np.triu(M) + np.triu(M, 1).T
    f = -np.linalg.solve(M, tau_d)
    assert np.allclose(res.internals["z3"][-1], f, rtol=1e-3, atol=1e-6)
    assert np.max(np.abs(res.error[-100:])) < 1e-6  # the offset a PD would leave is removed
    assert np.max(np.abs(res.error)) > 1e-4  # ... after a transient the disturbance did cause


def test_saturated_torque_is_inside_the_limits_and_the_observer_gets_what_was_applied(pendulum):
    limited = with_effort_limits(without_damping(pendulum), 0.5)
    ctrl = ComputedTorqueESOController(limited, ComputedTorqueESOParams(bandwidth=20.0))
    q = np.array([0.0, 0.0])
    v = np.zeros(2)
    ctrl.reset(0.0, q, v)
    ref = ptpin.Constant([1.0, -1.0])(0.0)
    tau = ctrl.step(0.0, q, v, ref)
    assert np.all(np.abs(tau) <= 0.5 + 1e-9)
    u_applied = ctrl.report()["u_applied"]
    model = limited.model
    # the acceleration the plant gets from tau: M u_applied + G = tau (v = 0, no friction)
    assert np.allclose(pin.rnea(model, model.createData(), q, v, u_applied), tau, atol=1e-9)
    assert not np.allclose(u_applied, ctrl.report()["u"])


def test_a_bandwidth_the_step_cannot_resolve_is_refused(pendulum):
    with pytest.raises(ConfigurationError, match=r"ESO bandwidth 2400 rad/s.*dt < 0.000833"):
        ComputedTorqueESOController(
            pendulum, ComputedTorqueESOParams(bandwidth=600.0, observer_ratio=4.0), dt=1e-3
        )


def test_observer_feedback_ignores_velocity_noise_that_measured_feedback_passes_on(pendulum):
    """ADRC's PD acts on the ESO's z2, estimated from q alone: noise on the
    measured v reaches its torque only through C(q, v) v."""
    from ptpin.measurement import Noisy

    ref = ptpin.Constant([0.5, 0.3])
    tv = {}
    for cls in (ComputedTorqueESOController, ADRCFeedforwardController):
        ctrl = cls(pendulum, ComputedTorqueESOParams(bandwidth=30.0))
        noisy = Noisy(ctrl, pendulum, sigma_q=0.0, sigma_v=0.05, seed=3)
        res = ptpin.Simulator(pendulum).run(noisy, ref, 1.0, q0=ref.value)
        tv[cls.feedback] = np.sum(np.abs(np.diff(res.tau, axis=0)))
    assert tv["observer"] < 0.1 * tv["measured"]


def test_the_friction_model_compensated_is_public_and_read_only():
    from ptpin.controllers import ADRCController, ComputedTorqueESOController

    robot = ptpin.load_robot("panda")
    for cls in (ComputedTorqueESOController, ADRCController):
        f = cls(robot).friction
        np.testing.assert_array_equal(f.damping, robot.damping)
        np.testing.assert_array_equal(f.coulomb, robot.friction)
        with pytest.raises(AttributeError):
            cls(robot).friction = f
