"""Sweeps: grid and Monte-Carlo, local processes and a Dask LocalCluster, failures recorded."""

from __future__ import annotations

import concurrent.futures as cf
import math

import pytest

import ptpin
from ptpin.sweep import grid, monte_carlo, sweep


def test_grid_and_monte_carlo():
    g = grid(payload=[0.0, 1.0], L2=[5.0, 10.0, 12.0])
    assert len(g) == 6 and g[0] == {"payload": 0.0, "L2": 5.0}
    mc = monte_carlo(20, seed=3, disturbance=(0.0, 2.0), initial_error=(-0.01, 0.01))
    assert len(mc) == 20 and all(0 <= s["disturbance"] <= 2 for s in mc)
    assert mc == monte_carlo(20, seed=3, disturbance=(0.0, 2.0), initial_error=(-0.01, 0.01))
    with pytest.raises(ptpin.ConfigurationError, match="unknown sweep knob 'mass'; valid: payload"):
        grid(mass=[1.0])


def test_sweep_records_failures_and_keeps_the_rest():
    scenarios = [
        {"payload": 0.0, "disturbance": 1.0},
        {"payload": 0.0, "eta_T": -1.0},  # invalid: recorded, not fatal
        {"payload": 0.5, "disturbance": 0.5},
    ]
    with cf.ThreadPoolExecutor(max_workers=2) as ex:
        rows = sweep("planar_2dof", scenarios, duration=1.5, batch_size=4, executor=ex)
    assert [r.get("payload") for r in rows] == [0.0, 0.0, 0.5]  # input order
    assert "eta_T must be finite and > 0" in rows[1]["error"]
    for r in (rows[0], rows[2]):
        assert r["error"] == "" and r["bound_violations"] == 0 and math.isnan(r["diverged_at"])
        assert r["max_abs_e1_after_T"] < 0.05


def test_sweep_refuses_what_check_feasibility_refuses_and_runs_the_rest():
    """UR5, the paper's law: a start 0.1 rad off on every joint saturates the shoulder so long
    that the error leaves the funnel's room (check_feasibility's rollout says so); it is
    recorded, not run."""
    from ptpin.sweep import run_scenarios

    paper = {"variant": "paper"}
    rows = run_scenarios(
        "ur5", [{"initial_error": 0.0, **paper}, {"initial_error": 0.1, **paper}], 0.2, 1e-3
    )
    ok, refused = rows
    assert ok["status"] == "ran" and ok["error"] == "" and ok["bound_violations"] == 0
    assert refused["status"] == "infeasible" and refused["error"] == ""
    assert refused["finding"].startswith("shoulder_lift_joint: torque at t = ")
    needed, has = (float(x) for x in refused["finding"].split("needs ")[1].split(", has "))
    assert needed > has == 150.0 * 0.9  # the URDF's 150 N·m, the check's 90 % share
    assert math.isnan(refused["bound_violations"]) and math.isnan(refused["rms_e1_after_T"])
    unchecked = run_scenarios("ur5", [{"initial_error": 0.1, **paper}], 0.2, 1e-3, check=False)
    assert unchecked[0]["status"] == "ran" and unchecked[0]["error"] == ""
    # the default variant, the blend, starts on the measured state: the same start is feasible
    blend = run_scenarios("ur5", [{"initial_error": 0.1}], 0.2, 1e-3)
    assert blend[0]["status"] == "ran" and blend[0]["bound_violations"] == 0


def test_a_sweep_refuses_an_unknown_variant_before_any_run():
    with pytest.raises(ptpin.UnknownNameError, match="unknown variant 'papr'; valid: paper, blend"):
        sweep("ur5", [{"variant": "papr"}], duration=0.1)


