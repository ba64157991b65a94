"""MuJoCo as a second plant: the same URDF, the same physics where both model
it (to round-off with the same semi-implicit Euler step), the documented
mapping, and zero bound violations in the default track."""

from __future__ import annotations

import sys

import numpy as np
import pinocchio as pin
import pytest

import ptpin
from conftest import one_joint_urdf, without_damping

pytest.importorskip("mujoco")
from ptpin.mujoco_plant import MujocoPlant, mujoco_model


@pytest.mark.parametrize("name", ["planar_2dof", "ur5", "panda", "double_pendulum_continuous"])
def test_frictionless_passive_swing_matches_the_pinocchio_plant(name):
    robot = without_damping(ptpin.load_robot(name))
    q0 = ptpin.start_configuration(robot)
    kw = {"q0": q0}
    a = ptpin.Simulator(robot, dt=1e-3, stops=False).run(None, None, 1.0, **kw)
    b = ptpin.Simulator(robot, dt=1e-3, stops=False, plant="mujoco").run(None, None, 1.0, **kw)
    assert np.ptp(a.joint_pos, axis=0).max() > 0.5  # a real swing
    # both are semi-implicit Euler at 1 ms: equal to round-off, far below the O(dt) error
    assert np.abs(robot.joint_error(b.q, a.joint_pos)).max() < 1e-9
    assert np.abs(b.v - a.v).max() < 1e-8
    assert b.meta["plant"] == "mujoco"


def test_the_mapping_of_limits_damping_friction_armature_effort_gravity():
    robot = ptpin.load_robot("xarm7")  # URDF damping and dry friction
    model = mujoco_model(robot, 1e-3)
    ids = [model.joint(n).id for n in robot.joint_names]
    dofs = model.jnt_dofadr[ids]
    lo, hi = robot.position_limits
    assert np.allclose(model.jnt_range[ids, 0], lo) and np.allclose(model.jnt_range[ids, 1], hi)
    assert model.jnt_limited[ids].all()
    assert np.allclose(model.dof_damping[dofs], robot.damping)
    assert np.allclose(model.dof_frictionloss[dofs], robot.friction)
    assert np.allclose(model.dof_armature[dofs], robot.armature)
    assert np.allclose(model.actuator_forcerange[:, 1], robot.effort_limit)
    assert np.allclose(model.opt.gravity, robot.model.gravity.linear)
    assert model.ngeom == 0  # no geometry: no contacts, no mesh files needed
    unlimited = mujoco_model(robot, 1e-3, limits=False)
    assert not unlimited.jnt_limited.any()


def test_payload_and_locked_fingers_reach_mujoco():
    panda = ptpin.load_robot("panda")
    heavy = ptpin.with_payload(panda, 2.0)
    model = mujoco_model(heavy, 1e-3)
    assert model.nv == 7  # fingers locked, as in Pinocchio
    moving = sum(heavy.model.inertias[j].mass for j in range(1, heavy.model.njoints))
    assert moving == pytest.approx(panda.total_mass - 0.629769 + 2.0)  # link0 is fixed
    assert model.body_mass.sum() == pytest.approx(moving, abs=1e-6)


def test_mujoco_joint_limits_hold_a_joint_thrown_at_them(tmp_path):
    rotor = ptpin.load_robot(
        one_joint_urdf(tmp_path / "r.urdf", lower=-0.5, upper=0.5, izz=0.1, damping=0.2)
    )
    res = ptpin.Simulator(rotor, dt=1e-3, plant="mujoco").run(None, None, 1.0, q0=[0.0], v0=[3.0])
    assert res.q[:, 0].max() - 0.5 < 1e-3  # MuJoCo's soft limit, solref = (2 dt, 1)
    assert ptpin.metrics.stop_contacts(res) > 0
    free = ptpin.Simulator(rotor, dt=1e-3, plant="mujoco", stops=False).run(
        None, None, 1.0, q0=[0.0], v0=[3.0]
    )
    assert free.q[-1, 0] > 1.0


def test_mimic_joint_follows_its_master_in_mujoco(tmp_path):
    from test_mimic import MULT, OFFSET, _urdf

    robot = ptpin.load_robot(_urdf(tmp_path / "m.urdf"))
    plant = MujocoPlant(robot, dt=1e-3)
    q, v = np.array([0.3, -0.4]), np.zeros(2)
    mimic = plant.model.joint("j3")
    for k in range(500):
        q, v, _ = plant.step(k * 1e-3, q, v, np.zeros(2), 1e-3)
        gap = plant.data.qpos[mimic.qposadr[0]] - (MULT * q[0] + OFFSET)
        assert abs(gap) < 1e-3  # a soft equality (solref = 2 dt)
    assert abs(q[0] - 0.3) > 0.05


