"""Issue 10: nothing lost, nothing overwritten, every bad input a typed error."""

from __future__ import annotations

import concurrent.futures as cf
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import ptpin
from ptpin._fast import compiler
from ptpin.trajectories import from_csv


def chain_urdf(
    path: Path,
    *,
    masses: tuple[str, ...] = ("1", "1"),
    inertia: str = 'ixx="0.01" iyy="0.01" izz="0.01"',
    mimic: bool = False,
    massless_inertia: str = 'ixx="0" iyy="0" izz="0"',
) -> Path:
    """A planar chain of revolute joints 'shoulder', 'elbow'... with the given link masses."""
    names = ["shoulder", "elbow", "wrist"]
    links = ['<link name="base"/>']
    joints = []
    for i, m in enumerate(masses):
        links.append(
            f'<link name="l{i}"><inertial><origin xyz="0.2 0 0"/><mass value="{m}"/>'
            f'<inertia {inertia if m != "0" else massless_inertia} ixy="0" ixz="0" iyz="0"/>'
            "</inertial></link>"
        )
        parent = "base" if i == 0 else f"l{i - 1}"
        extra = '<mimic joint="shoulder" multiplier="1"/>' if mimic and i == 1 else ""
        joints.append(
            f'<joint name="{names[i]}" type="revolute"><parent link="{parent}"/><child link="l{i}"/>'
            f'<origin xyz="{0.4 if i else 0} 0 0"/><axis xyz="0 0 1"/>'
            f'<limit lower="-3" upper="3" effort="50" velocity="5"/>{extra}</joint>'
        )
    path.write_text(f'<?xml version="1.0"?><robot name="chain">{"".join(links + joints)}</robot>')
    return path


# ---- robots -------------------------------------------------------------------
def test_missing_urdf_is_a_file_not_found_error(tmp_path):
    with pytest.raises(ptpin.URDFNotFoundError, match="does not exist") as info:
        ptpin.load_robot(tmp_path / "none.urdf")
    assert isinstance(info.value, FileNotFoundError) and isinstance(info.value, ptpin.URDFError)


@pytest.mark.parametrize(
    ("masses", "match"),
    [
        (("1", "-1"), r"link 'l1' .* has mass '-1'; a mass must be finite and >= 0"),
        (("nan", "1"), r"link 'l0' .* has mass 'nan'"),
        (("1", "inf"), r"link 'l1' .* has mass 'inf'"),
        (("1", "0"), r"link 'l1' .*moved by joint 'elbow', has zero mass and nothing"),
    ],
)
def test_unphysical_masses_are_refused_naming_the_link(tmp_path, masses, match):
    with pytest.raises(ptpin.URDFError, match=match):
        ptpin.load_robot(chain_urdf(tmp_path / "c.urdf", masses=masses))


def test_zero_mass_with_inertia_is_refused(tmp_path):
    path = chain_urdf(
        tmp_path / "c.urdf", masses=("1", "0"), massless_inertia='ixx="1" iyy="1" izz="1"'
    )
    with pytest.raises(ptpin.URDFError, match=r"link 'l1' .* zero mass but a non-zero inertia"):
        ptpin.load_robot(path)


def test_massless_link_carrying_a_massive_one_is_accepted(tmp_path):
    # a "virtual" link between two joints, as ROS URDFs have: M stays positive definite
    r = ptpin.load_robot(chain_urdf(tmp_path / "c.urdf", masses=("0", "1")))
    assert r.nv == 2


@pytest.mark.parametrize(
    "inertia",
    [
        'ixx="-0.01" iyy="0.01" izz="0.01"',  # negative moment
        'ixx="0.01" iyy="nan" izz="0.01"',
    ],
)
def test_inertia_not_physical_is_refused(tmp_path, inertia):
    with pytest.raises(ptpin.URDFError, match=r"link 'l0' .* inertia"):
        ptpin.load_robot(chain_urdf(tmp_path / "c.urdf", inertia=inertia))


def test_moments_breaking_the_triangle_inequality_load_with_a_warning(tmp_path):
    # izz > ixx + iyy: no rigid body has it, but it is positive definite and simulates
    # (example-robot-data's romeo_small has such a link: issue 24)
    path = chain_urdf(tmp_path / "c.urdf", inertia='ixx="0.01" iyy="0.01" izz="0.05"')
    with pytest.warns(ptpin.URDFWarning, match=r"link 'l0' has principal moments .*triangle"):
        robot = ptpin.load_robot(path)
    assert robot.model.inertias[1].inertia[2, 2] == pytest.approx(0.05)  # simulated as given


