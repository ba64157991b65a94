"""The simulator against independent physics: energy, integrator order, an
independent ODE solution, continuous joints, friction, saturation, errors."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import ptpin
from conftest import D_ROD, I_ROD, L_HALF, M_ROD, G, one_joint_urdf, rod_energy, without_damping
from ptpin.trajectories import ReferenceSample


def _rod_rhs(t, y, d=D_ROD, tau=0.0):
    theta, omega = y
    return [omega, (tau - d * omega - M_ROD * G * L_HALF * np.cos(theta)) / I_ROD]


def _final_state(robot, integrator, dt, duration=1.0, q0=0.3, v0=0.0):
    sim = ptpin.Simulator(robot, dt=dt, integrator=integrator)
    res = sim.run(None, None, duration, q0=[q0], v0=[v0])
    # one more step beyond the last logged sample is not logged: integrate it here
    return res


def test_passive_rod_conserves_energy_with_rk4(single_link):
    rod = without_damping(single_link)
    # from horizontal the rod swings to -pi, which its URDF limit (-3.14159) stops: no stops here
    res = ptpin.Simulator(rod, dt=1e-3, integrator="rk4", stops=False).run(
        None, None, 10.0, q0=[0.0]
    )
    e = rod_energy(res.q[:, 0], res.v[:, 0])
    assert np.ptp(res.q[:, 0]) > 3.0  # it really swings
    assert np.max(np.abs(e - e[0])) < 1e-8 * (M_ROD * G * L_HALF)


def test_passive_rod_semi_implicit_euler_energy_error_bounded(single_link):
    rod = without_damping(single_link)
    res = ptpin.Simulator(rod, dt=1e-3, integrator="euler").run(None, None, 10.0, q0=[0.0])
    e = rod_energy(res.q[:, 0], res.v[:, 0])
    drift = np.abs(e - e[0])
    # symplectic: error O(dt), oscillating, not growing over the run
    assert drift.max() < 1e-2 * (M_ROD * G * L_HALF)
    assert drift[-2000:].max() < 2.0 * drift[:2000].max() + 1e-12


def test_damped_rod_loses_energy_at_rate_d_v_squared(single_link):
    # 1 s: the balance error peaks in the first swing (the same maximum as over 3 s)
    res = ptpin.Simulator(single_link, dt=1e-4, integrator="rk4").run(
        None, None, 1.0, q0=[1.0], v0=[2.0]
    )
    e = rod_energy(res.q[:, 0], res.v[:, 0])
    dissipated = np.concatenate(
        [[0.0], np.cumsum(np.diff(res.t) * 0.5 * D_ROD * (res.v[1:, 0] ** 2 + res.v[:-1, 0] ** 2))]
    )
    assert e[-1] < e[0] - 0.1  # it loses a lot
    assert np.max(np.abs((e - e[0]) + dissipated)) < 1e-5


@pytest.mark.parametrize(("integrator", "order"), [("euler", 1), ("rk4", 4)])
def test_integrator_convergence_order(single_link, integrator, order):
    ref = solve_ivp(_rod_rhs, (0, 1.0), [0.3, 1.0], method="DOP853", rtol=1e-13, atol=1e-13)
    theta_T = ref.y[0, -1]
    errors = []
    dts = [0.01, 0.005, 0.0025] if integrator == "rk4" else [0.004, 0.002, 0.001]
    for dt in dts:
        sim = ptpin.Simulator(single_link, dt=dt, integrator=integrator)
        res = sim.run(
            None, None, 1.0 + dt, q0=[0.3], v0=[1.0]
        )  # the last logged sample is at t = 1
        assert res.t[-1] == pytest.approx(1.0)
        errors.append(abs(res.q[-1, 0] - theta_T))
    slopes = np.diff(np.log(errors)) / np.diff(np.log(dts))
    assert slopes == pytest.approx([order, order], abs=0.25)


def test_free_swing_matches_solve_ivp(single_link):
    res = ptpin.Simulator(single_link, dt=1e-3, integrator="rk4").run(
        None, None, 5.0, q0=[0.5], v0=[1.0]
    )
    ref = solve_ivp(_rod_rhs, (0, 5.0), [0.5, 1.0], t_eval=res.t, rtol=1e-12, atol=1e-12)
    assert np.max(np.abs(res.q[:, 0] - ref.y[0])) < 1e-9
    assert np.max(np.abs(res.v[:, 0] - ref.y[1])) < 1e-8
    assert np.max(np.abs(res.ddq[:, 0] - np.array([_rod_rhs(0, y)[1] for y in ref.y.T]))) < 1e-7


def test_continuous_joints_integrate_like_revolute_ones():
    cont = ptpin.load_robot("double_pendulum_continuous")
    rev = ptpin.load_robot("double_pendulum")
    theta0 = np.array([2.9, -1.0])
    v0 = np.array([6.0, 0.0])
    rc = ptpin.Simulator(cont, dt=1e-3, integrator="rk4").run(
        None, None, 3.0, q0=cont.configuration(theta0), v0=v0
    )
    rr = ptpin.Simulator(rev, dt=1e-3, integrator="rk4").run(None, None, 3.0, q0=theta0, v0=v0)
    wrapped = np.remainder(rr.q + np.pi, 2 * np.pi) - np.pi
    assert np.max(np.abs(np.angle(np.exp(1j * (rc.joint_pos - wrapped))))) < 1e-8
    assert rr.q[:, 0].max() > np.pi  # it crossed the +-pi seam
    norms = rc.q[:, 0::2] ** 2 + rc.q[:, 1::2] ** 2
    assert np.max(np.abs(norms - 1.0)) < 1e-12


class _ConstantTorque:
    def __init__(self, tau):
        self.tau = np.asarray(tau, dtype=float)
        self.calls = 0

    def reset(self, t, q, v):
        self.calls = 0

    def step(self, t, q, v, ref):
        self.calls += 1
        return self.tau


def test_effort_saturation_clips_and_is_logged(single_link):
    ctrl = _ConstantTorque([120.0])  # effort limit is 50 N.m
    res = ptpin.Simulator(single_link, dt=1e-3).run(ctrl, None, 0.05)
    assert np.all(res.tau_cmd[:, 0] == 120.0)
    assert np.all(res.tau[:, 0] == 50.0)
    assert res.saturated.all() and res.saturated_fraction[0] == 1.0
    # semi-implicit Euler logs the step's acceleration: (I + dt d) a = tau - d v - G
    theta, omega = res.q[3, 0], res.v[3, 0]
    gravity = M_ROD * G * L_HALF * np.cos(theta)
    expected = (50.0 - D_ROD * omega - gravity) / (I_ROD + 1e-3 * D_ROD)
    assert res.ddq[3, 0] == pytest.approx(expected, rel=1e-9)
    assert (res.v[4, 0] - res.v[3, 0]) / 1e-3 == pytest.approx(expected, rel=1e-9)
    res_off = ptpin.Simulator(single_link, dt=1e-3, saturate=False).run(ctrl, None, 0.05)
    assert np.all(res_off.tau[:, 0] == 120.0) and not res_off.saturated.any()


def test_disturbance_enters_as_in_equation_1(single_link):
    ctrl = _ConstantTorque([1.0])
    res = ptpin.Simulator(single_link, dt=1e-3, integrator="rk4").run(
        ctrl, None, 0.01, q0=[0.2], v0=[0.5], disturbance=lambda t, q, v: np.array([0.7])
    )
    assert res.disturbance[:, 0] == pytest.approx(0.7)
    assert res.ddq[0, 0] == pytest.approx(_rod_rhs(0, [0.2, 0.5], tau=1.0 - 0.7)[1], rel=1e-9)


def test_coulomb_friction_holds_below_and_slips_above_its_level(tmp_path):
    rotor = ptpin.load_robot(one_joint_urdf(tmp_path / "r.urdf", friction=1.0, izz=0.01))
    held = ptpin.Simulator(rotor, dt=1e-3).run(_ConstantTorque([0.8]), None, 1.0)
    # below the friction level the smoothed model creeps at v_s atanh(tau / f), no faster
    assert held.v[-1, 0] == pytest.approx(0.01 * np.arctanh(0.8), rel=1e-6)
    assert np.max(np.abs(held.v)) <= 0.01 * np.arctanh(0.8) * (1 + 1e-9)
    # it spins 25 rad in 1 s, past its +-3 rad limits, which are not the subject here
    slip = ptpin.Simulator(rotor, dt=1e-3, stops=False).run(_ConstantTorque([1.5]), None, 1.0)
    accel = np.diff(slip.v[500:, 0]).mean() / 1e-3
    assert accel == pytest.approx((1.5 - 1.0) / 0.01, rel=1e-3)


def test_control_period_is_a_zero_order_hold(single_link):
    ctrl = _ConstantTorque([0.0])
    res = ptpin.Simulator(single_link, dt=1e-4).run(ctrl, None, 0.1, control_dt=1e-3)
    assert ctrl.calls == 100 and len(res) == 100
    assert np.diff(res.t) == pytest.approx(1e-3)
    with pytest.raises(ptpin.ConfigurationError, match="integer multiple"):
        ptpin.Simulator(single_link, dt=1e-3).run(ctrl, None, 0.1, control_dt=1.5e-3)


def test_payload_changes_the_plant_only(single_link):
    heavy = ptpin.with_payload(single_link, 0.5)  # at the rod's tip frame
    import pinocchio as pin

    g = pin.computeGeneralizedGravity(heavy.model, heavy.model.createData(), np.array([0.4]))
    assert g[0] == pytest.approx((M_ROD * L_HALF + 0.5 * 2 * L_HALF) * G * np.cos(0.4))
    g0 = pin.computeGeneralizedGravity(
        single_link.model, single_link.model.createData(), np.array([0.4])
    )
    assert g0[0] == pytest.approx(M_ROD * L_HALF * G * np.cos(0.4))
    scaled = ptpin.scale_masses(single_link, 1.2)
    assert scaled.total_mass == pytest.approx(1.2 * single_link.total_mass)


def test_result_round_trips_npz_and_csv(single_link, tmp_path):
    class Reporting(_ConstantTorque):
        def report(self):
            return {"gain": np.array([self.calls * 1.0])}

    res = ptpin.Simulator(single_link, dt=1e-3).run(Reporting([0.1]), None, 0.02)
    back = ptpin.SimulationResult.load(res.save(tmp_path / "run.npz"))
    assert np.array_equal(back.q, res.q) and np.array_equal(
        back.internal("gain"), res.internal("gain")
    )
    assert back.meta["robot"] == "single_link" and back.joint_names == ["theta"]
    csv = res.to_csv(tmp_path / "run.csv").read_text().splitlines()
    assert csv[0].split(",")[:3] == ["t [s]", "joint_pos[theta] [rad]", "q_ref[theta] [rad]"]
    assert "gain[theta]" in csv[0] and len(csv) == len(res) + 1
    with pytest.raises(ptpin.ConfigurationError, match=r"no internal 'xi'.*gain"):
        res.internal("xi")


def test_log_decimation(single_link):
    res = ptpin.Simulator(single_link, dt=1e-3).run(None, None, 1.0, log_every=10)
    assert len(res) == 100 and res.t[1] == pytest.approx(0.01)


class _Unstable:
    def reset(self, t, q, v):
        pass

    def step(self, t, q, v, ref):
        return 1e4 * (q + v)


def test_divergence_stops_with_time_state_and_partial_log(single_link):
    sim = ptpin.Simulator(single_link, dt=1e-3, saturate=False)
    with pytest.raises(ptpin.SimulationDivergedError, match=r"diverged at t = [0-9.]+ s") as info:
        sim.run(_Unstable(), None, 10.0, q0=[0.1])
    err = info.value
    assert 0 < err.t < 10.0
    assert not (np.all(np.isfinite(err.v)) and np.max(np.abs(err.v)) <= 1e3)
    assert err.result is not None and len(err.result) == round(err.t / 1e-3)
    assert np.all(np.isfinite(err.result.v))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"dt": 0.0}, r"dt must be a finite number > 0 \[s\], got 0.0"),
        ({"dt": float("nan")}, "dt must be a finite number > 0"),
        ({"integrator": "leapfrog"}, "unknown integrator 'leapfrog'; valid: euler, rk4"),
    ],
)
def test_simulator_rejects_bad_options(single_link, kwargs, match):
    with pytest.raises((ptpin.ConfigurationError, ptpin.UnknownNameError), match=match):
        ptpin.Simulator(single_link, **kwargs)


def test_run_rejects_bad_inputs(single_link):
    sim = ptpin.Simulator(single_link)
    with pytest.raises(ptpin.ConfigurationError, match=r"q0 must have shape \(1,\)"):
        sim.run(None, None, 1.0, q0=[0.0, 1.0])
    with pytest.raises(ptpin.ConfigurationError, match="duration must be a finite number > 0"):
        sim.run(None, None, -1.0)
    with pytest.raises(ptpin.ConfigurationError, match=r"reference q must have shape \(1,\)"):
        sim.run(None, lambda t: ReferenceSample(np.zeros(2), np.zeros(2), np.zeros(2)), 1.0)
    cont = ptpin.load_robot("double_pendulum_continuous")
    with pytest.raises(ptpin.ConfigurationError, match="cos, sin"):
        ptpin.Simulator(cont).run(None, None, 1.0, q0=[1.0, 1.0, 1.0, 0.0])


def test_a_minimal_user_controller_runs_through_the_adapter(single_link):
    from ptpin.controllers.base import UserController, as_controller

    class Minimal:  # only the two methods the README promises
        def reset(self, t, q, v):
            self.started = (t, float(q[0]))

        def step(self, t, q, v, ref):
            return np.array([5.0 * (ref.q[0] - q[0]) - 1.0 * v[0]])

    user = Minimal()
    wrapped = as_controller(user)
    assert isinstance(wrapped, UserController) and isinstance(wrapped, ptpin.Controller)
    assert wrapped.control_dt is None and not wrapped.reports and wrapped.report() == {}
    assert as_controller(wrapped) is wrapped  # a Controller is used as it is
    res = ptpin.Simulator(single_link, dt=1e-3).run(user, None, 0.2, q0=[0.3])
    assert user.started == (0.0, 0.3)
    # the logged command is what the law gives at each logged state (reference: hold q0)
    np.testing.assert_allclose(
        res.tau_cmd[:, 0], 5.0 * (0.3 - res.q[:, 0]) - res.v[:, 0], rtol=1e-12
    )
    assert res.meta["controller"] == {"type": "Minimal"}
    with pytest.raises(ptpin.ConfigurationError, match=r"must have reset\(t, q, v\).*no step\(\)"):
        ptpin.Simulator(single_link).run(
            type("NoStep", (), {"reset": lambda s, t, q, v: None})(), None, 0.1
        )


def test_the_controller_protocol_gives_ref_period_and_report(single_link):
    seen = {}

    class Mine(ptpin.Controller):
        control_dt = 2e-3

        def reset(self, t, q, v, ref=None):
            seen["ref0"] = None if ref is None else float(ref.q[0])

        def step(self, t, q, v, ref):
            self.t = t
            return np.zeros(1)

        def report(self):
            return {"t_seen": np.array([self.t])}

    res = ptpin.Simulator(single_link, dt=1e-3).run(Mine(), None, 0.1, q0=[0.4])
    assert seen["ref0"] == pytest.approx(0.4)  # the first reference sample, given to reset
    assert len(res) == 50 and res.meta["control_dt"] == pytest.approx(2e-3)
    np.testing.assert_allclose(res.internal("t_seen")[:, 0], res.t)
    with pytest.raises(ptpin.ConfigurationError, match="differs from the controller's dt"):
        ptpin.Simulator(single_link, dt=1e-3).run(Mine(), None, 0.1, control_dt=1e-3)
