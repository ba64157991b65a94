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
- :func:`compare`: A beats B on a metric where A's interval lies wholly on
  the better side of B's (by more than a relative 1e-6,
  :data:`SEPARATION_RTOL`, so that floating-point noise between otherwise
  identical deterministic runs is no verdict), or, given the paired interval
  (:func:`paired_difference`: the median of the per-seed differences A - B on
  the same seeds, and its bootstrap interval), where that interval lies wholly
  on A's better side of 0: common random numbers make the paired test the
  sharper one. Otherwise ``"no difference"``. With fewer than
  :data:`MIN_SEEDS` seeds on either side there is no verdict at all
  (:data:`NO_VERDICT`): the interval of a median of one or two samples is no
  interval worth the name.
- :func:`best`: per metric, the controller that beats every other one so, or
  ``None`` with the controllers that tie with the best median.
- :data:`VERDICT_METHOD`: the rule above in one sentence, for the outputs.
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
    "MIN_SEEDS",
    "NO_DIFFERENCE",
    "NO_VERDICT",
    "SEPARATION_RTOL",
    "VERDICT_METHOD",
    "Interval",
    "Verdict",
    "best",
    "better_of",
    "bootstrap_median",
    "columns",
    "compare",
    "paired_difference",
    "summarise",
]

#: Which way is better, per metric (the names of :data:`ptpin.scores.SCHEMA`).
BETTER: dict[str, Literal["lower", "higher"]] = {
    "rms_e1_after_T": "lower",
    "max_abs_e1_after_T": "lower",
    "time_to_enter_final_bound": "lower",
    "time_to_1mrad": "lower",
    "max_abs_tau": "lower",
    "max_abs_tau_before_T": "lower",
    "saturated_fraction_before_T": "lower",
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

#: Fewest seeds per side for a verdict (``/shared/spec/evaluation.md``, "Statistics for one seed").
MIN_SEEDS = 3

#: What :func:`compare` and :func:`best` say below :data:`MIN_SEEDS` seeds.
NO_VERDICT = f"no verdict (fewer than {MIN_SEEDS} seeds)"

#: How verdicts are decided, for the outputs that print them.
VERDICT_METHOD = (
    "A beats B on a metric where A's 95 % bootstrap interval of the median lies wholly on "
    "the better side of B's, or where the 95 % bootstrap interval of the median per-seed "
    "difference A - B (paired: the same seeds) lies wholly on A's better side of 0; "
    f"no verdict with fewer than {MIN_SEEDS} seeds"
)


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


def paired_difference(
    a: Mapping[Any, float], b: Mapping[Any, float], *, resamples: int = 2000, seed: int = 0
) -> Interval:
    """Median of the per-seed differences a[s] - b[s] over the seeds both have, and
    its bootstrap interval (:func:`bootstrap_median`). A pair whose difference is
    undefined (NaN on either side, or both inf) is left out.

    Args:
        a: Seed -> value of controller A.
        b: Seed -> value of controller B.
        resamples: Bootstrap resamples.
        seed: Seed of the resampling.
    """
    common = [k for k in a if k in b]
    with np.errstate(invalid="ignore"):
        diff = np.array([float(a[k]) - float(b[k]) for k in common], dtype=float)
    return bootstrap_median(diff, resamples=resamples, seed=seed)


def _paired_beats(d: Interval | None, better: str, scale: float = 0.0) -> bool:
    """The paired interval of A - B wholly on A's better side of 0, by more than
    :data:`SEPARATION_RTOL` x ``scale`` (the larger median: floating-point noise between
    otherwise identical runs is no verdict, as for separated intervals)."""
    if d is None or d.n < MIN_SEEDS:
        return False
    gap = SEPARATION_RTOL * abs(scale) if math.isfinite(scale) else 0.0
    return d.high < -gap if better == "lower" else d.low > gap


def _too_few(*cells: Interval) -> bool:
    return any(c.n < MIN_SEEDS for c in cells)


def compare(
    name_a: str,
    a: Interval,
    name_b: str,
    b: Interval,
    metric: str,
    *,
    paired: Interval | None = None,
) -> str:
    """``name_a`` or ``name_b`` where it beats the other (module doc: separated
    intervals, or the paired interval ``paired`` of the per-seed differences
    a - b), :data:`NO_DIFFERENCE`, or :data:`NO_VERDICT` with fewer than
    :data:`MIN_SEEDS` seeds on either side."""
    better = better_of(metric)
    if _too_few(a, b):
        return NO_VERDICT
    worse = "higher" if better == "lower" else "lower"
    scale = max(abs(a.median), abs(b.median))
    if _beats(a, b, better) or _paired_beats(paired, better, scale):
        return name_a
    if _beats(b, a, better) or _paired_beats(paired, worse, scale):
        return name_b
    return NO_DIFFERENCE


@dataclass(frozen=True)
class Verdict:
    """The best controller on one metric of one scenario.

    Attributes:
        metric: The metric.
        winner: The controller that beats every other one, or None.
        tied: Without a winner: the controllers that the one with the best median
            does not beat (that one first).
        too_few_seeds: No verdict was made: some controller has fewer than
            :data:`MIN_SEEDS` seeds.
    """

    metric: str
    winner: str | None
    tied: tuple[str, ...] = ()
    too_few_seeds: bool = False

    def __str__(self) -> str:
        if self.too_few_seeds:
            return NO_VERDICT
        return self.winner if self.winner else f"{NO_DIFFERENCE} ({', '.join(self.tied)})"


def best(
    cells: Mapping[str, Interval],
    metric: str,
    *,
    samples: Mapping[str, Mapping[Any, float]] | None = None,
    resamples: int = 2000,
) -> Verdict:
    """The controller that beats every other on ``metric`` (cells: name -> interval;
    ``samples``: name -> {seed: value}, for the paired test of :func:`compare`)."""
    better = better_of(metric)
    valid = {k: c for k, c in cells.items() if c.n > 0}
    if not valid:
        return Verdict(metric, None, ())
    if _too_few(*valid.values()):
        return Verdict(metric, None, (), too_few_seeds=True)
    sign = 1.0 if better == "lower" else -1.0
    top = min(valid, key=lambda k: sign * valid[k].median)

    def beats(k: str) -> bool:
        if _beats(valid[top], valid[k], better):
            return True
        if samples is None or top not in samples or k not in samples:
            return False
        d = paired_difference(samples[top], samples[k], resamples=resamples)
        return _paired_beats(d, better, max(abs(valid[top].median), abs(valid[k].median)))

    rest = [k for k in valid if k != top]
    lost = [k for k in rest if not beats(k)]
    if not lost:
        return Verdict(metric, top, ())
    return Verdict(metric, None, (top, *lost))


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