def test_a_thin_rod_with_zero_axial_inertia_still_loads():
    assert ptpin.load_robot("single_link").nv == 1  # the paper's rod: ixx = 0


def test_mimic_joint_is_honoured_never_ignored(tmp_path):
    path = chain_urdf(tmp_path / "c.urdf", mimic=True)
    robot = ptpin.load_robot(path)  # the elbow follows the shoulder: no DOF of its own
    assert robot.nv == 1 and robot.mimic_joints == ("elbow",)
    assert ptpin.load_robot(path, lock_joints=["elbow"]).nv == 1


# ---- CSV trajectories -------------------------------------------------------------
def test_csv_columns_are_matched_by_joint_name(tmp_path):
    p = tmp_path / "ref.csv"
    p.write_text("t,elbow,shoulder\n0,0.1,-0.5\n1,0.2,-0.4\n2,0.3,-0.3\n")
    sp = from_csv(p, joint_names=("shoulder", "elbow"))
    assert sp.names == ["shoulder", "elbow"]
    assert sp(0.0).q == pytest.approx([-0.5, 0.1])  # shoulder driven by its own column
    # through parse_trajectory, as `ptpin track --trajectory ref.csv` does
    robot = ptpin.load_robot(chain_urdf(tmp_path / "c.urdf"))
    ref = ptpin.tracking.parse_trajectory(str(p), robot)
    assert ref(2.0).q == pytest.approx([-0.3, 0.3])
    # generic labels keep the positional mapping, with a warning saying so
    g = tmp_path / "g.csv"
    g.write_text("t,q1,q2\n0,1,2\n1,1,2\n")
    with pytest.warns(ptpin.PositionalColumnsWarning, match="q1, q2 name no joint"):
        assert from_csv(g, joint_names=("shoulder", "elbow"))(0.0).q == pytest.approx([1, 2])


def test_csv_header_naming_some_joints_wrongly_is_refused(tmp_path):
    p = tmp_path / "ref.csv"
    p.write_text("t,elbow,shouldr\n0,0,0\n1,0,0\n")
    with pytest.raises(
        ptpin.ConfigurationError,
        match=r"\['shouldr'\] are not joints of the robot; it has no column for \['shoulder'\]",
    ):
        from_csv(p, joint_names=("shoulder", "elbow"))


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("t,j1\n0,1,2\n1,2,3\n", r"line 2: 3 values, but the header has 2 columns"),
        ("t,j1,j2\n0,1\n1,2,3\n", r"line 2: 2 values, but the header has 3"),
        ("0,1\n1,2,3\n", r"line 2: 3 values, but the first row has 2"),
        ("t,j1\n0,1\n1,nan\n", r"finite numbers, got nan in data row 2, column j1"),
        ("t,j1\n0,1\n1,inf\n", r"finite numbers, got inf"),
        ("t,j1,j1\n0,1,1\n1,2,2\n", r"repeated columns \['j1'\]"),
    ],
)
def test_csv_bad_shapes_and_values_are_configuration_errors(tmp_path, text, match):
    p = tmp_path / "ref.csv"
    p.write_text(text)
    with pytest.raises(ptpin.ConfigurationError, match=match):
        from_csv(p)


def test_missing_csv_is_a_file_not_found_error(tmp_path):
    with pytest.raises(ptpin.ConfigurationError, match="does not exist") as info:
        from_csv(tmp_path / "none.csv")
    assert isinstance(info.value, FileNotFoundError)


# ---- sweeps: nothing lost ------------------------------------------------------------
SCENARIOS = [{"disturbance": 0.2 * i} for i in range(6)]
METRICS = ("bound_violations", "max_abs_tau", "saturated_fraction")


@pytest.fixture
def hooks(monkeypatch):
    monkeypatch.setenv("PTPIN_TEST_HOOKS", "1")


def _clean_rows():
    with cf.ThreadPoolExecutor(max_workers=1) as ex:
        return ptpin.sweep.sweep("planar_2dof", SCENARIOS, duration=0.2, batch_size=2, executor=ex)


