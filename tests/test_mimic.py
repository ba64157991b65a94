"""Mimic joints: honoured in the simulator, the controllers and batches (checked
against the plain model with the mimic coordinate written out, a batch against
single runs, the compiled loop against the Python one)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

import ptpin
import ptpin.fast

MULT, OFFSET, D_MIMIC = -0.5, 0.1, 0.3

_LINK = (
    '<link name="{n}"><inertial><origin xyz="{x} 0 0"/><mass value="{m}"/>'
    '<inertia ixx="0.001" iyy="{i}" izz="{i}" ixy="0" ixz="0" iyz="0"/></inertial></link>'
)


def _urdf(path, *, mimic: bool = True):
    """Three links in a vertical plane; j3 = MULT * j1 + OFFSET when ``mimic``."""
    tag = f'<mimic joint="j1" multiplier="{MULT}" offset="{OFFSET}"/>' if mimic else ""
    path.write_text(
        f"""<?xml version="1.0"?>
<robot name="mimic_arm">
  <link name="base"/>
  {_LINK.format(n="a", x=0.25, m=1.0, i=0.02)}
  {_LINK.format(n="b", x=0.1, m=0.5, i=0.005)}
  {_LINK.format(n="c", x=0.1, m=0.3, i=0.004)}
  <joint name="j1" type="revolute"><parent link="base"/><child link="a"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="50" velocity="10"/></joint>
  <joint name="j2" type="revolute"><parent link="a"/><child link="b"/><origin xyz="0.5 0 0"/>
    <axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="50" velocity="10"/></joint>
  <joint name="j3" type="revolute"><parent link="b"/><child link="c"/><origin xyz="0.2 0 0"/>
    <axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="50" velocity="10"/>
    <dynamics damping="{D_MIMIC}"/>{tag}</joint>
