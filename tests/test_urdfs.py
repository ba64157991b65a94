"""Issue 24: the URDFs people have. Bullet's static bases (mass 0, an inertia), every
robot of example-robot-data that Pinocchio loads, mimic joints listed before their
master, hostile inertials, and ``package:///abs/path`` meshes."""

from __future__ import annotations

import warnings
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import ptpin
from conftest import one_joint_urdf
from ptpin.robot import _world_fixed_links, example_robot_data_dir

DATA = Path(__file__).parent / "data"
BULLET = ["cartpole_bullet.urdf", "kuka_iiwa_bullet.urdf"]


def _load_quiet(path, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ptpin.URDFWarning)
        return ptpin.load_robot(path, **kw)


# ---- Bullet's convention: a static base of mass 0 with an inertia ---------------------
@pytest.mark.parametrize("name", BULLET)
def test_bullet_static_base_loads_with_one_note_and_tracks(name):
    path = DATA / name
    root_link = ET.parse(path).getroot().find("link")
    assert float(root_link.find("inertial/mass").get("value")) == 0.0  # the convention
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        robot = ptpin.load_robot(path)
    notes = [str(w.message) for w in caught]
    assert len(notes) == 1 and issubclass(caught[0].category, ptpin.URDFWarning)
    assert "\n" not in notes[0]
    assert f"links [{root_link.get('name')!r}] never move" in notes[0]
    # the dynamics are those of the same file with the base's inertial removed
    text = path.read_text()
    bare = ET.fromstring(text)
    bare.find("link").remove(bare.find("link/inertial"))
    plain = pin.buildModelFromXML(ET.tostring(bare, encoding="unicode"))
    rng = np.random.default_rng(0)
    for _ in range(3):
        q = pin.randomConfiguration(plain, -np.ones(plain.nq), np.ones(plain.nq))
        np.testing.assert_allclose(
            pin.crba(robot.model, robot.model.createData(), q),
            pin.crba(plain, plain.createData(), q),
            atol=1e-12,
        )
        v = rng.normal(size=plain.nv)
        np.testing.assert_allclose(
            pin.rnea(robot.model, robot.model.createData(), q, v, 0 * v),
            pin.rnea(plain, plain.createData(), q, v, 0 * v),
            atol=1e-12,
        )
    assert robot.total_mass == pytest.approx(sum(i.mass for i in plain.inertias))
    run = ptpin.run_tracking(robot, duration=1.2, initial_error=None)  # T = 1 s
    assert run.metrics["bound_violations"] == 0
    err = np.abs(robot.joint_error(run.result.q, run.result.q_ref))
    assert err[0].max() > 0.1 and err[-1].max() < 1e-3


def _mounted_urdf(path: Path, inertial: str, *, on_world: bool) -> Path:
    """A rotor with a 'mount' link fixed (through a second fixed link) to the world or
    to the moving wheel, whose inertial is ``inertial``."""
    parent = "base" if on_world else "wheel"
    path.write_text(
        f"""<?xml version="1.0"?>
<robot name="mounted">
  <link name="base"/>
  <link name="plate"/>
  <link name="mount"><inertial>{inertial}</inertial></link>
  <link name="wheel"><inertial><origin xyz="0.1 0 0"/><mass value="1"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="j" type="revolute"><parent link="base"/><child link="wheel"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="10" velocity="5"/></joint>
  <joint name="f1" type="fixed"><parent link="{parent}"/><child link="plate"/></joint>
  <joint name="f2" type="fixed"><parent link="plate"/><child link="mount"/></joint>
</robot>
"""
    )
    return path


