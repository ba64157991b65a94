"""Bootstrap intervals and verdicts against independent computations."""

from __future__ import annotations

import numpy as np
import pytest

from ptpin.errors import ConfigurationError, UnknownNameError
from ptpin.statistics import (
    NO_DIFFERENCE,
    NO_VERDICT,
    Interval,
    best,
    bootstrap_median,
    columns,
    compare,
    paired_difference,
    summarise,
)


def test_interval_is_the_percentiles_of_bootstrap_medians_drawn_with_the_same_rng():
    x = np.random.default_rng(11).lognormal(size=10)
    iv = bootstrap_median(x, seed=5)
    rng = np.random.default_rng(5)
    medians = []
    for _ in range(2000):  # one resample at a time, an independent loop
        idx = rng.integers(0, 10, 10)
        medians.append(np.median(x[idx]))
    medians = np.sort(medians)
    assert iv.median == np.median(x) and iv.n == 10
    # order statistics: the lower 2.5 % and upper 97.5 % bootstrap medians
    assert iv.low == medians[int(np.floor(0.025 * 1999))]
    assert iv.high == medians[int(np.ceil(0.975 * 1999))]
    assert iv.low <= iv.median <= iv.high


def test_interval_covers_the_true_median_about_95_percent_of_the_time():
    rng = np.random.default_rng(0)
    hits = 0
    for k in range(200):
        x = rng.normal(3.0, 1.0, size=25)
        iv = bootstrap_median(x, resamples=500, seed=k)
        hits += iv.low <= 3.0 <= iv.high
    assert 0.88 <= hits / 200 <= 1.0


def test_diverged_runs_as_inf_keep_the_interval_defined_and_nan_is_left_out():
    iv = bootstrap_median([1.0, 2.0, np.inf, np.inf, np.inf, np.nan])
    assert iv.n == 5 and iv.median == np.inf and iv.high == np.inf and np.isfinite(iv.low)
    assert np.isnan(bootstrap_median([np.nan]).median)


def test_separated_samples_give_a_verdict_overlapping_ones_none():
    a = bootstrap_median(np.linspace(1.0, 2.0, 10))
    b = bootstrap_median(np.linspace(3.0, 4.0, 10))
    c = bootstrap_median(np.linspace(1.2, 2.4, 10))
    assert a.low < c.high and c.low < a.high  # overlapping
    assert compare("A", a, "B", b, "rms_e1_after_T") == "A"
    assert compare("B", b, "A", a, "rms_e1_after_T") == "A"
    assert compare("A", a, "C", c, "rms_e1_after_T") == NO_DIFFERENCE
    assert compare("A", a, "C", c, "max_abs_tau") == NO_DIFFERENCE
    # equal degenerate intervals (both 0 violations): no difference, not a win
    zero = bootstrap_median([0.0] * 10)
    assert compare("A", zero, "B", zero, "bound_violations") == NO_DIFFERENCE


def test_best_names_the_winner_only_where_it_separates_from_every_other():
    a, b, c = (
        Interval(1.0, 0.8, 1.2, 10),
        Interval(2.0, 1.8, 2.2, 10),
        Interval(1.1, 1.0, 1.3, 10),
    )
    assert best({"a": a, "b": b}, "rms_e1_after_T").winner == "a"
    v = best({"a": a, "b": b, "c": c}, "rms_e1_after_T")
    assert v.winner is None and v.tied == ("a", "c")
    assert str(v) == "no difference (a, c)"


def test_columns_and_summary_rows():
    runs = [{"rms_e1_after_T": float(k), "diverged": 0.0} for k in range(10)]
    row = summarise(runs, ["rms_e1_after_T", "diverged"])
    assert list(row) == columns(["rms_e1_after_T", "diverged"])
    assert list(row)[:3] == [
        "rms_e1_after_T_median",
        "rms_e1_after_T_ci_low",
        "rms_e1_after_T_ci_high",
    ]
    assert row["rms_e1_after_T_median"] == 4.5 and row["seeds"] == 10
    assert row["diverged_ci_low"] == row["diverged_ci_high"] == 0.0


def test_bad_arguments_are_refused():
    with pytest.raises(UnknownNameError, match="unknown metric 'speed'; valid: rms_e1_after_T"):
        compare("a", Interval(1, 1, 1, 1), "b", Interval(1, 1, 1, 1), "speed")
    with pytest.raises(ConfigurationError, match=r"resamples must be an integer >= 1, got 0"):
        bootstrap_median([1.0], resamples=0)
    with pytest.raises(ConfigurationError, match=r"level must be in \(0, 1\), got 1.5"):
        bootstrap_median([1.0], level=1.5)


