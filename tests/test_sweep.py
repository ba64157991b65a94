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