@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_default_track_on_the_mujoco_plant_has_zero_bound_violations(name):
    robot = ptpin.load_robot(name)
    run = ptpin.run_tracking(robot, engine="mujoco")
    m = run.metrics
    assert m["bound_violations"] == 0
    assert m["position_limit_violations"] == 0 and m["velocity_limit_violations"] == 0
    assert max(m["max_abs_e1_after_T"]) < 1e-3


def test_track_cli_on_the_mujoco_plant(tmp_path, capsys):
    from ptpin.cli import main

    args = ["track", "--robot", "planar_2dof", "--duration", "1.5", "--plant", "mujoco"]
    assert main([*args, "--out", str(tmp_path / "run"), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "mujoco plant" in out and "error bound held at every sample" in out


def test_missing_mujoco_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "mujoco", None)
    with pytest.raises(ImportError, match=r'pip install "\.\[sim\]"'):
        ptpin.Simulator(ptpin.load_robot("single_link"), plant="mujoco")


def test_unknown_plant_is_refused_by_name():
    with pytest.raises(
        ptpin.UnknownNameError, match="unknown plant 'bullet'; valid: pinocchio, mujoco"
    ):
        ptpin.Simulator(ptpin.load_robot("single_link"), plant="bullet")


def test_the_realtime_interface_steps_the_mujoco_plant():
    from ptpin.realtime import SimulatedRobot

    robot = without_damping(ptpin.load_robot("planar_2dof"))
    q0 = ptpin.start_configuration(robot)
    sim = ptpin.Simulator(robot, dt=1e-3, plant="mujoco")
    hw = SimulatedRobot(sim, q0=q0, clock="cycle", period=2e-3)
    assert isinstance(hw.plant, MujocoPlant)
    reads = [hw.read_state()]
    for _ in range(149):
        hw.write_torque(np.zeros(2))
        reads.append(hw.read_state())
    ref = sim.run(None, None, 0.3, q0=q0)
    q = np.array([r[1] for r in reads])
    assert np.ptp(q, axis=0).max() > 0.1  # a real swing
    # the same MuJoCo steps as the Simulator's run, sampled every second step
    np.testing.assert_allclose(q, ref.q[::2], atol=1e-12)


@pytest.mark.parametrize(
    "fault", ["nan", "inf", "shape", "step", "reset", "hang", "reset_hang", "over"]
)
def test_an_injected_fault_on_the_mujoco_interface_writes_the_safe_command(fault):
    from test_realtime import check_fault_run

    sim = ptpin.Simulator(ptpin.load_robot("planar_2dof"), plant="mujoco")
    result, hw = check_fault_run(sim, fault)
    assert isinstance(hw.inner.plant, MujocoPlant)
    assert result.fault.kind == result.reason != "completed"


def test_the_rate_limit_and_the_gravity_hold_on_the_mujoco_interface():
    from ptpin.realtime import LoopParams, LoopRunner, SimulatedRobot
    from test_realtime import Faulty, Recorder

    robot = ptpin.load_robot("planar_2dof")
    hw = Recorder(
        SimulatedRobot(ptpin.Simulator(robot, plant="mujoco"), clock="cycle", period=2e-3)
    )
    params = LoopParams(
        frequency=500.0,
        duration=0.1,
        pace=False,
        check_bound=False,
        rate_limit=50.0,  # 0.1 N·m per cycle
        safe_stop="gravity",
        stop_damping=0.0,
        stop_duration=0.02,
    )
    result = LoopRunner(params).run(Faulty(robot, "over", at=20), hw, ptpin.Constant(np.zeros(2)))
    assert result.reason == "completed"
    written = np.array(hw.written)
    assert np.all(np.abs(np.diff(written, axis=0)) <= 0.1 + 1e-12)
    assert result.rate_limited[20:].all()
    # a fault with the gravity hold: g(q) at the state read, from MuJoCo's physics
    result = LoopRunner(params).run(Faulty(robot, "step", at=20), hw, ptpin.Constant(np.zeros(2)))
    assert result.reason == "step_error" and result.safe[20:].all()
    model = robot.model
    g = pin.rnea(model, model.createData(), result.q[20], np.zeros(2), np.zeros(2))
    np.testing.assert_allclose(result.tau[20], np.clip(g, -robot.effort_limit, robot.effort_limit))