HOSTILE = {
    "negative mass": (
        '<mass value="-2"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/>',
        r"link 'mount' of .* has mass '-2'; a mass must be finite and >= 0",
    ),
    "NaN mass": (
        '<mass value="nan"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/>',
        r"link 'mount' of .* has mass 'nan'",
    ),
    "NaN inertia": (
        '<mass value="1"/><inertia ixx="nan" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/>',
        r"link 'mount' of .* non-finite inertia \[\[nan",
    ),
    "non-PSD inertia": (
        '<mass value="1"/><inertia ixx="-1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/>',
        r"link 'mount' of .* principal moments \[-1\. +1\. +1\.\].*positive semi-definite",
    ),
    "missing inertia": (
        '<mass value="1"/>',
        r"link 'mount' of .* lacks ixx, iyy, izz, ixy, ixz, iyz; Pinocchio's parser would drop",
    ),
    "inertia missing ixy": (
        '<mass value="1"/><inertia ixx="1" iyy="1" izz="1" ixz="0" iyz="0"/>',
        r"link 'mount' of .* lacks ixy",
    ),
    "missing mass": (
        '<inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/>',
        r"link 'mount' of .* <inertial> without <mass value=\.\.\.>",
    ),
    "zero mass, an inertia": (
        '<mass value="0"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/>',
        None,  # on a moving link: kept (added to the wheel it is fixed to), with a note
    ),
}


@pytest.mark.parametrize("case", list(HOSTILE))
def test_a_link_fixed_to_the_world_is_accepted_whatever_its_inertial(tmp_path, case):
    path = _mounted_urdf(tmp_path / "m.urdf", HOSTILE[case][0], on_world=True)
    with pytest.warns(ptpin.URDFWarning, match=r"links \['mount'\] never move .* ignored"):
        robot = ptpin.load_robot(path)
    assert robot.nv == 1
    assert robot.total_mass == pytest.approx(1.0)  # the ignored data is nowhere
    m = pin.crba(robot.model, robot.model.createData(), np.zeros(1))[0, 0]
    assert m == pytest.approx(0.01 + 1.0 * 0.1**2)  # the wheel alone about its axis


@pytest.mark.parametrize("case", [c for c in HOSTILE if HOSTILE[c][1]])
def test_the_same_link_fixed_to_a_moving_one_is_refused_naming_it(tmp_path, case):
    path = _mounted_urdf(tmp_path / "m.urdf", HOSTILE[case][0], on_world=False)
    with pytest.raises(ptpin.URDFError, match=HOSTILE[case][1]):
        ptpin.load_robot(path)


def test_zero_mass_with_an_inertia_fixed_to_a_moving_body_is_kept(tmp_path):
    path = _mounted_urdf(tmp_path / "m.urdf", HOSTILE["zero mass, an inertia"][0], on_world=False)
    with pytest.warns(ptpin.URDFWarning, match=r"link 'mount' has zero mass but a non-zero"):
        robot = ptpin.load_robot(path)
    m = pin.crba(robot.model, robot.model.createData(), np.zeros(1))[0, 0]
    assert m == pytest.approx(0.01 + 0.1**2 + 1.0)  # the mount's izz = 1 turns with the wheel


def test_malformed_xml_names_the_file(tmp_path):
    p = tmp_path / "bad.urdf"
    p.write_text("<robot name='x'><link name='a'></robot>")
    with pytest.raises(ptpin.URDFError, match=rf"{p.name}.* not well-formed XML"):
        ptpin.load_robot(p)


# ---- every robot of example-robot-data ------------------------------------------------
def _erd_urdfs() -> list[Path]:
    try:
        return sorted(example_robot_data_dir().rglob("*.urdf"))
    except ptpin.PtpinError:  # pragma: no cover - the package is a test dependency
        return []


def _simulatable(model: pin.Model) -> bool:
    """Independent of ptpin's checks: Pinocchio's own model has a degree of freedom,
    every moving body a positive semi-definite rotational inertia, and M(q0) is
    positive definite (ABA can run)."""
    if model.nv == 0:
        return False
    for j in range(1, model.njoints):
        eig = np.linalg.eigvalsh(model.inertias[j].inertia)
        if eig[0] < -1e-9 * max(abs(eig).max(), 1e-300) - 1e-12:
            return False
    M = pin.crba(model, model.createData(), pin.neutral(model))
    eig = np.linalg.eigvalsh(0.5 * (M + M.T))
    return bool(eig[0] > 1e-12 * eig[-1])


