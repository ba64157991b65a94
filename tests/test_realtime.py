"""The fixed-rate loop (ptpin.realtime): pacing, timing statistics, safe stops, watchdog,
the output stage and fault injection (each fault: no unchecked command reached the
interface, the safe command was written, the report names the fault and its time).

Timing bounds are generous: the machine running the suite is shared and loaded.
"""

from __future__ import annotations

import math
import sys
import threading
import time
import warnings

import numpy as np
import pinocchio as pin
import pytest

import ptpin
from ptpin.realtime import (
    LoopParams,
    LoopRunner,
    RobotInterface,
    SimulatedRobot,
    loop_timing,
    safe_torque,
)

DT = 2e-3  # 500 Hz


@pytest.fixture(scope="module")
def link():
    return ptpin.load_robot("single_link")


def _ptc(robot, dt=DT):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ptpin.GainResolutionWarning)
        return ptpin.PrescribedTimeController(
            robot, ptpin.tracking_params(robot, dt=dt, variant="paper"), dt=dt
        )


def _run(params, ctrl, hw, ref):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ptpin.GainResolutionWarning)
        return LoopRunner(params).run(ctrl, hw, ref)


class Slow:
    """Wraps a controller; sleeps ``delay`` [s] in the steps listed (all when None)."""

    def __init__(self, inner, delay, at=None):
        self.inner, self.delay, self.at, self.k = inner, delay, at, 0

    def reset(self, t, q, v, ref=None):
        self.inner.reset(t, q, v, ref=ref)

    def step(self, t, q, v, ref):
        if self.at is None or self.k in self.at:
            time.sleep(self.delay)
        self.k += 1
        return self.inner.step(t, q, v, ref)


class Recorder:
    """Wraps an interface; records every torque that reaches ``write_torque``."""

    def __init__(self, inner, fail_read_at=None):
        self.inner, self.robot, self.written = inner, inner.robot, []
        self.effort_limit = inner.effort_limit
        self.reads, self.fail_read_at = 0, fail_read_at

    def read_state(self):
        self.reads += 1
        if self.reads == self.fail_read_at:
            raise KeyboardInterrupt  # as Ctrl-C arrives in the control thread
        return self.inner.read_state()

    def write_torque(self, tau):
        self.written.append(np.array(tau, dtype=float))
        self.inner.write_torque(tau)


class Faulty:
    """A PD hold that misbehaves at step ``at`` (and after): ``fault`` is one of
    FAULT_CASES' keys. A hung step waits on ``release`` and then returns 1e3 N·m."""

    def __init__(self, robot, fault, at=10):
        self.robot, self.fault, self.at, self.k = robot, fault, at, 0
        self.release, self.returned = threading.Event(), threading.Event()

    def reset(self, t, q, v):
        if self.fault == "reset":
            raise RuntimeError("no calibration for this robot")
        if self.fault == "reset_hang":
            self.release.wait(2.0)
            self.returned.set()

    def step(self, t, q, v, ref):
        k, self.k = self.k, self.k + 1
        nv = self.robot.nv
        tau = -20.0 * self.robot.joint_error(q, ref.q) - 1.0 * v + 1.0  # a good command
        if k < self.at:
            return tau
        if self.fault == "nan":
            tau[-1] = math.nan
        elif self.fault == "inf":
            tau[0] = -math.inf
        elif self.fault == "shape":
            return np.zeros(nv + 1)
        elif self.fault == "step":
            raise ZeroDivisionError(f"bad gain at step {k}")
        elif self.fault == "hang":
            self.release.wait(2.0)
            self.returned.set()
            return np.full(nv, 1e3)
        elif self.fault == "spin_hang":  # busy in Python: holds the interpreter lock
            end = time.perf_counter() + 2.0
            while not self.release.is_set() and time.perf_counter() < end:
                pass
            self.returned.set()
            return np.full(nv, 1e3)
        elif self.fault == "over":
            tau[:] = 1e6
        return tau


