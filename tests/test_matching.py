"""One-bandwidth tuning and peak-torque matching."""

from __future__ import annotations

import numpy as np
import pytest

import ptpin
from ptpin.controllers import (
    ADRCController,
    ADRCFeedforwardController,
    ComputedTorqueESOController,
    PIDController,
    PrescribedTimeController,
)
from ptpin.errors import ConfigurationError, UnknownNameError
from ptpin.matching import TUNABLE, factory, match_peak_torque, saturation_note, tune
from ptpin.scenarios import get_scenario


@pytest.fixture(scope="module")
def arm() -> ptpin.Robot:
    return ptpin.load_robot("planar_2dof")


@pytest.mark.parametrize("name", TUNABLE)
def test_every_controller_is_tuned_to_the_bandwidth_it_reports(arm, name):
    ctrl, v = tune(name, arm, 40.0, dt=1e-3, k_o=4.0, zeta=1.0)
    assert v["omega"] == pytest.approx(40.0) and v["kp"] > 0 and v["kd"] > 0
    if name == "pid":  # the same omega_n = sqrt(kp) as the others, its triple pole kept
        assert isinstance(ctrl, PIDController) and v["zeta"] == pytest.approx(np.sqrt(3) / 2)
        w = 40.0 / np.sqrt(3.0)
        assert (v["kp"], v["kd"], v["ki"]) == pytest.approx((1600.0, 3 * w, w**3))
        assert v["kd"] / (2 * np.sqrt(v["kp"])) == pytest.approx(v["zeta"])
        q0 = arm.q0
        ctrl.reset(0.0, q0, np.zeros(arm.nv))
        J = ctrl.inertia_diagonal(q0)  # the controller's own gains, per unit inertia
        assert np.allclose(ctrl.kp / J, v["kp"]) and np.allclose(ctrl.kd / J, v["kd"])
        # s^3 + kd s^2 + kp s + ki: every root at -omega / sqrt(3)
        assert np.allclose(np.roots([1, v["kd"], v["kp"], v["ki"]]), -w, atol=1e-3 * w)
        return
    assert v["zeta"] == pytest.approx(1.0)
    assert v["kp"] == pytest.approx(1600.0) and v["kd"] == pytest.approx(80.0)
    if isinstance(ctrl, PrescribedTimeController):  # read back from the controller itself
        lin = ctrl.linearised_gains()
        assert np.allclose(lin.omega_n, 40.0) and np.allclose(lin.zeta, 1.0)
    if isinstance(ctrl, (ComputedTorqueESOController, ADRCController)):
        assert v["k_o"] == 4.0
        assert ctrl.eso_params.bandwidth == pytest.approx(160.0)
        assert (ctrl.kp, ctrl.kd) == pytest.approx((1600.0, 80.0))


def test_adrc_ff_feeds_back_the_observer_and_adrc_refuses_another_damping(arm):
    assert isinstance(tune("adrc-ff", arm, 30.0)[0], ADRCFeedforwardController)
    assert tune("adrc-ff", arm, 30.0)[0].feedback == "observer"
    with pytest.raises(ConfigurationError, match=r"adrc has zeta = 1 built in .* got zeta=0.7"):
        tune("adrc", arm, 30.0, zeta=0.7)
    with pytest.raises(UnknownNameError, match="unknown controller 'lqr'; valid: ptc"):
        tune("lqr", arm, 30.0)
    with pytest.raises(
        ConfigurationError, match=r"bandwidth must be finite and > 0 \[rad/s\], got -1"
    ):
        tune("pid", arm, -1)


def _peak_on(arm, name, scenario, duration=0.5):
    def peak_of(omega):
        res = scenario.build(arm, 0, factory(name, omega), duration=duration).run()
        return float(np.max(np.abs(res.tau)))

    return peak_of


def test_peak_torque_match_reaches_the_target_within_two_percent(arm):
    """A start error of 0.1 rad makes the peak k_p e(0) M, growing with omega^2."""
    sc = get_scenario("disturbance").with_(e0=0.0, initial_offset=0.1)
    target = _peak_on(arm, "computed-torque", sc)(30.0)
    peak_of = _peak_on(arm, "computed-torque-eso", sc)
    m = match_peak_torque("computed-torque-eso", arm, target, peak_of, bounds=(2.0, 400.0))
    assert m.target == target and abs(m.peak / target - 1) <= 0.02
    assert abs(peak_of(m.omega) / target - 1) <= 0.02  # re-run independently
    assert m.tuned["omega"] == pytest.approx(m.omega) and m.evaluations <= 40
    same = match_peak_torque(
        "computed-torque", arm, target, _peak_on(arm, "computed-torque", sc), bounds=(2.0, 400.0)
    )
    assert abs(same.peak / target - 1) <= 0.02 and same.omega == pytest.approx(30.0, rel=0.05)


