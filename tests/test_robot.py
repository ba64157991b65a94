"""Robot loading: the project's URDFs against their formulas, registry, errors."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import ptpin
from conftest import D_ROD, I_ROD, L_HALF, M_ROD, G, one_joint_urdf
from ptpin.robot import describe


def test_single_link_matches_the_papers_plant(single_link):
    model, data = single_link.model, single_link.model.createData()
    assert single_link.nq == single_link.nv == 1
    for theta in np.linspace(-2.5, 2.5, 11):
        q = np.array([theta])
        M = pin.crba(model, data, q)
        assert M[0, 0] == pytest.approx(I_ROD, rel=1e-9)
        g = pin.computeGeneralizedGravity(model, data, q)
        assert g[0] == pytest.approx(M_ROD * G * L_HALF * np.cos(theta), abs=1e-9)
    assert single_link.damping == pytest.approx([D_ROD])
    assert single_link.friction == pytest.approx([0.0])
    # Coriolis is zero for one joint
    b = pin.rnea(model, data, np.array([0.3]), np.array([2.0]), np.zeros(1))
    assert b[0] == pytest.approx(M_ROD * G * L_HALF * np.cos(0.3), abs=1e-9)


def test_planar_2dof_has_limits_and_gravity_in_plane():
    r = ptpin.load_robot("planar_2dof")
    lo, hi = r.position_limits
    assert np.all(lo == -2.6) and np.all(hi == 2.6)
    assert r.effort_limit.tolist() == [40.0, 20.0]
    data = r.model.createData()
    g = pin.computeGeneralizedGravity(r.model, data, np.zeros(2))
    # arm stretched horizontally: torques of the two rods about each joint
    assert g[1] == pytest.approx(1.0 * G * 0.15, rel=1e-6)
    assert g[0] == pytest.approx(G * (2.0 * 0.2 + 1.0 * (0.4 + 0.15)), rel=1e-6)


def test_example_robot_data_by_name_with_locked_fingers_and_srdf_pose():
    panda = ptpin.load_robot("panda")
    assert panda.nv == 7 and "panda_finger_joint1" in panda.locked_joints
    assert panda.q0[3] == pytest.approx(-2.35619)  # SRDF "default" pose
    full = ptpin.load_robot("panda", lock_joints=())
    # 7 arm joints and finger 1; finger 2 mimics finger 1 (honoured: no DOF of its own)
    assert full.nv == 8 and full.mimic_joints == ("panda_finger_joint2",)
    assert full.total_mass == pytest.approx(panda.total_mass)


def test_continuous_joints_have_no_angle_limits_and_round_trip():
    r = ptpin.load_robot("double_pendulum_continuous")
    assert r.nq == 4 and r.nv == 2 and r.continuous.all()
    lo, hi = r.position_limits
    assert np.all(np.isinf(lo)) and np.all(np.isinf(hi))
    theta = np.array([3.0, -2.0])
    assert r.joint_positions(r.configuration(theta)) == pytest.approx(theta)
    # joint_error agrees with pin.difference, including across the +-pi seam
    q = r.configuration(np.array([3.1, -3.1]))
    ref = np.array([-3.1, 3.1])
    expected = pin.difference(r.model, r.configuration(ref), q)
    assert r.joint_error(q, ref) == pytest.approx(expected)
    assert np.all(np.abs(r.joint_error(q, ref)) < 0.2)


def test_joint_data_exposed_per_joint():
    x = ptpin.load_robot("xarm7")
    assert x.damping.max() > 0 and x.friction.max() > 0
    info = describe(x)
    assert len(info["joints"]) == 7 and info["joints"][0]["effort"] == 50.0
    dp = ptpin.load_robot("double_pendulum")
    assert np.all(np.isinf(dp.effort_limit))  # URDF gives none


def test_visual_models_load_meshes_from_package_dirs():
    panda = ptpin.load_robot("panda")
    names = {g.parentJoint for g in panda.visual_model.geometryObjects}
    assert names == set(range(0, panda.model.njoints))  # every link has geometry


def test_available_robots_lists_own_and_example_robot_data():
    names = ptpin.available_robots()
    for n in ("single_link", "planar_2dof", "panda", "ur5", "xarm7", "double_pendulum_continuous"):
        assert n in names


@pytest.mark.parametrize("name", ["ur3", "ur5", "ur10", "z1", "so100", "kinova", "talos_arm", "g1"])
def test_every_registered_robot_loads(name):
    r = ptpin.load_robot(name)
    assert r.nv > 0 and r.q0.shape == (r.nq,)


# ---- errors ---------------------------------------------------------------


def test_unknown_name_lists_valid_ones():
    with pytest.raises(
        ptpin.RobotNotFoundError, match=r"unknown robot 'pandaa'; valid: single_link.*panda.*xarm7"
    ):
        ptpin.load_robot("pandaa")
    with pytest.raises(KeyError):
        ptpin.load_robot("pandaa")


def test_missing_file(tmp_path):
    with pytest.raises(ptpin.URDFError, match="does not exist"):
        ptpin.load_robot(tmp_path / "nothing.urdf")


def test_malformed_xml(tmp_path):
    p = tmp_path / "bad.urdf"
    p.write_text("<robot name='x'><link name='a'></robot>")
    with pytest.raises(ptpin.URDFError, match="not well-formed XML"):
        ptpin.load_robot(p)


def test_no_movable_joint(tmp_path):
    p = tmp_path / "fixed.urdf"
    p.write_text("<robot name='x'><link name='a'/></robot>")
    with pytest.raises(ptpin.URDFError, match="no movable joint"):
        ptpin.load_robot(p)


def test_lower_above_upper(tmp_path):
    p = one_joint_urdf(tmp_path / "r.urdf", lower=1.0, upper=-1.0)
    with pytest.raises(ptpin.URDFError, match=r"lower limit .* above upper limit"):
        ptpin.load_robot(p)


def test_missing_mesh_fails_only_for_visual_model(tmp_path):
    p = one_joint_urdf(tmp_path / "r.urdf", mesh="package://nowhere/wheel.stl")
    robot = ptpin.load_robot(p)  # dynamics load fine
    assert robot.nv == 1
    with pytest.raises(ptpin.MeshNotFoundError, match=r"wheel.stl"):
        _ = robot.visual_model


def test_unknown_locked_joint_and_pose():
    with pytest.raises(ptpin.UnknownNameError, match=r"joint to lock 'elbow'.*panda_joint1"):
        ptpin.load_robot("panda", lock_joints=["elbow"])
    with pytest.raises(ptpin.UnknownNameError, match=r"pose 'sitting'.*default"):
        ptpin.load_robot("panda", pose="sitting")


def test_package_meshes_resolve_next_to_a_user_urdf(tmp_path):
    pkg = tmp_path / "rotor_description"
    (pkg / "urdf").mkdir(parents=True)
    (pkg / "meshes").mkdir()
    (pkg / "meshes" / "tri.stl").write_text(
        "solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 0.1 0 0\nvertex 0 0.1 0\n"
        "endloop\nendfacet\nendsolid t\n"
    )
    urdf = one_joint_urdf(
        pkg / "urdf" / "rotor.urdf", mesh="package://rotor_description/meshes/tri.stl"
    )
    robot = ptpin.load_robot(urdf)
    assert len(robot.visual_model.geometryObjects) == 1
