"""The comparison runner: rows, statistics, verdicts, outputs, matching and refusals."""

from __future__ import annotations

import csv
import math
import re

import numpy as np
import pytest

import ptpin
from ptpin.errors import ConfigurationError, UnknownNameError
from ptpin.evaluation import METRICS, csv_columns, evaluate, plot, to_markdown, write
from ptpin.matching import factory
from ptpin.model_error import with_effort_limits
from ptpin.scenarios import get_scenario
from ptpin.statistics import bootstrap_median


@pytest.fixture(scope="module")
def arm() -> ptpin.Robot:
    return ptpin.load_robot("planar_2dof")


@pytest.fixture(scope="module")
def small(arm):
    scen = [get_scenario("nominal"), get_scenario("disturbance")]
    return evaluate(
        arm,
        ["computed-torque", "computed-torque-eso", "ptc"],
        scen,
        seeds=(0, 1, 2),
        bandwidth=30.0,
        duration=1.5,
        workers=1,
        resamples=500,
    )


def test_rows_carry_the_tuning_and_the_bootstrap_of_the_runs(small):
    assert len(small.rows) == 6 and len(small.runs) == 18
    r = next(
        r
        for r in small.rows
        if r["controller"] == "computed-torque-eso" and r["scenario"] == "disturbance"
    )
    assert (r["match"], r["bandwidth"], r["zeta"], r["k_o"], r["seeds"]) == (
        "bandwidth",
        30.0,
        1.0,
        4.0,
        3,
    )
    vals = [
        x["rms_e1_after_T"]
        for x in small.runs
        if x["controller"] == r["controller"] and x["scenario"] == "disturbance"
    ]
    iv = bootstrap_median(vals, resamples=500)
    assert r["rms_e1_after_T_median"] == np.median(vals) == iv.median
    assert (r["rms_e1_after_T_ci_low"], r["rms_e1_after_T_ci_high"]) == (iv.low, iv.high)
    assert set(csv_columns()) <= set(r)


def test_the_eso_removes_the_disturbance_error_computed_torque_leaves(small):
    def rms(c):
        return next(
            r for r in small.rows if r["controller"] == c and r["scenario"] == "disturbance"
        )["rms_e1_after_T_ci_high"]

    ct = next(
        r
        for r in small.rows
        if r["controller"] == "computed-torque" and r["scenario"] == "disturbance"
    )
    # both ESO designs (ptc's linear ESO after T too) remove it
    assert max(rms("computed-torque-eso"), rms("ptc")) < ct["rms_e1_after_T_ci_low"] / 3
    md = to_markdown(small)
    assert "## disturbance" in md and "| computed-torque-eso | 30 | 1 | 4 | 900 | 60 |" in md
    block = md.split("## disturbance")[1]
    line = next(x for x in block.splitlines() if x.startswith("| rms_e1_after_T |"))
    verdict = line.split("|")[2].strip()
    names = set(verdict.removeprefix("no difference (").rstrip(")").split(", "))
    assert names <= {"computed-torque-eso", "ptc"} and names


def test_write_makes_the_csv_and_the_markdown_and_plot_the_picture(small, tmp_path):
    paths = write(small, tmp_path, picture=False)
    with paths["csv"].open() as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == csv_columns() and len(rows) == 6
    assert paths["md"].read_text() == to_markdown(small)
    png = plot(small, tmp_path / "c.png", metrics=("rms_e1_after_T", "max_abs_tau"))
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_peak_torque_match_puts_every_baseline_at_the_references_peak(arm):
    ev = evaluate(
        arm,
        ["computed-torque", "computed-torque-eso"],
        [get_scenario("nominal")],
        seeds=(0, 1, 2),
        match="peak-torque",
        match_seeds=2,
        reference="computed-torque",
        bandwidth=30.0,
        duration=0.5,
        workers=1,
        resamples=100,
    )
    ref = factory("computed-torque", 30.0)
    sc = get_scenario("disturbance")
    peaks = [np.max(np.abs(sc.build(arm, s, ref, duration=0.5).run().tau)) for s in (0, 1)]
    t = ev.tuned["computed-torque-eso"]
    assert t["target"] == ev.tuned["computed-torque"]["peak"] == pytest.approx(np.median(peaks))
    assert abs(t["peak"] / t["target"] - 1) <= 0.02
    assert t["deviation"] == pytest.approx(t["peak"] / t["target"] - 1)
    assert t["matched_on"] == ev.tuned["computed-torque"]["matched_on"] == "max_abs_tau"
    assert "unmatched" not in t and ev.rows[1]["error"] == ""
    assert ev.rows[1]["bandwidth"] == t["omega"] and ev.rows[1]["match"] == "peak-torque"


