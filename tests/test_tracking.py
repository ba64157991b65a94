"""Real robots: the prescribed-time controller with disturbance and payload error,
the CLI's track and compare."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

import ptpin
from ptpin._fast import compiler
from ptpin.tracking import default_reference, parse_disturbance, run_tracking, start_configuration


@pytest.mark.parametrize("name", ["panda", "ur5", "xarm7", "double_pendulum_continuous"])
def test_tracking_with_disturbance_and_payload_error_stays_in_bounds(name):
    robot = ptpin.load_robot(name)
    run = run_tracking(
        robot, controller="ptc", duration=4.0, disturbance="sine", payload=0.2 * robot.total_mass
    )
    m, res = run.metrics, run.result
    assert m["bound_violations"] == 0
    assert m["position_limit_violations"] == 0
    eta_T = res.internal("eta")[-1]
    assert np.all(np.array(m["max_abs_e1_after_T"]) < eta_T)
    assert np.abs(res.disturbance).max() > 0  # the disturbance was there
    assert res.meta["robot"] != robot.name  # and the plant differed (payload)


def test_default_reference_respects_limits_and_starts_at_rest():
    for name in ("panda", "ur5", "xarm7", "z1"):
        robot = ptpin.load_robot(name)
        q0 = start_configuration(robot)
        ref = default_reference(robot, q_start=q0)
        assert ref(0.0).q == pytest.approx(robot.joint_positions(q0))
        assert ref(0.0).v == pytest.approx(np.zeros(robot.nv))
        band = 4 * ptpin.constraints.default_bounds(robot)["eta_T"]  # the default eta0
        ptpin.constraints.check_reference(robot, ref, 10.0, eta=band)


def test_disturbance_specs():
    robot = ptpin.load_robot("planar_2dof")
    d = parse_disturbance("step:2:1.5", robot)
    assert d(1.0, None, None).tolist() == [0, 0] and d(2.0, None, None).tolist() == [2.0, 2.0]
    s = parse_disturbance("sine:1:0.5", robot)
    assert s(0.0, None, None) == pytest.approx([0.4, 0.4])
    assert parse_disturbance("none", robot) is None
    with pytest.raises(ptpin.ConfigurationError, match="valid forms: none, sine"):
        parse_disturbance("gust", robot)


def test_unknown_controller_lists_the_valid_ones():
    with pytest.raises(
        ptpin.UnknownNameError,
        match="unknown controller 'lqr'; valid: ptc, ptc-paper, ptc-paper-section4, pd-gravity",
    ):
        run_tracking(ptpin.load_robot("planar_2dof"), controller="lqr", duration=1.0)


def test_one_default_variant_for_the_library_the_names_and_the_cli():
    from ptpin.cli import _build_parser
    from ptpin.constraints import DEFAULT_VARIANT
    from ptpin.tracking import make_controller

    robot = ptpin.load_robot("planar_2dof")
    assert ptpin.tracking_params(robot).variant == DEFAULT_VARIANT == "blend"
    assert make_controller("ptc", robot).params.variant == DEFAULT_VARIANT
    paper = make_controller("ptc-paper", robot)
    assert paper.params.variant == "paper" and paper.params.compensation == "full"
    with pytest.raises(ptpin.ConfigurationError, match="'ptc-paper' is the paper's laws"):
        make_controller("ptc-paper", robot, variant="blend")
    args = _build_parser().parse_args(["track", "--robot", "planar_2dof"])
    assert args.variant is None  # the library's default decides, not a second copy
    for name in ("adrc-ff", "computed-torque-eso"):
        assert make_controller(name, robot).robot is robot


def test_track_cli_writes_metrics_csv_and_plots(tmp_path, capsys):
    from ptpin.cli import main

    out = tmp_path / "run"
    args = [
        "track",
        "--robot",
        "planar_2dof",
        "--duration",
        "2",
        "--disturbance",
        "sine",
        "--payload",
        "0.3",
    ]
    assert main([*args, "--out", str(out), "--quiet", "--csv"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    for key in (
        "bound_violations",
        "position_limit_violations",
        "max_abs_e1_after_T",
        "rms_e1_after_T",
        "saturated_fraction",
    ):
        assert key in m
    assert m["bound_violations"] == 0 and len(m["max_abs_e1_after_T"]) == 2
    for png in ("tracking", "errors", "observer", "torques"):
        assert (out / f"{png}.png").stat().st_size > 5000
    assert (out / "trajectory.csv").read_text().startswith("t [s],")
    text = capsys.readouterr().out
    assert "bound violations: 0" in text and "shoulder" in text
    # --no-plots: the same run, the same metrics, no figure
    bare = tmp_path / "bare"
    assert main([*args, "--out", str(bare), "--quiet", "--no-plots"]) == 0
    assert not list(bare.glob("*.png"))
    assert json.loads((bare / "metrics.json").read_text())["rms_e1_after_T"] == m["rms_e1_after_T"]
    assert "tracking.png" not in capsys.readouterr().out.splitlines()[-1]


def test_track_cli_reports_bad_input_with_a_message(tmp_path, capsys):
    from ptpin.cli import main

    assert main(["track", "--robot", "nosuchbot", "--out", str(tmp_path)]) == 2
    assert "unknown robot 'nosuchbot'" in capsys.readouterr().err


def test_compare_cli_writes_the_table(tmp_path):
    from ptpin.cli import main

    out = tmp_path / "cmp"
    assert (
        main(
            [
                "compare",
                "--robot",
                "planar_2dof",
                "--duration",
                "1.5",
                "--scenarios",
                "nominal,payload",
                "--controllers",
                "ptc,pd-gravity",
                "--seeds",
                "3",  # a verdict needs 3 seeds
                "--workers",
                "1",
                "--out",
                str(out),
                "--quiet",
            ]
        )
        == 0
    )
    rows = list(csv.DictReader((out / "comparison.csv").open()))
    assert len(rows) == 4 and {r["seeds"] for r in rows} == {"3"}
    assert list(rows[0])[:4] == ["controller", "scenario", "match", "bandwidth"]
    by = {(r["controller"], r["scenario"]): r for r in rows}
    assert float(by[("ptc", "payload")]["bound_violations_ci_high"]) == 0
    # at the same bandwidth, ptc's nominal error interval lies below PD + gravity's
    assert float(by[("ptc", "nominal")]["rms_e1_after_T_ci_high"]) < float(
        by[("pd-gravity", "nominal")]["rms_e1_after_T_ci_low"]
    )
    md = (out / "comparison.md").read_text()
    assert "## nominal" in md and "| rms_e1_after_T | ptc |" in md
    assert (out / "comparison.png").read_bytes()[:4] == b"\x89PNG"


def test_track_cli_shows_a_progress_bar_on_long_runs(tmp_path, capsys, monkeypatch):
    import warnings

    from ptpin.cli import main

    # the bar is the Python loop's (a compiled run of 3 s takes milliseconds)
    monkeypatch.setattr(compiler, "is_built", lambda: False)

    warnings.simplefilter("error", ptpin.GainResolutionWarning)  # URDF defaults must resolve

    assert (
        main(
            [
                "track",
                "--robot",
                "single_link",
                "--duration",
                "3",
                "--out",
                str(tmp_path),
                "--progress",
            ]
        )
        == 0
    )
    err = capsys.readouterr().err
    assert "100.0%" in err and "[" in err


def test_run_tracking_forwards_the_live_callback_and_runs_compiled(monkeypatch):
    robot = ptpin.load_robot("planar_2dof")
    seen = []
    run_tracking(robot, duration=0.2, on_sample=lambda t, q, q_ref: seen.append(t))
    assert len(seen) == 200 and seen[-1] == pytest.approx(0.199)
    from ptpin import fast

    if fast.available():
        run = dict(duration=0.5, disturbance="step:1.0:0.2", controller="ptc-paper")  # stops on
        compiled = run_tracking(robot, compiled=True, **run)
        assert compiled.result.meta["loop"] == "compiled (ptpin.fast)"
        monkeypatch.setattr(compiler, "is_built", lambda: False)  # "auto" then runs Python
        python = run_tracking(robot, **run)
        assert python.result.meta["loop"] == f"Python ({fast.NOT_BUILT})"
        np.testing.assert_allclose(compiled.result.error, python.result.error, atol=1e-9)
        assert compiled.metrics["bound_violations"] == python.metrics["bound_violations"]
        with pytest.raises(ptpin.ConfigurationError, match="live view"):
            run_tracking(robot, compiled=True, on_sample=lambda *a: None, **run)


@pytest.mark.parametrize("margin", [1.25, 3.0])
def test_the_error_band_checked_before_a_run_is_the_controllers(margin, monkeypatch):
    """run_tracking checks q_d +- eta0 with eta0 as the controller resolves it (eta0_margin)."""
    import ptpin.tracking as tracking
    from ptpin.constraints import ReferenceLimitError

    robot = ptpin.load_robot("planar_2dof")  # limits +-2.6
    e0 = 0.03  # the start is e0 below a reference held 0.05 inside the upper limit
    ref = ptpin.Sinusoid(amplitude=[0.0, 0.0], frequency=0.5, offset=[2.55, 0.0])
    monkeypatch.setattr(
        tracking, "start_configuration", lambda r: robot.configuration(np.array([2.55 - e0, 0.0]))
    )
    params = ptpin.tracking_params(
        robot, variant="paper", eta0=0.025, eta_T=0.02, eta0_margin=margin
    )
    ctrl = ptpin.PrescribedTimeController(robot, params)  # auto_eta0: eta0 -> margin * e0
    if margin * e0 > 0.05:
        with pytest.raises(ReferenceLimitError, match=f"eta = {margin * e0:.4g}"):
            run_tracking(robot, controller=ctrl, reference=ref, duration=0.05)
    else:  # the band fits: what refuses this run, if anything, is the torque it needs
        try:
            run_tracking(robot, controller=ctrl, reference=ref, duration=0.05)
        except ptpin.InfeasibleError as exc:
            assert "torque" in str(exc) and "position" not in str(exc)


def test_default_track_run_starts_outside_the_bound_and_arrives_between_half_T_and_T(
    tmp_path, capsys
):
    """Issue 12, point 6: the default start is 5 eta_T off (at most 0.2 v_max T), so the
    joints enter eta_T late in [0, T], not at once; the summary prints those times."""
    from ptpin.tracking import default_initial_error

    robot = ptpin.load_robot("panda")
    e0 = default_initial_error(robot)
    assert e0 == pytest.approx(np.full(7, 0.25))  # 5 x eta_T = 0.05 rad, inside 0.2 x 2.175
    slow = default_initial_error(robot, eta_T=0.05, T=0.1)
    assert slow == pytest.approx(0.2 * robot.velocity_limit * 0.1)  # capped by the speed
    from ptpin.cli import main

    out = tmp_path / "run"
    assert (
        main(["track", "--robot", "panda", "--duration", "1.2", "--quiet", "--out", str(out)]) == 0
    )
    m = json.loads((out / "metrics.json").read_text())
    entry = np.array(m["time_to_enter_final_bound"])
    assert np.all((entry >= 0.5) & (entry <= 1.0)), entry
    lines = capsys.readouterr().out.splitlines()
    row = next(line for line in lines if line.startswith("panda_joint1"))
    assert f"{entry[0]:.3g} s" in row
