"""Batch runs match single runs, scale, and bound their memory."""

from __future__ import annotations

import numpy as np
import pytest

import ptpin
from ptpin.batch import BatchSimulator
from ptpin.plant import SinusoidalDisturbance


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
        ptpin.tracking_params(robot, eta_T=tuple(np.full(7, e)), variant="paper")
        for e in rng.uniform(0.03, 0.05, B)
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
    single = ptpin.PrescribedTimeController(robot, ptpin.tracking_params(robot, variant="paper"))
    with pytest.raises(ptpin.ConfigurationError, match="built for a batch of 4"):
        BatchSimulator(robot, 4).run(single, ptpin.default_reference(robot), 0.1)


@pytest.mark.parametrize("name", ["xarm7", "double_pendulum_continuous", "panda"])
def test_batch_euler_step_equals_single_steps(name):
    """One (B, n) semi-implicit Euler step = B single steps, Coulomb friction included."""
    from ptpin.integrators import SemiImplicitEuler
    from ptpin.plant import Plant

    robot = ptpin.load_robot(name)
    B, n = 5, robot.nv
    rng = np.random.default_rng(7)
    theta = robot.joint_positions(robot.q0) + rng.uniform(-0.3, 0.3, (B, n))
    q = np.array([robot.configuration(th) for th in theta])
    v = rng.normal(0.0, 0.5, (B, n))
    v[0] = 0.0  # at rest: the stiffest dry-friction slope
    tau = rng.normal(0.0, 2.0, (B, n))
    amp = rng.uniform(0.0, 1.0, (B, n))
    dist = lambda t, q, v: amp * np.sin(3.0 * t)  # noqa: E731
    euler = SemiImplicitEuler()
    batch = Plant(robot, disturbance=dist, batch=B)
    if name == "xarm7":
        assert batch.friction.has_coulomb
    qb, vb, ab = euler.step(batch, 0.3, q, v, tau, 1e-3)
    for b in range(B):
        single = Plant(robot, disturbance=lambda t, q, v, b=b: amp[b] * np.sin(3.0 * t))
        q1, v1, a1 = euler.step(single, 0.3, q[b], v[b], tau[b], 1e-3)
        np.testing.assert_allclose(ab[b], a1, rtol=0, atol=1e-12 * max(1.0, np.abs(a1).max()))
        np.testing.assert_allclose(vb[b], v1, rtol=0, atol=1e-12)
        np.testing.assert_allclose(qb[b], q1, rtol=0, atol=1e-12)


def test_batch_with_coulomb_friction_matches_single_runs():
    robot = ptpin.load_robot("xarm7")
    q0 = ptpin.start_configuration(robot)
    ref = ptpin.default_reference(robot, q_start=q0)
    params = ptpin.tracking_params(
        robot, compensation="gravity", variant="paper"
    )  # the batch controller refuses "full"
    B = 2
    q0s = q0 + np.array([[0.0] * robot.nq, [0.01] * robot.nq])
    ctrl = ptpin.PrescribedTimeController(robot, params, batch=B)
    res = BatchSimulator(robot, B).run(ctrl, ref, 0.3, q0=q0s, log_every=1)
    for b in range(B):
        r1 = ptpin.Simulator(robot).run(
            ptpin.PrescribedTimeController(robot, params), ref, 0.3, q0=q0s[b]
        )
        np.testing.assert_allclose(res.log["error"][:, b], r1.error, rtol=0, atol=1e-9)


def _kicked_batch():
    """Two paper rods: item 0 pushed far beyond its motor (diverges), item 1 not."""
    rod = ptpin.load_robot("single_link")
    ref = ptpin.Sinusoid(amplitude=2.0, frequency=1 / np.pi)
    kick = SinusoidalDisturbance(np.zeros((2, 1)), 0.0, np.array([[5e3], [0.2]]))
    make = lambda: ptpin.PrescribedTimeController(rod, ptpin.PrescribedTimeParams.paper(), batch=2)  # noqa: E731
    return rod, ref, kick, make


def test_numpy_batch_keeps_a_diverged_item_at_its_state_of_divergence():
    rod, ref, kick, make = _kicked_batch()
    res = BatchSimulator(rod, 2, max_velocity=50.0).run(
        make(), ref, 2.0, q0=[0.5], disturbance=kick
    )
    single = None
    with pytest.raises(ptpin.SimulationDivergedError) as info:
        ptpin.Simulator(rod, max_velocity=50.0).run(
            ptpin.PrescribedTimeController(rod, ptpin.PrescribedTimeParams.paper()),
            ref, 2.0, q0=[0.5], disturbance=lambda t, q, v: np.array([5e3]),
        )  # fmt: skip
    single = info.value
    assert res.diverged.tolist() == [True, False]
    assert res.diverged_at[0] == pytest.approx(single.t) and np.isnan(res.diverged_at[1])
    np.testing.assert_allclose(res.q_final[0], single.q, rtol=1e-12)
    np.testing.assert_allclose(res.v_final[0], single.v, rtol=1e-12)
    assert np.isnan(res.rms_e1_after_T[0]).all() and np.isfinite(res.rms_e1_after_T[1]).all()