</robot>
"""
    )
    return path


@pytest.fixture
def arms(tmp_path):
    robot = ptpin.load_robot(_urdf(tmp_path / "mimic.urdf"))
    plain = pin.buildModelFromUrdf(str(_urdf(tmp_path / "plain.urdf", mimic=False)))
    return robot, plain


# q_full = G q + c: the plain model's coordinates from the mimic model's
G = np.array([[1.0, 0.0], [0.0, 1.0], [MULT, 0.0]])
C = np.array([0.0, 0.0, OFFSET])


def test_mimic_joint_is_no_dof_and_narrows_the_master_range(arms):
    robot, _ = arms
    assert robot.nv == 2 and robot.joint_names == ("j1", "j2")
    assert robot.mimic_joints == ("j3",)
    lo, hi = robot.position_limits
    # j3 in [-1, 1] with j3 = -0.5 j1 + 0.1  =>  j1 in [-1.8, 2.2]
    assert lo[0] == pytest.approx(-1.8) and hi[0] == pytest.approx(2.2)
    assert robot.damping[0] == pytest.approx(MULT**2 * D_MIMIC)


def test_mimic_link_follows_multiplier_q_plus_offset_in_simulation(arms):
    robot, plain = arms
    res = ptpin.Simulator(robot, dt=1e-3).run(None, None, 1.0, q0=[0.3, -0.4])
    assert np.ptp(res.q[:, 0]) > 0.5  # it swings
    data, pdata = robot.model.createData(), plain.createData()
    c_id, pc_id = robot.model.getFrameId("c"), plain.getFrameId("c")
    for q in res.q[::50]:
        pin.framesForwardKinematics(robot.model, data, q)
        pin.framesForwardKinematics(plain, pdata, G @ q + C)
        assert np.allclose(data.oMf[c_id].homogeneous, pdata.oMf[pc_id].homogeneous, atol=1e-12)


def test_simulated_acceleration_is_the_constrained_dynamics_of_the_plain_model(arms):
    robot, plain = arms
    res = ptpin.Simulator(robot, dt=1e-3, integrator="rk4", stops=False).run(
        None, None, 0.5, q0=[0.3, -0.4], v0=[1.0, -2.0]
    )
    pdata = plain.createData()
    D = np.diag([0.0, 0.0, D_MIMIC])
    for q, v, a in zip(res.q[::25], res.v[::25], res.ddq[::25]):
        qf, vf = G @ q + C, G @ v
        M = pin.crba(plain, pdata, qf)
        b = pin.nonLinearEffects(plain, pdata, qf, vf)
        expected = np.linalg.solve(G.T @ M @ G, -G.T @ (b + D @ vf))
        assert np.allclose(a, expected, rtol=1e-9, atol=1e-9)


def test_free_swing_with_a_mimic_conserves_the_plain_model_energy(tmp_path):
    path = _urdf(tmp_path / "m.urdf")
    path.write_text(path.read_text().replace(f'damping="{D_MIMIC}"', 'damping="0"'))
    robot = ptpin.load_robot(path)
    plain = pin.buildModelFromUrdf(str(_urdf(tmp_path / "p.urdf", mimic=False)))
    res = ptpin.Simulator(robot, dt=1e-3, integrator="rk4", stops=False).run(
        None, None, 2.0, q0=[0.3, -0.4]
    )
    d = plain.createData()
    energy = [
        pin.computeKineticEnergy(plain, d, G @ q + C, G @ v)
        + pin.computePotentialEnergy(plain, d, G @ q + C)
        for q, v in zip(res.q, res.v)
    ]
    assert np.ptp(res.q[:, 1]) > 0.5
    assert np.ptp(energy) < 1e-7


def test_controller_tracks_a_robot_with_a_mimic_joint(arms):
    robot, _ = arms
    run = ptpin.run_tracking(robot, duration=2.0)
    assert run.metrics["bound_violations"] == 0
    assert run.metrics["position_limit_violations"] == 0


@pytest.mark.parametrize("coulomb", [0.0, 0.2])
def test_a_batch_of_mimic_runs_equals_single_runs(arms, tmp_path, coulomb):
    from ptpin.batch import BatchSimulator

    robot, _ = arms
    if coulomb:  # dry friction: the per-item implicit path of the batch plant
        path = _urdf(tmp_path / "dry.urdf")
        path.write_text(path.read_text().replace("<dynamics ", f'<dynamics friction="{coulomb}" '))
        robot = ptpin.load_robot(path)
        assert robot.friction[0] > 0
    B, dt, rng = 3, 1e-3, np.random.default_rng(4)
    q0s = ptpin.start_configuration(robot) + rng.uniform(-0.05, 0.05, (B, 2))
    amp = rng.uniform(0.2, 1.0, (B, 1)) * np.ones((1, 2))
    ref = ptpin.default_reference(robot)
    # a batch controller compensates dry friction in no batch: gravity only then
    params = dataclasses.replace(
        ptpin.tracking_params(robot, variant="paper"), compensation="gravity" if coulomb else "full"
    )
    ctrl = ptpin.PrescribedTimeController(robot, params, dt=dt, batch=B)
    res = BatchSimulator(robot, B, dt=dt).run(
        ctrl, ref, 1.0, q0=q0s, disturbance=lambda t, q, v: amp * np.sin(3.0 * t), log_every=1
    )
    for b in range(B):
        one = ptpin.PrescribedTimeController(robot, params, dt=dt)
        r1 = ptpin.Simulator(robot, dt=dt, stops=False).run(
            one, ref, 1.0, q0=q0s[b], disturbance=lambda t, q, v, b=b: amp[b] * np.sin(3.0 * t)
        )
        assert np.ptp(r1.q[:, 1]) > 0.05  # the second joint moves
        np.testing.assert_allclose(res.log["error"][:, b], r1.error, rtol=0, atol=1e-10)
        np.testing.assert_allclose(res.log["tau"][:, b], r1.tau, rtol=0, atol=1e-10)
        np.testing.assert_allclose(res.log["q"][:, b], r1.q, rtol=0, atol=1e-10)


def test_batch_dynamics_of_a_mimic_model_is_the_constrained_plain_model(arms):
    from ptpin.dynamics import Dynamics

    robot, plain = arms
    rng = np.random.default_rng(2)
    q, v, tau = (rng.normal(size=(4, 2)) for _ in range(3))
    dyn = Dynamics(robot.model, batch=4, num_threads=2)
    acc = dyn.aba(q, v, tau)
    back = dyn.rnea(q, v, acc)
    np.testing.assert_allclose(back, tau, rtol=0, atol=1e-10)  # RNEA inverts it
    pdata = plain.createData()
    for b in range(4):
        qf, vf = G @ q[b] + C, G @ v[b]
        M = pin.crba(plain, pdata, qf)
        h = pin.nonLinearEffects(plain, pdata, qf, vf)
        # with G constant, the constrained acceleration solves (G^T M G) a = tau - G^T h
        expected = np.linalg.solve(G.T @ M @ G, tau[b] - G.T @ h)
        np.testing.assert_allclose(acc[b], expected, rtol=1e-9, atol=1e-9)


_needs_kernel = pytest.mark.skipif(
    not ptpin.fast.available(), reason="needs g++ and cmeel-eigen (the fast extra)"
)


@_needs_kernel
def test_compiled_loop_equals_python_on_the_mimic_robot(arms, kernel):
    from ptpin import fast
    from ptpin.plant import SinusoidalDisturbance

    robot, _ = arms
    q0 = ptpin.start_configuration(robot)
    ref = ptpin.default_reference(robot, q_start=q0)
    dist = SinusoidalDisturbance(np.full(2, 0.5), 0.5, 0.1)
    make = lambda: ptpin.PrescribedTimeController(  # noqa: E731
        robot, ptpin.tracking_params(robot, variant="paper")
    )
    r_py = ptpin.Simulator(robot, dt=1e-3, stops=False).run(
        make(), ref, 2.0, q0=q0, disturbance=dist
    )
    r_c = fast.simulate(robot, make(), ref, 2.0, q0=q0, disturbance=dist, stops=False)
    assert r_c.meta["backend"] == "compiled" and len(r_c) == len(r_py) == 2000
    for key in ("q", "v", "ddq", "tau_cmd", "tau", "error"):
        np.testing.assert_allclose(getattr(r_c, key), getattr(r_py, key), rtol=0, atol=1e-9)
    for key in fast.INTERNALS:
        np.testing.assert_allclose(r_c.internals[key], r_py.internals[key], rtol=1e-9, atol=1e-9)


@_needs_kernel
def test_compiled_loop_equals_python_on_the_panda_with_its_fingers(kernel):
    from ptpin import fast

    panda = ptpin.load_robot("panda", lock_joints=())  # prismatic finger 2 mimics finger 1
    q0 = ptpin.start_configuration(panda)
    ref = ptpin.default_reference(panda, q_start=q0)
    make = lambda: ptpin.PrescribedTimeController(  # noqa: E731
        panda, ptpin.tracking_params(panda, variant="paper")
    )
    r_py = ptpin.Simulator(panda, dt=1e-3, stops=False).run(make(), ref, 1.0, q0=q0)
    r_c = fast.simulate(panda, make(), ref, 1.0, q0=q0, stops=False)
    for key in ("q", "v", "ddq", "tau", "error"):
        np.testing.assert_allclose(getattr(r_c, key), getattr(r_py, key), rtol=0, atol=1e-9)


@_needs_kernel
def test_compiled_batch_equals_the_numpy_batch_on_the_mimic_robot(arms, kernel):
    from ptpin import fast
    from ptpin.batch import BatchSimulator

    robot, _ = arms
    B, rng = 4, np.random.default_rng(3)
    q0s = ptpin.start_configuration(robot) + rng.uniform(-0.05, 0.05, (B, 2))
    ref = ptpin.default_reference(robot)
    make = lambda: ptpin.PrescribedTimeController(  # noqa: E731
        robot, ptpin.tracking_params(robot, variant="paper"), batch=B
    )
    a = BatchSimulator(robot, B).run(make(), ref, 1.0, q0=q0s)
    b = fast.simulate_batch(robot, make(), ref, 1.0, q0=q0s)
    assert np.array_equal(a.bound_violations, b.bound_violations)
    for key in ("max_abs_e1_after_T", "rms_e1_after_T", "max_abs_tau", "q_final", "v_final"):
        np.testing.assert_allclose(getattr(b, key), getattr(a, key), rtol=1e-9, atol=1e-11)


def test_panda_fingers_unlocked_move_together():
    panda = ptpin.load_robot("panda", lock_joints=())
    assert panda.mimic_joints == ("panda_finger_joint2",)
    q = panda.q0.copy()
    q[-1] = 0.03
    data = panda.model.createData()
    pin.framesForwardKinematics(panda.model, data, q)
    left = data.oMf[panda.model.getFrameId("panda_leftfinger")]
    right = data.oMf[panda.model.getFrameId("panda_rightfinger")]
    hand = data.oMf[panda.model.getFrameId("panda_hand")]
    gap = hand.actInv(left).translation - hand.actInv(right).translation
    assert np.linalg.norm(gap) == pytest.approx(2 * 0.03, abs=1e-9)  # each finger opens by 0.03 m
    assert panda.joint_units[-1] == ("m", "m/s", "N")  # a prismatic finger


def test_a_sweep_runs_a_mimic_robot(tmp_path):
    from ptpin.sweep import run_scenarios

    urdf = _urdf(tmp_path / "m.urdf")
    rows = run_scenarios(str(urdf), [{"disturbance": 0.0}, {"disturbance": 0.5}], 2.0, 1e-3)
    assert [r["error"] for r in rows] == ["", ""]
    assert all(r["bound_violations"] == 0 for r in rows)
