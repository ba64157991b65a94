"""Files read by their headers, the payload's frame, locked joints, "did you mean", and
quiet, honest CLI output (issue 25, points 3 and 4): through the API and ``cli.main``."""

from __future__ import annotations

import contextlib
import io
import json
import re
import warnings
from pathlib import Path

import numpy as np
import pytest

import ptpin
from ptpin import cli
from ptpin.constraints import check_reference
from ptpin.metrics import NOISE_FLOOR, above_noise
from ptpin.model_error import payload_frame, with_payload
from ptpin.result import SimulationResult
from ptpin.trajectories import from_csv

ROBOT = "double_pendulum"  # joints joint1, joint2; starts at (0, 0); no position limits


def _main(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = cli.main(argv)
        except SystemExit as exc:  # argparse's own errors
            code = int(exc.code)
    return code, out.getvalue(), err.getvalue()


def _track(tmp_path: Path, *extra: str, duration: float = 1.05) -> tuple[int, str, str]:
    """``ptpin track`` on the pendulum, just past T = 1 s (a shorter run is not evaluated)."""
    out = tmp_path / f"run{len(list(tmp_path.iterdir()))}"
    argv = ["track", "--robot", ROBOT, "--duration", str(duration), "--no-plots", "--out", str(out)]
    return _main([*argv, *extra])


@pytest.fixture(scope="module")
def pendulum() -> ptpin.Robot:
    return ptpin.load_robot(ROBOT)


# ---- CSV files read by their headers -------------------------------------------------
def _csv(path: Path, header: str | None, rows: list[tuple[float, ...]]) -> Path:
    lines = ([header] if header else []) + [",".join(map(str, r)) for r in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


ROWS = [(0.0, 0.0, 0.0), (0.2, 0.1, -0.05), (0.25, 0.1, -0.05)]  # t, first column, second


def test_csv_columns_follow_the_header_not_the_file_order(tmp_path, pendulum):
    p = _csv(tmp_path / "r.csv", "t,joint2,joint1", ROWS)
    ref = from_csv(p, joint_names=pendulum.joint_names)
    assert ref.names == ["joint1", "joint2"]
    assert ref(0.3).q == pytest.approx([-0.05, 0.1])  # joint1 from its own column
    check_reference(pendulum, ref, 0.3)
    # read without the robot's names, it keeps the header's, and check_reference refuses
    # the file order rather than passing it
    loose = from_csv(p)
    assert loose.names == ["joint2", "joint1"] and loose(0.3).q == pytest.approx([0.1, -0.05])
    with pytest.raises(
        ptpin.ConfigurationError,
        match=r"\(joint2, joint1\) name the joints of robot 'double_pendulum' in another order "
        r"than its own \(joint1, joint2\); read the file with from_csv\(path, "
        r"joint_names=robot.joint_names\)",
    ):
        check_reference(pendulum, loose, 0.3)


def test_a_header_naming_some_joints_but_not_all_is_refused_with_the_valid_names(tmp_path):
    p = _csv(tmp_path / "r.csv", "t,joint2,jiont1", ROWS)
    with pytest.raises(
        ptpin.ConfigurationError,
        match=r"names joints in its header, but \['jiont1'\] are not joints of the robot; it "
        r"has no column for \['joint1'\]; valid joint names: joint1, joint2 \(or read it by "
        r"position: by_position=True, ptpin track --by-position\)",
    ):
        from_csv(p, joint_names=("joint1", "joint2"))


def test_by_position_only_when_asked_or_with_a_warning(tmp_path):
    p = _csv(tmp_path / "r.csv", "t,q1,q2", ROWS)
    with pytest.warns(
        ptpin.PositionalColumnsWarning,
        match=r"columns q1, q2 name no joint of the robot, so they drive joint1, joint2 by "
        r"position \(by_position=True, ptpin track --by-position, says so",
    ):
        ref = from_csv(p, joint_names=("joint1", "joint2"))
    assert ref(0.3).q == pytest.approx([0.1, -0.05])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # asked for: silent
        asked = from_csv(p, joint_names=("joint1", "joint2"), by_position=True)
        # a header that does name the joints, read by position because asked to
        named = _csv(tmp_path / "n.csv", "t,joint2,joint1", ROWS)
        swapped = from_csv(named, joint_names=("joint1", "joint2"), by_position=True)
        bare = from_csv(_csv(tmp_path / "b.csv", None, ROWS))  # no header: nothing to match
    assert asked(0.3).q == pytest.approx([0.1, -0.05]) and asked.names == ["joint1", "joint2"]
    assert swapped(0.3).q == pytest.approx([0.1, -0.05])
    assert bare.names is None and bare(0.3).q == pytest.approx([0.1, -0.05])


def test_track_reads_the_csv_by_its_header_and_by_position_when_asked(tmp_path):
    named = _csv(tmp_path / "named.csv", "t,joint2,joint1", ROWS)
    code, out, err = _track(tmp_path, "--trajectory", str(named), "--quiet")
    assert code == cli.EXIT_OK, err
    folder = Path(out.strip().splitlines()[-1].rsplit(" to ", 1)[1])
    res = SimulationResult.load(folder / "result.npz")
    assert res.q_ref[-1] == pytest.approx([-0.05, 0.1])  # joint1 = the joint1 column
    generic = _csv(tmp_path / "generic.csv", "t,q1,q2", ROWS)
    code, out, err = _track(tmp_path, "--trajectory", str(generic), "--quiet")
    assert code == cli.EXIT_OK, err
    lines = [line for line in err.splitlines() if "warning" in line]
    assert len(lines) == 1 and lines[0].startswith("ptpin: warning: trajectory file ")
    assert lines[0].endswith("(--by-position silences it)")
    code, out, err = _track(tmp_path, "--trajectory", str(generic), "--by-position", "--quiet")
    assert code == cli.EXIT_OK and "warning" not in err
    partial = _csv(tmp_path / "partial.csv", "t,joint2,jiont1", ROWS)
    code, out, err = _track(tmp_path, "--trajectory", str(partial))
    assert code == cli.EXIT_INPUT
    assert re.search(r"\['jiont1'\] are not joints .* valid joint names: joint1, joint2", err)


def test_the_csv_howto_command_runs_as_written(tmp_path, monkeypatch):
    """docs/howto/trajectory-csv.md: its path.csv and its ``ptpin track`` command (its Python
    example runs in test_docs), not refused at the default T."""
    text = (Path(__file__).parents[1] / "docs" / "howto" / "trajectory-csv.md").read_text()
    table = re.search(r"```text\n(.*?)```", text, re.S).group(1)
    command = re.search(r"```bash\n(ptpin track .*?)\n```", text, re.S).group(1)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "path.csv").write_text(table)
    code, out, err = _main([*command.split()[1:], "--out", "howto", "--quiet"])
    assert code == cli.EXIT_OK, err
    assert "error bound held at every sample" in out and "warning" not in err


# ---- the payload's frame -----------------------------------------------------------
def _link(name: str, mass: float = 1.0) -> str:
    return (
        f'<link name="{name}"><inertial><origin xyz="0 0 -0.1"/><mass value="{mass}"/>'
        '<inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>'
    )


def _joint(name: str, parent: str, child: str, y: float = 0.0) -> str:
    return (
        f'<joint name="{name}" type="revolute"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="0 {y} -0.2"/><axis xyz="0 1 0"/>'
        '<limit lower="-2" upper="2" effort="50" velocity="5"/></joint>'
    )


def _tree_urdf(path: Path, *, from_base: bool) -> Path:
    """Two legs on a fixed trunk (``from_base``), or one arm ending in two fingers."""
    if from_base:
        body = [_link("trunk"), _link("leg_a"), _link("leg_b")]
        body += [_joint("hip_a", "trunk", "leg_a", 0.1), _joint("hip_b", "trunk", "leg_b", -0.1)]
    else:
        body = [_link("base"), _link("arm"), _link("finger_a", 0.1), _link("finger_b", 0.1)]
        body += [_joint("shoulder", "base", "arm"), _joint("fa", "arm", "finger_a", 0.02)]
        body += [_joint("fb", "arm", "finger_b", -0.02)]
    path.write_text(f'<?xml version="1.0"?><robot name="{path.stem}">{"".join(body)}</robot>')
    return path


def test_the_payload_frame_is_the_end_effector_or_refused_on_a_tree_from_the_base(tmp_path):
    serial = ptpin.load_robot(ROBOT)
    assert payload_frame(serial) == "link2"  # the last frame of the last joint
    loaded = with_payload(serial, 0.5)
    assert loaded.model.inertias[2].mass == pytest.approx(serial.model.inertias[2].mass + 0.5)
    hand = ptpin.load_robot(_tree_urdf(tmp_path / "hand.urdf", from_base=False))
    assert payload_frame(hand) == "arm"  # where the two fingers meet
    legs = ptpin.load_robot(_tree_urdf(tmp_path / "legs.urdf", from_base=True))
    with pytest.raises(
        ptpin.ConfigurationError,
        match=r"robot 'legs' branches from its fixed base into 2 chains, ending at leg_a, leg_b: "
        r"no single end effector .* ptpin track --payload-frame NAME, e.g. 'leg_a'",
    ):
        with_payload(legs, 0.5)
    chosen = with_payload(legs, 0.5, frame="leg_b")
    jid = legs.model.getJointId("hip_b")
    assert chosen.model.inertias[jid].mass == pytest.approx(legs.model.inertias[jid].mass + 0.5)
    with pytest.raises(ptpin.UnknownNameError, match=r"unknown payload frame 'leg_c'.*did you"):
        payload_frame(legs, "leg_c")


@pytest.mark.parametrize(
    ("urdf", "feet"),
    [
        ("go2_description/urdf/go2.urdf", "FL_foot, FR_foot, RL_foot, RR_foot"),
        ("solo_description/robots/solo12.urdf", None),
    ],
)
def test_legged_robots_of_example_robot_data_ask_for_the_payload_frame(urdf, feet):
    """Loaded with the trunk fixed, a quadruped's four legs branch from the base: the old
    default (the last frame of the last joint) put the payload on one foot."""
    from ptpin.robot import example_robot_data_dir

    path = example_robot_data_dir() / urdf
    if not path.is_file():
        pytest.skip(f"example-robot-data has no {urdf}")
    robot = ptpin.load_robot(path)
    with pytest.raises(ptpin.ConfigurationError, match=r"into 4 chains.*--payload-frame NAME") as e:
        payload_frame(robot)
    if feet:
        assert f"ending at {feet}:" in str(e.value)


def test_track_names_the_payload_frame_and_takes_payload_frame(tmp_path):
    code, out, err = _track(tmp_path, "--payload", "0.2", "--quiet")
    assert code == cli.EXIT_OK, err
    assert "payload 0.2 kg at link2," in out.splitlines()[0]
    legs = str(_tree_urdf(tmp_path / "legs.urdf", from_base=True))
    code, out, err = _main(["track", "--robot", legs, "--payload", "0.2", "--duration", "0.2"])
    assert code == cli.EXIT_INPUT and "--payload-frame NAME" in err
    argv = ["track", "--robot", legs, "--payload", "0.2", "--payload-frame", "leg_a"]
    code, out, err = _main([*argv, "--duration", "1.05", "--out", str(tmp_path / "l"), "--quiet"])
    assert code == cli.EXIT_OK, err
    assert "payload 0.2 kg at leg_a," in out
    assert json.loads((tmp_path / "l" / "metrics.json").read_text())["payload_frame"] == "leg_a"


# ---- locked joints -----------------------------------------------------------------
def test_track_and_simulate_lock_joints(tmp_path):
    code, out, err = _track(tmp_path, "--lock-joints", "joint2", "--quiet")
    assert code == cli.EXIT_OK, err
    assert out.startswith("double_pendulum: 1 joints (joint2 locked),")
    code, out, err = _track(tmp_path, "--lock-joints", "joint1,jiont2")
    assert code == cli.EXIT_INPUT
    assert "unknown joint to lock 'jiont2'; valid: joint1, joint2; did you mean 'joint2'" in err
    argv = ["simulate", "--robot", ROBOT, "--lock-joints", "joint1", "--duration", "0.1"]
    code, out, err = _main([*argv, "--out", str(tmp_path / "s")])
    assert code == cli.EXIT_OK and "(1 DOF)" in out


# ---- did you mean ------------------------------------------------------------------
def test_did_you_mean_for_robot_controller_and_scenario_names(tmp_path):
    with pytest.raises(ptpin.RobotNotFoundError, match=r"; did you mean 'panda'\?$"):
        ptpin.load_robot("pandaa")
    with pytest.raises(
        ptpin.UnknownNameError, match=r"did you mean 'computed-torque' or 'computed-torque-eso'\?"
    ):
        ptpin.tracking.make_controller("computed_torque", ptpin.load_robot(ROBOT))
    from ptpin.scenarios import get_scenario

    with pytest.raises(ptpin.UnknownNameError, match=r"did you mean 'nominal'\?"):
        get_scenario("nominl")
    with pytest.raises(ptpin.UnknownNameError) as nothing_close:
        get_scenario("zzzz")
    assert "did you mean" not in str(nothing_close.value) and not nothing_close.value.suggestions
    # the same sentence on the command line, one line each
    code, _, err = _main(["track", "--robot", "ur55", "--duration", "0.1"])
    assert code == cli.EXIT_INPUT and err.strip().endswith("did you mean 'ur5'?")
    code, _, err = _main(["track", "--controller", "pd_gravity"])
    assert code == cli.EXIT_INPUT and "did you mean 'pd-gravity'?" in err
    code, _, err = _main(["compare", "--robot", ROBOT, "--scenarios", "nominl", "--seeds", "1"])
    assert code == cli.EXIT_INPUT and err.strip().endswith("did you mean 'nominal'?")


# ---- quiet, honest output ----------------------------------------------------------
def test_cli_warnings_are_one_line_with_the_option_that_fixes_them(tmp_path):
    before = warnings.showwarning
    argv = ["track", "--robot", "single_link", "--controller", "ptc-paper", "--dt", "0.005"]
    code, _, err = _main([*argv, "--duration", "0.3", "--out", str(tmp_path / "w")])
    assert code in (cli.EXIT_OK, cli.EXIT_BOUND), err
    lines = [line for line in err.splitlines() if "warning" in line.lower()]
    assert lines == [
        "ptpin: warning: control step dt=0.005 s is too coarse for the prescribed-time gains: "
        "the rate cap rho_max=2 1/s is below the starting rate m/T=4 1/s, so the scaling is flat "
        "and convergence by T is not to be expected; use a smaller dt or a larger T"
    ]  # the message names its fix: no hint repeats it
    assert "self." not in err and ".py:" not in err  # no source line, no file name
    assert warnings.showwarning is before  # installed for the command only


def test_each_kind_of_warning_gets_its_own_hint_or_none():
    from ptpin.errors import GainResolutionWarning, StartClippedWarning

    a2 = "Assumption A2 fails on the velocity half ... (auto_eta0 on; a T >= 3.93 s would meet it)"
    assert cli._warning_hint(StartClippedWarning, a2) == ""  # its own T, not the dt/T hint
    flat = "... convergence by T is not to be expected; use a smaller dt or a larger T"
    assert cli._warning_hint(GainResolutionWarning, flat) == ""  # said already
    cap = "rho_max=1e+06 1/s gives dt x loop gain = 1e+03 >= 2 at dt=0.001 s: the discrete ..."
    assert cli._warning_hint(GainResolutionWarning, cap) == "a smaller --dt fixes it"


def test_progress_bars_only_on_a_terminal_unless_asked(tmp_path):
    argv = ["compare", "--robot", ROBOT, "--controllers", "ptc", "--scenarios", "nominal"]
    argv += ["--seeds", "1", "--duration", "0.2", "--workers", "1"]
    code, _, err = _main([*argv, "--out", str(tmp_path / "a")])
    assert code == cli.EXIT_OK, err
    assert "\r" not in err and "runs," not in err  # stderr is no terminal here
    code, _, err = _main([*argv, "--out", str(tmp_path / "b"), "--progress"])
    assert code == cli.EXIT_OK and "\r[" in err and "1/1 runs" in err


def test_one_value_ranges_and_noise_print_as_one_value_and_zero(tmp_path):
    assert cli._span([0.05, 0.05]) == "0.05" and cli._span([0.05, 0.1]) == "0.05..0.1"
    assert cli._span([0.05, 0.0500001]) == "0.05"  # alike as printed
    assert above_noise(6.75e-20, 0.05) == 0.0
    assert above_noise(2 * NOISE_FLOOR * 0.05, 0.05) == pytest.approx(2 * NOISE_FLOOR * 0.05)
    assert above_noise(-1e-3, 0.05) == -1e-3
    code, out, err = _track(tmp_path, "--quiet")
    assert code == cli.EXIT_OK, err
    line = next(x for x in out.splitlines() if x.startswith("T = "))
    assert "eta_T = 0.05, bandwidth 50 rad/s," in line and ".." not in line
    folder = Path(out.strip().splitlines()[-1].rsplit(" to ", 1)[1])
    m = json.loads((folder / "metrics.json").read_text())
    shown = re.search(r"eta relaxation max: (\S+)$", line).group(1)
    expected = above_noise(m["eta_relaxation_max"], min(m["eta_T"]))
    assert shown == f"{expected:.3g}"
    if m["eta_relaxation_max"] < NOISE_FLOOR * min(m["eta_T"]):
        assert shown == "0"
    assert np.isfinite(m["eta_relaxation_max"])
