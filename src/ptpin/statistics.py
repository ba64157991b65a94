"""Statistics of a comparison cell: the median over seeds, a percentile
bootstrap interval of it, and verdicts that claim only what the intervals carry
(``/shared/spec/evaluation.md``, "Statistics and verdicts").

- :func:`bootstrap_median`: median of the samples and the 95 % percentile
  bootstrap interval of the median: ``resamples`` resamples with replacement
  drawn at once from ``numpy.random.default_rng(seed)`` as an index array
  ``rng.integers(0, n, (resamples, n))``; the interval's ends are order
  statistics of the bootstrap medians (``numpy.percentile`` with
  ``method="lower"`` for the low end, ``"higher"`` for the high end), so no
  interpolation happens and a run scored ``inf`` (diverged) keeps the
  interval defined. NaN samples are left out.
- :func:`compare`: A beats B on a metric only where A's interval lies wholly
  on the better side of B's (by more than a relative 1e-6,
  :data:`SEPARATION_RTOL`, so that floating-point noise between otherwise
  identical deterministic runs is no verdict); otherwise ``"no difference"``.
- :func:`best`: per metric, the controller whose interval beats every other
  one's, or ``None`` with the controllers that tie with the best median.
- :func:`summarise` and :func:`columns`: the CSV columns
  ``<metric>_median``, ``<metric>_ci_low``, ``<metric>_ci_high`` and ``seeds``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from .errors import ConfigurationError, UnknownNameError

__all__ = [
    "BETTER",
    "NO_DIFFERENCE",
    "SEPARATION_RTOL",
    "Interval",
    "Verdict",
    "best",
    "better_of",
    "bootstrap_median",
    "columns",
    "compare",
    "summarise",
]

#: Which way is better, per metric (the names of :data:`ptpin.scores.SCHEMA`).
BETTER: dict[str, Literal["lower", "higher"]] = {
    "rms_e1_after_T": "lower",
    "max_abs_e1_after_T": "lower",
    "time_to_enter_final_bound": "lower",
    "time_to_1mrad": "lower",
    "max_abs_tau": "lower",
    "torque_total_variation": "lower",
    "hf_torque_share": "lower",
    "saturated_fraction": "lower",
    "saturated_any_fraction": "lower",
    "bound_violations": "lower",
    "position_limit_violations": "lower",
    "velocity_limit_violations": "lower",
    "diverged": "lower",
}

#: What :func:`compare` says where the intervals overlap.
NO_DIFFERENCE = "no difference"


@dataclass(frozen=True)
class Interval:
    """A median and its bootstrap interval.

    Attributes:
        median: Median of the samples (nan if none is finite or inf).
        low: Low end of the interval.
        high: High end of the interval.
        n: Number of samples used (NaN left out).
    """

    median: float
    low: float
    high: float
    n: int


def bootstrap_median(
    samples: Iterable[float], *, resamples: int = 2000, level: float = 0.95, seed: int = 0
) -> Interval:
    """Median and percentile-bootstrap interval of the median (module doc).

    Args:
        samples: One value per seed (``inf`` allowed, ``nan`` left out).
        resamples: Number of bootstrap resamples, >= 1.
        level: Coverage of the interval, in (0, 1).
        seed: Seed of the resampling.
    """
    x = np.asarray(list(samples), dtype=float).reshape(-1)
    if not (isinstance(resamples, (int, np.integer)) and resamples >= 1):
        raise ConfigurationError(f"resamples must be an integer >= 1, got {resamples!r}")
    if not 0.0 < float(level) < 1.0:
        raise ConfigurationError(f"level must be in (0, 1), got {level!r}")
    x = x[~np.isnan(x)]
    if x.size == 0:
        return Interval(float("nan"), float("nan"), float("nan"), 0)
    rng = np.random.default_rng(seed)
    medians = np.median(x[rng.integers(0, x.size, (resamples, x.size))], axis=1)
    tail = 50.0 * (1.0 - float(level))
    low = float(np.percentile(medians, tail, method="lower"))
    high = float(np.percentile(medians, 100.0 - tail, method="higher"))
    return Interval(float(np.median(x)), low, high, int(x.size))


def better_of(metric: str) -> Literal["lower", "higher"]:
    """``"lower"`` or ``"higher"``: which way ``metric`` improves."""
    try:
        return BETTER[metric]
    except KeyError:
        raise UnknownNameError("metric", metric, BETTER) from None


#: Relative gap below which two interval ends count as equal: runs that differ
#: only by floating-point noise (deterministic cells, degenerate intervals) tie.
SEPARATION_RTOL = 1e-6


def _beats(a: Interval, b: Interval, better: str) -> bool:
    """a's interval wholly on the better side of b's, by more than :data:`SEPARATION_RTOL`."""
    lo, hi = (a.high, b.low) if better == "lower" else (b.high, a.low)
    return hi - lo > SEPARATION_RTOL * max(abs(lo), abs(hi)) if math.isfinite(hi - lo) else lo < hi


def compare(name_a: str, a: Interval, name_b: str, b: Interval, metric: str) -> str:
    """``name_a`` or ``name_b`` where its interval lies wholly on the better
    side of the other's, else :data:`NO_DIFFERENCE`."""
    better = better_of(metric)
    if _beats(a, b, better):
        return name_a
    if _beats(b, a, better):
        return name_b
    return NO_DIFFERENCE


@dataclass(frozen=True)
class Verdict:
    """The best controller on one metric of one scenario.

    Attributes:
        metric: The metric.
        winner: The controller whose interval beats every other one's, or None.
        tied: Without a winner: the controllers whose intervals overlap the one
            with the best median (that one first).
    """

    metric: str
    winner: str | None
    tied: tuple[str, ...] = ()

    def __str__(self) -> str:
        return self.winner if self.winner else f"{NO_DIFFERENCE} ({', '.join(self.tied)})"


def best(cells: Mapping[str, Interval], metric: str) -> Verdict:
    """The controller that beats every other on ``metric`` (cells: name -> interval)."""
    better = better_of(metric)
    valid = {k: c for k, c in cells.items() if c.n > 0}
    if not valid:
        return Verdict(metric, None, ())
    sign = 1.0 if better == "lower" else -1.0
    top = min(valid, key=lambda k: sign * valid[k].median)
    rest = [k for k in valid if k != top]
    if all(_beats(valid[top], valid[k], better) for k in rest):
        return Verdict(metric, top, ())
    tied = [k for k in rest if not _beats(valid[top], valid[k], better)]
    return Verdict(metric, None, (top, *tied))


def columns(metrics: Sequence[str]) -> list[str]:
    """``<metric>_median``, ``<metric>_ci_low``, ``<metric>_ci_high`` per metric, then ``seeds``."""
    return [f"{m}_{s}" for m in metrics for s in ("median", "ci_low", "ci_high")] + ["seeds"]


def summarise(
    runs: Sequence[Mapping[str, Any]],
    metrics: Sequence[str],
    *,
    resamples: int = 2000,
    seed: int = 0,
) -> dict[str, Any]:
    """One CSV row (:func:`columns`) from per-seed runs (dicts metric -> value)."""
    row: dict[str, Any] = {}
    for m in metrics:
        iv = bootstrap_median([r[m] for r in runs], resamples=resamples, seed=seed)
        row.update({f"{m}_median": iv.median, f"{m}_ci_low": iv.low, f"{m}_ci_high": iv.high})
    row["seeds"] = len(runs)
    return row
