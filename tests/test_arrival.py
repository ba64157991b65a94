"""The bandwidth design and the prescribed-time arrival (issue 12, points 2 and 4)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import ptpin
from ptpin.arrival import BETA_PEAK_ACCELERATION, PrescribedTimeBlend
from ptpin.controllers import PrescribedTimeController, PrescribedTimeParams
from ptpin.tracking import default_reference, parse_disturbance, start_configuration
from ptpin.tuning import bandwidth_gains, default_bandwidth


def test_blend_starts_at_the_state_and_arrives_at_T_with_bounded_acceleration():
    e0, de0, T = np.array([0.2, -0.1]), np.array([0.5, 0.0]), 0.8
    b = PrescribedTimeBlend(e0=e0, de0=de0, T=T)
    d, dv, da = b.evaluate(0.0)
    assert d == pytest.approx(e0) and dv == pytest.approx(de0) and da == pytest.approx(0.0)
    for t in (T - 1e-9, T, 2 * T):
        d, dv, da = b.evaluate(t)
        assert np.abs(d).max() < 1e-12 and np.abs(dv).max() < 1e-6 and np.abs(da).max() < 1e-4
    ts = np.linspace(0, T, 4001)
    x = np.array([b.evaluate(t)[0] for t in ts])
    a = np.array([b.evaluate(t)[2] for t in ts])
    # derivatives are consistent (finite differences) and within the stated peak
    fd = np.gradient(np.gradient(x, ts, axis=0), ts, axis=0)
    assert np.abs(fd[5:-5] - a[5:-5]).max() < 1e-3 * np.abs(a).max()
    assert np.all(np.abs(a).max(axis=0) <= b.peak_acceleration() * (1 + 1e-9))
    # position only: the bound is attained, 10 / sqrt(3) |e0| / T^2
    a0 = np.array([PrescribedTimeBlend(e0=e0, de0=0 * e0, T=T).evaluate(t)[2] for t in ts])
    assert np.abs(a0).max(axis=0) == pytest.approx(
        BETA_PEAK_ACCELERATION * np.abs(e0) / T**2, rel=1e-4
    )


def test_bandwidth_gains_give_the_chosen_loop_whatever_the_bound():
    for eta_T, L2 in ((0.01, 5.0), (0.2, 40.0)):
        g = bandwidth_gains(40.0, 0.8, eta_T, L2)
        a, b, c = g["k_alpha"] / eta_T, g["k_u"], g["cross"] * L2**2 / eta_T**2
        assert a + b == pytest.approx(2 * 0.8 * 40.0) and a * b + c == pytest.approx(1600.0)
    assert default_bandwidth(1e-3) == pytest.approx(50.0)
    assert default_bandwidth(4e-3) == pytest.approx(0.5 / (4 * 4e-3))


def test_paper_linearisation_matches_the_spec_numbers():
    robot = ptpin.load_robot("panda")
    ctrl = PrescribedTimeController(robot, ptpin.tracking_params(robot, variant="paper"))
    lin = ctrl.linearised_gains()
    g = ctrl.gains
    kp = (g.k_u + g.L2**2) * g.k_alpha / g.eta_T + g.L2**2 / g.eta_T**2
    assert lin.kp == pytest.approx(kp) and lin.kd == pytest.approx(
        g.k_u + g.L2**2 + g.k_alpha / g.eta_T
    )
    assert lin.kp[0] == pytest.approx(33600, rel=0.02) and lin.omega_n[0] == pytest.approx(
        183, rel=0.02
    )
    assert g.bandwidth == pytest.approx(lin.omega_n) and g.damping == pytest.approx(lin.zeta)


@pytest.mark.parametrize("omega", [20.0, 60.0])
def test_blend_loop_after_T_has_the_chosen_bandwidth(omega):
    """A small step after a 1 ms blend: the error follows e0 (1 + omega t) exp(-omega t)."""
    robot = ptpin.load_robot("double_pendulum")
    p = PrescribedTimeParams(
        variant="blend", compensation="full", T=1e-3, bandwidth=omega, eta_T=0.05, L2=3.0
    )
    ctrl = PrescribedTimeController(robot, p)
    lin = ctrl.linearised_gains()
    assert lin.omega_n == pytest.approx(omega) and lin.zeta == pytest.approx(1.0)
    ref = ptpin.Sinusoid(amplitude=0.0, frequency=1.0, offset=[0.3, -0.2])
    e0 = np.array([0.01, -0.01])
    res = ptpin.Simulator(robot).run(ctrl, ref, 0.3, q0=np.array([0.3, -0.2]) + e0)
    t = res.t[res.t >= 2e-3]
    e = res.error[res.t >= 2e-3]
    model = e0 * (1 + omega * t[:, None]) * np.exp(-omega * t[:, None])
    assert np.abs(e - model).max() < 0.08 * 0.01
    # a loop at 1.5 omega would not match: the test discriminates
    w2 = 1.5 * omega
    other = e0 * (1 + w2 * t[:, None]) * np.exp(-w2 * t[:, None])
    assert np.abs(e - other).max() > 0.15 * 0.01


def _arrival(robot_name: str, e: float, T: float):
    robot = ptpin.load_robot(robot_name)
    qs = start_configuration(robot)
    ref = default_reference(robot, q_start=qs)
    sign = np.where(np.arange(robot.nv) % 2 == 0, 1.0, -1.0)
    q0 = robot.configuration(robot.joint_positions(qs) + sign * e)
    p = ptpin.tracking_params(robot, variant="blend", T=T, eta_T=0.01, eta0=0.04)
    ctrl = PrescribedTimeController(robot, p)
    res = ptpin.Simulator(robot).run(
        ctrl, ref, T + 0.5, q0=q0, disturbance=parse_disturbance("sine", robot)
    )
    inside = np.abs(res.error) < 0.01
    entry = np.array([res.t[np.nonzero(~inside[:, j])[0][-1] + 1] for j in range(robot.nv)])
    model, data = robot.model, robot.model.createData()
    fb = 0.0
    u, z3 = res.internal("u"), res.internal("z3")
    for k in range(len(res.t)):
        M = pin.crba(model, data, res.q[k])
        M = np.triu(M) + np.triu(M, 1).T
        fb = max(fb, float(np.abs(M @ (u[k] + z3[k] - res.a_ref[k])).max()))
    return entry, fb, res


@pytest.mark.parametrize(("robot_name", "e"), [("panda", 0.1), ("ur5", 0.2), ("xarm7", 0.2)])
def test_joints_arrive_together_at_T_and_T_trades_time_for_torque(robot_name, e):
    peaks = {}
    for T in (0.5, 2.0):
        entry, peaks[T], res = _arrival(robot_name, e, T)
        assert np.all(entry <= T) and np.all(entry >= 0.5 * T), entry
        assert np.ptp(entry) < 0.1 * T  # together
        after = res.t >= T
        assert np.abs(res.error[after]).max() < 0.01
    assert peaks[2.0] <= 0.5 * peaks[0.5], peaks


class _Noisy:
    """Measurement noise on q and v (sigma_q [rad], sigma_v [rad/s]) in front of a controller."""

    def __init__(self, ctrl, robot, sq=1e-4, sv=1e-3, seed=0):
        self.c, self.r, self.sq, self.sv = ctrl, robot, sq, sv
        self.rng = np.random.default_rng(seed)

    def reset(self, t, q, v, ref=None):
        self.c.reset(t, q, v, ref) if ref is not None else self.c.reset(t, q, v)

    def step(self, t, q, v, ref):
        theta = self.r.joint_positions(q) + self.rng.normal(0.0, self.sq, self.r.nv)
        noisy_v = v + self.rng.normal(0.0, self.sv, self.r.nv)
        return self.c.step(t, self.r.configuration(theta), noisy_v, ref)


def test_noise_torque_variation_within_twice_computed_torque_eso_at_the_same_bandwidth():
    from ptpin.metrics import torque_total_variation
    from ptpin.tracking import run_tracking
    from test_degradation import _ComputedTorqueESO

    robot = ptpin.load_robot("panda")
    ptc = PrescribedTimeController(robot, ptpin.tracking_params(robot, variant="blend"))
    omega = float(ptc.linearised_gains().omega_n[0])
    runs = [
        run_tracking(
            robot, controller=_Noisy(c, robot), duration=1.5, disturbance="sine", check=False
        )
        for c in (ptc, _ComputedTorqueESO(robot, omega=omega))
    ]
    tv = [torque_total_variation(r.result).sum() for r in runs]
    rms = [max(r.metrics["rms_e1_after_T"]) for r in runs]
    assert tv[0] <= 2.0 * tv[1], tv
    assert rms[0] <= 1.5 * rms[1], rms
    paper = PrescribedTimeController(
        robot, ptpin.tracking_params(robot, variant="paper")
    )  # the old default
    old = run_tracking(
        robot, controller=_Noisy(paper, robot), duration=1.5, disturbance="sine", check=False
    )
    assert torque_total_variation(old.result).sum() > 3.0 * tv[0]  # what the bandwidth design fixed


def test_blend_runs_as_a_batch_exactly_as_single_runs():
    from ptpin.batch import BatchSimulator
    from test_batch import _setup

    B = 3
    robot, ref, q0s, amp, params = _setup(B)
    params = [p.with_(variant="blend") for p in params]
    ctrl = PrescribedTimeController(robot, params, dt=1e-3, batch=B)
    res = BatchSimulator(robot, B, dt=1e-3).run(
        ctrl, ref, 0.6, q0=q0s, disturbance=lambda t, q, v: amp * np.sin(3.0 * t), log_every=1
    )
    for b in range(B):
        single = ptpin.Sinusoid(
            amplitude=ref.amplitude[b],
            frequency=ref.frequency[b],
            phase=ref.phase[b],
            offset=ref.offset[b],
        )
        r1 = ptpin.Simulator(robot, dt=1e-3).run(
            PrescribedTimeController(robot, params[b], dt=1e-3),
            single,
            0.6,
            q0=q0s[b],
            disturbance=lambda t, q, v, b=b: amp[b] * np.sin(3.0 * t),
        )
        np.testing.assert_allclose(res.log["error"][:, b], r1.error, atol=1e-12)
        assert np.abs(r1.error).max() > 1e-3  # the start error was there to remove
