"""Prismatic joints are in m, m/s, N wherever a unit is printed, written or
plotted; every plot has a title."""

from __future__ import annotations

import numpy as np
import pytest

import ptpin
from ptpin import plots


def _cart_pole(path):
    path.write_text(
        """<?xml version="1.0"?>
<robot name="cart_pole">
  <link name="rail"/>
  <link name="cart"><inertial><mass value="2"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="pole"><inertial><origin xyz="0 0 0.3"/><mass value="0.5"/>
    <inertia ixx="0.015" iyy="0.015" izz="0.001" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="slider" type="prismatic"><parent link="rail"/><child link="cart"/>
    <axis xyz="1 0 0"/><limit lower="-1" upper="1" effort="100" velocity="2"/></joint>
  <joint name="hinge" type="revolute"><parent link="cart"/><child link="pole"/>
    <axis xyz="0 1 0"/><limit lower="-1.5" upper="1.5" effort="20" velocity="5"/></joint>
</robot>
"""
    )
    return path


@pytest.fixture
def cart_pole(tmp_path):
    return ptpin.load_robot(_cart_pole(tmp_path / "cart_pole.urdf"))


def test_robot_reports_units_per_joint(cart_pole):
    assert cart_pole.joint_units == (("m", "m/s", "N"), ("rad", "rad/s", "N·m"))
    assert cart_pole.prismatic.tolist() == [True, False]


def test_csv_headers_carry_the_units(cart_pole, tmp_path):
    res = ptpin.Simulator(cart_pole).run(None, None, 0.05)
    header = res.to_csv(tmp_path / "run.csv").read_text().splitlines()[0].split(",")
    for col in (
        "joint_pos[slider] [m]",
        "v[slider] [m/s]",
        "ddq[slider] [m/s²]",
        "tau[slider] [N]",
        "joint_pos[hinge] [rad]",
        "tau[hinge] [N·m]",
    ):
        assert col in header


def test_track_prints_and_plots_prismatic_units_and_titles(cart_pole, tmp_path, capsys):
    from ptpin.cli import main

    out = tmp_path / "run"
    args = ["track", "--robot", str(cart_pole.urdf_path), "--duration", "1.5", "--quiet"]
    assert main([*args, "--out", str(out)]) == 0
    text = capsys.readouterr().out
    rows = {line.split()[0]: line for line in text.splitlines() if line.split()}
    assert " m " in rows["slider"] + " " and " N " in rows["slider"] + " "
    assert "rad" not in rows["slider"] and "N·m" in rows["hinge"]
    assert f"to {out}" in text  # where the files are

    run = ptpin.run_tracking(cart_pole, duration=1.5)
    res = run.result
    figures = [
        plots.plot_tracking(res),
        plots.plot_velocity_tracking(res),
        plots.plot_errors(res),
        plots.plot_observer(res),
        plots.plot_observer_errors(res, joint=0),
        plots.plot_barriers(res),
        plots.plot_signal(res, "u"),
        plots.plot_torques(res),
    ]
    for fig in figures:
        assert fig._suptitle is not None and fig._suptitle.get_text()
    labels = [ax.get_ylabel() for ax in plots.plot_tracking(res).axes]
    assert labels == ["slider [m]", "hinge [rad]"]
    assert plots.plot_torques(res).axes[0].get_ylabel() == "slider [N]"
    assert plots.plot_observer(res).axes[0].get_ylabel() == "slider [m/s²]"
    rows = [{"controller": "ptc", "scenario": "nominal", "rms": 1e-3}]
    assert plots.plot_comparison(rows, "rms").axes[0].get_title()


def test_divergence_message_is_per_joint_in_joint_units_without_internals(cart_pole):
    class Kick:
        def reset(self, t, q, v):
            pass

        def step(self, t, q, v, ref):
            return np.array([1e6, 0.0])

    sim = ptpin.Simulator(cart_pole, stops=False, saturate=False, max_velocity=50.0)
    with pytest.raises(ptpin.SimulationDivergedError) as info:
        sim.run(Kick(), None, 1.0)
    msg = str(info.value)
    err = info.value
    fastest = cart_pole.joint_names[int(np.argmax(np.abs(err.v)))]
    assert f"diverged at t = {err.t:.6g} s: joint '{fastest}' reached" in msg
    q, v = cart_pole.joint_positions(err.q), err.v  # nv values, each in its joint's units
    assert f"slider {q[0]:.4g} m at {v[0]:.4g} m/s, hinge {q[1]:.4g} rad at {v[1]:.4g} rad/s" in msg
    assert ".result" not in msg
    assert info.value.result is not None and len(info.value.result) > 0


def test_describe_gives_units_and_mimic_joints(cart_pole):
    from ptpin.robot import describe

    info = describe(cart_pole)
    assert [j["units"] for j in info["joints"]] == [["m", "m/s", "N"], ["rad", "rad/s", "N·m"]]
    assert info["mimic_joints"] == {}
