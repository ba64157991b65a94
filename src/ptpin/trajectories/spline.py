"""References through waypoints: a cubic spline, and one read from a CSV file."""

from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline

from ..errors import ConfigurationError
from .base import ReferenceSample, Trajectory

__all__ = ["Spline", "from_csv"]


class Spline(Trajectory):
    """Cubic spline through (time, position) waypoints, per joint.

    Args:
        times: Strictly increasing times [s], size K >= 2.
        positions: Positions, shape (K, n) [rad or m].
        bc_type: scipy ``CubicSpline`` end conditions: ``"clamped"`` (zero
            end velocity, the default: the robot starts and ends at rest),
            ``"natural"`` or ``"not-a-knot"``.
        names: Optional joint names (e.g. from a CSV header).

    Holds the first / last position outside [times[0], times[-1]].
    """

    def __init__(
        self,
        times: object,
        positions: object,
        *,
        bc_type: str = "clamped",
        names: list[str] | None = None,
    ) -> None:
        t = np.asarray(times, dtype=float).reshape(-1)
        q = np.asarray(positions, dtype=float)
        if q.ndim == 1:
            q = q[:, None]
        if t.size < 2 or q.shape[0] != t.size:
            raise ConfigurationError(
                f"need K >= 2 times and positions of shape (K, n), got {t.size} times and {q.shape}"
            )
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(q))):
            raise ConfigurationError("spline times and positions must be finite")
        if np.any(np.diff(t) <= 0):
            k = int(np.argmax(np.diff(t) <= 0))
            raise ConfigurationError(
                f"spline times must increase strictly; t[{k}]={t[k]} >= t[{k + 1}]={t[k + 1]}"
            )
        valid = ("clamped", "natural", "not-a-knot")
        if bc_type not in valid:
            from ..errors import UnknownNameError

            raise UnknownNameError("spline end condition", bc_type, valid)
        self.times, self.positions, self.names = t, q, names
        self.n = q.shape[1]
        self._s = CubicSpline(t, q, axis=0, bc_type=bc_type)
        self._d1, self._d2 = self._s.derivative(1), self._s.derivative(2)

    def sample(self, t: float) -> ReferenceSample:
        if t <= self.times[0] or t >= self.times[-1]:
            q = self.positions[0] if t <= self.times[0] else self.positions[-1]
            z = np.zeros(self.n)
            return ReferenceSample(q.copy(), z, z.copy())
        return ReferenceSample(self._s(t), self._d1(t), self._d2(t))


def from_csv(path: str | os.PathLike[str], *, bc_type: str = "clamped") -> Spline:
    """A :class:`Spline` through the rows of a CSV file.

    The file has a column ``t`` [s] (or its first column is time) and one
    column per joint [rad or m]; a header row is optional.

    Raises:
        ConfigurationError: The file is missing, empty or not numeric.
    """
    p = Path(path)
    if not p.is_file():
        raise ConfigurationError(f"trajectory file {str(p)!r} does not exist")
    with p.open(newline="") as fh:
        rows = [r for r in csv.reader(fh) if r and any(c.strip() for c in r)]
    if not rows:
        raise ConfigurationError(f"trajectory file {str(p)!r} is empty")
    header: list[str] | None = None
    try:
        float(rows[0][0])
    except ValueError:
        header, rows = [c.strip() for c in rows[0]], rows[1:]
    try:
        data = np.array([[float(c) for c in r] for r in rows], dtype=float)
    except ValueError as exc:
        raise ConfigurationError(
            f"trajectory file {str(p)!r} has a non-numeric entry: {exc}"
        ) from None
    if data.ndim != 2 or data.shape[1] < 2 or data.shape[0] < 2:
        raise ConfigurationError(
            f"trajectory file {str(p)!r} needs >= 2 rows of t and one column per joint, got shape {data.shape}"
        )
    t_col = header.index("t") if header and "t" in header else 0
    joints = [j for j in range(data.shape[1]) if j != t_col]
    names = [header[j] for j in joints] if header else None
    return Spline(data[:, t_col], data[:, joints], bc_type=bc_type, names=names)