def test_divergence_is_the_same_in_the_numpy_and_compiled_batches(kernel):
    rod, ref, kick, make = _kicked_batch()
    a = BatchSimulator(rod, 2, max_velocity=50.0).run(make(), ref, 2.0, q0=[0.5], disturbance=kick)
    b = ptpin.fast.simulate_batch(
        rod, make(), ref, 2.0, q0=[0.5], disturbance=kick, max_velocity=50.0
    )
    np.testing.assert_array_equal(a.diverged, b.diverged)
    np.testing.assert_allclose(a.diverged_at, b.diverged_at, rtol=1e-12)
    np.testing.assert_allclose(a.q_final, b.q_final, rtol=1e-9)
    np.testing.assert_allclose(a.v_final, b.v_final, rtol=1e-9)
    for key in ("max_abs_tau", "saturated_fraction", "rms_e1_after_T", "bound_violations"):
        np.testing.assert_allclose(getattr(a, key), getattr(b, key), rtol=1e-9, err_msg=key)


def test_pool_workers_default_to_one_kernel_thread(monkeypatch):
    import concurrent.futures as cf
    import os

    from ptpin.dynamics import default_threads

    monkeypatch.delenv("PTPIN_THREADS", raising=False)
    assert default_threads() == max(1, os.cpu_count() or 1)
    with cf.ProcessPoolExecutor(1) as ex:  # sibling workers share the cores
        assert ex.submit(default_threads).result() == 1
    monkeypatch.setenv("PTPIN_THREADS", "3")
    assert default_threads() == 3


class _Passive(ptpin.Controller):
    """Zero torque for a batch (a passive arm falls onto its stops)."""

    def __init__(self, n, batch):
        self.n, self.batch = n, batch

    def reset(self, t, q, v, ref=None):
        pass

    def step(self, t, q, v, ref):
        return np.zeros((self.batch, self.n))


def _passive_panda(B):
    panda = ptpin.load_robot("panda")
    lo, hi = panda.position_limits
    q0s, v0s = np.tile(panda.q0, (4, 1)), np.zeros((4, 7))
    q0s[0, 6], v0s[0, 6] = hi[6] - 0.05, 20.0  # the wrist thrown into its upper stop
    q0s[1, 0], v0s[1, 0] = lo[0] + 0.05, -10.0  # the base into its lower stop
    q0s[2, 3], v0s[2, 3] = hi[3] - 0.02, 3.0  # the elbow, slowly
    ref = ptpin.Sinusoid(amplitude=np.zeros(7), offset=panda.q0)  # only for the error
    return panda, q0s[:B], v0s[:B], ref


def test_batch_with_stops_equals_single_runs_with_stops():
    B, duration = 4, 0.15  # item 3 starts at rest at q0: it reaches no stop by then
    panda, q0s, v0s, ref = _passive_panda(B)
    res = BatchSimulator(panda, B).run(_Passive(7, B), ref, duration, q0=q0s, v0=v0s, log_every=1)
    contacts = []
    for b in range(B):
        r1 = ptpin.Simulator(panda).run(None, None, duration, q0=q0s[b], v0=v0s[b])
        np.testing.assert_allclose(res.log["q"][:, b], r1.q, rtol=0, atol=1e-10)
        np.testing.assert_allclose(res.log["v"][:, b], r1.v, rtol=0, atol=1e-10)
        np.testing.assert_array_equal(res.log["stop_contact"][:, b], r1.stop_contact)
        contacts.append(ptpin.metrics.stop_contacts(r1))
    assert res.stop_contacts.tolist() == contacts
    assert min(contacts[:3]) > 5 and contacts[3] == 0  # items on a stop and one free


def test_no_batch_item_passes_a_limit_by_more_than_the_stated_penetration():
    from ptpin.joint_stops import JointStops

    B = 3
    panda, q0s, v0s, ref = _passive_panda(B)
    res = BatchSimulator(panda, B).run(_Passive(7, B), ref, 1.0, q0=q0s, v0=v0s, log_every=1)
    lo, hi = panda.position_limits
    past = np.maximum(res.log["q"] - hi, lo - res.log["q"]).max(axis=0)  # (B, nv)
    stated = JointStops.for_robot(panda, 1e-3).stated_penetration
    assert past.max() > 0.0 and np.all(res.stop_contacts > 100)  # they fall onto their stops
    assert np.all(past <= stated)
    assert np.abs(res.log["v"]).max() > 20.0  # at speed


