"""Issue 10: nothing lost, nothing overwritten, every bad input a typed error."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import ptpin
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
        'ixx="0.01" iyy="0.01" izz="0.05"',  # izz > ixx + iyy: no rigid body
        'ixx="0.01" iyy="nan" izz="0.01"',
    ],
)
def test_inertia_not_physical_is_refused(tmp_path, inertia):
    with pytest.raises(ptpin.URDFError, match=r"link 'l0' .* inertia"):
        ptpin.load_robot(chain_urdf(tmp_path / "c.urdf", inertia=inertia))


def test_a_thin_rod_with_zero_axial_inertia_still_loads():
    assert ptpin.load_robot("single_link").nv == 1  # the paper's rod: ixx = 0


def test_mimic_joint_is_refused_unless_locked(tmp_path):
    path = chain_urdf(tmp_path / "c.urdf", mimic=True)
    with pytest.raises(ptpin.URDFError, match=r"joint 'elbow' .* mimics 'shoulder'; .*lock it"):
        ptpin.load_robot(path)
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
    # generic labels keep the positional mapping
    g = tmp_path / "g.csv"
    g.write_text("t,q1,q2\n0,1,2\n1,1,2\n")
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


def _unused() -> None:  # keep imports used by later sections
    _ = (math, np)
