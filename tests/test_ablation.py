"""The factorial ablation (issue 22): the grid, the part columns, the paired effects,
the tight-bound calibration and ``ptpin compare --ablation``."""

from __future__ import annotations

import csv

import numpy as np
import pytest

import ptpin
from ptpin import ablation
from ptpin.cli import main
from ptpin.comparison import CompareParams, compare, write
from ptpin.errors import ConfigurationError
from ptpin.evaluation import PART_COLUMNS, evaluate
from ptpin.scenarios import get_scenario

SEEDS = (0, 1, 2)
OMEGA = 50.0


@pytest.fixture(scope="module")
def robot():
    return ptpin.load_robot("planar_2dof")


@pytest.fixture(scope="module")
def grid_run(robot):
    """The ablation on planar_2dof: nominal and tight-bound, 3 seeds, 1.5 s."""
    params = CompareParams(
        scenarios=("nominal", "tight-bound"), seeds=3, duration=1.5, workers=1, ablation=True
    )
    return compare(robot, params)


def test_the_grid_has_24_cells_and_every_one_runs_its_own_observer(robot):
    from ptpin.controllers.prescribed_time import PrescribedTimeController
    from ptpin.observer import LinearESOParams, NoObserverParams, pteso_from_bandwidth
    from ptpin.registry import spec

    assert len(ablation.cells()) == 24
    assert len({c.name for c in ablation.cells()}) == 24
    ran, skipped = ablation.grid(robot, OMEGA)
    assert skipped == () and ran == ablation.cells()
    for c in ran:
        ctrl = spec("ptc").build(robot, 1e-3, bandwidth=OMEGA, observer_ratio=4.0,
                                 **c.params(OMEGA, 4.0))  # fmt: skip
        assert isinstance(ctrl, PrescribedTimeController)
        want = {"none": NoObserverParams(), "pteso": pteso_from_bandwidth(OMEGA, 4.0),
                "eso": LinearESOParams(bandwidth=4.0 * OMEGA, start_bandwidth=500.0)}  # fmt: skip
        assert ctrl.observer_params == want[c.observer], c.name
        assert ctrl.params.parts["observer"] == c.observer


def test_a_cell_whose_build_is_refused_is_skipped_with_the_reason(robot, monkeypatch):
    from ptpin.errors import ConfigurationError as Refused

    def refuse(self, omega, k_o):
        raise Refused(f"no {self.observer} here")

    monkeypatch.setattr(ablation.Cell, "params", refuse)
    ran, skipped = ablation.grid(robot, OMEGA)
    assert ran == () and len(skipped) == 24
    assert skipped[-1].reason == "refused: no pteso here"


def test_every_row_carries_its_parts(robot, grid_run, tmp_path):
    paths = write(grid_run, tmp_path, CompareParams(ablation=True), picture=False)
    with paths["csv"].open() as fh:
        rows = list(csv.DictReader(fh))
    by_name = {c.name: c for c in grid_run.ablation["cells"]}
    assert len(rows) == 24 * 2
    for r in rows:
        c = by_name[r["controller"]]
        want = {
            "arrival": c.arrival,
            "observer": c.observer,
            "feedback": {"blf": "barrier", "pd": "pd"}[c.feedback],
            "governor": c.governor,
        }
        assert {k: r[k] for k in PART_COLUMNS} == want
    # an ordinary comparison: the registry's parts, with --arrival applied
    ev = evaluate(robot, ["ptc", "computed-torque-eso"], [get_scenario("nominal")], (0,),
                  duration=1.2, workers=1, arrival=True)  # fmt: skip
    parts = {r["controller"]: {k: r[k] for k in PART_COLUMNS} for r in ev.rows}
    assert parts["ptc"] == {"arrival": "on", "observer": "eso", "feedback": "barrier",
                            "governor": "on"}  # fmt: skip
    assert parts["computed-torque-eso"] == {"arrival": "on", "observer": "eso",
                                            "feedback": "pd", "governor": "off"}  # fmt: skip


def test_the_paired_effect_is_the_median_of_the_per_seed_ratios(grid_run):
    found = ablation.effects(grid_run.runs, grid_run.ablation["cells"])
    value = {(r["controller"], r["scenario"], r["seed"]): r for r in grid_run.runs}
    cells = grid_run.ablation["cells"]
    for switch, metric in (("feedback", "max_abs_tau"), ("observer", "rms_e1_after_T"),
                           ("observer:pteso", "rms_e1_after_T"), ("observer:pteso", "max_abs_tau"),
                           ("arrival", "bound_violations")):  # fmt: skip
        off, on = ablation.OFF[switch]
        part = ablation.part_of(switch)
        xs = []
        for c in cells:
            if getattr(c, part) != off:
                continue
            twin = ablation.Cell(**{**c.parts, part: on})
            for s in SEEDS:
                a = value[(twin.name, "nominal", s)][metric]
                b = value[(c.name, "nominal", s)][metric]
                xs.append(a - b if metric in ablation.COUNTS else a / b)
        e = next(e for e in found if (e.part, e.scenario, e.metric) == (switch, "nominal", metric))
        assert e.pairs == len(xs) == 24 // len(ablation.PARTS[part]) * 3  # off cells x seeds
        assert e.interval.median == pytest.approx(np.median(xs), rel=1e-12)
        x = np.asarray(xs)
        boot = np.median(x[np.random.default_rng(0).integers(0, x.size, (2000, x.size))], axis=1)
        assert e.interval.low == pytest.approx(np.percentile(boot, 2.5, method="lower"))
        assert e.interval.high == pytest.approx(np.percentile(boot, 97.5, method="higher"))
        assert e.kind == ("difference" if metric in ablation.COUNTS else "ratio")


