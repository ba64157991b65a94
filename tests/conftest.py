"""Shared fixtures and small URDF builders for the tests."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

import ptpin

G = 9.81
M_ROD, L_HALF, D_ROD = 1.0, 0.25, 2.0
I_ROD = 4.0 / 3.0 * M_ROD * L_HALF**2


def one_joint_urdf(
    path: Path,
    *,
    axis: str = "0 0 1",
    joint_type: str = "revolute",
    lower: float = -3.0,
    upper: float = 3.0,
    effort: float = 10.0,
    damping: float = 0.0,
    friction: float = 0.0,
    izz: float = 0.1,
    mesh: str | None = None,
) -> Path:
    """A single rotor (inertia izz about z, COM on the axis) written to ``path``."""
    visual = f'<visual><geometry><mesh filename="{mesh}"/></geometry></visual>' if mesh else ""
    limit = (
        f'<limit lower="{lower}" upper="{upper}" effort="{effort}" velocity="5"/>'
        if joint_type != "continuous"
        else f'<limit effort="{effort}" velocity="5"/>'
    )
    path.write_text(
        f"""<?xml version="1.0"?>
<robot name="rotor">
  <link name="base"/>
  <link name="wheel">
    <inertial><origin xyz="0 0 0"/><mass value="1"/>
      <inertia ixx="{izz}" iyy="{izz}" izz="{izz}" ixy="0" ixz="0" iyz="0"/></inertial>
    {visual}
  </link>
  <joint name="j" type="{joint_type}">
    <parent link="base"/><child link="wheel"/><axis xyz="{axis}"/>
    {limit}
    <dynamics damping="{damping}" friction="{friction}"/>
  </joint>
</robot>
"""
    )
    return path


@pytest.fixture(scope="session")
def single_link() -> ptpin.Robot:
    return ptpin.load_robot("single_link")


def without_damping(robot: ptpin.Robot) -> ptpin.Robot:
    model = robot.model.copy()
    model.damping = np.zeros(model.nv)
    model.friction = np.zeros(model.nv)
    return dataclasses.replace(robot, model=model)


def rod_energy(theta: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """Independent energy of the paper's rod: kinetic + potential (theta from horizontal)."""
    return 0.5 * I_ROD * omega**2 + M_ROD * G * L_HALF * np.sin(theta)


@pytest.fixture(scope="session")
def kernel():
    """The compiled kernel (``ptpin.fast``), built at most once per test session, into
    the shared cache (``$PTPIN_CACHE``, default ``~/.cache/ptpin``); skips without a compiler."""
    from ptpin import fast

    if not fast.available():
        pytest.skip("needs g++ and cmeel-eigen (the fast extra)")
    return fast.build(verbose=True)
