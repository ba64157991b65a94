"""``ptpin compare``: the fair-comparison job on the command line (issue 14)."""

from __future__ import annotations

import contextlib
import csv
import io
import math
import re

import pytest

from ptpin.cli import main
from ptpin.comparison import PROTOCOL_NOTES, CompareParams, csv_columns
from ptpin.errors import ConfigurationError, UnknownNameError
from ptpin.evaluation import METRICS
from ptpin.scenarios import get_scenario
from ptpin.statistics import NO_VERDICT, VERDICT_METHOD

CONTROLLERS = ("ptc", "computed-torque", "computed-torque-eso")
SCENARIOS = ("nominal", "disturbance")
BANDWIDTH = 40.0


def _run(out, *extra):
    argv = [
        "compare",
        "--robot",
        "planar_2dof",
        "--seeds",
        "2",
        "--scenarios",
        ",".join(SCENARIOS),
        "--controllers",
        ",".join(CONTROLLERS),
        "--duration",
        "1.5",
        "--workers",
        "1",
        "--out",
        str(out),
        *extra,
    ]
    return main(argv)


# the runs are module-scoped (capsys is not): their output is captured here
@pytest.fixture(scope="module")
def bandwidth_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("bw") / "cmp"
    err, std = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(std):
        code = _run(out, "--bandwidth", str(BANDWIDTH), "--progress")
    return code, out, std.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def peak_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("pk") / "cmp"
    err, std = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(std):
        code = _run(out, "--match", "peak-torque", "--bandwidth", str(BANDWIDTH), "--quiet")
    return code, out, std.getvalue(), err.getvalue()


def _rows(out):
    with (out / "comparison.csv").open() as fh:
        return list(csv.DictReader(fh))