def test_batch_without_stops_passes_the_limits_as_single_runs_do():
    B = 2
    panda, q0s, v0s, ref = _passive_panda(B)
    res = BatchSimulator(panda, B, stops=False).run(
        _Passive(7, B), ref, 0.3, q0=q0s, v0=v0s, log_every=1
    )
    lo, hi = panda.position_limits
    assert np.maximum(res.log["q"] - hi, lo - res.log["q"]).max() > 0.1
    assert not res.log["stop_contact"].any() and res.stop_contacts.tolist() == [0, 0]
    for b in range(B):
        r1 = ptpin.Simulator(panda, stops=False).run(None, None, 0.3, q0=q0s[b], v0=v0s[b])
        np.testing.assert_allclose(res.log["q"][:, b], r1.q, rtol=0, atol=1e-10)
        np.testing.assert_allclose(res.log["v"][:, b], r1.v, rtol=0, atol=1e-10)


def test_stop_torque_of_a_batch_is_the_torque_of_each_item():
    from ptpin.joint_stops import JointStops

    panda = ptpin.load_robot("panda")
    stops = JointStops.for_robot(panda, 1e-3)
    lo, hi = panda.position_limits
    rng = np.random.default_rng(2)
    q = 0.5 * (lo + hi) + rng.uniform(-0.3, 0.3, (6, 7)) * (hi - lo)
    v = rng.normal(0.0, 2.0, (6, 7))
    q[0, 6], v[0, 6] = hi[6] + 0.002, 1.0  # in contact, pressing on
    q[1, 0], v[1, 0] = lo[0] - 0.003, -0.5  # at the lower stop
    q[2, 3], v[2, 3] = hi[3] - 0.0005, 2.0  # enters within the step (speculative)
    q[3, 1], v[3, 1] = hi[1] + 0.001, -5.0  # leaving fast: released
    tau, arm, contact = stops.torque_and_slope(q, v, 1e-3)
    assert tau.shape == arm.shape == contact.shape == (6, 7)
    assert np.argwhere(contact).tolist() == [[0, 6], [1, 0], [2, 3]]
    assert np.all(arm[contact] > 0) and np.all(arm[~contact] == 0) and tau[1, 0] > 0
    for b in range(6):
        t1, a1, c1 = stops.torque_and_slope(q[b], v[b], 1e-3)
        np.testing.assert_array_equal(tau[b], t1)
        np.testing.assert_array_equal(arm[b], a1)
        np.testing.assert_array_equal(contact[b], c1)
    # an item beyond its upper limit and moving on is pushed back by k p + c v
    k, c = stops.stiffness, stops.damping
    on = contact & (q > hi) & (v > 0)
    np.testing.assert_allclose(tau[on], -(k * (q - hi + 1e-3 * v) + c * v)[on], rtol=1e-12)


@pytest.mark.parametrize("name", ["xarm7", "panda"])
def test_batch_euler_step_with_items_on_a_stop_equals_single_steps(name):
    """Items in contact (some joints beyond a limit, one entering within the step) and
    items free, in one (B, n) step = B single steps, Coulomb friction included (xarm7)."""
    from ptpin.integrators import SemiImplicitEuler
    from ptpin.joint_stops import JointStops
    from ptpin.plant import Plant

    robot = ptpin.load_robot(name)
    B, n = 5, robot.nv
    lo, hi = robot.position_limits
    rng = np.random.default_rng(11)
    q = 0.5 * (lo + hi) + rng.uniform(-0.3, 0.3, (B, n)) * (hi - lo)
    v = rng.normal(0.0, 0.5, (B, n))
    q[0, 1], v[0, 1] = hi[1] + 0.003, 0.5
    q[1, 0], v[1, 0] = lo[0] - 0.001, -2.0
    q[1, 3], v[1, 3] = hi[3] + 0.002, 0.0
    q[2, 2], v[2, 2] = hi[2] - 0.001, 3.0  # enters within the step
    tau = rng.normal(0.0, 2.0, (B, n))
    stops = JointStops.for_robot(robot, 1e-3)
    euler = SemiImplicitEuler()
    batch = Plant(robot, batch=B, stops=stops)
    qb, vb, ab = euler.step(batch, 0.0, q, v, tau, 1e-3)
    assert batch.last_contact.any(axis=1).tolist() == [True, True, True, False, False]
    for b in range(B):
        single = Plant(robot, stops=stops)
        q1, v1, a1 = euler.step(single, 0.0, q[b], v[b], tau[b], 1e-3)
        np.testing.assert_array_equal(batch.last_contact[b], single.last_contact)
        np.testing.assert_allclose(ab[b], a1, rtol=0, atol=1e-12 * max(1.0, np.abs(a1).max()))
        np.testing.assert_allclose(vb[b], v1, rtol=0, atol=1e-12)
        np.testing.assert_allclose(qb[b], q1, rtol=0, atol=1e-12)
    assert np.all(vb[0, 1] < v[0, 1]) and vb[1, 0] > v[1, 0]  # pushed back into the range