# fault -> the reason the loop ends, and the words its report names
FAULT_CASES = {
    "nan": ("nonfinite", "non-finite torque"),
    "inf": ("nonfinite", "non-finite torque"),
    "shape": ("shape", "must have shape"),
    "step": ("step_error", "ZeroDivisionError: bad gain at step 10"),
    "reset": ("reset_error", "RuntimeError: no calibration for this robot"),
    "hang": ("watchdog", "step called at t = 0.02 s did not return within 20 ms"),
    "reset_hang": ("watchdog", "reset called at t = 0 s did not return within 50 ms"),
    "spin_hang": ("watchdog", "step called at t = 0.02 s did not return within 20 ms"),
    "over": ("limit", "exceeds the effort limit"),
}


def fault_loop(sim, fault, *, safe_stop="damping", **kw):
    """A short unpaced run of a Faulty controller on ``sim``'s physics, every write recorded."""
    robot = sim.robot
    hw = Recorder(SimulatedRobot(sim, clock="cycle", period=DT))
    params = LoopParams(
        frequency=1 / DT,
        duration=0.1,
        pace=False,
        check_bound=False,
        stop_duration=0.02,
        safe_stop=safe_stop,
        stop_damping=3.0,
        strict_limits=fault == "over",
        watchdog_timeout=0.02,  # unpaced, the hang limit is max(3 periods, this)
        reset_timeout=0.05,
        **kw,
    )
    ctrl = Faulty(robot, fault)
    return LoopRunner(params).run(ctrl, hw, ptpin.Constant(np.zeros(robot.nv))), hw, ctrl


def check_fault_run(sim, fault, safe_stop="damping"):
    """The guarantees for one injected fault (used for the Pinocchio and MuJoCo plants)."""
    robot = sim.robot
    result, hw, ctrl = fault_loop(sim, fault, safe_stop=safe_stop)
    kind, words = FAULT_CASES[fault]
    at = 0 if fault.startswith("reset") else ctrl.at
    f = result.fault
    # the report: the fault, its cycle and time, the message, the last good state
    assert result.reason == kind == f.kind and words in f.message
    assert f.cycle == at and f.t == result.t[at] == pytest.approx(at * DT) == result.stop_time
    assert f.safe_written
    if at:
        t_good, q_good, v_good = f.last_good
        assert t_good == result.t[at - 1] and np.array_equal(v_good, result.v[at - 1])
        assert np.array_equal(q_good, result.q[at - 1])
    else:
        assert f.last_good is None
    if fault in ("step", "reset"):
        assert isinstance(f.exception, (ZeroDivisionError, RuntimeError))
    # every write is a logged row, finite, of shape nv, within the effort limits
    written = np.array(hw.written)
    assert written.shape == (len(result), robot.nv)
    np.testing.assert_array_equal(written, result.tau)
    assert np.isfinite(written).all()
    assert np.all(np.abs(written) <= robot.effort_limit)
    # the controller's good commands before the fault, the safe command from the faulty cycle on
    assert not result.safe[:at].any() and result.safe[at:].all() and len(result) > at + 5
    np.testing.assert_array_equal(written[:at], result.command[:at])
    if safe_stop == "damping":
        np.testing.assert_allclose(written[at:], -3.0 * result.v[at:], rtol=1e-12)
    if fault.endswith("hang"):  # caught at its deadline, not when it returns
        timeout = 0.05 if fault == "reset_hang" else 0.02
        assert timeout <= result.done[at] - result.wake[at] < timeout + 0.1
    if fault.endswith("hang"):  # the hung call returns after the run: its 1e3 N·m is never written
        n = len(hw.written)
        ctrl.release.set()
        assert ctrl.returned.wait(2.0)
        time.sleep(0.01)
        assert len(hw.written) == n and not np.any(written == 1e3)
    return result, hw


@pytest.mark.parametrize("fault", sorted(FAULT_CASES))
def test_an_injected_fault_stops_the_loop_with_the_safe_command(fault, link):
    check_fault_run(ptpin.Simulator(link), fault)