def test_example_robot_data_ships_the_robots_this_test_is_about():
    names = {p.name for p in _erd_urdfs()}
    assert {"talos_full_v2.urdf", "panda.urdf", "romeo.urdf", "bolt.urdf"} <= names
    assert len(names) > 50


@pytest.mark.parametrize("urdf", _erd_urdfs(), ids=lambda p: str(p.relative_to(p.parents[2])))
def test_every_example_robot_data_urdf_pinocchio_can_load_loads(urdf):
    try:
        plain = pin.buildModelFromUrdf(str(urdf))
    except (ValueError, RuntimeError) as exc:
        with pytest.raises(ptpin.URDFError, match=r"could not be parsed") as info:
            ptpin.load_robot(urdf)
        assert str(urdf) in str(info.value) and str(exc)[:30] in str(info.value)
        return
    fixed = {f.name for f in plain.frames if f.type == pin.FrameType.BODY and f.parentJoint == 0}
    assert _world_fixed_links(ET.parse(urdf).getroot()) == fixed  # what Pinocchio merges
    if not _simulatable(plain):
        with pytest.raises(ptpin.URDFError, match=r"no movable joint|positive|mass") as info:
            ptpin.load_robot(urdf)
        assert str(urdf) in str(info.value)
        return
    robot = _load_quiet(urdf, lock_joints=())
    assert robot.nv == plain.nv - len(robot.mimic_joints)
    assert set(robot.model.names) == set(plain.names)


def test_the_unsimulatable_example_robot_data_files_say_why_and_how():
    erd = example_robot_data_dir()
    # iCub: neck_yaw and neck_roll line up at q = 0, so M(q0) is singular there
    with pytest.raises(
        ptpin.URDFError, match=r"not positive definite .*\['neck_yaw', 'neck_roll'\]"
    ):
        ptpin.load_robot(erd / "icub_description/robots/icub.urdf")
    # Romeo's hands have no mass at all: the message says to lock them, and that works
    romeo = erd / "romeo_description/urdf/romeo.urdf"
    with pytest.raises(ptpin.URDFError, match=r"moved by joint 'LHand'.*lock_joints=\['LHand'\]"):
        ptpin.load_robot(romeo)
    robot = _load_quiet(romeo, lock_joints=["LHand", "RHand"])
    assert robot.mimic_joints == () and "LFinger12" in robot.locked_joints
    # romeo_laas_small: a moving link's inertia has a negative principal moment
    with pytest.raises(
        ptpin.URDFError, match=r"link 'LHipPitch_link' .* principal moments \[-0\.0027"
    ):
        ptpin.load_robot(erd / "romeo_description/urdf/romeo_laas_small.urdf")


# ---- mimic joints Pinocchio visits before their master --------------------------------
def test_talos_full_v2_loads_with_its_gripper_mimic_joints_honoured():
    urdf = example_robot_data_dir() / "talos_data/robots/talos_full_v2.urdf"
    with pytest.raises(ValueError, match="mimic joint is not in the kinematic tree"):
        pin.buildModelFromUrdf(str(urdf), mimic=True)  # Pinocchio alone cannot
    robot = ptpin.load_robot(urdf)
    plain = pin.buildModelFromUrdf(str(urdf))
    assert len(robot.mimic_joints) == 12 and robot.nv == plain.nv - 12
    assert robot.mimic_relations["gripper_left_fingertip_1_joint"] == (
        "gripper_left_joint",
        -1.0,
        0.0,
    )
    _assert_mimic_kinematics(robot, plain)