def test_floating_point_noise_between_deterministic_runs_is_no_verdict():
    a, b = bootstrap_median([1.0] * 10), bootstrap_median([1.0 + 1e-9] * 10)
    assert compare("A", a, "B", b, "rms_e1_after_T") == NO_DIFFERENCE
    c = bootstrap_median([1.001] * 10)  # a real, if small, deterministic difference
    assert compare("A", a, "C", c, "rms_e1_after_T") == "A"
    inf = bootstrap_median([np.inf] * 10)
    assert compare("A", a, "D", inf, "rms_e1_after_T") == "A"
    assert compare("D", inf, "E", inf, "rms_e1_after_T") == NO_DIFFERENCE


def test_fewer_than_three_seeds_give_no_verdict_however_far_apart():
    a, b = bootstrap_median([1.0, 1.1]), bootstrap_median([5.0, 5.1])
    assert (a.n, b.n) == (2, 2)
    assert compare("A", a, "B", b, "rms_e1_after_T") == NO_VERDICT
    v = best({"A": a, "B": b}, "rms_e1_after_T")
    assert (
        v.winner is None
        and v.too_few_seeds
        and str(v) == NO_VERDICT == "no verdict (fewer than 3 seeds)"
    )
    three = bootstrap_median([1.0, 1.1, 1.2]), bootstrap_median([5.0, 5.1, 5.2])
    assert compare("A", three[0], "B", three[1], "rms_e1_after_T") == "A"


def test_paired_difference_is_the_median_of_the_per_seed_differences_on_common_seeds():
    a = {0: 1.0, 1: 2.0, 2: 4.0, 3: 8.0, 9: 100.0}
    b = {0: 0.5, 1: 2.5, 2: 3.0, 3: 9.0, 4: 7.0}
    d = paired_difference(a, b, resamples=200)
    assert d.n == 4 and d.median == np.median([0.5, -0.5, 1.0, -1.0])
    assert d.low <= d.median <= d.high
    both_inf = paired_difference({0: np.inf, 1: 1.0}, {0: np.inf, 1: 0.0})
    assert both_inf.n == 1 and both_inf.median == 1.0  # inf - inf is undefined: left out


def test_a_paired_verdict_where_common_seeds_separate_what_the_intervals_do_not():
    # seeds spread each controller's values over [1, 3]; B is 5 % worse on every seed
    base = np.linspace(1.0, 3.0, 10)
    a_seeds = dict(enumerate(base))
    b_seeds = dict(enumerate(base * 1.05))
    a, b = bootstrap_median(base), bootstrap_median(base * 1.05)
    assert a.high > b.low  # the separated intervals overlap: no verdict from them
    assert compare("A", a, "B", b, "rms_e1_after_T") == NO_DIFFERENCE
    d = paired_difference(a_seeds, b_seeds)
    assert d.high < 0  # every per-seed difference is negative
    assert compare("A", a, "B", b, "rms_e1_after_T", paired=d) == "A"
    assert (
        compare("B", b, "A", a, "rms_e1_after_T", paired=paired_difference(b_seeds, a_seeds)) == "A"
    )
    samples = {"A": a_seeds, "B": b_seeds}
    assert best({"A": a, "B": b}, "rms_e1_after_T", samples=samples).winner == "A"
    # noise around zero in the pairs: no verdict either way
    rng = np.random.default_rng(1)
    c_seeds = {k: v * (1 + rng.normal(0, 0.05)) for k, v in a_seeds.items()}
    c = bootstrap_median(list(c_seeds.values()))
    v = best({"A": a, "C": c}, "rms_e1_after_T", samples={"A": a_seeds, "C": c_seeds})
    assert v.winner is None and set(v.tied) == {"A", "C"}


def test_a_paired_difference_at_floating_point_noise_is_no_verdict():
    base = np.linspace(1.0, 3.0, 10)
    a, b = dict(enumerate(base)), dict(enumerate(base * (1 + 1e-9)))
    ia, ib = bootstrap_median(base), bootstrap_median(base * (1 + 1e-9))
    d = paired_difference(a, b)
    assert d.high < 0  # every pair differs, by rounding
    assert compare("A", ia, "B", ib, "rms_e1_after_T", paired=d) == NO_DIFFERENCE
    assert best({"A": ia, "B": ib}, "rms_e1_after_T", samples={"A": a, "B": b}).winner is None