def test_tight_bound_is_1_5_times_the_calibration_runs_max_error(robot, grid_run):
    ev = evaluate(robot, ["computed-torque-eso"], [get_scenario("disturbance")], SEEDS,
                  duration=1.5, workers=1)  # fmt: skip
    worst = max(r["max_abs_e1_after_T"] for r in ev.runs)
    assert grid_run.calibration["eta_T"]["tight-bound"] == pytest.approx(1.5 * worst, rel=1e-12)
    # a prescribed-time controller runs with that bound
    from ptpin.evaluation import _make, _setup

    cell = grid_run.ablation["cells"][-1]
    setup = _setup(robot, 1e-3, 1.5, 4.0, 1.0)
    setup.compositions.update(ablation.compositions([cell]))
    ctrl = _make(setup, cell.name, OMEGA, robot, 1e-3, 1.5 * worst)[0]
    assert np.allclose(ctrl.params.eta_T, 1.5 * worst)


def test_the_pteso_cells_are_tuned_at_the_bandwidth_they_run_at(robot):
    """low-bandwidth runs every cell at 10 rad/s: the PTESO's after-T gain follows, as the
    ESO's poles do (k_o x the bandwidth)."""
    from ptpin.errors import UnknownNameError
    from ptpin.evaluation import _make, _setup
    from ptpin.observer import pteso_from_bandwidth

    setup = _setup(robot, 1e-3, 1.5, 4.0, 1.0)
    pteso, eso = ablation.Cell("on", "pteso", "pd", "off"), ablation.Cell("on", "eso", "pd", "off")
    setup.compositions.update(ablation.compositions([pteso, eso]))
    for omega in (OMEGA, 10.0):
        ctrl, values = _make(setup, pteso.name, omega, robot, 1e-3)
        assert values["k_o"] == pytest.approx(4.0) and values["omega"] == pytest.approx(omega)
        assert ctrl.observer_params == pteso_from_bandwidth(omega, 4.0)
        w = ctrl.observer_params.w_after
        assert w**3 * ctrl.observer_params.G3 == pytest.approx((4.0 * omega) ** 3)
        assert _make(setup, eso.name, omega, robot, 1e-3)[0].observer_params.bandwidth == 4 * omega
    with pytest.raises(UnknownNameError, match="observer 'sign'; valid: none, pteso"):
        ablation.tuned_parts({"observer": "sign"}, OMEGA, 4.0)
    with pytest.raises(ConfigurationError, match="tuned from the bandwidth it runs at"):
        ablation.tuned_parts(pteso.composition(), None, 4.0)


def test_compare_ablation_through_the_cli(tmp_path, capsys):
    out = tmp_path / "abl"
    code = main(["compare", "--robot", "planar_2dof", "--ablation", "--seeds", "3",
                 "--duration", "1.2", "--scenarios", "nominal", "--workers", "1",
                 "--out", str(out), "--quiet"])  # fmt: skip
    assert code == 0
    for name in ("comparison.csv", "comparison.md", "ablation.md", "ablation.png"):
        assert (out / name).is_file()
    text = (out / "ablation.md").read_text()
    assert "24 of 24 compositions" in text and "## feedback: pd -> blf" in text
    assert "## observer: none -> eso" in text and "## observer: eso -> pteso" in text
    assert "Skipped" not in text and "- ablation:arrival/pteso/blf/gov" in text
    with pytest.raises(ConfigurationError, match="drop controllers"):
        CompareParams(ablation=True, controllers=("ptc",))


def test_an_ablation_resumed_from_its_journal_runs_nothing_again(robot, tmp_path, monkeypatch):
    from ptpin import evaluation
    from ptpin.sweep import Journal

    params = CompareParams(scenarios=("nominal",), seeds=3, duration=1.2, workers=1, ablation=True)
    journal = Journal(tmp_path / "compare.journal", of="comparison")
    first = compare(robot, params, journal=journal)

    def refuse(*args, **kwargs):
        raise AssertionError("a journaled cell ran again")

    monkeypatch.setattr(evaluation, "run_cell", refuse)
    again = compare(robot, params, journal=Journal(tmp_path / "compare.journal", of="comparison"))
    key = lambda r: (r["controller"], r["scenario"], r["seed"])  # noqa: E731
    assert sorted(map(key, again.runs)) == sorted(map(key, first.runs))
    assert [r["rms_e1_after_T"] for r in again.runs] == [r["rms_e1_after_T"] for r in first.runs]


def test_the_pteso_cells_a_4_ms_step_cannot_run_are_named_in_ablation_md(robot):
    """At a 4 ms control step the PTESO matched at 50 rad/s (fastest pole after T 669 rad/s)
    is refused (explicit Euler needs dt < 2 / 669 s): its 8 cells have no run there, which
    ablation.md says, and the ESO -> PTESO switch has no pair (no verdict)."""
    from ptpin.comparison import ablation_markdown

    params = CompareParams(scenarios=("slow-rate-4ms",), seeds=3, duration=1.2, workers=1,
                           ablation=True)  # fmt: skip
    ev = compare(robot, params)
    bad = {r["controller"] for r in ev.runs if r["error"]}
    assert bad == {c.name for c in ablation.cells() if c.observer == "pteso"}
    text = ablation_markdown(ev)
    assert "- slow-rate-4ms, 8 cells (ablation:x_d/pteso/pd/nogov, " in text
    assert text.count("cannot resolve the PTESO after t_F") == 1
    found = ablation.effects(ev.runs, ev.ablation["cells"])
    switch = [e for e in found if e.part == "observer:pteso"]
    assert switch and all(e.pairs == 0 and ablation.verdict(e) == "no verdict" for e in switch)