def test_a_fault_on_two_joints_and_the_gravity_hold():
    robot = ptpin.load_robot("planar_2dof")
    result, hw = check_fault_run(ptpin.Simulator(robot), "nan", safe_stop="gravity")
    at = result.fault.cycle
    assert np.isnan(result.command[at, -1])  # the rejected command is logged, never written
    model = robot.model
    for k in range(at, len(result)):  # g(q) - D v, from the state read in that cycle
        g = pin.rnea(model, model.createData(), result.q[k], np.zeros(2), np.zeros(2))
        np.testing.assert_allclose(hw.written[k], g - 3.0 * result.v[k], atol=1e-12)


def test_over_the_effort_limit_is_clipped_and_counted(link):
    sim = ptpin.Simulator(link, saturate=False)  # the robot would take 1e6: the loop clips
    result, _, _ = fault_loop(sim, "over")
    assert result.reason == "limit"  # strict, in fault_loop
    hw = Recorder(SimulatedRobot(sim, clock="cycle", period=DT))
    params = LoopParams(frequency=1 / DT, duration=0.05, pace=False, check_bound=False)
    result = LoopRunner(params).run(Faulty(link, "over"), hw, ptpin.Constant(np.zeros(1)))
    assert result.reason == "completed"
    written = np.array(hw.written)
    np.testing.assert_array_equal(written[10:], 50.0)  # the URDF effort limit
    assert result.clipped[10:].all() and not result.clipped[:10].any()
    assert result.clipped_cycles == len(result) - 10
    assert np.all(result.command[10:] == 1e6)
    # a tighter limit of the user's
    params = LoopParams(
        frequency=1 / DT, duration=0.05, pace=False, check_bound=False, effort_limit=20.0
    )
    hw = Recorder(SimulatedRobot(sim, clock="cycle", period=DT))
    result = LoopRunner(params).run(Faulty(link, "over"), hw, ptpin.Constant(np.zeros(1)))
    assert np.max(np.abs(hw.written)) == 20.0


