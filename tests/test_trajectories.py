"""Trajectories against their formulas and each other; references against limits."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import ptpin
from ptpin.constraints import ReferenceLimitError, check_reference, default_bounds
from ptpin.trajectories import Constant, MinimumJerk, Quintic, Sinusoid, Spline, from_csv


def _fd(traj, t, h=1e-5):
    a, b = traj(t - h), traj(t + h)
    return (b.q - a.q) / (2 * h), (b.v - a.v) / (2 * h)


@pytest.mark.parametrize(
    "traj",
    [
        Sinusoid(amplitude=[0.5, 1.0], frequency=[0.3, 1.1], phase=[0.1, 2.0], offset=[0.0, -1.0]),
        Quintic([0.0, 1.0], [1.0, -1.0], 2.0, t0=0.5),
        MinimumJerk([[0, 0], [1, 1], [0.5, -1], [0.2, 0.3]], [1.0, 1.5, 0.7]),
        Spline([0.0, 0.6, 1.5, 2.0], [[0, 1], [1, 0], [0.2, 0.4], [0.5, 0.5]]),
    ],
)
def test_velocity_and_acceleration_are_the_derivatives(traj):
    for t in (0.3, 0.9, 1.27, 1.9):
        dq, dv = _fd(traj, t)
        s = traj(t)
        assert s.v == pytest.approx(dq, rel=1e-5, abs=1e-6)
        assert s.a == pytest.approx(dv, rel=1e-4, abs=1e-5)


def test_quintic_formula_and_rest_ends():
    q = Quintic([0.0], [2.0], 4.0)
    assert q(2.0).q == pytest.approx([1.0])  # symmetric midpoint
    assert q(2.0).v == pytest.approx([2.0 * 30 / 16 / 4.0])  # peak 1.875 dq / T
    for t in (0.0, 4.0, 5.0):
        assert q(t).v == pytest.approx([0.0]) and q(t).a == pytest.approx([0.0])
    assert q(10.0).q == pytest.approx([2.0])


def test_minimum_jerk_with_two_points_is_the_quintic():
    mj = MinimumJerk([[0.0, 1.0], [1.0, -1.0]], [2.0])
    qu = Quintic([0.0, 1.0], [1.0, -1.0], 2.0)
    for t in np.linspace(0, 2, 9):
        assert mj(t).q == pytest.approx(qu(t).q, abs=1e-12)
        assert mj(t).a == pytest.approx(qu(t).a, abs=1e-9)


def test_minimum_jerk_passes_the_via_points_at_rest_ends():
    pts = [[0, 0], [1, 1], [0.5, -1]]
    mj = MinimumJerk(pts, [1.0, 1.5])
    for tk, p in zip([0.0, 1.0, 2.5], pts):
        assert mj(tk).q == pytest.approx(p)
    assert mj(0.0).v == pytest.approx([0, 0]) and mj(2.5).a == pytest.approx([0, 0])
    assert np.linalg.norm(mj(1.0).v) > 0.1  # it does not stop at the via point


def test_spline_from_csv(tmp_path):
    p = tmp_path / "ref.csv"
    p.write_text("t,j1,j2\n0,0,1\n1,0.5,0.5\n2,1,0\n")
    sp = from_csv(p)
    assert sp.names == ["j1", "j2"] and sp.n == 2
    assert sp(1.0).q == pytest.approx([0.5, 0.5]) and sp(0.0).v == pytest.approx([0, 0])
    (tmp_path / "bad.csv").write_text("t,j1\n0,a\n1,2\n")
    with pytest.raises(ptpin.ConfigurationError, match="non-numeric"):
        from_csv(tmp_path / "bad.csv")
    with pytest.raises(ptpin.ConfigurationError, match="does not exist"):
        from_csv(tmp_path / "none.csv")
    with pytest.raises(ptpin.ConfigurationError, match="increase strictly"):
        Spline([0.0, 0.0, 1.0], [[0], [1], [2]])


def test_reference_outside_position_limits_is_refused_with_joint_and_time():
    panda = ptpin.load_robot("panda")
    _lo, hi = panda.position_limits
    q0 = panda.joint_positions(panda.q0)
    target = q0.copy()
    target[3] = hi[3] + 0.2  # joint 4 beyond its upper limit
    with pytest.raises(
        ReferenceLimitError, match=r"upper position limit of joint 'panda_joint4' at t = [0-9.]+ s"
    ) as info:
        check_reference(panda, Quintic(q0, target, 2.0), 2.0, velocity=False)
    assert info.value.joint == "panda_joint4" and 0.5 < info.value.t < 2.0


def test_reference_too_fast_and_band_outside_limits_are_refused():
    panda = ptpin.load_robot("panda")
    q0 = panda.joint_positions(panda.q0)
    fast = Sinusoid(amplitude=[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5], frequency=2.0, offset=q0)
    with pytest.raises(
        ReferenceLimitError, match=r"velocity limit of joint 'panda_joint7'.*> 2.61"
    ):
        check_reference(panda, fast, 1.0)
    _lo, hi = panda.position_limits
    near = Constant(np.where(np.arange(7) == 3, hi[3] - 0.05, q0))
    check_reference(panda, near, 1.0)  # the reference itself is inside
    with pytest.raises(ReferenceLimitError, match="the band q_d \\+- eta"):
        check_reference(panda, near, 1.0, eta=0.1)


def test_continuous_joints_accept_any_angle():
    dp = ptpin.load_robot("double_pendulum_continuous")
    check_reference(dp, Sinusoid(amplitude=10.0, frequency=0.01, n=2), 2.0)


def test_default_bounds_follow_the_documented_rule():
    panda = ptpin.load_robot("panda")
    b = default_bounds(panda)
    lo, hi = panda.position_limits
    eta_min = (1.0 + 2 * 2.0 * 4.0 / 1.0) * 1e-3 / 0.5  # (k_alpha + 2 c_alpha m / T) h / kappa
    assert eta_min == pytest.approx(0.034)
    assert b["eta_T"] == pytest.approx(np.clip(0.02 * (hi - lo), eta_min, 0.05))
    l_min = 2 * np.sqrt(1.0 / b["eta_T"])
    assert b["L2"] == pytest.approx(np.clip(panda.velocity_limit, l_min, np.sqrt(0.25 / 1e-3 - 1)))
    dp = default_bounds(ptpin.load_robot("double_pendulum_continuous"))
    assert dp["eta_T"] == pytest.approx([0.05, 0.05]) and dp["L2"] == pytest.approx([10.0, 10.0])


def test_a_spline_that_would_overflow_between_its_waypoints_is_refused():
    """Waypoints 1e103 s apart give coefficients whose samples overflow (inf * 0 = nan
    inside the interval): refused up front, naming the time steps."""
    with pytest.raises(ptpin.ConfigurationError, match=r"overflows \(time steps 1\.12876e\+103"):
        Spline([-1.1287606188244725e103, 0.0], [[0.0], [0.0]])
    wide = Spline([0.0, 1.0], [[0.0], [1e300]])  # large but finite everywhere
    s = wide.sample_many(np.linspace(0.0, 1.0, 11))
    assert all(np.isfinite(x).all() for x in (s.q, s.v, s.a))


@pytest.mark.parametrize("duration", [0.0, 1e-7, 1e-200, 1e9, 1e200, float("nan")])
def test_a_polynomial_move_outside_its_duration_range_is_refused_before_any_sample(duration):
    """A hypothesis run found overflow RuntimeWarnings at extreme durations (~1e-160 s
    divided twice, duration**2 of 1e200 s): such a duration is refused by name, with
    the allowed range, and nothing warns."""
    msg = r"must be finite and >= 1e-06 and < 1e\+09 \[s\], got"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a RuntimeWarning would fail the test
        with pytest.raises(ptpin.ConfigurationError, match=r"^duration " + msg):
            Quintic([0.0], [1.0], duration)
        with pytest.raises(ValueError, match=r"^durations " + msg + r".*\(entry 1\)"):
            MinimumJerk([[0.0], [1.0], [0.5]], [1.0, duration])


@pytest.mark.parametrize("duration", [1e-6, 0.5, 9.99e8])
def test_a_polynomial_move_at_the_ends_of_its_duration_range_is_finite(duration):
    """At the ends of the range (and in it) the moves sample finitely, without a warning,
    and the quintic keeps its formula: peak speed 1.875 dq / duration at the midpoint."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        qu = Quintic([0.0], [2.0], duration)
        mj = MinimumJerk([[0.0], [2.0], [0.5]], [duration, duration])
        for traj in (qu, mj):
            t = np.linspace(0.0, traj.duration, 41)
            s = traj.sample_many(t)
            assert np.isfinite(s.q).all() and np.isfinite(s.v).all() and np.isfinite(s.a).all()
        assert qu(0.5 * duration).v == pytest.approx([1.875 * 2.0 / duration])
        assert qu(duration).q == pytest.approx([2.0]) and mj(2 * duration).q == pytest.approx([0.5])


def test_a_minimum_jerk_path_beyond_floating_point_is_refused_without_a_warning():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ptpin.ConfigurationError, match="non-finite minimum-jerk path"):
            MinimumJerk([[0.0], [1e300], [0.5]], [1e-6, 1e-6])  # a ~ 1e312
