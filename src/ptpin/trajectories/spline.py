"""References through waypoints: a cubic spline, and one read from a CSV file."""

from __future__ import annotations

import csv
import os
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..errors import ConfigurationError, InputFileNotFoundError, PositionalColumnsWarning
from .base import ReferenceSample, Trajectory

__all__ = ["Spline", "column_order", "from_csv"]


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
        # on first use (scipy.interpolate: 0.4 s to import)
        from scipy.interpolate import CubicSpline

        self._s = CubicSpline(t, q, axis=0, bc_type=bc_type)
        self._d1, self._d2 = self._s.derivative(1), self._s.derivative(2)
        if not _finite_inside(self._s.c, np.diff(t)):
            raise ConfigurationError(
                f"the spline through these waypoints overflows (time steps {np.diff(t).min():g} "
                f"to {np.diff(t).max():g} s, positions up to {np.abs(q).max():g}): rescale the "
                "times or the positions"
            )

    def sample(self, t: float) -> ReferenceSample:
        if t <= self.times[0] or t >= self.times[-1]:
            q = self.positions[0] if t <= self.times[0] else self.positions[-1]
            z = np.zeros(self.n)
            return ReferenceSample(q.copy(), z, z.copy())
        return ReferenceSample(self._s(t), self._d1(t), self._d2(t))

    def sample_many(self, t: np.ndarray) -> ReferenceSample:
        """Samples at many times, arrays of shape (len(t), n) (vectorised)."""
        t = np.asarray(t, dtype=float)
        inside = ((t > self.times[0]) & (t < self.times[-1]))[:, None]
        tc = np.clip(t, self.times[0], self.times[-1])
        held = np.where((t <= self.times[0])[:, None], self.positions[0], self.positions[-1])
        q = np.where(inside, self._s(tc), held)
        return ReferenceSample(
            q, np.where(inside, self._d1(tc), 0.0), np.where(inside, self._d2(tc), 0.0)
        )


def _finite_inside(c: np.ndarray, h: np.ndarray) -> bool:
    """Whether position, velocity and acceleration stay finite inside every interval:
    with x = t - t_i in [0, h_i], p(x) = sum_k c[k] x^(3-k) (scipy's layout), so each
    is bounded by a sum of |c[k]| h^j terms; all those sums finite means every sample is."""
    h = h.reshape((-1,) + (1,) * (c.ndim - 2))
    a = np.abs(c)
    with np.errstate(over="ignore", invalid="ignore"):
        bounds = (
            a[0] * h**3 + a[1] * h**2 + a[2] * h + a[3],
            3 * a[0] * h**2 + 2 * a[1] * h + a[2],
            6 * a[0] * h + 2 * a[1],
        )
        return all(bool(np.all(np.isfinite(b))) for b in bounds)


def from_csv(
    path: str | os.PathLike[str],
    *,
    bc_type: str = "clamped",
    joint_names: Sequence[str] | None = None,
    by_position: bool = False,
) -> Spline:
    """A :class:`Spline` through the rows of a CSV file.

    The file has a column ``t`` [s] (or its first column is time) and one
    column per joint [rad or m]; a header row is optional.

    Columns are matched to joints by the header's names: with ``joint_names``
    (the robot's, in its order: ``robot.joint_names``) a header
    ``t,elbow,shoulder`` drives ``shoulder`` with its own column, in any column
    order. Without ``joint_names`` the spline keeps the header's names
    (:attr:`Spline.names`, in file order) and :func:`ptpin.check_reference`
    refuses it for a robot whose joints they do not name in its order.

    By position (column k drives joint k) only when asked, ``by_position=True``,
    or when there is nothing to match: a file without a header, or a header
    that names no joint (``t,q1,q2``; then with a :class:`ptpin.PositionalColumnsWarning`
    saying so, which ``by_position=True`` silences). The command line is the
    same: ``ptpin track --trajectory path.csv [--by-position]``.

    Raises:
        InputFileNotFoundError: The file does not exist.
        ConfigurationError: The file is empty, ragged (a row longer or shorter
            than the header), not numeric, not finite, or its header names some
            joints but not all (the unknown and the missing columns named, and
            the valid joint names listed).
    """
    p = Path(path)
    if not p.is_file():
        raise InputFileNotFoundError(f"trajectory file {str(p)!r} does not exist")
    header, data = _read_table(p)
    t_col = header.index("t") if header and "t" in header else 0
    cols = [j for j in range(data.shape[1]) if j != t_col]
    names = [header[j] for j in cols] if header else None
    joints = None if joint_names is None else list(joint_names)
    if by_position:
        names = joints if joints is not None and len(joints) == len(cols) else None
    elif names is not None and joints is not None:
        order = column_order(names, joints, source=f"trajectory file {str(p)!r}")
        if order is None:
            names = None  # read by position, as the warning said
        else:
            cols, names = [cols[k] for k in order], joints
    try:
        return Spline(data[:, t_col], data[:, cols], bc_type=bc_type, names=names)
    except ConfigurationError as exc:  # times not increasing, an overflowing spline
        raise ConfigurationError(f"trajectory file {str(p)!r}: {exc}") from exc