def test_compare_writes_the_three_files_and_prints_the_markdown(bandwidth_run):
    code, out, printed, err = bandwidth_run
    assert code == 0
    assert sorted(p.name for p in out.iterdir()) == [
        "comparison.csv",
        "comparison.md",
        "comparison.png",
    ]
    assert (out / "comparison.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (out / "comparison.md").read_text()
    assert printed.startswith(md)
    assert md.split("\n\n")[2] == PROTOCOL_NOTES[0]  # the departures, under the set-up line
    assert "ETA" in err  # a progress bar: stderr is no terminal here, but --progress
    assert "12/12 runs" in err  # 2 scenarios x 3 controllers x 2 seeds, no matching runs


def test_compare_csv_has_the_protocol_columns_and_the_tuning(bandwidth_run):
    _, out, _, _ = bandwidth_run
    rows = _rows(out)
    header = list(rows[0])
    assert header == list(csv_columns())
    for m in METRICS:
        assert {f"{m}_median", f"{m}_ci_low", f"{m}_ci_high"} <= set(header)
    assert {"seeds", "controller", "scenario", "match", "bandwidth", "kp", "kd"} <= set(header)
    assert {(r["controller"], r["scenario"]) for r in rows} == {
        (c, s) for c in CONTROLLERS for s in SCENARIOS
    }
    for r in rows:
        assert (r["match"], float(r["bandwidth"]), int(r["seeds"])) == ("bandwidth", BANDWIDTH, 2)
        for m in METRICS:
            lo, med, hi = (float(r[f"{m}_{k}"]) for k in ("ci_low", "median", "ci_high"))
            assert lo <= med <= hi or math.isnan(med)
    ct = next(r for r in rows if r["controller"] == "computed-torque")
    zeta = float(ct["zeta"])
    # evaluation.md, "Matching": computed torque k_p = omega^2, k_d = 2 zeta omega
    assert float(ct["kp"]) == pytest.approx(BANDWIDTH**2)
    assert float(ct["kd"]) == pytest.approx(2 * zeta * BANDWIDTH)
    eso = next(r for r in rows if r["controller"] == "computed-torque-eso")
    assert float(eso["k_o"]) > 1


def _verdicts(md: str, scenario: str) -> dict[str, str]:
    part = md.split(f"## {scenario}\n", 1)[1].split("\n## ", 1)[0]
    lines = [ln for ln in part.splitlines() if ln.startswith("| ")]
    head = [c.strip() for c in lines[0].strip("|").split("|")]
    assert head[:2] == ["metric", "verdict"]
    cells = {}
    for ln in lines[1:]:
        c = [x.strip() for x in ln.strip("|").split("|")]
        cells[c[0]] = c[1]
    return cells


def test_compare_with_two_seeds_prints_the_values_and_no_verdict_and_says_why(bandwidth_run):
    _, out, printed, _ = bandwidth_run
    md = (out / "comparison.md").read_text()
    assert "With 2 seeds per cell no verdict is made" in printed
    assert "a verdict needs --seeds 3 or more" in md
    assert f"Verdicts: {VERDICT_METHOD}." in md  # the method is stated
    rows = {(r["controller"], r["scenario"]): r for r in _rows(out)}
    for sc in SCENARIOS:
        verdicts = _verdicts(md, sc)
        assert set(verdicts) == set(METRICS)
        assert set(verdicts.values()) == {NO_VERDICT}
        # the values are still shown: every controller's median of the CSV
        part = md.split(f"## {sc}\n", 1)[1].split("\n## ", 1)[0]
        line = next(x for x in part.splitlines() if x.startswith("| rms_e1_after_T |"))
        for c in CONTROLLERS:
            median = float(rows[c, sc]["rms_e1_after_T_median"])
            assert f"| {median:.3g} |" in line
        assert "[" not in line  # no interval of two samples


def test_compare_peak_torque_reports_the_matched_bandwidths(peak_run):
    code, out, printed, err = peak_run
    assert code == 0 and err == ""  # --quiet: no progress bar
    rows = _rows(out)
    by = {r["controller"]: r for r in rows if r["scenario"] == "nominal"}
    assert {r["match"] for r in rows} == {"peak-torque"}
    assert float(by["ptc"]["bandwidth"]) == BANDWIDTH
    target = float(by["ptc"]["target_peak_torque"])
    for c in ("computed-torque", "computed-torque-eso"):
        w = float(by[c]["bandwidth"])
        assert w != BANDWIDTH
        assert float(by[c]["target_peak_torque"]) == target
        assert float(by[c]["matched_peak_torque"]) == pytest.approx(target, rel=0.02)
        assert f"| {c} | {w:.4g} |" in printed  # the tuned omega is in what is printed
    assert "Peak |tau| on the disturbance scenario (median over all 2 seeds)" in printed
    for c in ("computed-torque", "computed-torque-eso"):  # the achieved deviation, printed
        line = next(x for x in printed.splitlines() if x.startswith(f"| {c} | ") and " % |" in x)
        achieved = float(line.split("|")[5].replace("%", ""))
        peak, target = (float(by[c][k]) for k in ("matched_peak_torque", "target_peak_torque"))
        assert achieved == pytest.approx(100 * (peak / target - 1), abs=0.051)
        assert abs(achieved) <= 2.0
        assert float(by[c]["match_deviation"]) == pytest.approx(peak / target - 1)
        assert by[c]["matched_on"] == line.split("|")[7].strip() == "max_abs_tau"
        assert by[c]["unmatched"] == ""


def test_compare_bad_match_is_one_line_and_exit_2(tmp_path, capsys):
    out = tmp_path / "never"
    assert _run(out, "--match", "fastest") == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1
    assert "unknown match 'fastest'" in lines[0]
    assert "bandwidth, peak-torque, none" in lines[0]
    assert not out.exists()  # refused before any folder or run


def test_compare_refuses_a_non_empty_out_without_force(tmp_path, capsys):
    (tmp_path / "keep.txt").write_text("x")
    assert _run(tmp_path) == 2
    assert "--force" in capsys.readouterr().err
    assert [p.name for p in tmp_path.iterdir()] == ["keep.txt"]


def test_compare_params_set_the_noise_scenario_and_refuse_it_missing():
    default = get_scenario("noise")
    sc = CompareParams(scenarios=("noise",), sigma_q=3e-4).selected_scenarios()
    assert (sc[0].sigma_q, sc[0].sigma_v) == (3e-4, default.sigma_v)
    with pytest.raises(ConfigurationError, match="'noise' scenario, which is not among"):
        CompareParams(scenarios=("nominal",), sigma_v=1e-2)
    with pytest.raises(ConfigurationError, match=r"sigma_q must be .*>= 0.*-1"):
        CompareParams(scenarios=("noise",), sigma_q=-1.0)


def test_compare_params_refuse_bad_names_and_counts():
    with pytest.raises(UnknownNameError, match="unknown controller 'lqr'; valid: ptc"):
        CompareParams(controllers=("ptc", "lqr"))
    with pytest.raises(UnknownNameError, match="unknown scenario 'storm'"):
        CompareParams(scenarios=("storm",))
    with pytest.raises(ConfigurationError, match="seeds must be an integer >= 1, got 0"):
        CompareParams(seeds=0)
    with pytest.raises(ConfigurationError, match=r"workers must be an integer >= 1, got 1\.5"):
        CompareParams(workers=1.5)
    with pytest.raises(ConfigurationError, match=r"match_seeds must be at most seeds \(2\), got 3"):
        CompareParams(seeds=2, match_seeds=3)
    with pytest.raises(ConfigurationError, match="match_seeds must be an integer >= 1, got 0"):
        CompareParams(match_seeds=0)


def test_a_default_scenario_left_out_is_noted_in_one_line(monkeypatch):
    import ptpin.scenarios
    from ptpin.comparison import to_markdown
    from ptpin.evaluation import evaluate
    from ptpin.scenarios import get_scenario

    robot = ptpin.load_robot("planar_2dof")
    ev = evaluate(robot, ["pid"], [get_scenario("nominal")], (0,), duration=0.2, workers=1)
    note = "mujoco-plant: skipped, the mujoco package is not installed (pip install 'ptpin[sim]')"
    monkeypatch.setattr(ptpin.scenarios, "SKIPPED", (note,))
    assert f"\n\n{note}\n\nProtocol notes:" in to_markdown(ev, CompareParams())
    assert note not in to_markdown(ev, CompareParams(scenarios=("nominal",)))
    monkeypatch.setattr(ptpin.scenarios, "SKIPPED", ())
    assert "skipped" not in to_markdown(ev, CompareParams())


def test_the_time_section_adds_up_the_runs_cpu_seconds():
    from ptpin.comparison import time_lines
    from ptpin.evaluation import Evaluation

    runs = [
        {"controller": c, "scenario": s, "seconds": x}
        for c, s, x in [("a", "n", 1.0), ("a", "d", 2.0), ("b", "n", 4.0), ("b", "d", 8.0)]
    ]
    tuned = {"a": {"seconds": 10.0}, "b": {"seconds": 20.0}}
    lines = time_lines(Evaluation([], runs, tuned, "peak-torque", "arm", seconds=30.0))
    assert lines[2] == (
        "45 CPU-s in all (22 s on 2 free cores), 30 s wall; the peak-torque matching 30 CPU-s."
    )
    assert lines[6:] == ["| n | 5 | a | 3 |", "| d | 10 | b | 12 |"]


def test_compare_prints_where_the_time_went(bandwidth_run):
    code, _, printed, _ = bandwidth_run
    assert code == 0
    runs = len(CONTROLLERS) * len(SCENARIOS) * 2
    assert f"{runs} runs in" in printed and "## Where the time went" in printed
    table = printed.split("## Where the time went")[1].split("\n| ")[2:]
    cells = [row.split(" | ") for row in table]
    cpu = {c[0]: float(c[1]) for c in cells if c[0].strip()}
    assert len(cells) == max(len(CONTROLLERS), len(SCENARIOS))
    assert set(SCENARIOS) <= set(cpu) and all(cpu[s] > 0 for s in SCENARIOS)


# ---- warnings: each kind once, with its runs ----------------------------------------
def _warned(tmp_path, name, scenarios, *extra):
    """(exit code, the warning lines on stderr, comparison.md) of a short compare of
    ptc-paper-section4, whose rate cap is flat at a 4 ms step."""
    argv = ["compare", "--robot", "planar_2dof", "--controllers", "ptc-paper-section4"]
    argv += ["--scenarios", scenarios, "--seeds", "2", "--duration", "1", "--workers", "1"]
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main([*argv, "--quiet", "--out", str(tmp_path / name), *extra])
    lines = [x for x in err.getvalue().splitlines() if x.startswith("ptpin: warning: ")]
    return code, lines, (tmp_path / name / "comparison.md").read_text()


FLAT = (
    r"ptpin: warning: control step dt=0\.004 s is too coarse for the prescribed-time gains: "
    r"the rate cap rho_max=\S+ 1/s is below the starting rate m/T=4 1/s, so the scaling is "
    r"flat and convergence by T is not to be expected; use a smaller dt or a larger T "
)


def test_compare_prints_a_warning_every_cell_raises_once_with_its_count(tmp_path):
    code, lines, md = _warned(tmp_path, "one", "slow-rate-4ms", "--workers", "2")  # a pool
    assert code == 0
    (line,) = lines  # 2 runs, one line; the message names its fix: no hint after it
    assert re.fullmatch(
        FLAT + r"\(2 runs: controller ptc-paper-section4, scenario slow-rate-4ms\)", line
    ), line
    section = md.split("## Warnings\n", 1)[1].split("\n## ")[0]
    head, table = section.split("|---|---:|---|---|---|\n")
    assert "| kind | runs | controller | scenarios | example |" in head
    (row,) = [x for x in table.splitlines() if x.startswith("| ")]
    assert row.startswith("| GainResolutionWarning | 2 | ptc-paper-section4 | slow-rate-4ms | ")
    assert "the rate cap rho_max=" in row and row.endswith("or a larger T |")


def test_compare_prints_two_kinds_of_warning_once_each(tmp_path):
    code, lines, md = _warned(tmp_path, "two", "slow-rate-4ms,initial-error")
    assert code == 0 and len(lines) == 2, lines
    assert re.fullmatch(FLAT + r"\(2 runs: controller ptc-paper-section4, scenario slow-rate-4ms\)",
                        lines[0]), lines[0]  # fmt: skip
    a2 = r"ptpin: warning: Assumption A2 fails on the velocity half for joint '\w+': .* "
    a2 += r"\(auto_eta0 on; a T >= \S+ s would meet it\) "
    a2 += r"\([12] runs?: controller ptc-paper-section4, scenario initial-error\)"
    assert re.fullmatch(a2, lines[1]), lines[1]  # its own T, not the dt/T hint
    assert "--dt" not in lines[1] and "fixes it" not in "".join(lines)
    rows = md.split("## Warnings\n", 1)[1].split("\n## ")[0].splitlines()
    kinds = [x.split(" | ")[0] for x in rows if x.startswith("| ") and "ptc-paper" in x]
    assert kinds == ["| GainResolutionWarning", "| StartClippedWarning"]


def test_compare_without_warnings_prints_none_and_no_section(bandwidth_run):
    code, out, _, err = bandwidth_run
    assert code == 0 and "warning" not in err.lower()
    assert "## Warnings" not in (out / "comparison.md").read_text()


def test_a_resumed_comparison_warns_of_the_journaled_cells_too(tmp_path):
    import warnings

    from ptpin.errors import GainResolutionWarning
    from ptpin.evaluation import evaluate
    from ptpin.robot import load_robot
    from ptpin.sweep import Journal

    robot, journal = load_robot("planar_2dof"), Journal(tmp_path / "j", of="comparison")
    kw = {"controllers": ["ptc-paper-section4"], "scenarios": [get_scenario("slow-rate-4ms")]}
    kw |= {"seeds": (0, 1), "duration": 1.0, "workers": 1, "journal": journal}
    with pytest.warns(GainResolutionWarning) as first:
        ev = evaluate(robot, **kw)
    assert journal.path.is_file()
    with warnings.catch_warnings(record=True) as again:  # every cell from the journal
        warnings.simplefilter("always")
        resumed = evaluate(robot, **kw)
    assert [str(w.message) for w in again] == [str(w.message) for w in first]
    assert resumed.warnings == ev.warnings and ev.warnings[0]["runs"] == 2
    assert ev.warnings[0]["scenarios"] == ["slow-rate-4ms"]
    assert "warnings" not in ev.runs[0]  # out of the per-run records
