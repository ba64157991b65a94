"""The fixed-rate loop (ptpin.realtime): pacing, timing statistics, safe stops, watchdog.

Timing bounds are generous: the machine running the suite is shared and loaded.
"""

from __future__ import annotations

import math
import time
import warnings

import numpy as np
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


def test_a_short_loop_at_500_hz_keeps_time_and_tracks(link):
    hw = SimulatedRobot(ptpin.Simulator(link), q0=ptpin.start_configuration(link))
    assert isinstance(hw, RobotInterface)
    ref = ptpin.default_reference(link)
    params = LoopParams(frequency=500.0, duration=0.3, max_deadline_misses=1000)
    start = time.perf_counter()
    result = _run(params, _ptc(link), hw, ref)
    wall = time.perf_counter() - start
    s = result.timing
    assert result.reason == "completed" and math.isnan(result.stop_time)
    assert not result.safe.any()
    # paced by the wall clock: 150 cycles over 0.3 s, one period apart on average
    assert 0.29 <= wall < 1.5
    # slots skipped after overruns (a loaded machine) make up the 150 (the last one may go uncounted)
    assert 30 <= s.cycles <= s.cycles + s.skipped_slots <= 150
    assert s.nominal_period == pytest.approx(DT)
    assert s.period_mean == pytest.approx(np.ptp(result.wake) / (s.cycles - 1))
    assert DT * 0.95 <= s.period_mean <= DT * 5
    assert 0.0 <= s.period_std < DT
    assert DT * 0.9 <= s.period_p99 <= s.period_max < 0.1
    assert 0.0 <= s.compute_mean <= s.compute_max
    assert s.deadline_misses == int(result.deadline_missed.sum())
    # robot time follows the wall clock and the error stays inside the controller's bound
    assert 0.2 <= result.t[-1] <= 0.35
    assert np.all(np.diff(result.t) >= 0)
    assert np.all(np.abs(result.error) < result.bound)
    assert np.all(np.isfinite(result.bound))  # the controller's own eta(t) was used


def test_a_slow_controller_triggers_the_deadline_stop(link):
    hw = SimulatedRobot(
        ptpin.Simulator(link), q0=ptpin.start_configuration(link), watchdog_timeout=1.0
    )
    params = LoopParams(frequency=500.0, duration=2.0, max_deadline_misses=5, stop_duration=0.05)
    result = _run(params, Slow(_ptc(link), 3 * DT), hw, ptpin.default_reference(link))
    assert result.reason == "deadline"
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
    assert result.reason == "bound"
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


def test_the_watchdog_fires_when_the_controller_hangs(link):
    hw = SimulatedRobot(
        ptpin.Simulator(link), q0=ptpin.start_configuration(link), watchdog_timeout=0.03
    )
    params = LoopParams(
        frequency=500.0, duration=2.0, watchdog_timeout=0.03, max_deadline_misses=100
    )
    result = _run(params, Slow(_ptc(link), 0.12, at={20}), hw, ptpin.default_reference(link))
    assert result.reason == "watchdog"
    assert int((~result.safe).sum()) == 21  # the hung cycle is the last control cycle
    # the drive did not wait for the loop: it applied its own safe torque during the hang
    assert hw.watchdog_tripped
    assert result.t[19] < hw.watchdog_time < result.t[20] + 0.12
    # it tripped one timeout after the last command before the hang (cycle 19's write)
    assert hw.watchdog_time - result.t[19] == pytest.approx(0.03, abs=DT + 1e-3)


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