def _peak_match(arm, match_seeds):
    return evaluate(
        arm,
        ["ptc", "computed-torque", "computed-torque-eso"],
        [get_scenario("disturbance")],
        seeds=tuple(range(5)),
        match="peak-torque",
        match_seeds=match_seeds,
        bandwidth=30.0,
        duration=0.5,
        workers=1,
        resamples=100,
    )


def test_by_default_the_reported_peak_medians_are_the_matched_ones(arm):
    """The match is on all the seeds the table reports: a baseline's peak grows with
    each seed's initial error (ptc's does not), so a median over fewer seeds is not
    the one reported."""
    ev = _peak_match(arm, None)
    assert ev.match_seeds == 5
    rows = {r["controller"]: r for r in ev.rows}
    target = rows["ptc"]["max_abs_tau_median"]
    assert target == pytest.approx(ev.tuned["ptc"]["target"])
    for c in ("computed-torque", "computed-torque-eso"):
        peaks = [r["max_abs_tau"] for r in ev.runs if r["controller"] == c]
        assert len(peaks) == 5 and rows[c]["max_abs_tau_median"] == pytest.approx(np.median(peaks))
        assert abs(rows[c]["max_abs_tau_median"] / target - 1) <= 0.02
        assert rows[c]["bandwidth"] < 30.0  # held to ptc's peak, slower than ptc
    one = {r["controller"]: r for r in _peak_match(arm, 1).rows}  # matched on seed 0 alone
    assert one["computed-torque-eso"]["max_abs_tau_median"] / target - 1 > 0.02


def test_a_saturated_reference_is_no_target_and_the_baselines_say_why(arm):
    """Joint 0 limited to 11 N·m: computed torque at 60 rad/s peaks there (14.7 N·m unlimited)."""
    tight = with_effort_limits(arm, [11.0, 20.0])
    ev = evaluate(
        tight,
        ["computed-torque", "computed-torque-eso"],
        [get_scenario("nominal")],
        seeds=(0,),
        match="peak-torque",
        reference="computed-torque",
        bandwidth=60.0,
        duration=0.5,
        workers=1,
        resamples=50,
    )
    ref, other = ev.tuned["computed-torque"], ev.tuned["computed-torque-eso"]
    assert ref["target"] == pytest.approx(11.0, rel=0.02)  # the applied peak is the limit
    note = (
        r"seed 0: its peak \|tau\| 1[01](\.\d+)? N·m on joint 0 is within 2 % of that "
        r"joint's effort limit 11 N·m"
    )
    assert re.fullmatch(r"target refused: computed-torque saturates, " + note, ref["unmatched"])
    assert re.fullmatch(
        r"target refused: the reference computed-torque saturates on the disturbance scenario "
        rf"\({note}\); every bandwidth at which a baseline reaches that limit too would match "
        r"it, so the peak torque identifies no bandwidth",
        other["unmatched"],
    )
    assert ref["matched_on"] == other["matched_on"] == "none"
    assert math.isnan(other["peak"]) and "evaluations" not in other  # no bisection was run
    row = next(r for r in ev.rows if r["controller"] == "computed-torque-eso")
    assert row["bandwidth"] == 60.0  # run at the reference's bandwidth, and the row says so
    assert row["error"].startswith("not matched, run at the reference bandwidth: target refused")


