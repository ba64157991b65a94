"""The shortcuts of the Python loop's per-step cost (issue 9) change no number.

Semi-implicit Euler skips the stops' test along a run while a lower bound of
``JointStops.slack`` stays positive; the log stacks the contacts as one copy.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

import ptpin
from ptpin.integrators import Integrator, get_integrator
from ptpin.joint_stops import CLEAR_SPEED, JointStops
from ptpin.plant import Plant, SinusoidalDisturbance
from ptpin.trajectories import ReferenceSample


@pytest.fixture(scope="module")
def panda():
    return ptpin.load_robot("panda")


def test_slack_is_the_fixed_margin_test_of_clear(panda):
    stops = JointStops.for_robot(panda, 1e-3)
    lo, hi = panda.position_limits
    rng = np.random.default_rng(11)
    positive = 0
    for _ in range(2000):
        q = rng.uniform(lo - 0.02, hi + 0.02) if rng.random() < 0.3 else rng.uniform(lo, hi)
        v = rng.normal(0.0, 20.0, 7)
        slack = stops.slack(q)
        assert stops.clear(q, v, 1e-3) == (slack > 0.0 and v.dot(v) < CLEAR_SPEED**2)
        # slack is the distance to the margins: a move of d changes it by at most d
        d = rng.uniform(-1e-3, 1e-3, 7)
        assert stops.slack(q + d) >= slack - np.abs(d).max() - 1e-12
        positive += slack > 0.0
    assert 100 < positive < 1900
    # by hand: joint 4 (index 3) nearest its upper margin, 50 mrad inside the limit
    mid = 0.5 * (lo + hi)
    mid[3] = hi[3] - 0.08
    assert stops.slack(mid) == pytest.approx(0.03, abs=1e-12)
    assert np.isnan(stops.slack(np.full(7, np.nan)))


def _euler_run(robot, plant, step, n):
    """n steps of joint 1 driven by computed torque into its upper stop (2.8973 rad),
    held there, then out again (contact from about step 80 to 150)."""
    m = robot.model
    d = m.createData()
    q, v = robot.q0.copy(), np.zeros(7)
    q[0] = 2.4
    out = []
    for k in range(n):
        target = robot.q0.copy()
        target[0] = 3.4 if k < 150 else 2.2
        M = pin.crba(m, d, q)
        M = np.triu(M) + np.triu(M, 1).T
        tau = pin.computeGeneralizedGravity(m, d, q) + M @ (400.0 * (target - q) - 40.0 * v)
        q, v, a = step(k * 1e-3, q, v, tau)
        out.append((q, v, a, plant.last_contact.copy(), plant.last_disturbance))
    return out


@pytest.mark.parametrize("disturbed", [False, True])
def test_the_euler_stepper_along_a_run_is_the_step(panda, monkeypatch, disturbed):
    # free flight, contact, release: the stepper (fed its own output, as the simulator
    # does) gives the very same numbers as step() while it skips most stop tests
    dist = SinusoidalDisturbance(np.linspace(0.5, 2.0, 7), 3.0, 0.1) if disturbed else None
    stops = JointStops.for_robot(panda, 1e-3)
    euler = get_integrator("euler")
    plant_a = Plant(panda, stops=stops, disturbance=dist)
    want = _euler_run(panda, plant_a, lambda t, q, v, u: euler.step(plant_a, t, q, v, u, 1e-3), 300)
    calls = []
    clear = JointStops.clear
    monkeypatch.setattr(
        JointStops, "clear", lambda self, q, *a: calls.append(id(q)) or clear(self, q, *a)
    )
    plant_b = Plant(panda, stops=stops, disturbance=dist)
    got = _euler_run(panda, plant_b, euler.stepper(plant_b, 1e-3), 300)
    for k, (g, w) in enumerate(zip(got, want)):
        for x, y in zip(g, w):
            assert np.array_equal(x, y), k
    contact = np.array([w[3][0] for w in want])
    assert contact[85:145].all() and not contact[:60].any() and not contact[200:].any()
    # the states tested: those near the stop only (about 100), not each of the 300
    assert 60 < len(set(calls)) < 120


def test_the_stepper_takes_the_exact_test_for_a_state_it_did_not_make(panda):
    # a state passed in that the stepper did not return (here: moved into the stop
    # in place of the one it returned) is tested afresh, never taken as clear
    stops = JointStops.for_robot(panda, 1e-3)
    plant = Plant(panda, stops=stops)
    step = get_integrator("euler").stepper(plant, 1e-3)
    q, v, _ = step(0.0, panda.q0.copy(), np.zeros(7), np.zeros(7))
    assert not plant.last_contact.any()
    inside = q.copy()
    inside[0] = panda.position_limits[1][0] + 1e-3
    step(1e-3, inside, v, np.zeros(7))
    assert plant.last_contact[0]


def test_the_log_stacks_contacts_as_they_were(panda):
    thrown = panda.q0.copy()
    thrown[0] = 2.8
    v0 = np.zeros(7)
    v0[0] = 3.0
    res = ptpin.Simulator(panda, dt=1e-3).run(None, None, 0.1, q0=thrown, v0=v0)
    assert res.stop_contact.dtype == bool and res.stop_contact.shape == (100, 7)
    assert res.stop_contact[:, 0].any() and not res.stop_contact[:, 1:].any()
    assert res.stop_contact.flags.writeable and res.stop_contact.flags.owndata


class _Constant:
    def __init__(self, tau):
        self.tau = tau

    def reset(self, t, q, v):
        pass

    def step(self, t, q, v, ref):
        return self.tau.copy()


def test_a_command_is_clipped_only_where_it_exceeds_its_limit(panda):
    # inside its limits a command is applied as it is; beyond, clipped joint by joint
    lim = panda.effort_limit
    cmd = 0.5 * lim
    cmd[4], cmd[1] = 1.5 * lim[4], -2.0 * lim[1]
    res = ptpin.Simulator(panda, dt=1e-3).run(_Constant(cmd), None, 0.005)
    want = cmd.copy()
    want[4], want[1] = lim[4], -lim[1]
    assert np.array_equal(res.tau_cmd[0], cmd) and np.array_equal(res.tau[0], want)
    assert res.saturated[0].tolist() == [False, True, False, False, True, False, False]
    inside = ptpin.Simulator(panda, dt=1e-3).run(_Constant(0.5 * lim), None, 0.005)
    assert np.array_equal(inside.tau, inside.tau_cmd) and not inside.saturated.any()


def test_a_trajectory_that_redefines_call_is_called(panda):
    # the loop calls a trajectory's sample() directly only when __call__ is the base one
    class Shifted(ptpin.Sinusoid):
        def __call__(self, t):
            s = self.sample(t)
            return type(s)(s.q + 0.01, s.v, s.a)

    kw = dict(amplitude=np.full(7, 0.1), frequency=np.ones(7), offset=panda.q0)
    sim = ptpin.Simulator(panda, dt=1e-3)
    plain = sim.run(None, ptpin.Sinusoid(**kw), 0.01)
    shifted = sim.run(None, Shifted(**kw), 0.01)
    np.testing.assert_allclose(shifted.q_ref - plain.q_ref, 0.01, rtol=0, atol=1e-12)


def test_the_effort_test_is_abs_within_the_limits():
    # the generated chain of comparisons is |tau_j| <= limit_j for every j, False for a NaN
    from ptpin.simulator import _within

    limits = (87.0, math.inf, 0.0, 12.0, 1e-300)
    within = _within(limits)
    rng = np.random.default_rng(3)
    specials = [0.0, -0.0, 12.0, -12.0, np.nextafter(12.0, 13.0), math.inf, -math.inf, math.nan]
    for _ in range(3000):
        x = rng.normal(0.0, 30.0, 5)
        x[rng.random(5) < 0.3] = rng.choice(specials)
        want = bool(np.all(np.abs(x) <= np.array(limits)))
        assert within(x.tolist()) is want, x
    assert _within(())([]) is True


class _OneBuffer:
    """Returns its one torque buffer, overwritten in place at every step."""

    def __init__(self, view: bool = False):
        self.buf = np.zeros(14 if view else 7)
        self.out = self.buf[::2] if view else self.buf
        self.k = 0

    def reset(self, t, q, v):
        self.k = 0

    def step(self, t, q, v, ref):
        self.k += 1
        self.out[:] = 0.01 * self.k
        return self.out


@pytest.mark.parametrize("view", [False, True])
def test_the_log_keeps_each_sample_as_it_was(panda, view):
    # a controller reusing its output (or returning a strided view) is logged step by step
    res = ptpin.Simulator(panda, dt=1e-3).run(_OneBuffer(view), None, 0.005)
    want = 0.01 * np.arange(1, 6)[:, None] * np.ones(7)
    assert np.array_equal(res.tau_cmd, want) and np.array_equal(res.tau, want)
    assert res.q.flags.owndata and res.tau_cmd.flags.c_contiguous


def test_the_log_holds_every_record_from_the_start_and_reads_only_those_written():
    """The run's records are allocated before the loop (writes never grow the buffer, so
    it is never copied); the columns hold the records written, none of the zeros after."""
    from ptpin.simulator import _Log

    log = _Log(9, 7, 50, (1, 1e-3))
    size = 50 * log.record.itemsize
    assert len(log.buffer.getvalue()) == size and log.buffer.tell() == 0
    for i in range(3):
        log.write(np.full(log.record.itemsize // 8, float(i + 1)).tobytes())
    assert len(log.buffer.getvalue()) == size  # not grown
    cols = log.columns()
    assert cols["q"].shape == (3, 9) and np.array_equal(cols["tau_cmd"][:, 0], [1.0, 2.0, 3.0])
    assert _Log(9, 7, 0, (1, 1e-3)).columns()["q"].shape == (0, 9)


def test_a_reference_of_other_array_likes_is_converted_and_checked(panda):
    q0 = panda.q0

    def lists(t):  # lists, integers and float32: logged as float64 values
        return ReferenceSample(q0.tolist(), np.zeros(7, dtype=int), np.ones(7, np.float32))

    res = ptpin.Simulator(panda, dt=1e-3).run(None, lists, 0.003)
    assert res.q_ref.dtype == float and np.array_equal(res.q_ref, np.tile(q0, (3, 1)))
    assert np.array_equal(res.v_ref, np.zeros((3, 7)))
    assert np.array_equal(res.a_ref, np.ones((3, 7)))

    def shrinking(t):  # the right shape at t = 0 only
        return ReferenceSample(q0 if t == 0.0 else q0[:6], np.zeros(7), np.zeros(7))

    with pytest.raises(ptpin.ConfigurationError, match=r"q_ref must have 7 values .*\(6,\)"):
        ptpin.Simulator(panda, dt=1e-3).run(None, shrinking, 0.003)


class _SinglePrecisionEuler(Integrator):
    """Semi-implicit Euler whose state is rounded to float32 (a user's integrator)."""

    name = "euler32"
    order = 1

    def step(self, plant, t, q, v, tau, dt):
        q1, v1, a = get_integrator("euler").step(plant, t, q, v, tau, dt)
        return q1.astype(np.float32), v1.astype(np.float32), a.astype(np.float32)


def test_the_arrays_of_a_users_integrator_are_converted(panda):
    res = ptpin.Simulator(panda, dt=1e-3, integrator=_SinglePrecisionEuler()).run(None, None, 0.004)
    assert res.q.dtype == float and np.array_equal(res.q[1:], res.q[1:].astype(np.float32))
    assert not np.array_equal(res.q[1], res.q[0])  # it moved (under gravity)


@pytest.mark.parametrize("name", ["euler", "rk4"])
def test_the_checked_stepper_tells_whether_the_speed_is_within(panda, name):
    # the same numbers as step(), and ok == (|v_next| <= max_speed), False for a NaN
    method = get_integrator(name)
    stops = JointStops.for_robot(panda, 1e-3)
    plant_a, plant_b = Plant(panda, stops=stops), Plant(panda, stops=stops)
    checked = method.checked_stepper(plant_b, 1e-3, 2.0)
    q, v = panda.q0.copy(), np.zeros(7)
    rng = np.random.default_rng(5)
    seen = set()
    for k in range(60):
        tau = rng.normal(0.0, 30.0, 7)
        want = method.step(plant_a, k * 1e-3, q, v, tau, 1e-3)
        *got, ok = checked(k * 1e-3, q, v, tau)
        for x, y in zip(got, want):
            assert np.array_equal(x, y), k
        assert ok is bool(np.linalg.norm(want[1]) <= 2.0)
        seen.add(ok)
        q, v = got[0], got[1]
    assert seen == {True, False}
    nan = np.full(7, np.nan)
    assert checked(0.0, panda.q0.copy(), np.zeros(7), nan)[3] is False


def test_last_contact_is_the_shared_no_contact_mask_while_no_stop_acts(panda):
    # the log records contacts only where last_contact is not Plant.no_contact
    stops = JointStops.for_robot(panda, 1e-3)
    plant = Plant(panda, stops=stops)
    assert plant.last_contact is plant.no_contact and not plant.no_contact.flags.writeable
    step = get_integrator("euler").stepper(plant, 1e-3)
    step(0.0, panda.q0.copy(), np.zeros(7), np.zeros(7))
    assert plant.last_contact is plant.no_contact and not plant.no_contact.any()
    inside = panda.q0.copy()
    inside[0] = panda.position_limits[1][0] + 1e-3
    step(1e-3, inside, np.zeros(7), np.zeros(7))
    assert plant.last_contact is not plant.no_contact and plant.last_contact[0]
