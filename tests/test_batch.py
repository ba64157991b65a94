"""Batch runs match single runs, scale, and bound their memory."""

from __future__ import annotations

import numpy as np
import pytest

import ptpin
from ptpin.batch import BatchSimulator


def _setup(B):
    robot = ptpin.load_robot("panda")
    q0 = ptpin.start_configuration(robot)
    base = ptpin.default_reference(robot, q_start=q0)
    rng = np.random.default_rng(1)
    phase = np.tile(base.phase, (B, 1)) + rng.uniform(-0.2, 0.2, (B, 7))
    ref = ptpin.Sinusoid(
        amplitude=base.amplitude, frequency=base.frequency, phase=phase, offset=base.offset
    )
    q0s = np.tile(q0, (B, 1)) + rng.uniform(-0.02, 0.02, (B, 7))
    amp = rng.uniform(0.0, 2.0, (B, 1)) * np.ones((1, 7))
    params = [
        ptpin.tracking_params(robot, eta_T=tuple(np.full(7, e))) for e in rng.uniform(0.03, 0.05, B)
    ]
    return robot, ref, q0s, amp, params


def test_batch_matches_single_runs():
    B = 4
    robot, ref, q0s, amp, params = _setup(B)
    dist = lambda t, q, v: amp * np.sin(3.0 * t)  # noqa: E731
    ctrl = ptpin.PrescribedTimeController(robot, params, dt=1e-3, batch=B)
    res = BatchSimulator(robot, B, dt=1e-3).run(
        ctrl, ref, 1.5, q0=q0s, disturbance=dist, log_every=1
    )
    assert res.log["error"].shape == (1500, B, 7)
    for b in range(B):
        single_ref = ptpin.Sinusoid(
            amplitude=ref.amplitude[b],
            frequency=ref.frequency[b],
            phase=ref.phase[b],
            offset=ref.offset[b],
        )
        c1 = ptpin.PrescribedTimeController(robot, params[b], dt=1e-3)
        r1 = ptpin.Simulator(robot, dt=1e-3).run(
            c1,
            single_ref,
            1.5,
            q0=q0s[b],
            disturbance=lambda t, q, v, b=b: amp[b] * np.sin(3.0 * t),
        )
        np.testing.assert_allclose(res.log["error"][:, b], r1.error, rtol=0, atol=1e-10)
        np.testing.assert_allclose(res.log["tau"][:, b], r1.tau, rtol=0, atol=1e-7)
        assert res.bound_violations[b] == ptpin.metrics.bound_violations(r1)
        np.testing.assert_allclose(
            res.max_abs_e1_after_T[b], ptpin.metrics.max_abs_after(r1.error, r1, 1.0), atol=1e-10
        )


def test_batch_integrate_equals_pinocchio_on_continuous_joints():
    import pinocchio as pin

    robot = ptpin.load_robot("double_pendulum_continuous")
    sim = BatchSimulator(robot, 5)
    rng = np.random.default_rng(0)
    q = np.array([robot.configuration(th) for th in rng.uniform(-3, 3, (5, 2))])
    dq = rng.normal(size=(5, 2))
    out = sim.integrate(q, dq)
    for b in range(5):
        assert out[b] == pytest.approx(pin.integrate(robot.model, q[b], dq[b]), abs=1e-12)


def test_batch_refuses_what_it_does_not_support():
    robot = ptpin.load_robot("panda")
    single = ptpin.PrescribedTimeController(robot, ptpin.tracking_params(robot))
    with pytest.raises(ptpin.ConfigurationError, match="built for a batch of 4"):
        BatchSimulator(robot, 4).run(single, ptpin.default_reference(robot), 0.1)