def test_a_baseline_that_cannot_reach_the_target_is_unmatched_with_the_reason(arm):
    """ADRC at 1 rad/s peaks at 5.6 N·m; computed torque needs 9.5 N·m at any omega >= 1."""
    ev = evaluate(
        arm,
        ["adrc", "computed-torque"],
        [get_scenario("nominal")],
        seeds=(0,),
        match="peak-torque",
        reference="adrc",
        bandwidth=1.0,
        duration=0.5,
        workers=1,
        resamples=50,
    )
    t = ev.tuned["computed-torque"]
    assert ev.tuned["adrc"]["matched_on"] == "max_abs_tau"
    target = ev.tuned["adrc"]["target"]
    assert 5.0 < target < 6.0 and t["target"] == target
    assert re.fullmatch(
        rf"computed-torque: no bandwidth within the bounds reaches the target peak torque "
        rf"{target:.4g} N·m \(peaks found: 9\.\d+ N·m at omega = 1 rad/s\); widen the bounds",
        t["unmatched"],
    )
    assert t["matched_on"] == "none" and t["omega"] == 1.0 and math.isnan(t["peak"])
    row = next(r for r in ev.rows if r["controller"] == "computed-torque")
    assert row["error"] == "not matched, run at the reference bandwidth: " + t["unmatched"]


def test_diverged_runs_score_inf_and_refused_cells_say_why():
    unlimited = ptpin.load_robot("double_pendulum")  # no effort limit holds the runaway back
    ev = evaluate(
        unlimited,
        ["computed-torque", "computed-torque-eso"],
        [get_scenario("slow-rate-4ms")],
        seeds=(0, 1),
        bandwidth=400.0,  # k_d h = 3.2: the sampled PD is unstable; the ESO cannot be built
        duration=1.0,
        workers=1,
        resamples=100,
    )
    ct, eso = ev.rows
    assert (
        ct["diverged_median"] == 1.0
        and ct["rms_e1_after_T_median"] == math.inf
        and ct["seeds"] == 2
    )
    assert eso["seeds"] == 0 and math.isnan(eso["rms_e1_after_T_median"])
    assert "cannot resolve the ESO bandwidth 1600 rad/s" in eso["error"]


def test_a_pool_gives_the_same_rows_as_one_process(arm):
    kw = dict(seeds=(0, 1), bandwidth=30.0, duration=0.5, resamples=100)
    one = evaluate(arm, ["adrc-ff", "pid"], [get_scenario("noise")], workers=1, **kw)
    two = evaluate(arm, ["adrc-ff", "pid"], [get_scenario("noise")], workers=2, **kw)
    assert [r["torque_total_variation_median"] for r in one.rows] == [
        r["torque_total_variation_median"] for r in two.rows
    ]
    assert set(METRICS) <= set(one.runs[0])


def test_bad_requests_are_refused(arm):
    with pytest.raises(
        UnknownNameError, match="unknown match 'speed'; valid: bandwidth, peak-torque, none"
    ):
        evaluate(arm, ["pid"], [get_scenario("nominal")], (0,), match="speed")
    with pytest.raises(UnknownNameError, match="unknown controller 'lqr'"):
        evaluate(arm, ["lqr"], [get_scenario("nominal")], (0,))
    with pytest.raises(
        ConfigurationError, match="needs controllers, scenarios and seeds, got 1, 1 and 0"
    ):
        evaluate(arm, ["pid"], [get_scenario("nominal")], ())
    with pytest.raises(
        ConfigurationError, match=r"match_seeds must be an integer in \[1, 1\], got 2"
    ):
        evaluate(arm, ["pid"], [get_scenario("nominal")], (0,), match_seeds=2)
    with pytest.raises(ConfigurationError, match="peak-torque reference 'ptc' must be one of"):
        evaluate(arm, ["pid"], [get_scenario("nominal")], (0,), match="peak-torque")


