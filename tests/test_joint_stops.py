"""Hard stops: a passive Panda stays within the stated penetration, a contact
dissipates energy, a steady push rests at tau / k, continuous joints have none."""

from __future__ import annotations

import numpy as np
import pytest

import ptpin
from conftest import one_joint_urdf
from ptpin import metrics
from ptpin.joint_stops import JointStops, StopParams


class _ConstantTorque:
    def __init__(self, tau):
        self.tau = np.asarray(tau, dtype=float)

    def reset(self, t, q, v):
        pass

    def step(self, t, q, v, ref):
        return self.tau


def _past_limits(robot, res):
    lo, hi = robot.position_limits
    return np.maximum(res.joint_pos - hi, lo - res.joint_pos).max(axis=0)


def test_passive_panda_never_passes_a_limit_by_more_than_the_stated_penetration(tmp_path, capsys):
    from ptpin.cli import main

    out = tmp_path / "sim"
    assert main(["simulate", "--robot", "panda", "--out", str(out), "--quiet", "--full-log"]) == 0
    res = ptpin.SimulationResult.load(out / "result.npz")
    panda = ptpin.load_robot("panda")
    stops = JointStops.for_robot(panda, 1e-3)
    past = _past_limits(panda, res)
    assert metrics.stop_contacts(res) > 100  # it falls onto its stops
    assert past.max() > 0.0  # and presses into them
    assert np.all(past <= stops.stated_penetration)
    # the speed-dependent bound with the speeds this run really reached
    assert np.all(past <= stops.max_penetration(np.abs(res.v).max(axis=0), panda.effort_limit))
    assert stops.stated_penetration.max() < 0.01  # [rad]
    assert not (out / "trajectory.csv").exists()  # CSV only on request
    text = capsys.readouterr().out
    assert "hard stops: stated penetration" in text and "held" in text


def test_without_stops_the_passive_panda_passes_its_limits():
    panda = ptpin.load_robot("panda")
    res = ptpin.Simulator(panda, stops=False).run(None, None, 2.0)
    assert _past_limits(panda, res).max() > 0.1
    assert res.stop_contact is not None and not res.stop_contact.any()


def _rotor(tmp_path, **kw):
    # axis z, COM on the axis: no gravity torque; limits [-0.5, 0.5] rad
    return ptpin.load_robot(one_joint_urdf(tmp_path / "r.urdf", lower=-0.5, upper=0.5, **kw))


@pytest.mark.parametrize("integrator", ["euler", "rk4"])
def test_a_stop_contact_dissipates_energy(tmp_path, integrator):
    rotor = _rotor(tmp_path, izz=0.1)  # no gravity, no friction: only the stop acts
    res = ptpin.Simulator(rotor, dt=1e-3, integrator=integrator).run(
        None, None, 1.0, q0=[0.0], v0=[3.0]
    )
    k = 0.1 * (2.0 / 1e-3) ** 2
    spring = 0.5 * k * np.maximum(res.q[:, 0] - 0.5, 0.0) ** 2
    energy = 0.5 * 0.1 * res.v[:, 0] ** 2 + spring  # kinetic + stored in the stop
    hit = np.flatnonzero(res.stop_contact[:, 0])
    assert hit.size > 0 and res.v[hit[0] - 1, 0] == pytest.approx(3.0)  # free flight before
    assert energy.max() <= energy[0] * (1 + 1e-12)
    assert energy[-1] < 0.05 * energy[0]  # critically damped: almost all of it is lost
    if integrator == "euler":  # implicit and speculative: every step loses energy, no overshoot
        assert np.all(np.diff(energy) <= 1e-12)
        assert res.q[:, 0].max() - 0.5 <= 1e-3 * 3.0 / 9  # h v / (1 + W)^2, W = 2
    else:  # RK4 meets the stop at its stages: up to a fraction of a step late
        assert res.q[:, 0].max() - 0.5 <= 0.5 * 1e-3 * 3.0


def test_a_steady_push_rests_at_tau_over_k(tmp_path):
    rotor = _rotor(tmp_path, izz=0.1, damping=0.5)
    res = ptpin.Simulator(rotor, dt=1e-3).run(_ConstantTorque([2.0]), None, 2.0, q0=[0.4])
    stops = JointStops.for_robot(rotor, 1e-3)
    k = 0.1 * (2.0 / 1e-3) ** 2  # I (W / h)^2, independent of the module
    assert stops.stiffness[0] == pytest.approx(k)
    assert res.q[-1, 0] == pytest.approx(0.5 + 2.0 / k, rel=1e-6)
    assert res.stop_contact[-100:, 0].all()
    # the schema's streaming count (what batches report) is the log's count
    from ptpin.scores import score_result

    count = int(res.stop_contact[:, 0].sum())
    assert 100 < count < len(res) and score_result(res, 1.0)["stop_contacts"] == count


def test_continuous_joints_have_no_stops(tmp_path):
    wheel = ptpin.load_robot(one_joint_urdf(tmp_path / "c.urdf", joint_type="continuous"))
    stops = JointStops.for_robot(wheel, 1e-3)
    assert not stops.active and stops.stiffness.tolist() == [0.0]
    res = ptpin.Simulator(wheel, dt=1e-3).run(_ConstantTorque([1.0]), None, 1.0)
    assert not res.stop_contact.any() and metrics.stop_contacts(res) == 0
    assert np.abs(res.v[-1, 0] - 1.0 / 0.1 * (1.0 - 1e-3)) < 1e-9  # tau / I t, unhindered