def column_order(names: Sequence[str], joints: Sequence[str], *, source: str) -> list[int] | None:
    """Which column drives each joint, by name: the column index (into ``names``) per
    joint of ``joints``, in their order; ``None`` when no name is a joint (the columns
    are then taken by position, with a :class:`~ptpin.errors.PositionalColumnsWarning`).

    Raises:
        ConfigurationError: The names name some joints but not all (or name others):
            the unknown and the missing ones named, the valid names listed.
    """
    names, joints = list(names), list(joints)
    if not any(n in joints for n in names):
        warnings.warn(
            PositionalColumnsWarning(
                f"{source}: its columns {', '.join(names)} name no joint of the robot, so they "
                f"drive {', '.join(joints)} by position (by_position=True, ptpin track --by-position, "
                "says so; or name the columns after the joints)"
            ),
            stacklevel=3,
        )
        return None
    unknown = [n for n in names if n not in joints]
    missing = [j for j in joints if j not in names]
    if unknown or missing:
        raise ConfigurationError(
            f"{source} names joints in its header, but "
            + "; ".join(
                x
                for x in (
                    f"{unknown} are not joints of the robot" if unknown else "",
                    f"it has no column for {missing}" if missing else "",
                )
                if x
            )
            + f"; valid joint names: {', '.join(joints)} (or read it by position: by_position=True, ptpin track --by-position)"
        )
    return [names.index(j) for j in joints]


def _read_table(p: Path) -> tuple[list[str] | None, np.ndarray]:
    """The header (or None) and the numbers of a CSV file, every row checked."""
    try:
        with p.open(newline="", encoding="utf-8-sig") as fh:
            rows = [
                (i + 1, r) for i, r in enumerate(csv.reader(fh)) if r and any(c.strip() for c in r)
            ]
    except (UnicodeDecodeError, csv.Error, OSError) as exc:
        raise ConfigurationError(
            f"trajectory file {str(p)!r} cannot be read as UTF-8 CSV text: {exc}"
        ) from exc
    if not rows:
        raise ConfigurationError(f"trajectory file {str(p)!r} is empty")
    header: list[str] | None = None
    if not _is_number(rows[0][1][0]):
        header, rows = [c.strip() for c in rows[0][1]], rows[1:]
        dup = sorted({c for c in header if header.count(c) > 1})
        if dup:
            raise ConfigurationError(f"trajectory file {str(p)!r} has repeated columns {dup}")
    width = len(header) if header else (len(rows[0][1]) if rows else 0)
    values = []
    for line, r in rows:
        if len(r) != width:
            raise ConfigurationError(
                f"trajectory file {str(p)!r}, line {line}: {len(r)} values, but "
                f"{'the header has' if header else 'the first row has'} {width} columns"
            )
        try:
            values.append([float(c) for c in r])
        except ValueError as exc:
            raise ConfigurationError(
                f"trajectory file {str(p)!r}, line {line} has a non-numeric entry: {exc}"
            ) from None
    data = np.array(values, dtype=float).reshape(len(values), width)
    if data.shape[1] < 2 or data.shape[0] < 2:
        raise ConfigurationError(
            f"trajectory file {str(p)!r} needs >= 2 rows of t and one column per joint, got shape {data.shape}"
        )
    bad = ~np.isfinite(data)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise ConfigurationError(
            f"trajectory file {str(p)!r}: entries must be finite numbers, got {data[r, c]} "
            f"in data row {r + 1}, column {header[c] if header else c + 1}"
        )
    return header, data


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True