def test_where_the_peak_hardly_depends_on_omega_the_largest_matching_one_is_taken(arm):
    """On the plain disturbance scenario gravity makes most of the peak."""
    peak_of = _peak_on(arm, "computed-torque", get_scenario("disturbance"), duration=1.0)
    target = peak_of(30.0)
    assert abs(peak_of(5.0) / target - 1) < 0.05  # flat: many bandwidths would do
    m = match_peak_torque("computed-torque", arm, target, peak_of, bounds=(2.0, 400.0))
    assert abs(m.peak / target - 1) <= 0.02 and m.omega > 30.0
    assert peak_of(m.omega * 1.02) > 1.02 * target  # just above it the budget is exceeded


def test_a_target_outside_the_bounds_is_refused(arm):
    peak_of = _peak_on(arm, "computed-torque", get_scenario("disturbance"))
    with pytest.raises(
        ConfigurationError,
        match=r"no bandwidth within the bounds reaches the target peak torque 1e\+06 N·m \(peaks found: [\d.]+ N·m at omega = 50 rad/s\)",
    ):
        match_peak_torque("computed-torque", arm, 1e6, peak_of, bounds=(5.0, 50.0))


def test_the_bracket_grows_from_the_start_onto_the_rising_branch_of_a_u_shaped_peak(arm):
    """peak = 100 / omega + omega: too soft a loop also peaks high (the arm swings away)."""
    calls = []

    def peak_of(omega):
        calls.append(omega)
        return 100.0 / omega + omega

    m = match_peak_torque("pd-gravity", arm, 30.0, peak_of, start=10.0, bounds=(1.0, 400.0))
    largest = (30.6 + np.sqrt(30.6**2 - 400.0)) / 2  # the rising root of peak = 1.02 target
    assert largest / 1.01 <= m.omega <= largest
    assert abs(m.peak / 30.0 - 1) <= 0.02 and m.evaluations == len(calls) <= 15
    assert min(calls) >= 10.0  # never went down to the falling branch


def test_match_none_keeps_the_pids_own_default_triple_pole(arm):
    from ptpin.controllers import PIDParams
    from ptpin.evaluation import DEFAULT_BANDWIDTH

    ctrl, v = tune("pid", arm, DEFAULT_BANDWIDTH["pid"])
    assert ctrl.params.bandwidth == pytest.approx(PIDParams().bandwidth)  # 15 rad/s
    assert v["omega"] == pytest.approx(np.sqrt(3) * PIDParams().bandwidth)


def test_a_target_met_only_at_the_upper_bound_is_refused_not_returned(arm):
    """A saturated peak is flat in omega: no crossing, so no bandwidth is identified."""

    def peak_of(omega):  # capped at 50 N·m from omega = 50 rad/s on
        return min(omega, 50.0)

    with pytest.raises(
        ConfigurationError,
        match=r"pd-gravity: the peak torque reaches the target 50 N·m only at the upper bound "
        r"omega = 400 rad/s \(50 N·m there\) and does not rise through it .*no bandwidth is "
        r"identified",
    ):
        match_peak_torque("pd-gravity", arm, 50.0, peak_of, start=10.0, bounds=(1.0, 400.0))


def test_a_peak_that_jumps_across_the_target_is_refused_with_where(arm):
    def peak_of(omega):  # 30 N·m below 40 rad/s, 90 N·m above: never near 60
        return 30.0 if omega < 40.0 else 90.0

    with pytest.raises(
        ConfigurationError,
        match=r"pid: the peak torque jumps across the target 60 N·m between omega = (39\.\d+) "
        r"and (40\.\d+) rad/s",
    ):
        match_peak_torque("pid", arm, 60.0, peak_of, start=10.0, bounds=(1.0, 400.0))


def test_saturation_note_names_the_joint_its_peak_and_limit():
    tau = np.array([[1.0, -19.7], [3.0, 5.0]])
    note = saturation_note(tau, np.array([40.0, 20.0]))
    assert note == (
        "its peak |tau| 19.7 N·m on joint 1 is within 2 % of that joint's effort limit 20 N·m"
    )
    assert saturation_note(tau, np.array([40.0, 20.2])) == ""  # 19.7 < 0.98 x 20.2
    # the joint where |tau| peaks decides: joint 0 at its limit does not count if joint 1 peaks
    assert saturation_note(np.array([[2.0, 5.0]]), np.array([2.0, np.inf])) == ""
    assert saturation_note(np.array([[2.0, 1.0]]), np.array([np.inf, 1.0])) == ""