def _assert_mimic_kinematics(robot: ptpin.Robot, plain: pin.Model) -> None:
    """Every frame of ``robot`` at a random q is where the plain model puts it with each
    mimic joint at multiplier * q_master + offset."""
    model = robot.model
    q = pin.randomConfiguration(model, -0.5 * np.ones(model.nq), 0.5 * np.ones(model.nq))
    angle = {}
    for j in range(1, model.njoints):
        if model.joints[j].nq == 1:
            angle[model.names[j]] = q[model.joints[j].idx_q]
    for name, (master, mult, offset) in robot.mimic_relations.items():
        angle[name] = mult * angle[master] + offset
    qp = pin.neutral(plain)
    for j in range(1, plain.njoints):
        if plain.joints[j].nq == 1:
            qp[plain.joints[j].idx_q] = angle[plain.names[j]]
    data, pdata = model.createData(), plain.createData()
    pin.framesForwardKinematics(model, data, q)
    pin.framesForwardKinematics(plain, pdata, qp)
    for f in plain.frames:
        a = data.oMf[model.getFrameId(f.name, f.type)]
        b = pdata.oMf[plain.getFrameId(f.name, f.type)]
        np.testing.assert_allclose(a.homogeneous, b.homogeneous, atol=1e-9, err_msg=f.name)


def _sibling_mimic_urdf(path: Path, master: str = "b_leader") -> Path:
    """Two fingers on one palm; 'a_follower' (listed first by name) mimics ``master``."""
    body = '<inertial><origin xyz="0.05 0 0"/><mass value="0.2"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>'
    path.write_text(
        f"""<?xml version="1.0"?>
<robot name="hand">
  <link name="base"/>
  <link name="palm">{body}</link><link name="f1">{body}</link><link name="f2">{body}</link>
  <joint name="wrist" type="revolute"><parent link="base"/><child link="palm"/>
    <axis xyz="0 0 1"/><limit lower="-2" upper="2" effort="10" velocity="5"/></joint>
  <joint name="a_follower" type="revolute"><parent link="palm"/><child link="f1"/>
    <origin xyz="0.1 0.02 0"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="10" velocity="5"/>
    <mimic joint="{master}" multiplier="-0.5" offset="0.1"/></joint>
  <joint name="b_leader" type="revolute"><parent link="palm"/><child link="f2"/>
    <origin xyz="0.1 -0.02 0"/><axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" effort="10" velocity="5"/></joint>
</robot>
"""
    )
    return path


def test_a_mimic_joint_sorted_before_its_master_is_honoured(tmp_path):
    path = _sibling_mimic_urdf(tmp_path / "hand.urdf")
    with pytest.raises(ValueError, match="mimic joint is not in the kinematic tree"):
        pin.buildModelFromUrdf(str(path), mimic=True)
    robot = ptpin.load_robot(path)
    assert robot.nv == 2 and robot.mimic_joints == ("a_follower",)
    assert robot.joint_names == ("wrist", "b_leader")  # names kept, no rename left over
    assert robot.mimic_relations == {"a_follower": ("b_leader", -0.5, 0.1)}
    _assert_mimic_kinematics(robot, pin.buildModelFromUrdf(str(path)))
    assert robot.locked_positions == {}  # the full model rebuilds the same way
    locked = ptpin.load_robot(path, lock_joints=["b_leader"])
    assert locked.nv == 1 and set(locked.locked_joints) == {"b_leader", "a_follower"}
    assert locked.locked_positions["a_follower"] == pytest.approx(0.1)


def test_a_mimic_tag_naming_no_joint_is_an_independent_joint_with_a_note(tmp_path):
    path = _sibling_mimic_urdf(tmp_path / "hand.urdf", master="index_q1")
    with pytest.warns(
        ptpin.URDFWarning, match=r"'a_follower' mimics 'index_q1', which is no joint"
    ):
        robot = ptpin.load_robot(path)
    assert robot.nv == 3 and robot.mimic_joints == ()


# ---- package:/// meshes ---------------------------------------------------------------
TRI = "solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 0.1 0 0\nvertex 0 0.1 0\nendloop\nendfacet\nendsolid t\n"


