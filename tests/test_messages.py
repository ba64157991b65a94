"""Messages for people: sweep statistics per grid cell, n/a for what a
baseline does not have, trajectory syntax in --help, divergence on the
command line with the log kept."""

from __future__ import annotations

import csv
import statistics

import numpy as np
import pytest

import ptpin
from ptpin.cli import main


def test_sweep_prints_statistics_per_grid_cell(tmp_path, capsys):
    cfg = tmp_path / "s.toml"
    cfg.write_text(
        'robot = "planar_2dof"\nduration = 2.0\n[grid]\npayload = [0.0, 0.2]\n'
        "disturbance = [0.0, 1.0]\n[monte_carlo]\nn = 2\ninitial_error = [-0.01, 0.01]\n"
    )
    out = tmp_path / "s.csv"
    assert main(["sweep", str(cfg), "--out", str(out), "--quiet"]) == 0
    text = capsys.readouterr().out.splitlines()
    head = next(i for i, line in enumerate(text) if "runs" in line and "payload" in line)
    assert "median max|e| after T" in text[head] and "outside bound" in text[head]
    rows = {tuple(line.split()[:2]): line.split() for line in text[head + 1 : head + 6]}
    records = list(csv.DictReader(out.open()))
    for p in ("0", "0.2"):
        for d in ("0", "1"):
            cell = [
                r
                for r in records
                if r["payload"]
                and float(r["payload"]) == float(p)
                and float(r["disturbance"]) == float(d)
            ]
            row = rows[(p, d)]
            assert int(row[2]) == len(cell) == 1 and int(row[3]) == 0  # runs, failed
            med = statistics.median(float(r["max_abs_e1_after_T"]) for r in cell)
            assert float(row[5]) == pytest.approx(med, rel=2e-3)
    assert ("-", "-") in rows and int(rows[("-", "-")][2]) == 2  # the Monte-Carlo draws
    assert text[-1].startswith("6 scenarios, 0 failed")


def test_baselines_print_counts_not_none(tmp_path, capsys):
    """A baseline is held to the prescribed-time controller's bound (issue 23, point 4):
    counts, not None or n/a."""
    args = ["track", "--robot", "planar_2dof", "--controller", "pd-gravity", "--duration", "1.5"]
    args += ["--initial-error", "0.02"]
    assert main([*args, "--out", str(tmp_path / "run"), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "bound violations: 0" in out and "None" not in out and "n/a" not in out
    assert "error bound held at every sample" in out
    assert "eta_T + |delta(t)| of the prescribed-time controller, eta_T = 0.05, T = 1 s" in out


def test_track_help_explains_the_trajectory_syntax(capsys):
    with pytest.raises(SystemExit):
        main(["track", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "a swing of A [rad or m] (not +-A)" in text
    assert "q0 -> q0 +- A -> q0" in text and "minimum-jerk" in text
    assert "--plant" in text and "--no-stops" in text and "--mesh-dir" in text


def test_divergence_on_the_command_line_keeps_the_log(tmp_path, capsys):
    out = tmp_path / "run"
    args = ["simulate", "--robot", "double_pendulum", "--dt", "0.05", "--integrator", "rk4"]
    assert main([*args, "--no-stops", "--out", str(out), "--quiet"]) == 3  # diverged
    err = capsys.readouterr().err
    assert "simulation diverged at t = " in err and ".result" not in err
    assert "joint1" in err and "joint2" in err and "rad/s" in err
    partial = ptpin.SimulationResult.load(out / "partial_result.npz")
    assert len(partial) > 0 and np.all(np.isfinite(partial.v))
    assert f"the log up to the failure is in {out / 'partial_result.npz'}" in err
