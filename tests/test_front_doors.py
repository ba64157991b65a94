"""Every built-in controller through every front door (issue 25, point 6): ``ptpin track``
(exit 0, the plots of the internals that controller logs), ``ptpin compare`` and the
library API. The names are read from the parser, as the CLI reads them, so that a new
controller is covered without editing this file."""

from __future__ import annotations

import argparse
import contextlib
import csv
import io
import json
import math

import numpy as np
import pytest

import ptpin
from ptpin import cli
from ptpin.result import SimulationResult

ROBOT = "double_pendulum"  # 2 DOF: cheap on either loop
DURATION = 1.2  # past T = 1 s, so the after-T metrics exist


def _choices(command: str, option: str) -> tuple[str, ...]:
    """The values ``ptpin <command> <option>`` accepts, from the parser itself."""
    sub = next(a for a in cli._build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    parser = sub.choices[command]
    action = next(a for a in parser._actions if option in a.option_strings)
    return tuple(action.choices)


TRACK_CONTROLLERS = _choices("track", "--controller")


def test_the_parser_offers_every_controller_the_library_builds():
    """The CLI's list is the library's (tracking.CONTROLLERS, which compare shares)."""
    from ptpin.evaluation import CONTROLLERS as COMPARED

    assert TRACK_CONTROLLERS == ptpin.tracking.CONTROLLERS
    assert set(COMPARED) == set(TRACK_CONTROLLERS)
    assert {"computed-torque-eso", "adrc-ff", "ptc"} <= set(TRACK_CONTROLLERS)


def _quiet_main(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main(argv)
    return code, out.getvalue(), err.getvalue()


@pytest.mark.parametrize("name", TRACK_CONTROLLERS)
def test_track_runs_every_controller_and_plots_what_it_logs(tmp_path, name):
    folder = tmp_path / name
    argv = ["track", "--robot", ROBOT, "--controller", name, "--duration", str(DURATION)]
    code, out, err = _quiet_main([*argv, "--out", str(folder), "--quiet"])
    assert code == cli.EXIT_OK, err
    assert "error" not in err
    internals = set(SimulationResult.load(folder / "result.npz").internals)
    expected = {"tracking.png", "errors.png", "torques.png", "metrics.json", "result.npz"}
    if "z3" in internals:
        expected.add("observer.png")
    if {"xi1", "xi2"} <= internals:
        expected.add("barriers.png")
    assert {p.name for p in folder.iterdir()} == expected
    # the ESO-based controllers show their observer, the prescribed-time ones their barriers
    if name in ("computed-torque-eso", "adrc-ff", "ptc", "ptc-paper"):
        assert "observer.png" in expected
    if name.startswith("ptc"):
        assert "barriers.png" in expected
    m = json.loads((folder / "metrics.json").read_text())
    assert m["controller"] == name and not m["diverged"]
    assert f"controller {name}," in out
    wrote = next(line for line in out.splitlines() if line.startswith("wrote "))
    assert all(f in wrote for f in expected - {"result.npz", "metrics.json"})


def test_compare_runs_every_controller_in_one_tiny_comparison(tmp_path):
    from ptpin.evaluation import CONTROLLERS

    argv = ["compare", "--robot", ROBOT, "--controllers", ",".join(CONTROLLERS)]
    argv += ["--scenarios", "nominal", "--seeds", "1", "--duration", str(DURATION)]
    code, _, err = _quiet_main([*argv, "--workers", "1", "--out", str(tmp_path / "c"), "--quiet"])
    assert code == cli.EXIT_OK, err
    with (tmp_path / "c" / "comparison.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert {r["controller"] for r in rows} == set(CONTROLLERS)
    for r in rows:
        err_after_T = float(r["max_abs_e1_after_T_median"])
        assert math.isfinite(err_after_T) and err_after_T < 0.1, r["controller"]


@pytest.mark.parametrize("name", TRACK_CONTROLLERS)
def test_the_library_runs_every_controller_the_cli_accepts(name):
    robot = ptpin.load_robot(ROBOT)
    run = ptpin.run_tracking(robot, controller=name, duration=DURATION, initial_error=None)
    m = run.metrics
    assert m["controller"] == name and not m["diverged"]
    err = np.asarray(m["max_abs_e1_after_T"])
    assert err.shape == (robot.nv,) and np.all(err < 0.1), err  # every one tracks here
    assert tuple(run.result.joint_names) == robot.joint_names