@pytest.mark.parametrize("fault", ["kill", "exit"])
def test_a_crashed_worker_costs_only_its_own_scenario(hooks, fault):
    scenarios = [dict(s) for s in SCENARIOS]
    scenarios[2]["_fault"] = fault  # SIGKILL / os._exit in the worker, every time
    seen = []
    rows = ptpin.sweep.sweep(
        "planar_2dof",
        scenarios,
        duration=0.2,
        batch_size=2,
        max_workers=2,
        on_record=lambda i, r: seen.append(i),
    )
    assert rows[2]["error"] == "worker crashed (BrokenProcessPool), twice"
    clean = _clean_rows()
    for i in (0, 1, 3, 4, 5):  # the others ran, with the results of an undisturbed sweep
        assert rows[i]["error"] == ""
        assert [rows[i][k] for k in METRICS] == [clean[i][k] for k in METRICS]
    assert sorted(seen) == list(range(6))  # each delivered once, as it finished


def test_a_hung_scenario_times_out_and_the_sweep_goes_on(hooks):
    scenarios = [dict(s) for s in SCENARIOS[:4]]
    scenarios[1]["_fault"] = "hang"
    t0 = time.monotonic()
    rows = ptpin.sweep.sweep(
        "planar_2dof", scenarios, duration=0.2, batch_size=2, max_workers=2, timeout=1.0
    )
    assert rows[1]["error"] == "timed out after 1 s"
    assert all(rows[i]["error"] == "" and rows[i]["bound_violations"] == 0 for i in (0, 2, 3))
    assert time.monotonic() - t0 < 30


def test_sweep_timeout_is_validated(tmp_path, capsys):
    from ptpin.cli import main

    with pytest.raises(ptpin.ConfigurationError, match=r"timeout must be finite and > 0 \[s\]"):
        ptpin.sweep.sweep("planar_2dof", SCENARIOS, timeout=0)
    cfg = _write_config(tmp_path / "s.toml")
    assert main(["sweep", str(cfg), "--out", str(tmp_path / "s.csv"), "--timeout", "-1"]) == 2
    assert "timeout must be finite and > 0" in capsys.readouterr().err


def _write_config(path: Path, extra: str = "") -> Path:
    path.write_text(
        'robot = "planar_2dof"\nduration = 0.2\nbatch_size = 1\nworkers = 1\n'
        f"[grid]\ndisturbance = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7]\n{extra}"
    )
    return path


def _cli(*args: str, env: dict | None = None, **kw) -> subprocess.Popen:
    src = str(Path(ptpin.__file__).parents[1])
    env = {**os.environ, "PYTHONPATH": src, **(env or {})}
    return subprocess.Popen(
        [sys.executable, "-m", "ptpin", *args],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kw,
    )


def test_sweep_interrupt_writes_what_is_done_and_resume_finishes(tmp_path):
    cfg = _write_config(tmp_path / "s.toml", '_fault = ["sleep:0.4"]\n')
    out, journal = tmp_path / "s.csv", tmp_path / "s.csv.journal"
    proc = _cli("sweep", str(cfg), "--out", str(out), "--quiet", env={"PTPIN_TEST_HOOKS": "1"})
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and (
        not journal.exists() or len(journal.read_text().splitlines()) < 2
    ):
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    done = out.read_text().splitlines()
    assert 3 <= len(done) < 9 and "interrupted" in err and "--resume" in err
    # without --resume the journal is not silently discarded
    again = _cli("sweep", str(cfg), "--out", str(out), "--quiet", env={"PTPIN_TEST_HOOKS": "1"})
    assert again.wait(timeout=60) == 2 and "pass --resume" in again.stderr.read()
    resumed = _cli(
        "sweep", str(cfg), "--out", str(out), "--quiet", "--resume", env={"PTPIN_TEST_HOOKS": "1"}
    )
    _, err = resumed.communicate(timeout=120)
    assert resumed.returncode == 0, err
    assert f"resuming: {len(done) - 1} of 8" in err
    rows = out.read_text().splitlines()
    assert len(rows) == 9 and rows[: len(done)] == done  # the first records kept as they were
    assert not journal.exists()


def test_sweep_interrupted_before_any_scenario_finished_can_resume(tmp_path):
    cfg = _write_config(tmp_path / "s.toml", '_fault = ["sleep:30"]\n')
    out, journal = tmp_path / "s.csv", tmp_path / "s.csv.journal"
    proc = _cli("sweep", str(cfg), "--out", str(out), "--quiet", env={"PTPIN_TEST_HOOKS": "1"})
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not journal.exists():
        time.sleep(0.05)
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "0 of 8 scenarios done" in err
    assert journal.exists() and not out.exists()  # unfinished, and nothing empty written
    _write_config(cfg)  # without the sleep; the journal is empty, so all 8 run
    resumed = _cli("sweep", str(cfg), "--out", str(out), "--quiet", "--resume")
    assert resumed.wait(timeout=120) == 0 and len(out.read_text().splitlines()) == 9