def test_sweep_on_a_dask_local_cluster_on_loopback():
    distributed = pytest.importorskip("dask.distributed")
    with (
        distributed.LocalCluster(
            n_workers=1,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        rows = sweep(
            "ur5",  # no Coulomb friction: each task runs as one batch
            grid(payload=[0.0, 0.3], disturbance=[0.0, 1.0]),
            duration=1.0,
            batch_size=2,
            executor=client.get_executor(),
        )
    assert len(rows) == 4 and all(r["error"] == "" for r in rows)
    assert all(r["bound_violations"] == 0 for r in rows)


def test_sweep_cli_writes_csv(tmp_path):
    from ptpin.cli import main

    cfg = tmp_path / "s.toml"
    cfg.write_text(
        'robot = "planar_2dof"\nduration = 1.0\n[grid]\npayload = [0.0, 0.2]\n[monte_carlo]\nn = 2\ndisturbance = [0.0, 1.0]\n'
    )
    out = tmp_path / "s.csv"
    assert main(["sweep", str(cfg), "--out", str(out), "--quiet"]) == 0
    lines = out.read_text().splitlines()
    assert len(lines) == 5 and "bound_violations" in lines[0]
    bad = tmp_path / "bad.toml"
    bad.write_text('robot = "planar_2dof"\nspeed = 3\n')
    assert main(["sweep", str(bad), "--quiet"]) == 2


def _old_direct_records(robot_name, scenarios, duration, dt):
    """What run_scenarios gave before it read the registry: the prescribed-time batch
    built directly (PrescribedTimeController on tracking_params, the default variant)."""
    import numpy as np

    from ptpin.batch import BatchSimulator
    from ptpin.constraints import DEFAULT_VARIANT, tracking_params
    from ptpin.controllers import PrescribedTimeController
    from ptpin.plant import SinusoidalDisturbance
    from ptpin.robot import load_robot
    from ptpin.scores import EVALUATION_METRICS
    from ptpin.scores import row as metric_row
    from ptpin.tracking import default_reference, run_tracking, start_configuration

    robot = load_robot(robot_name)
    q0 = start_configuration(robot)
    ref = default_reference(robot, q_start=q0)
    B, n = len(scenarios), robot.nv
    amp = np.array([float(s.get("disturbance", 0.0)) for s in scenarios])[:, None] * np.ones(n)
    freq = np.array([float(s.get("frequency", 0.5)) for s in scenarios])[:, None]
    theta0 = (
        robot.joint_positions(q0)
        + np.array([float(s.get("initial_error", 0.0)) for s in scenarios])[:, None]
    )
    params = [
        tracking_params(
            robot, dt=dt, variant=s.get("variant", DEFAULT_VARIANT),
            **{k: tuple(np.full(n, float(s[k])).tolist()) for k in ("L2", "eta_T") if k in s},
        )
        for s in scenarios
    ]  # fmt: skip
    try:
        ctrl = PrescribedTimeController(robot, params, dt=dt, batch=B)
    except ptpin.ConfigurationError:  # e.g. the paper law's batch and Coulomb friction
        rows = []
        for b, p in enumerate(params):
            run = run_tracking(
                robot, controller=PrescribedTimeController(robot, p, dt=dt), reference=ref,
                duration=duration, dt=dt, plant=robot, check=False,
                disturbance=SinusoidalDisturbance(amp[b], freq[b], 0.4 * amp[b]),
            )  # fmt: skip
            rows.append(metric_row(run.metrics, EVALUATION_METRICS))
        return rows
    res = BatchSimulator(robot, B, dt=dt).run(
        ctrl, ref, duration, q0=np.array([robot.configuration(th) for th in theta0]),
        disturbance=SinusoidalDisturbance(amp, freq, 0.4 * amp),
    )  # fmt: skip
    return res.records()


def _same(a, b):
    return a == b or (
        isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b)
    )


def test_a_ptc_sweep_built_by_the_registry_gives_the_records_of_the_direct_construction():
    from ptpin.sweep import run_scenarios

    tasks = [
        [{"disturbance": 1.0, "L2": 8.0}, {"initial_error": 0.02, "eta_T": 0.03}],
        [{"variant": "paper", "disturbance": 0.5}],  # Coulomb friction: one by one
    ]
    for task in tasks:
        rows = run_scenarios("planar_2dof", task, 0.4, 1e-3)
        old = _old_direct_records("planar_2dof", task, 0.4, 1e-3)
        for row, s, o in zip(rows, task, old, strict=True):
            assert row["status"] == "ran" and row["error"] == ""
            assert {k: row[k] for k in s} == s
            assert set(o) <= set(row)
            bad = {k: (row[k], o[k]) for k in o if not _same(row[k], o[k])}
            assert not bad


def test_a_registered_controller_is_swept_as_track_builds_it():
    """computed-torque through sweep(controller=...): each scenario's record is the metrics of
    the run make_controller + run_tracking give for its knobs."""
    import numpy as np

    from ptpin.plant import SinusoidalDisturbance
    from ptpin.robot import load_robot
    from ptpin.scores import EVALUATION_METRICS
    from ptpin.scores import row as metric_row
    from ptpin.tracking import default_reference, make_controller, run_tracking, start_configuration

    scenarios = [{"bandwidth": 15.0, "disturbance": 1.0}, {"bandwidth": 30.0}]
    with cf.ThreadPoolExecutor(max_workers=1) as ex:
        rows = sweep(
            "planar_2dof", scenarios, duration=0.4, executor=ex, controller="computed-torque"
        )
    robot = load_robot("planar_2dof")
    q0 = start_configuration(robot)
    for row, s in zip(rows, scenarios, strict=True):
        a = np.full(robot.nv, s.get("disturbance", 0.0))
        run = run_tracking(
            robot, controller=make_controller("computed-torque", robot, bandwidth=s["bandwidth"]),
            reference=default_reference(robot, q_start=q0), duration=0.4, dt=1e-3,
            disturbance=SinusoidalDisturbance(a, np.full(1, 0.5), 0.4 * a), check=False,
        )  # fmt: skip
        want = metric_row(run.metrics, EVALUATION_METRICS)
        assert row["status"] == "ran" and row["error"] == ""
        assert not {k: (row[k], want[k]) for k in want if not _same(row[k], want[k])}
    assert rows[0]["rms_e1_after_T"] != rows[1]["rms_e1_after_T"]  # the knob reached the law


def test_a_sweep_refuses_a_knob_the_controller_does_not_have_before_any_run():
    with pytest.raises(
        ptpin.ConfigurationError, match="unknown sweep knob 'L2' of controller 'pid'"
    ):
        sweep("planar_2dof", [{"L2": 5.0}], duration=0.1, controller="pid")
    with pytest.raises(
        ptpin.ConfigurationError, match="'variant' of controller 'pid'; valid: payload"
    ):
        sweep("planar_2dof", [{"variant": "paper"}], duration=0.1, controller="pid")
    with pytest.raises(ptpin.UnknownNameError, match="unknown controller 'pdd'"):
        sweep("planar_2dof", [{}], duration=0.1, controller="pdd")


def test_a_sweep_point_with_an_initial_error_runs_the_same_batched_and_one_by_one(monkeypatch):
    """The one-by-one path (a robot or controller the batch does not take) honours the
    ``initial_error`` knob as the batch does: the same start (every joint offset by it),
    the same records; it used to start at zero error."""
    import numpy as np

    import ptpin.batch
    import ptpin.simulator
    from ptpin.robot import load_robot
    from ptpin.sweep import run_scenarios
    from ptpin.tracking import start_configuration

    robot = load_robot("planar_2dof")
    want = robot.joint_positions(start_configuration(robot)) + 0.03
    task = [{"initial_error": 0.03, "disturbance": 0.5}]
    batched = run_scenarios("planar_2dof", task, 1.2, 1e-3)

    def no_batch(*args, **kwargs):
        raise ptpin.ConfigurationError("no batch here")  # what a robot the batch refuses does

    starts = []
    run = ptpin.simulator.Simulator.run

    def spy(self, controller, reference, duration, *, q0=None, **kwargs):
        starts.append(robot.joint_positions(np.asarray(q0)))
        return run(self, controller, reference, duration, q0=q0, **kwargs)

    monkeypatch.setattr(ptpin.batch, "BatchSimulator", no_batch)
    monkeypatch.setattr(ptpin.simulator.Simulator, "run", spy)
    one = run_scenarios("planar_2dof", task, 1.2, 1e-3)
    assert len(starts) == 1 and starts[0] == pytest.approx(want, abs=1e-12)
    assert one[0]["status"] == batched[0]["status"] == "ran"
    # the batch and a single run sum in another order: equal to round-off (1e-14 here;
    # the zero-error start the one-by-one path had is ~1e-2 away); a batch leaves the
    # metrics that need the whole log (not streaming: hf_torque_share) nan
    from ptpin.scores import SCHEMA

    logged = {m.name for m in SCHEMA if not m.streaming}
    a, b = one[0], batched[0]
    assert set(a) == set(b) and "rms_e1_after_T" in b
    bad = {
        k: (a[k], b[k])
        for k in b
        if k not in logged and not (_same(a[k], b[k]) or a[k] == pytest.approx(b[k], rel=1e-9))
    }
    assert not bad
    zero = run_scenarios("planar_2dof", [{"disturbance": 0.5}], 1.2, 1e-3)
    assert zero[0]["rms_e1_after_T"] != one[0]["rms_e1_after_T"]  # the knob matters here


def test_a_sweep_config_names_its_controller(tmp_path, capsys):
    """``controller = "computed-torque"`` in the TOML sweeps that controller (its knob
    ``bandwidth`` taken, the CSV the records of sweep(controller=...)); a typo is refused
    before anything is written, with the valid names and a "did you mean"."""
    import csv

    from ptpin.cli import main

    cfg = tmp_path / "s.toml"
    text = 'robot = "planar_2dof"\ncontroller = "{}"\nduration = 0.4\n[grid]\nbandwidth = [15.0, 30.0]\n'
    cfg.write_text(text.format("computed-torque"))
    out = tmp_path / "s.csv"
    assert main(["sweep", str(cfg), "--out", str(out), "--quiet"]) == 0
    rows = list(csv.DictReader(out.open()))
    with cf.ThreadPoolExecutor(max_workers=1) as ex:
        want = sweep(
            "planar_2dof",
            [{"bandwidth": 15.0}, {"bandwidth": 30.0}],
            duration=0.4,
            executor=ex,
            controller="computed-torque",
        )
    assert [r["bandwidth"] for r in rows] == ["15.0", "30.0"]
    for row, w in zip(rows, want, strict=True):
        assert row["status"] == "ran" and row["error"] == ""
        assert float(row["max_abs_tau"]) == pytest.approx(w["max_abs_tau"], rel=1e-12)
    assert rows[0]["max_abs_tau"] != rows[1]["max_abs_tau"]  # the knob reached the law
    capsys.readouterr()
    cfg.write_text(text.format("computed-torqe"))
    bad = tmp_path / "bad.csv"
    assert main(["sweep", str(cfg), "--out", str(bad), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert f"unknown {cfg}: controller 'computed-torqe'; valid: ptc, ptc-paper," in err
    assert "did you mean 'computed-torque' or 'computed-torque-eso'?" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.csv", "s.toml"]  # nothing written
    cfg.write_text(text.replace("bandwidth", "L2").format("pid"))
    with pytest.raises(
        ptpin.ConfigurationError, match=r"s.toml: unknown sweep knob 'L2' of controller 'pid'"
    ):
        ptpin.sweep.read_config(cfg)
    cfg.write_text(text.format("pdd"))
    with pytest.raises(ptpin.UnknownNameError, match=r"controller 'pdd'.*did you mean 'pid'\?"):
        ptpin.sweep.read_config(cfg)


def test_a_sweep_warns_each_kind_once_with_how_many_scenarios_raised_it():
    import warnings

    from ptpin.errors import GainResolutionWarning

    grid = [{"disturbance": 0.1, "eta_T": e} for e in (0.01, 0.02, 0.03)]  # 3 rate caps
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        records = sweep(
            "planar_2dof", grid, duration=0.2, dt=0.004, batch_size=1, max_workers=1,
            controller="ptc-paper",
        )  # fmt: skip
    (w,) = seen  # one per kind, not one per scenario (the cap's number differs)
    assert w.category is GainResolutionWarning
    assert str(w.message).startswith("control step dt=0.004 s is too coarse")
    assert str(w.message).endswith("a larger T (3 of the 3 scenarios this sweep ran)")
    assert all("warnings" not in r and r["status"] == "ran" for r in records)