def test_markdown_compares_the_ablation_pair_alone_and_lists_refusals():
    from ptpin.evaluation import Evaluation

    def row(name, rms, err=""):
        stats = {}
        for m in METRICS:
            v = rms if m == "rms_e1_after_T" else 0.0
            stats |= {f"{m}_median": v, f"{m}_ci_low": 0.9 * v, f"{m}_ci_high": 1.1 * v}
        return {"controller": name, "scenario": "noise", "seeds": 10, "error": err, **stats}

    tuned = {
        n: {"omega": 50.0, "zeta": 1.0, "k_o": 4.0, "kp": 2500.0, "kd": 100.0}
        for n in ("ptc", "computed-torque-eso", "pid")
    }
    rows = [
        row("ptc", 2.0),
        row("computed-torque-eso", 1.0),
        row("pid", 1.05, "refused: too coarse"),
    ]
    md = to_markdown(Evaluation(rows, [], tuned, "bandwidth", "arm"))
    line = next(x for x in md.splitlines() if x.startswith("| rms_e1_after_T |"))
    cols = [c.strip() for c in line.split("|")]
    assert cols[2].startswith("no difference (computed-torque-eso, pid")  # overlaps pid
    assert cols[3] == "computed-torque-eso"  # but beats ptc
    assert "| metric | verdict | ptc vs computed-torque-eso |" in md
    assert "- pid: refused: too coarse" in md


def test_every_winner_in_the_markdown_beats_each_other_controller_separated_or_paired(small):
    from ptpin.statistics import BETTER, VERDICT_METHOD, paired_difference

    md = to_markdown(small)
    assert f"Verdicts: {VERDICT_METHOD}." in md and "no verdict is made" not in md
    names = ["computed-torque", "computed-torque-eso", "ptc"]
    winners = 0
    for sc in ("nominal", "disturbance"):
        block = md.split(f"## {sc}\n", 1)[1].split("\n## ", 1)[0]
        rows = {r["controller"]: r for r in small.rows if r["scenario"] == sc}
        for line in block.splitlines():
            cols = [c.strip() for c in line.strip("|").split("|")]
            if len(cols) < 2 or cols[0] not in METRICS or cols[1] not in names:
                continue
            m, w = cols[0], cols[1]
            winners += 1
            per = {
                n: {
                    r["seed"]: r[m]
                    for r in small.runs
                    if r["controller"] == n and r["scenario"] == sc
                }
                for n in names
            }
            for other in (n for n in names if n != w):
                lo, hi = rows[w][f"{m}_ci_low"], rows[w][f"{m}_ci_high"]
                olo, ohi = rows[other][f"{m}_ci_low"], rows[other][f"{m}_ci_high"]
                separated = hi < olo if BETTER[m] == "lower" else lo > ohi
                d = paired_difference(per[w], per[other])
                paired = d.high < 0 if BETTER[m] == "lower" else d.low > 0
                assert separated or paired, (sc, m, w, other)
    assert winners > 0  # the check saw verdicts


def test_a_governor_for_every_controller_is_refused_before_any_run_where_one_cannot_have_it(
    arm,
):
    """The paper's law does not compose with the governor: asked for every controller,
    the request is refused before the first run, naming the controllers, why, and the
    --controllers that can."""
    with pytest.raises(ConfigurationError) as info:
        evaluate(
            arm,
            controllers=("computed-torque-eso", "ptc-paper", "ptc-paper-section4"),
            scenarios=(get_scenario("nominal"),),
            seeds=(0,),
            duration=1.2,
            governor=True,
            workers=1,
        )
    msg = str(info.value)
    assert "governor on for every controller: ptc-paper, ptc-paper-section4" in msg
    assert "no governor" in msg and msg.count("the paper variant") == 1
    assert "--controllers computed-torque-eso" in msg