def test_journal_keeps_records_ignores_a_cut_line_and_refuses_another_sweep(tmp_path):
    from ptpin.sweep import Journal

    j = Journal(tmp_path / "s.journal")
    scen = [{"payload": 0.0}, {"payload": 0.5}]
    j.append(1, scen[1], {"payload": 0.5, "rms_e1_after_T": float("nan"), "error": ""})
    with j.path.open("a") as fh:
        fh.write('{"i": 0, "scenario": {"payload": 0.0}, "rec')  # killed mid-write
    with pytest.warns(ptpin.errors.DamagedJournalWarning, match="line 2 is damaged or cut short"):
        done = Journal(j.path).load(scen)
    assert list(done) == [1] and math.isnan(done[1]["rms_e1_after_T"])
    j.append(0, scen[0], {"payload": 0.0, "error": ""})  # a resumed sweep goes on appending
    j.append(1, scen[1], {"payload": 0.5, "error": ""})
    with pytest.warns(ptpin.errors.DamagedJournalWarning, match="line 2 "):
        assert sorted(Journal(j.path).load(scen)) == [0, 1]
    assert len(j.path.read_text().splitlines()) == 4  # one new line after the cut one, no blanks
    with pytest.raises(ptpin.ConfigurationError, match="written for another sweep"):
        Journal(j.path).load([{"payload": 0.0}, {"payload": 0.7}])


def test_sweep_output_is_checked_before_any_work(tmp_path, capsys):
    from ptpin.cli import main

    cfg = tmp_path / "s.toml"
    cfg.write_text('robot = "panda"\nduration = 60.0\n[grid]\npayload = [0.0, 1.0, 2.0]\n')
    t0 = time.monotonic()
    assert main(["sweep", str(cfg), "--out", str(tmp_path / "nope" / "s.csv"), "--quiet"]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["sweep", str(cfg), "--out", str(tmp_path), "--quiet"]) == 2
    assert "is a folder" in capsys.readouterr().err
    (tmp_path / "old.csv").write_text("precious\n")
    assert main(["sweep", str(cfg), "--out", str(tmp_path / "old.csv"), "--quiet"]) == 2
    assert "exists; pass --force" in capsys.readouterr().err
    assert (tmp_path / "old.csv").read_text() == "precious\n"
    assert time.monotonic() - t0 < 10  # refused before any scenario ran