def test_the_rate_limit_bounds_each_change_per_joint():
    robot = ptpin.load_robot("planar_2dof")
    rate = (100.0, 500.0)  # [N·m/s]: 0.2 and 1 N·m per 2 ms cycle
    hw = Recorder(SimulatedRobot(ptpin.Simulator(robot), clock="cycle", period=DT))
    params = LoopParams(
        frequency=1 / DT, duration=0.1, pace=False, check_bound=False, rate_limit=rate
    )

    class Square:  # +-5 N·m steps every 10 cycles
        k = 0

        def reset(self, t, q, v):
            pass

        def step(self, t, q, v, ref):
            self.k += 1
            return np.full(2, 5.0 if (self.k // 10) % 2 == 0 else -5.0)

    result = LoopRunner(params).run(Square(), hw, None)
    assert result.reason == "completed"
    written = np.array(hw.written)
    change = np.abs(np.diff(np.vstack([np.zeros(2), written]), axis=0))  # the first from zero
    step = np.array(rate) * DT
    assert np.all(change <= step * (1 + 1e-12))
    assert change[:, 0].max() == pytest.approx(step[0])  # the ramp is used, not skipped
    assert written[4, 1] == pytest.approx(5.0)  # joint 2 reaches 5 N·m in 5 cycles
    assert result.rate_limited.any(axis=0).all() and result.rate_limited_cycles == len(result)
    np.testing.assert_array_equal(written, result.tau)


def test_refused_sizes_and_models_write_nothing(link):
    hw = Recorder(SimulatedRobot(ptpin.Simulator(link), clock="cycle", period=DT))
    params = LoopParams(frequency=1 / DT, duration=0.05, pace=False, rate_limit=(1.0, 2.0, 3.0))
    with pytest.raises(ptpin.ConfigurationError, match=r"rate_limit has 3 values.*nv = 1"):
        LoopRunner(params).run(ptpin.ZeroTorque(1), hw, None)
    assert hw.written == []

    class Bare:  # a driver without a ptpin.Robot
        def read_state(self):
            return 0.0, np.zeros(1), np.zeros(1)

        def write_torque(self, tau):
            raise AssertionError("nothing must be written")

    with pytest.raises(ptpin.ConfigurationError, match="safe_stop='gravity' needs the interface"):
        LoopRunner(LoopParams(safe_stop="gravity")).run(ptpin.ZeroTorque(1), Bare(), None)


def test_an_interface_error_and_ctrl_c_leave_the_safe_command(link):
    class Flaky(Recorder):
        def write_torque(self, tau):
            if len(self.written) == 5:
                self.written.append(None)  # refused, not applied
                raise OSError("bus error")
            super().write_torque(tau)

    hw = Flaky(SimulatedRobot(ptpin.Simulator(link), clock="cycle", period=DT))
    params = LoopParams(frequency=1 / DT, duration=0.1, pace=False, check_bound=False)
    result = LoopRunner(params).run(Faulty(link, "none"), hw, ptpin.Constant(np.zeros(1)))
    assert (
        result.reason == "error"
        and "write_torque raised OSError: bus error" in result.fault.message
    )
    assert result.fault.cycle == 5 and result.safe[5:].all()
    np.testing.assert_allclose(hw.written[6], -2.0 * result.v[5])  # the safe command, same cycle
    # Ctrl-C in the control thread: re-raised once the safe command is written
    hw = Recorder(SimulatedRobot(ptpin.Simulator(link), clock="cycle", period=DT), fail_read_at=8)
    with pytest.raises(KeyboardInterrupt):
        LoopRunner(params).run(Faulty(link, "none"), hw, ptpin.Constant(np.zeros(1)))
    assert len(hw.written) == 8
    np.testing.assert_allclose(hw.written[-1], -2.0 * hw.inner.v, atol=1e-12)


def test_ctrl_c_in_the_calling_thread_writes_the_safe_command_and_stops_the_loop(link):
    import _thread

    class Interrupting(Faulty):
        def step(self, t, q, v, ref):
            if self.k == 10:
                _thread.interrupt_main()  # Ctrl-C, delivered to the thread that called run()
            return super().step(t, q, v, ref)

    class Reads(Recorder):
        def read_state(self):
            self.last = super().read_state()
            return self.last

    hw = Reads(SimulatedRobot(ptpin.Simulator(link), clock="cycle", period=DT))
    params = LoopParams(frequency=1 / DT, duration=2.0, pace=False, check_bound=False)
    with pytest.raises(KeyboardInterrupt):
        LoopRunner(params).run(Interrupting(link, "none"), hw, ptpin.Constant(np.zeros(1)))
    n = len(hw.written)
    assert 10 < n < 1000  # the loop was stopped long before its end
    np.testing.assert_allclose(hw.written[-1], -2.0 * hw.last[2], atol=1e-12)  # the safe command
    time.sleep(0.05)
    assert len(hw.written) == n  # the control thread touches the robot no more


def test_a_short_loop_at_500_hz_keeps_time_and_tracks(link):
    """Pacing, proved by the loop's own accounting, not by how loaded the machine is.

    Every cycle is released on the 500 Hz grid (t0 + k P, never early); every one of the
    150 slots of the 0.3 s is either run or counted as skipped; every cycle that ended
    after its slot is counted as a deadline miss and is followed by a skip (no burst of
    late cycles); the statistics are those of the log; the loop lasts its duration on the
    wall clock (unpaced it would take ~30 ms) and ends with its slots; robot time follows
    the wall clock; commands never stop for the watchdog; the error stays in its bound.
    (Under load, misses and skips happen, and the period's spread with them: it used to be
    asserted below one period, and failed on a busy machine.)
    """
    hw = SimulatedRobot(ptpin.Simulator(link), q0=ptpin.start_configuration(link))
    assert isinstance(hw, RobotInterface)
    ref = ptpin.default_reference(link)
    params = LoopParams(
        frequency=500.0, duration=0.3, max_deadline_misses=1000, watchdog_periods=50
    )
    start = time.perf_counter()
    result = _run(params, _ptc(link), hw, ref)
    wall = time.perf_counter() - start
    s = result.timing
    assert result.reason == "completed" and math.isnan(result.stop_time)
    assert result.fault is None
    assert not result.safe.any()
    wake, release, done = result.wake, result.release, result.done
    eps = 1e-9
    # released on the grid, in order, never before the release
    slots = release / DT
    assert np.allclose(slots, np.rint(slots), rtol=0, atol=1e-6) and slots[0] == 0
    gaps = np.rint(np.diff(slots)).astype(int)
    assert np.all(gaps >= 1)
    assert np.all(wake >= release - eps) and np.all(done >= wake)
    # every slot of the duration run, counted as skipped, or overrun by the last cycle
    # (which ends after the last slot's release: below)
    assert s.cycles == len(result) and s.skipped_slots == int(np.sum(gaps - 1))
    assert s.cycles + s.skipped_slots == int(np.rint(slots[-1])) + 1
    assert release[-1] <= params.duration - DT + eps
    # deadline misses: counted and reported, each followed by a skip, never a burst
    assert np.array_equal(result.deadline_missed, done > release + DT)
    assert s.deadline_misses == int(result.deadline_missed.sum())
    assert np.all(release[1:] >= done[:-1] - eps)
    assert s.deadline_misses <= s.skipped_slots + 1
    # the statistics are the log's; the mean period is the grid's plus the skipped slots
    assert s.nominal_period == pytest.approx(DT)
    assert s.period_mean == pytest.approx(np.ptp(wake) / (s.cycles - 1))
    late = wake - release
    span = DT * (s.cycles - 1 + s.skipped_slots) + late[-1] - late[0]
    assert s.period_mean * (s.cycles - 1) == pytest.approx(span, abs=1e-9)
    assert s.period_max == pytest.approx(np.diff(wake).max())
    assert 0.0 <= s.period_std and s.period_p99 <= s.period_max
    assert s.lateness_max == pytest.approx(late.max())
    assert 0.0 <= s.compute_mean <= s.compute_max == pytest.approx((done - wake).max())
    # paced: it lasts its duration (to the last slot) and ends with its slots; commands
    # never too far apart
    assert params.duration - DT - eps <= done[-1] <= wall
    assert np.diff(done).max() <= params.watchdog_timeout
    # robot time follows the wall clock: the state read between wake and done of its cycle
    dt = hw.simulator.dt
    assert np.all(result.t > wake - done[0] - dt - eps)
    assert np.all(result.t <= done - wake[0] + eps)
    assert np.all(np.diff(result.t) >= 0)
    # the error stays inside the controller's own bound eta(t)
    assert np.all(np.abs(result.error) < result.bound)
    assert np.all(np.isfinite(result.bound))


def test_a_slow_controller_triggers_the_deadline_stop(link):
    hw = SimulatedRobot(
        ptpin.Simulator(link), q0=ptpin.start_configuration(link), watchdog_timeout=1.0
    )
    params = LoopParams(
        frequency=500.0,
        duration=2.0,
        max_deadline_misses=5,
        stop_duration=0.05,
        watchdog_periods=100,  # slow, not hung (200 ms: a late step is a hang, also under load)
    )
    result = _run(params, Slow(_ptc(link), 3 * DT), hw, ptpin.default_reference(link))
    assert result.reason == "deadline" and result.fault.kind == "deadline"
    assert "6 deadlines missed" in result.fault.message
    control = ~result.safe
    assert int(result.deadline_missed[control].sum()) == 6  # one more than allowed
    assert result.timing.deadline_misses == 6
    assert result.timing.compute_max >= 3 * DT
    assert result.t[control][-1] < 1.0  # stopped long before the end
    # the safe phase writes the damping torque -D v
    safe = result.safe
    assert safe.any()
    np.testing.assert_allclose(result.tau[safe], -2.0 * result.v[safe])


def test_a_forced_bound_violation_stops_the_loop_with_zero_torque(link):
    # no torque against gravity: the link falls out of a fixed 0.05 rad bound
    hw = SimulatedRobot(
        ptpin.Simulator(link), q0=link.configuration([0.0]), clock="cycle", period=DT
    )
    params = LoopParams(
        frequency=500.0, duration=2.0, pace=False, error_bound=0.05, safe_stop="zero"
    )
    ref = ptpin.Constant(np.zeros(1))
    result = _run(params, ptpin.ZeroTorque(1), hw, ref)
    assert result.reason == "bound" and result.fault.t == result.stop_time
    assert "the error left its bound" in result.fault.message
    control = ~result.safe
    e = np.abs(result.error[control, 0])
    assert e[-1] >= 0.05 and np.all(e[:-1] < 0.05)  # stopped at the first violation
    # free fall from horizontal: theta = -(3 g / (4 l)) t² / 2 (no damping yet) reaches 0.05 rad
    # at about t = sqrt(2 * 0.05 / 29.4) = 0.058 s; damping only slows it
    assert 0.05 <= result.stop_time <= 0.2
    assert result.stop_time == result.t[control][-1]
    assert np.all(result.tau[result.safe] == 0.0)
    # unpaced on the cycle clock: robot time advances one period per cycle
    np.testing.assert_allclose(np.diff(result.t[control]), DT, rtol=1e-9)


def test_the_watchdog_catches_a_hung_step_within_its_periods(link):
    sim = ptpin.Simulator(link)
    hw = Recorder(SimulatedRobot(sim, q0=ptpin.start_configuration(link), watchdog_timeout=0.03))
    params = LoopParams(frequency=500.0, duration=2.0, max_deadline_misses=100, watchdog_periods=5)
    slow = Slow(_ptc(link), 0.12, at={20})
    result = _run(params, slow, hw, ptpin.default_reference(link))
    assert result.reason == "watchdog" and result.fault.cycle == 20
    assert int((~result.safe).sum()) == 20 and result.safe[20]  # the hung cycle: safe command
    assert result.fault.t == result.t[20] == result.stop_time
    assert "did not return within 10 ms (5 periods)" in result.fault.message
    # caught by the control thread 5 periods after the step was called, not after it returned
    assert 0.01 <= result.done[20] - result.wake[20] < 0.06
    np.testing.assert_allclose(result.tau[20], -2.0 * result.v[20])
    # the loop's safe command came before the drive's own 30 ms watchdog
    assert not hw.inner.watchdog_tripped
    t_good, q_good, v_good = result.fault.last_good
    assert t_good == result.t[19] and np.array_equal(q_good, result.q[19])
    assert np.array_equal(v_good, result.v[19])
    # the hung step returns later: its torque is discarded, never written
    n = len(hw.written)
    time.sleep(0.15)
    assert slow.k == 21 and len(hw.written) == n
    np.testing.assert_array_equal(np.array(hw.written), result.tau)


def test_a_late_step_is_a_hang_even_when_the_watchdog_thread_did_not_run(link):
    """A step that returns after its deadline before the watchdog thread got to run
    (a loaded machine; here a step busy in Python holding the interpreter lock for
    longer than its limit, the switch interval set longer still) is a hang all the same:
    its result is discarded, its cycle's row is the safe command."""

    class Late(Faulty):
        def step(self, t, q, v, ref):
            if self.k != 10:
                return super().step(t, q, v, ref)
            self.k += 1
            interval = sys.getswitchinterval()
            sys.setswitchinterval(1.0)  # the watchdog thread cannot take the lock back in time
            end = time.perf_counter() + 0.04  # twice the 20 ms limit, the lock held
            while time.perf_counter() < end:
                pass
            sys.setswitchinterval(interval)
            return np.full(1, 33.0)  # a plausible command, never to be written

    hw = Recorder(SimulatedRobot(ptpin.Simulator(link), clock="cycle", period=DT))
    params = LoopParams(
        frequency=1 / DT, duration=0.1, pace=False, check_bound=False, watchdog_timeout=0.02
    )
    result = LoopRunner(params).run(Late(link, "none"), hw, ptpin.Constant(np.zeros(1)))
    f = result.fault
    assert result.reason == f.kind == "watchdog" and f.cycle == 10
    assert "step called at t = 0.02 s did not return within 20 ms" in f.message
    assert not result.safe[:10].any() and result.safe[10:].all() and len(result) > 15
    written = np.array(hw.written)
    np.testing.assert_array_equal(written, result.tau)
    assert not np.any(written == 33.0)
    np.testing.assert_allclose(written[10:], -2.0 * result.v[10:], rtol=1e-12)
    assert result.done[10] - result.wake[10] >= 0.04  # written when the step returned


def test_the_drive_applies_its_safe_torque_when_no_command_arrives(link):
    hw = SimulatedRobot(
        ptpin.Simulator(link, dt=1e-3),
        q0=link.configuration([0.0]),
        clock="cycle",
        period=2e-3,
        watchdog_timeout=0.01,
        safe_stop="zero",
    )
    hw.read_state()
    hw.write_torque(np.array([5.0]))
    for _ in range(10):
        hw.read_state()
    assert hw.watchdog_tripped and hw.watchdog_time == pytest.approx(0.011, abs=1e-9)
    assert hw.tau[0] == 5.0  # held in the drive, but not applied after the trip
    hw.write_torque(np.array([7.0]))
    assert hw.watchdog_tripped  # latched


def test_loop_timing_from_known_times():
    release = np.array([0.0, 1.0, 2.0, 4.0]) * 1e-3
    wake = release + np.array([0.0, 0.1, 0.2, 0.0]) * 1e-3
    done = wake + np.array([0.5, 0.5, 1.9, 0.5]) * 1e-3
    s = loop_timing(wake, release, done, 1e-3)
    assert s.cycles == 4 and s.skipped_slots == 1 and s.deadline_misses == 1
    assert s.period_max == pytest.approx(1.8e-3)
    assert s.period_mean == pytest.approx((4.0e-3 - 0.0) / 3)
    assert s.lateness_max == pytest.approx(0.2e-3)
    assert s.compute_max == pytest.approx(1.9e-3)


def test_safe_torque_and_parameter_errors():
    np.testing.assert_allclose(safe_torque("damping", np.array([1.0, -2.0]), 3.0), [-3.0, 6.0])
    assert np.all(safe_torque("zero", np.array([1.0, -2.0]), 3.0) == 0.0)
    with pytest.raises(ptpin.UnknownNameError, match="brake"):
        safe_torque("brake", np.zeros(1), 1.0)
    with pytest.raises(ptpin.ConfigurationError, match=r"frequency .*> 0 \[Hz\], got -1"):
        LoopParams(frequency=-1)
    with pytest.raises(ValueError, match="max_deadline_misses must be an integer >= 0"):
        LoopParams(max_deadline_misses=-2)
    with pytest.raises(KeyError, match="hold"):
        LoopParams(safe_stop="hold")
    with pytest.raises(
        ptpin.ConfigurationError, match="watchdog_periods must be a finite number >= 1"
    ):
        LoopParams(watchdog_periods=0.5)
    for bad in (-1.0, 0.0, math.nan, math.inf, (1.0, 0.0), [[1.0]], "fast", True, ()):
        with pytest.raises(
            ptpin.ConfigurationError, match=r"rate_limit must be a number > 0 \[N·m/s\]"
        ):
            LoopParams(rate_limit=bad)
    with pytest.raises(
        ptpin.ConfigurationError, match=r"effort_limit must be a number > 0 \[N·m\]"
    ):
        LoopParams(effort_limit=(10.0, -1.0))
    assert LoopParams(rate_limit=np.array([1.0, 2.0])).rate_limit == (1.0, 2.0)
    assert LoopParams(effort_limit=math.inf).effort_limit == math.inf
    # the gravity hold: g(theta) = M g l cos(theta) of the single link (M = 1 kg, l = 0.25 m)
    robot = ptpin.load_robot("single_link")
    q = robot.configuration([0.3])
    g = 1.0 * 9.81 * 0.25 * math.cos(0.3)
    tau = safe_torque("gravity", np.array([0.5]), 2.0, q=q, robot=robot)
    assert tau[0] == pytest.approx(g - 1.0, rel=1e-6)
    with pytest.raises(ptpin.ConfigurationError, match="'gravity' safe stop needs the robot model"):
        safe_torque("gravity", np.zeros(1), 1.0)


def test_simulated_robot_checks_its_inputs(link):
    sim = ptpin.Simulator(link, dt=1e-3)
    with pytest.raises(ptpin.ConfigurationError, match=r"period=0.0015 s must be an integer"):
        SimulatedRobot(sim, clock="cycle", period=1.5e-3)
    with pytest.raises(ptpin.ConfigurationError, match="needs the loop period"):
        SimulatedRobot(sim, clock="cycle")
    hw = SimulatedRobot(sim, clock="cycle", period=2e-3)
    hw.read_state()
    with pytest.raises(ptpin.ConfigurationError, match="torque must be 1 finite values"):
        hw.write_torque(np.array([np.nan]))
    hw.write_torque(np.array([1e6]))  # clipped at the effort limit
    assert hw.tau[0] == pytest.approx(link.effort_limit[0])


def test_the_reference_and_the_error_function_raising_are_faults(link):
    def reference(t):
        if t > 0.021:
            raise ValueError("path ended")
        return ptpin.Constant(np.zeros(1))(t)

    params = LoopParams(frequency=1 / DT, duration=0.1, pace=False, check_bound=False)
    hw = Recorder(SimulatedRobot(ptpin.Simulator(link), clock="cycle", period=DT))
    result = LoopRunner(params).run(Faulty(link, "none"), hw, reference)
    assert (
        result.reason == "error" and "the reference raised at t = 0.022 s" in result.fault.message
    )
    at = result.fault.cycle
    assert at == 11 and result.safe[at:].all() and not result.safe[:at].any()
    assert np.isnan(result.q_ref[at:]).all()  # no reference to log in the safe rows
    np.testing.assert_array_equal(np.array(hw.written), result.tau)

    calls = []

    def error(q, q_ref):  # fails after the write of the 6th cycle
        calls.append(1)
        if len(calls) == 6:
            raise FloatingPointError("bad wrap")
        return q - q_ref

    hw = Recorder(SimulatedRobot(ptpin.Simulator(link), clock="cycle", period=DT))
    result = LoopRunner(params).run(
        Faulty(link, "none"), hw, ptpin.Constant(np.zeros(1)), joint_error=error
    )
    assert result.reason == "error" and "FloatingPointError: bad wrap" in result.fault.message
    assert result.fault.cycle == 5 and not result.safe[5] and result.safe[6:].all()
    np.testing.assert_array_equal(np.array(hw.written), result.tau)  # one row per write


def test_a_driver_without_a_model_gets_no_nan_either():
    class Bare:  # a driver with no ptpin.Robot and no effort limits: the checks still hold
        def __init__(self):
            self.t, self.written = 0.0, []

        def read_state(self):
            self.t += DT
            return self.t, np.zeros(2), np.array([0.5, -1.0])

        def write_torque(self, tau):
            self.written.append(np.array(tau))

    hw = Bare()
    params = LoopParams(frequency=1 / DT, duration=0.1, pace=False, stop_duration=0.01)
    result = LoopRunner(params).run(Faulty(ptpin.load_robot("planar_2dof"), "inf"), hw, None)
    assert result.reason == "nonfinite" and result.fault.cycle == 10
    written = np.array(hw.written)
    assert np.isfinite(written).all() and len(written) == len(result)
    np.testing.assert_allclose(written[10:], [[-1.0, 2.0]] * (len(written) - 10))  # -D v


def test_a_first_read_that_fails_writes_nothing_and_reports():
    class Dead:
        def read_state(self):
            raise OSError("no link to the drive")

        def write_torque(self, tau):
            raise AssertionError("nothing must be written")

    result = LoopRunner(LoopParams(pace=False)).run(ptpin.ZeroTorque(1), Dead(), None)
    assert result.reason == "error" and len(result) == 0
    assert result.fault.message == "read_state raised OSError: no link to the drive"
    assert not result.fault.safe_written and result.fault.last_good is None
    assert isinstance(result.fault.exception, OSError)
