"""Rest-to-rest polynomial references: the quintic (minimum-jerk) move and a
minimum-jerk path through via points."""

from __future__ import annotations

import numpy as np

from .._validation import check_real, per_joint
from ..errors import ConfigurationError
from .base import ReferenceSample, Trajectory

__all__ = ["DURATION_RANGE", "MinimumJerk", "Quintic"]

#: The move times [s] a polynomial reference takes, [low, high): a move shorter than a
#: microsecond (a thousandth of the default step) has an acceleration ~ delta / duration^2
#: that no step resolves and that leaves floating point for tiny ones; 1e9 s (~32 years)
#: is beyond any run, and far below where duration^2 overflows.
DURATION_RANGE = (1e-6, 1e9)


class Quintic(Trajectory):
    """Rest-to-rest move from q_start to q_end in ``duration`` seconds.

    q(t) = q_start + (q_end - q_start) (10 s^3 - 15 s^4 + 6 s^5), s = (t - t0) / duration:
    zero velocity and acceleration at both ends (the minimum-jerk move of
    Flash & Hogan, 1985). Holds q_start before t0 and q_end after.

    Args:
        q_start: Start positions [rad or m], size n.
        q_end: End positions, size n.
        duration: Move time [s], in :data:`DURATION_RANGE`.
        t0: Start time [s].

    Raises:
        ConfigurationError: A duration outside :data:`DURATION_RANGE`, or ends of
            different sizes.
    """

    def __init__(self, q_start: object, q_end: object, duration: float, *, t0: float = 0.0) -> None:
        self.q_start = np.atleast_1d(np.asarray(q_start, dtype=float)).copy()
        self.q_end = np.atleast_1d(np.asarray(q_end, dtype=float)).copy()
        if self.q_start.shape != self.q_end.shape or self.q_start.ndim != 1:
            raise ConfigurationError(
                f"q_start and q_end must be 1-D of equal size, got {self.q_start.shape} and {self.q_end.shape}"
            )
        lo, hi = DURATION_RANGE
        self.duration = check_real("duration", duration, ge=lo, lt=hi, unit="s")
        self.t0 = check_real("t0", t0, unit="s")
        self.n = self.q_start.size
        self._delta = self.q_end - self.q_start

    def sample(self, t: float) -> ReferenceSample:
        s = min(max((t - self.t0) / self.duration, 0.0), 1.0)
        p = s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
        dp = 30.0 * s * s * (1.0 - s) ** 2 / self.duration
        ddp = 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s) / self.duration**2
        return ReferenceSample(self.q_start + self._delta * p, self._delta * dp, self._delta * ddp)

    def sample_many(self, t: np.ndarray) -> ReferenceSample:
        """Samples at many times, arrays of shape (len(t), n) (vectorised)."""
        s = np.clip((np.asarray(t, dtype=float)[:, None] - self.t0) / self.duration, 0.0, 1.0)
        p = s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
        dp = 30.0 * s * s * (1.0 - s) ** 2 / self.duration
        ddp = 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s) / self.duration**2
        return ReferenceSample(self.q_start + self._delta * p, self._delta * dp, self._delta * ddp)


class MinimumJerk(Trajectory):
    """Minimum-jerk path through via points, at rest at both ends.

    The quintic spline through the via points with zero velocity and
    acceleration at the ends and continuous derivatives up to the fourth at
    the interior points minimises the integral of squared jerk
    (scipy's ``make_interp_spline`` with k = 5). With two points it is the
    :class:`Quintic` move.

    Args:
        waypoints: Positions, shape (K + 1, n) [rad or m].
        durations: Time of each of the K segments [s], each in :data:`DURATION_RANGE`.
        t0: Start time [s].

    Raises:
        ConfigurationError: A duration outside :data:`DURATION_RANGE`, waypoints of the
            wrong shape or not finite, or a path that is not finite.
    """

    def __init__(self, waypoints: object, durations: object, *, t0: float = 0.0) -> None:
        pts = np.asarray(waypoints, dtype=float)
        if pts.ndim == 1:
            pts = pts[:, None]
        dur = np.atleast_1d(np.asarray(durations, dtype=float))
        if pts.ndim != 2 or pts.shape[0] < 2:
            raise ConfigurationError(
                f"waypoints must have shape (K + 1, n) with K >= 1, got {pts.shape}"
            )
        if dur.shape != (pts.shape[0] - 1,):
            raise ConfigurationError(
                f"durations must have one entry per segment ({pts.shape[0] - 1}), got {dur.shape[0]}"
            )
        lo, hi = DURATION_RANGE
        per_joint("durations", dur, ge=lo, lt=hi, unit="s")  # before the fit
        if not np.all(np.isfinite(pts)):
            raise ConfigurationError("waypoints must be finite")
        self.t0 = check_real("t0", t0, unit="s")
        self.times = self.t0 + np.concatenate([[0.0], np.cumsum(dur)])
        self.waypoints = pts
        self.n = pts.shape[1]
        rest = [(1, np.zeros(self.n)), (2, np.zeros(self.n))]
        # fitted in normalised time u = (t - t0) / total, so that long or short moves
        # do not overflow t^5; derivatives are scaled back in sample()
        self._total = float(self.times[-1] - self.t0)
        knots = (self.times - self.t0) / self._total
        try:
            # on first use (scipy.interpolate: 0.4 s to import)
            from scipy.interpolate import make_interp_spline

            self._spline = make_interp_spline(knots, pts, k=5, bc_type=(rest, rest))
        except (ValueError, np.linalg.LinAlgError) as exc:
            raise ConfigurationError(
                f"no minimum-jerk path through these waypoints and durations {dur.tolist()} [s]: {exc}"
            ) from None
        self._d1 = self._spline.derivative(1)
        self._d2 = self._spline.derivative(2)
        mids = 0.5 * (self.times[1:] + self.times[:-1])
        for t in mids:
            with np.errstate(over="ignore", invalid="ignore"):  # refused below, not warned
                s = self.sample(float(t))
            if not (
                np.all(np.isfinite(s.q)) and np.all(np.isfinite(s.v)) and np.all(np.isfinite(s.a))
            ):
                raise ConfigurationError(
                    f"durations {dur.tolist()} [s] give a non-finite minimum-jerk path "
                    "(too long or too short for floating point)"
                )

    @property
    def duration(self) -> float:
        """Total time [s]."""
        return float(self.times[-1] - self.times[0])

    def sample(self, t: float) -> ReferenceSample:
        if t <= self.times[0] or t >= self.times[-1]:
            q = self.waypoints[0] if t <= self.times[0] else self.waypoints[-1]
            z = np.zeros(self.n)
            return ReferenceSample(q.copy(), z, z.copy())
        u = (t - self.t0) / self._total
        return ReferenceSample(
            self._spline(u), self._d1(u) / self._total, self._d2(u) / self._total / self._total
        )

    def sample_many(self, t: np.ndarray) -> ReferenceSample:
        """Samples at many times, arrays of shape (len(t), n) (vectorised)."""
        t = np.asarray(t, dtype=float)
        inside = ((t > self.times[0]) & (t < self.times[-1]))[:, None]
        u = (np.clip(t, self.times[0], self.times[-1]) - self.t0) / self._total
        held = np.where((t <= self.times[0])[:, None], self.waypoints[0], self.waypoints[-1])
        q = np.where(inside, self._spline(u), held)
        v = np.where(inside, self._d1(u) / self._total, 0.0)
        a = np.where(inside, self._d2(u) / self._total / self._total, 0.0)
        return ReferenceSample(q, v, a)