def test_package_uri_of_an_absolute_path_resolves_as_pinocchio_does(tmp_path):
    mesh = tmp_path / "elsewhere" / "tri.stl"
    mesh.parent.mkdir()
    mesh.write_text(TRI)
    deep = tmp_path / "a" / "b" / "c" / "d" / "e"  # "/" is not among the URDF's parents
    deep.mkdir(parents=True)
    urdf = one_joint_urdf(deep / "r.urdf", mesh=f"package://{mesh}")
    assert f"package:///{str(mesh).lstrip('/')}" in urdf.read_text()
    # Pinocchio joins folder + "/" + "/abs/path": found through "/" only
    model = pin.buildModelFromUrdf(str(urdf))
    with pytest.raises(ValueError, match="could not be found"):
        pin.buildGeomFromUrdf(model, str(urdf), pin.GeometryType.VISUAL, None, [str(deep)])
    geom = pin.buildGeomFromUrdf(model, str(urdf), pin.GeometryType.VISUAL, None, ["/"])
    assert Path(geom.geometryObjects[0].meshPath).resolve() == mesh
    robot = ptpin.load_robot(urdf)
    visual = robot.visual_model
    assert len(visual.geometryObjects) == 1
    assert Path(visual.geometryObjects[0].meshPath).resolve() == mesh
    assert robot.package_dirs == tuple(str(p) for p in list(urdf.resolve().parents)[:4])


def test_package_uri_of_a_missing_absolute_path_is_a_mesh_not_found_error(tmp_path):
    urdf = one_joint_urdf(tmp_path / "r.urdf", mesh=f"package://{tmp_path}/none.stl")
    robot = ptpin.load_robot(urdf)
    with pytest.raises(ptpin.MeshNotFoundError, match=r"mesh 'package:///.*none\.stl' of"):
        _ = robot.visual_model


def test_example_robot_data_package_uris_resolve_from_a_urdf_loaded_by_path():
    # talos_full_v2 names its meshes package:///example-robot-data/robots/...: Pinocchio
    # finds them under share/ (folder + "/" + "/example-robot-data/..."), five levels up
    urdf = example_robot_data_dir() / "talos_data/robots/talos_full_v2.urdf"
    assert "package:///example-robot-data/robots/" in urdf.read_text()
    robot = _load_quiet(urdf)
    geom = robot.collision_model  # no MeshNotFoundError, no capsules
    plain = pin.buildModelFromUrdf(str(urdf))
    share = str(example_robot_data_dir().parents[1])
    ref = pin.buildGeomFromUrdf(plain, str(urdf), pin.GeometryType.COLLISION, None, [share])
    assert [o.name for o in geom.geometryObjects] == [o.name for o in ref.geometryObjects]
    assert [o.meshPath for o in geom.geometryObjects] == [o.meshPath for o in ref.geometryObjects]
    # placed alike by the reordered mimic model and by Pinocchio's plain one (at q = 0)
    data, gdata = robot.model.createData(), geom.createData()
    pin.updateGeometryPlacements(robot.model, data, geom, gdata, pin.neutral(robot.model))
    pdata, rdata = plain.createData(), ref.createData()
    pin.updateGeometryPlacements(plain, pdata, ref, rdata, pin.neutral(plain))
    for a, b in zip(gdata.oMg, rdata.oMg, strict=True):
        np.testing.assert_allclose(a.homogeneous, b.homogeneous, atol=1e-12)


def test_the_command_line_prints_the_note_as_one_line(tmp_path):
    import subprocess
    import sys

    cmd = [sys.executable, "-m", "ptpin", "simulate", "--robot", str(DATA / BULLET[0])]
    cmd += ["--duration", "0.01", "--quiet", "--out", str(tmp_path / "run")]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    notes = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(notes) == 1 and notes[0].startswith("ptpin: warning: URDF ")
    assert "links ['slideBar'] never move" in notes[0]