@pytest.mark.parametrize(
    ("toml", "match"),
    [
        ('duration = "3"', r"duration must be a number, got str '3'"),
        ("batch_size = 2.5", r"batch_size must be an integer, got float 2.5"),
        ("robot = 3", r"robot must be a string, got int 3"),
        ("[grid]\npayload = 1.0", r"grid.payload must be a list of numbers, got 1.0"),
        ("[monte_carlo]\nn = 2\npayload = [1]", r"monte_carlo.payload must be a \[low, high\]"),
        ('[monte_carlo]\nn = "2"', r"monte_carlo.n must be an integer"),
        ("workers = 0\n[grid]\npayload = [0.0]", r"workers must be an integer >= 1, got 0"),
        ('robot = "nosuch"\n[grid]\npayload = [0.0]', r"unknown robot 'nosuch'"),
    ],
)
def test_sweep_config_values_of_the_wrong_type_name_the_key(tmp_path, capsys, toml, match):
    from ptpin.cli import main

    cfg = tmp_path / "s.toml"
    cfg.write_text(toml + "\n")
    assert main(["sweep", str(cfg), "--out", str(tmp_path / "s.csv"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
    assert __import__("re").search(match, err), err


# ---- CLI: errors, exit codes, outputs ------------------------------------------------
@pytest.mark.parametrize("dt", ["0", "nan", "-1"])
def test_bad_dt_is_a_one_line_error_naming_dt(tmp_path, capsys, dt, monkeypatch):
    from ptpin.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(["track", "--robot", "single_link", "--dt", dt, "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "dt must be finite and > 0 [s]" in err
    assert list(tmp_path.iterdir()) == []  # no folder left behind


def test_tracking_params_T_zero_names_T():
    robot = ptpin.load_robot("single_link")
    with pytest.raises(ptpin.ConfigurationError, match=r"T must be finite and > 0 \[s\], got 0"):
        ptpin.tracking_params(robot, T=0, variant="paper")
    with pytest.raises(ptpin.ConfigurationError, match=r"dt must be finite and > 0 \[s\]"):
        ptpin.tracking.make_controller("pid", robot, dt=0.0)


def test_errors_are_one_line_and_debug_shows_the_traceback(tmp_path, capsys):
    from ptpin.cli import main

    assert main(["track", "--robot", str(tmp_path / "none.urdf")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "does not exist" in err and "Traceback" not in err
    assert main(["track", "--robot", str(tmp_path / "none.urdf"), "--debug"]) == 2
    assert "Traceback (most recent call last)" in capsys.readouterr().err


def test_exit_codes_for_infeasible_and_internal_errors(monkeypatch, capsys):
    from ptpin import cli

    def infeasible(args):
        raise ptpin.InfeasibleError(
            "joint 'j' needs 80 N·m at t = 0.1 s, has 50", joint="j", time=0.1, needed=80.0,
            available=50.0, min_T=1.6,
        )  # fmt: skip

    monkeypatch.setattr(cli, "_cmd_robots", infeasible)
    assert cli.main(["robots"]) == 4
    monkeypatch.setattr(cli, "_cmd_robots", lambda args: [][1])
    assert cli.main(["robots"]) == 1
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("ptpin: error: refused as infeasible: joint 'j' needs 80")
    assert err[1].startswith("ptpin: error: internal error IndexError") and len(err) == 2


def test_html_into_a_missing_folder_is_refused_before_the_run(tmp_path, capsys):
    from ptpin.cli import main

    out = tmp_path / "run"
    html = tmp_path / "nope" / "x.html"
    args = ["track", "--robot", "planar_2dof", "--out", str(out), "--html", str(html)]
    assert main([*args, "--quiet"]) == 2
    assert "its folder does not exist" in capsys.readouterr().err and not out.exists()


def test_out_into_a_non_empty_folder_needs_force(tmp_path, capsys):
    from ptpin.cli import main

    out = tmp_path / "run"
    out.mkdir()
    (out / "trajectory.csv").write_text("mine\n")
    args = ["simulate", "--robot", "single_link", "--duration", "0.05", "--out", str(out)]
    assert main(args) == 2
    assert "not empty" in capsys.readouterr().err
    assert (out / "trajectory.csv").read_text() == "mine\n"
    assert main([*args, "--force", "--csv"]) == 0
    assert (out / "trajectory.csv").read_text().startswith("t [s],")
    assert sorted(p.name for p in out.iterdir()) == ["result.npz", "trajectory.csv"]  # no temp


def test_default_output_folders_are_unique(tmp_path, monkeypatch):
    from ptpin.cli import _fresh_dir

    monkeypatch.chdir(tmp_path)
    folders = {_fresh_dir(None, "track") for _ in range(5)}  # same second
    assert len(folders) == 5 and all(f.parent == tmp_path and f.is_dir() for f in folders)


def test_divergence_without_out_saves_the_partial_log_and_exits_3(tmp_path, monkeypatch, capsys):
    from ptpin.cli import main

    monkeypatch.chdir(tmp_path)
    args = [
        "track",
        "--robot",
        "planar_2dof",
        "--duration",
        "2",
        "--quiet",
        "--no-stops",
    ]  # stops would hold it
    # T = 0.9: the step comes after T, beyond the feasibility check's path [0, T] (a
    # step inside it is refused before the run, exit 4: it needs 1000 N·m of the joints)
    assert main([*args, "--T", "0.9", "--disturbance", "step:1000:1"]) == 3
    (folder,) = tmp_path.iterdir()
    partial = ptpin.SimulationResult.load(folder / "partial_result.npz")
    assert 900 < len(partial) < 1100 and np.all(np.isfinite(partial.q))
    assert "the log up to the failure is in" in capsys.readouterr().err


def test_a_run_that_leaves_its_bound_exits_3(tmp_path, capsys):
    from ptpin.cli import main

    out = tmp_path / "run"
    args = ["track", "--robot", "single_link", "--duration", "1.5", "--quiet", "--out", str(out)]
    assert main([*args, "--disturbance", "step:1000:1", "--out", str(tmp_path / "x")]) == 4
    assert main([*args, "--T", "0.9", "--disturbance", "step:1000:1"]) == 3  # after T
    m = __import__("json").loads((out / "metrics.json").read_text())
    assert m["bound_violations"] > 0 and max(m["max_abs_e1_after_T"]) > 1.0
    assert "ptpin: VIOLATED (error bound" in capsys.readouterr().err


def test_writes_are_atomic(tmp_path, monkeypatch):
    from ptpin import result as result_mod

    path = tmp_path / "x.csv"
    path.write_text("old\n")
    with pytest.raises(KeyboardInterrupt), result_mod.atomic_write(path) as tmp:
        tmp.write_text("half")
        raise KeyboardInterrupt
    assert path.read_text() == "old\n" and list(tmp_path.iterdir()) == [path]
    res = ptpin.Simulator(ptpin.load_robot("single_link")).run(None, None, 0.01)

    class Failing:
        def __init__(self, fh):
            self.fh = fh

        def writerow(self, row):
            self.fh.write(",".join(map(str, row)) + "\n")

        def writerows(self, rows):
            raise OSError(28, "No space left on device")

    monkeypatch.setattr(result_mod.csv, "writer", Failing)
    with pytest.raises(OSError, match="No space"):
        res.to_csv(path)
    assert path.read_text() == "old\n" and list(tmp_path.iterdir()) == [path]
    with pytest.raises(ptpin.OutputExistsError, match="refusing to overwrite"):
        res.save(tmp_path / "x.csv", overwrite=True) and res.save(tmp_path / "r.npz") and res.save(
            tmp_path / "r.npz", overwrite=False
        )


# ---- simulator: callbacks, shapes, memory ---------------------------------------------
class _Raising:
    def __init__(self, at: float) -> None:
        self.at = at

    def reset(self, t, q, v):
        pass

    def step(self, t, q, v, ref):
        if t >= self.at:
            raise RuntimeError("sensor timeout")
        return np.zeros(2)


def test_a_raising_controller_keeps_the_log(planar):
    with pytest.raises(
        ptpin.ControllerError, match=r"controller raised RuntimeError at t = 0\.05"
    ) as info:
        ptpin.Simulator(planar).run(_Raising(0.05), None, 0.2)
    e = info.value
    assert e.what == "controller" and e.t == pytest.approx(0.05)
    assert len(e.result) == 50 and e.result.t[-1] == pytest.approx(0.049)
    assert isinstance(e.__cause__, RuntimeError) and isinstance(e, ptpin.PtpinError)


@pytest.mark.parametrize("what", ["disturbance", "on_sample"])
def test_a_raising_callback_keeps_the_log(planar, what):
    def bad(t, *args):
        if t >= 0.02:
            raise ValueError("lost")
        return np.zeros(2)

    with pytest.raises(ptpin.CallbackError, match=f"the {what} raised ValueError") as info:
        ptpin.Simulator(planar).run(None, None, 0.1, **{what: bad})
    assert info.value.what == what and len(info.value.result) in (20, 21)


class _Constant:
    def __init__(self, tau):
        self.tau = tau

    def reset(self, t, q, v):
        pass

    def step(self, t, q, v, ref):
        return self.tau


@pytest.mark.parametrize("tau", [1.0, [1.0], [1.0, 2.0, 3.0], [[1.0, 2.0]]])
def test_a_torque_of_the_wrong_shape_is_refused(planar, tau):
    with pytest.raises(ptpin.ConfigurationError, match=r"it must have shape \(2,\)"):
        ptpin.Simulator(planar).run(_Constant(tau), None, 0.1)


def test_a_scalar_torque_for_a_single_joint_is_applied(single_link):
    res = ptpin.Simulator(single_link).run(_Constant(0.5), None, 0.01)
    assert res.tau.shape == (10, 1) and np.all(res.tau == 0.5)


def test_a_log_too_large_is_refused_before_allocating(planar):
    with pytest.raises(ptpin.ConfigurationError, match=r"PiB .* pass log_every=\d+"):
        ptpin.Simulator(planar).run(None, None, 1e12)
    with pytest.raises(ptpin.ConfigurationError, match="PiB"):
        ptpin.run_tracking(planar, duration=1e12)


def test_a_batch_shorter_than_T_scores_nan_after_T():
    from ptpin.batch import BatchSimulator
    from ptpin.controllers import PrescribedTimeController

    robot = ptpin.load_robot("double_pendulum")  # damping only: runs as a batch
    params = ptpin.tracking_params(robot, variant="paper")
    ctrl = PrescribedTimeController(robot, [params, params], batch=2)
    ref = ptpin.default_reference(robot)
    res = BatchSimulator(robot, 2).run(ctrl, ref, 0.5)  # T = 1 s
    assert np.all(np.isnan(res.max_abs_e1_after_T)) and np.all(np.isnan(res.rms_e1_after_T))
    assert np.all(np.isfinite(res.max_abs_tau))
    with pytest.raises(ptpin.ConfigurationError, match="shorter than one step"):
        BatchSimulator(robot, 2).run(ctrl, ref, 1e-4)
    (row,) = ptpin.sweep.sweep(
        "double_pendulum", [{"disturbance": 0.0}], duration=0.5, executor=cf.ThreadPoolExecutor(1)
    )
    assert math.isnan(row["max_abs_e1_after_T"]) and math.isnan(row["rms_e1_after_T"])


@pytest.fixture(scope="module")
def planar():
    return ptpin.load_robot("planar_2dof")


# ---- ptpin.fast: inputs and the kernel cache (a fake compiler: no real build) --------
def _fast_case(robot):
    ctrl = ptpin.PrescribedTimeController(robot, ptpin.tracking_params(robot, variant="paper"))
    return ctrl, ptpin.default_reference(robot)


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"q0": [np.nan, 0.0]}, r"q0 must be finite"),
        ({"q0": [np.inf, 0.0]}, r"q0 must be finite"),
        ({"q0": [0.0, 0.0, 0.0]}, r"q0 must have shape \(2,\), got \(3,\)"),
        ({"v0": [0.0]}, r"v0 must have shape \(2,\)"),
        ({"duration": np.nan}, r"duration must be a finite number > 0 \[s\], got nan"),
        ({"duration": -1.0}, r"duration must be a finite number > 0 \[s\], got -1.0"),
        ({"duration": 1e-5}, r"duration 1e-05 s is shorter than one step dt=0.001 s"),
    ],
)
def test_fast_validates_its_inputs_before_running(planar, kw, match):
    from ptpin import fast

    ctrl, ref = _fast_case(planar)
    kw = {"duration": 1.0, **kw}
    with pytest.raises(ptpin.ConfigurationError, match=match):
        fast.simulate(planar, ctrl, ref, kw.pop("duration"), **kw)


def test_fast_batch_validates_q0():
    from ptpin import fast

    robot = ptpin.load_robot("double_pendulum")
    ctrl = ptpin.PrescribedTimeController(
        robot, [ptpin.tracking_params(robot, variant="paper")] * 2, batch=2
    )
    ref = ptpin.default_reference(robot)
    with pytest.raises(ptpin.ConfigurationError, match=r"q0 must have shape \(2,\) or \(2, 2\)"):
        fast.simulate_batch(robot, ctrl, ref, 1.0, q0=np.zeros((3, 2)))
    with pytest.raises(ptpin.ConfigurationError, match="q0 must be finite"):
        fast.simulate_batch(robot, ctrl, ref, 1.0, q0=[[0.0, np.nan], [0.0, 0.0]])


FAKE_CXX = """#!{python}
import os, sys, time
if "--version" in sys.argv:
    print(os.environ.get("FAKECC_VERSION", "fakecc 1.0"))
    sys.exit(0)
with open(os.environ["FAKECC_LOG"], "a") as fh:
    fh.write(" ".join(sys.argv[1:]) + "\\n")
time.sleep(float(os.environ.get("FAKECC_SLEEP", "0")))
if os.environ.get("FAKECC_FAIL"):
    print("kernel.cpp:12:3: error: 'boom' was not declared", file=sys.stderr)
    sys.exit(1)
out = sys.argv[sys.argv.index("-o") + 1]
with open(out, "wb") as fh:
    fh.write(b"not an ELF file")
"""


@pytest.fixture
def fake_cxx(tmp_path, monkeypatch):

    cxx = tmp_path / "fakecc"
    cxx.write_text(FAKE_CXX.format(python=sys.executable))
    cxx.chmod(0o755)
    log = tmp_path / "cc.log"
    monkeypatch.setenv("CXX", str(cxx))
    monkeypatch.setenv("FAKECC_LOG", str(log))
    monkeypatch.setenv("PTPIN_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(compiler, "_lib", None)
    compiler._compiler_id.cache_clear()
    yield log
    compiler._compiler_id.cache_clear()


def _builds(log: Path) -> int:
    """Number of kernel builds (compiler calls that link: ``-shared``)."""
    lines = log.read_text().splitlines() if log.exists() else []
    return sum("-shared" in line.split() for line in lines)


def test_kernel_cache_key_covers_compiler_and_install(fake_cxx, monkeypatch, tmp_path):

    first = compiler._cached_path()
    monkeypatch.setenv("FAKECC_VERSION", "fakecc 2.0")
    compiler._compiler_id.cache_clear()
    assert compiler._cached_path() != first  # another compiler version
    monkeypatch.setattr(compiler, "_prefix", lambda: tmp_path / "other-venv" / "cmeel.prefix")
    assert compiler._cached_path() not in (first,)
    cmd = compiler._command("g++", tmp_path / "k.so")
    assert not any("rpath" in a for a in cmd)  # nothing ties the kernel to the venv that built it


def test_kernel_is_built_once_and_a_damaged_file_is_rebuilt(fake_cxx):
    from ptpin import fast

    lib = fast.build()
    assert _builds(fake_cxx) == 1 and lib.read_bytes() == b"not an ELF file"
    assert fast.build() == lib and _builds(fake_cxx) == 1  # cached
    lib.write_bytes(b"truncated")  # damaged (or someone else's file)
    assert fast.build() == lib and _builds(fake_cxx) == 2
    lib.with_suffix(".json").unlink()  # a foreign file without our manifest
    fast.build()
    assert _builds(fake_cxx) == 3
    assert sorted(p.suffix for p in lib.parent.iterdir()) == [".json", ".lock", ".so"]


def _build_in_subprocess(env: dict) -> subprocess.Popen:
    code = "import ptpin.fast as f; print(f.build())"
    src = str(Path(ptpin.__file__).parents[1])
    return subprocess.Popen(
        [sys.executable, "-c", code],
        env={**os.environ, **env, "PYTHONPATH": src},
        stdout=subprocess.PIPE,
        text=True,
    )


def test_concurrent_first_builds_compile_once(fake_cxx):
    env = {k: os.environ[k] for k in ("CXX", "FAKECC_LOG", "PTPIN_CACHE")}
    procs = [_build_in_subprocess({**env, "FAKECC_SLEEP": "1.5"}) for _ in range(3)]
    paths = {p.communicate(timeout=60)[0].strip() for p in procs}
    assert all(p.returncode == 0 for p in procs) and len(paths) == 1
    assert _builds(fake_cxx) == 1


def test_unwritable_cache_falls_back_to_a_private_folder(fake_cxx, tmp_path, monkeypatch):
    from ptpin import fast

    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv("PTPIN_CACHE", str(blocker / "cache"))  # under a file: cannot be created
    with pytest.warns(ptpin.errors.KernelCacheWarning, match="cannot be written"):
        lib = fast.build()
    assert not str(lib).startswith(str(blocker)) and lib.is_file()


def test_compiler_failure_is_a_kernel_build_error_with_its_output(fake_cxx, monkeypatch, capsys):
    from ptpin import fast
    from ptpin.cli import main

    monkeypatch.setenv("FAKECC_FAIL", "1")
    with pytest.raises(ptpin.KernelBuildError, match="failed") as info:
        fast.build()
    assert "'boom' was not declared" in info.value.output
    args = ["track", "--robot", "planar_2dof", "--compiled", "--no-stops", "--variant", "paper"]
    args += ["--initial-error", "0", "--duration", "0.1", "--quiet"]
    monkeypatch.chdir(fake_cxx.parent)
    assert main(args) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if "error" in line]
    assert len(err) == 1 and "--debug shows the compiler's output" in err[0]


def test_a_library_that_cannot_be_loaded_is_a_kernel_build_error(fake_cxx, planar):
    from ptpin import fast

    ctrl, ref = _fast_case(planar)
    with pytest.raises(ptpin.KernelBuildError, match="cannot be loaded"):
        fast.simulate(planar, ctrl, ref, 0.1)


def test_html_onto_an_existing_file_is_refused_before_the_run(tmp_path, capsys):
    from ptpin.cli import main

    page = tmp_path / "run.html"
    page.write_text("mine\n")
    args = ["track", "--robot", "single_link", "--duration", "0.05", "--quiet"]
    assert main([*args, "--out", str(tmp_path / "run"), "--html", str(page)]) == 2
    assert "exists; pass --force" in capsys.readouterr().err
    assert page.read_text() == "mine\n" and not (tmp_path / "run").exists()


def test_paper_writes_compressed_npz_and_csv_only_on_request(tmp_path):
    from ptpin.cli import main

    assert main(["paper", "--out", str(tmp_path / "a"), "--duration", "0.2"]) == 0
    names = {p.name for p in (tmp_path / "a").iterdir()}
    assert "result.npz" in names and "trajectory.csv" not in names
    assert not any(n.endswith(".tmp") for n in names)
    res = ptpin.SimulationResult.load(tmp_path / "a" / "result.npz")
    assert len(res) == 200