def test_velocity_limit_violations_are_counted_apart_from_position_ones(tmp_path):
    rotor = ptpin.load_robot(one_joint_urdf(tmp_path / "v.urdf", lower=-100.0, upper=100.0))
    res = ptpin.Simulator(rotor, dt=1e-3).run(_ConstantTorque([1.0]), None, 1.0)
    # v = (tau / I) t = 10 t rad/s passes the 5 rad/s limit after 0.5 s
    expected = int(np.sum(10.0 * res.t > 5.0 + 1e-9))
    assert abs(metrics.velocity_limit_violations(res) - expected) <= 1
    assert metrics.position_limit_violations(res) == 0
    summary = metrics.summary(res, T=0.5)
    assert summary["velocity_limit_violations"] == metrics.velocity_limit_violations(res)
    assert summary["stop_contacts"] == 0


def test_stop_parameters_are_checked():
    with pytest.raises(ptpin.ConfigurationError, match=r"omega_h must be in \(0, 100\], got 0"):
        StopParams(omega_h=0.0)
    with pytest.raises(ValueError, match=r"damping_ratio must be in \(0, 10\], got -1"):
        StopParams(damping_ratio=-1.0)


def test_no_stops_option_on_the_command_line(tmp_path, capsys):
    from ptpin.cli import main

    args = ["simulate", "--robot", "panda", "--duration", "0.5", "--quiet", "--no-stops"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    assert "hard stops off" in capsys.readouterr().out


def test_clear_is_false_whenever_a_stop_acts():
    # random states near and beyond the Panda's limits: a stop that pushes is never skipped,
    # and mid-range states at ordinary speeds are recognised as clear
    panda = ptpin.load_robot("panda")
    stops = JointStops.for_robot(panda, 1e-3)
    lo, hi = panda.position_limits
    rng = np.random.default_rng(3)
    acting = 0
    for _ in range(3000):
        q = rng.uniform(lo - 0.01, hi + 0.01) if rng.random() < 0.5 else hi - rng.random(7) * 0.01
        v = rng.normal(0.0, 5.0, 7)
        _, _, contact = stops.torque_and_slope(q, v, 1e-3)
        if contact.any():
            acting += 1
            assert not stops.clear(q, v, 1e-3), (q, v)
    assert acting > 100
    mid = 0.5 * (lo + hi)
    assert stops.clear(mid, np.full(7, 2.0), 1e-3)
    # the margins: dt * CLEAR_SPEED (50 mrad at 1 ms) inside each limit, |v| < CLEAR_SPEED
    near = mid.copy()
    near[3] = hi[3] - 0.051
    assert stops.clear(near, np.full(7, 2.0), 1e-3)
    near[3] = hi[3] - 0.049  # within the margin: left to the exact test
    assert not stops.clear(near, np.zeros(7), 1e-3)
    assert not stops.clear(mid, np.full(7, 19.0), 1e-3)  # |v| = 50.3 rad/s
    assert not stops.clear(mid, np.full(7, np.nan), 1e-3)
    # a step longer than dt: the general test, h |v| inside every limit
    assert stops.clear(near, np.zeros(7), 2e-3) and not stops.clear(near, np.full(7, 30.0), 2e-3)


def test_joint_stops_derive_once_and_stay_frozen(tmp_path):
    import dataclasses

    stops = JointStops.for_robot(_rotor(tmp_path), 1e-3)
    before = dict(vars(stops))
    stops.torque_and_slope(np.array([0.0]), np.array([1.0]), 1e-3)
    stops.torque_and_slope(np.zeros((3, 1)), np.zeros((3, 1)), 1e-3)  # a batch too
    stops.clear(np.array([0.49]), np.array([20.0]), 1e-3)
    assert vars(stops).keys() == before.keys()  # nothing cached later into the instance
    assert all(vars(stops)[k] is v for k, v in before.items())
    with pytest.raises(dataclasses.FrozenInstanceError):
        stops.dt = 2e-3  # type: ignore[misc]
    zero = stops.torque_and_slope(np.array([0.0]), np.array([1.0]), 1e-3)
    assert not any(a.flags.writeable for a in zero)  # shared: nobody may write into them
    # the stated penetration is the bound at the design speed and the effort limit (10 N.m)
    assert stops.stated_penetration[0] == pytest.approx(
        1e-3 * 50.0 / 9 + 10.0 / (0.1 * 2000.0**2), rel=1e-12
    )


def test_joint_stops_refuse_inconsistent_arrays():
    good = dict(
        lower=[-1.0, -np.inf],
        upper=[1.0, np.inf],
        stiffness=[4e5, 0.0],
        damping=[400.0, 0.0],
        omega=[2000.0, 0.0],
        q_index=[0],
        v_index=[0],
        dt=1e-3,
        stated_penetration=[0.0, 0.0],
    )
    JointStops(**good)
    cases = [
        ({"upper": [1.0]}, r"arrays must all have nv values, got sizes"),
        ({"lower": [2.0, -np.inf]}, r"finite with lower < upper, got lower \[2.0\], upper \[1.0\]"),
        ({"stiffness": [0.0, 0.0]}, r"stiffness of the stopped joints must be finite and > 0"),
        ({"damping": [-1.0, 0.0]}, r"damping finite and >= 0, got stiffness \[400000.0\]"),
        ({"v_index": [2]}, r"v_index must be distinct indices in \[0, 2\), .* got v_index \[2\]"),
        ({"v_index": [0, 1]}, r"one entry per stopped joint, got \[0\] and \[0, 1\]"),
        ({"q_index": [0.5]}, r"q_index must hold integers, got \[0.5\]"),
        ({"dt": 0.0}, r"dt must be a finite number > 0 \[s\], got 0.0"),
    ]
    for change, match in cases:
        with pytest.raises(ptpin.ConfigurationError, match=match):
            JointStops(**{**good, **change})
    with pytest.raises(ValueError):  # the built-in it also derives from
        JointStops(**{**good, "dt": -1.0})
