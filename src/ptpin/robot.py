"""Robots: a Pinocchio model with the per-joint data a tracking controller needs.

:func:`load_robot` takes a URDF path, one of ptpin's own robots
(``single_link``, ``planar_2dof``), or a robot of the ``example-robot-data``
package by name (``panda``, ``ur5``, ``xarm7``...). That package (6.x) ships
only files: the URDF, SRDF and meshes are found in its installation prefix
(``share/example-robot-data/robots``) and the prefix's ``share`` folder is
passed as a ``package_dirs`` entry so that ``package://`` mesh paths resolve.

Joint data are exposed per velocity coordinate (size ``nv``). Continuous
joints (Pinocchio's ``RUB`` joints, nq = 2, nv = 1) have no angle limit:
Pinocchio stores bounds on their cos/sin coordinates, which ptpin reports as
``-inf``/``+inf``. URDF limits of 0 effort or 0 velocity mean "not given" and
are reported as ``inf``; a revolute joint with ``lower == upper`` likewise.

Mimic joints (URDF ``<mimic joint= multiplier= offset=>``, e.g. a gripper's
second finger) are honoured with Pinocchio's own support
(``buildModelFromUrdf(path, mimic=True)``): a mimic joint is no degree of
freedom (nq = nv = 0), its angle is multiplier * q_master + offset in the
kinematics, and CRBA / RNEA include its inertia through the constraint
Jacobian. Pinocchio's ABA does not accept mimic joints, so the forward
dynamics of such a model is M(q)^-1 (tau - C v - G) from CRBA and RNEA
(:func:`forward_dynamics`). What Pinocchio's parser drops is mapped onto the
master joint by hand (:func:`_fold_mimic_dynamics`): the mimic joint's
damping d and friction f add m² d and |m| f to the master's, and its
position range, divided through q = m q_master + c, narrows the master's.
Locking a master locks its mimic joints too.
"""

from __future__ import annotations

import os
import sys
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from .errors import (
    ConfigurationError,
    MeshNotFoundError,
    RobotNotFoundError,
    UnknownNameError,
    URDFError,
    URDFNotFoundError,
    URDFWarning,
)

__all__ = [
    "Robot",
    "RobotInfo",
    "available_robots",
    "describe",
    "example_robot_data_dir",
    "forward_dynamics",
    "has_mimic",
    "load_robot",
]


@dataclass(frozen=True)
class RobotInfo:
    """Where a named robot's files are, relative to its data folder.

    Attributes:
        urdf: URDF path relative to the data folder.
        srdf: SRDF path (reference poses), or ``None``.
        pose: Name of the SRDF reference pose to start from, or ``None``.
        lock: Joints locked by default (e.g. a gripper's fingers).
        source: ``"ptpin"`` or ``"example-robot-data"``.
        description: One line for ``ptpin robots``.
    """

    urdf: str
    srdf: str | None = None
    pose: str | None = None
    lock: tuple[str, ...] = ()
    source: str = "example-robot-data"
    description: str = ""


_OWN_ROBOTS: dict[str, RobotInfo] = {
    "single_link": RobotInfo(
        "single_link.urdf", source="ptpin", description="the paper's Section 4 plant (1 DOF)"
    ),
    "planar_2dof": RobotInfo(
        "planar_2dof.urdf", source="ptpin", description="planar two-link arm, as in Figure 1"
    ),
}

_ERD_ROBOTS: dict[str, RobotInfo] = {
    "panda": RobotInfo(
        "panda_description/urdf/panda.urdf",
        "panda_description/srdf/panda.srdf",
        "default",
        ("panda_finger_joint1", "panda_finger_joint2"),
        description="Franka Emika Panda, fingers locked",
    ),
    "ur3": RobotInfo("ur_description/urdf/ur3_robot.urdf", description="Universal Robots UR3"),
    "ur5": RobotInfo("ur_description/urdf/ur5_robot.urdf", description="Universal Robots UR5"),
    "ur10": RobotInfo("ur_description/urdf/ur10_robot.urdf", description="Universal Robots UR10"),
    "xarm7": RobotInfo(
        "xarm_description/urdf/xarm7.urdf",
        "xarm_description/srdf/xarm7.srdf",
        "home",
        description="UFactory xArm7 (URDF damping and friction)",
    ),
    "z1": RobotInfo(
        "z1_description/urdf/z1.urdf",
        "z1_description/srdf/z1.srdf",
        "home",
        ("jointGripper",),
        description="Unitree Z1 arm, gripper locked",
    ),
    "so100": RobotInfo("so_arm_description/urdf/so100.urdf", description="SO-100 arm"),
    "so101": RobotInfo("so_arm_description/urdf/so101.urdf", description="SO-101 arm"),
    "kinova": RobotInfo(
        "kinova_description/robots/kinova.urdf",
        "kinova_description/srdf/kinova.srdf",
        "arm_up",
        description="Kinova arm (continuous joints)",
    ),
    "talos_arm": RobotInfo(
        "talos_data/robots/talos_left_arm.urdf",
        "talos_data/srdf/talos.srdf",
        "half_sitting",
        ("gripper_left_joint",),
        description="TALOS left arm, gripper locked",
    ),
    "finger_edu": RobotInfo(
        "finger_edu_description/robots/finger_edu.urdf",
        "finger_edu_description/srdf/finger_edu.srdf",
        "hanging",
        description="TriFinger-edu finger",
    ),
    "asr_twodof": RobotInfo(
        "asr_twodof_description/urdf/TwoDofs.urdf", description="two-DOF planar arm"
    ),
    "double_pendulum": RobotInfo(
        "double_pendulum_description/urdf/double_pendulum.urdf", description="double pendulum"
    ),
    "double_pendulum_continuous": RobotInfo(
        "double_pendulum_description/urdf/double_pendulum_continuous.urdf",
        description="double pendulum, continuous joints",
    ),
    "double_pendulum_simple": RobotInfo(
        "double_pendulum_description/urdf/double_pendulum_simple.urdf",
        description="double pendulum, simple geometry",
    ),
    "baxter": RobotInfo(
        "baxter_description/urdf/baxter.urdf",
        "baxter_description/srdf/baxter_manipulation.srdf",
        "neutral",
        (
            "l_gripper_l_finger_joint",
            "l_gripper_r_finger_joint",
            "r_gripper_l_finger_joint",
            "r_gripper_r_finger_joint",
        ),
        description="Rethink Baxter (both arms, head), grippers locked",
    ),
    "g1": RobotInfo(
        "g1_description/urdf/g1_29dof_rev_1_0.urdf",
        description="Unitree G1 humanoid, 29 DOF, base fixed",
    ),
}


def example_robot_data_dir() -> Path:
    """The ``robots`` folder of the installed ``example-robot-data`` package.

    Raises:
        RobotNotFoundError: The package's data cannot be found.
    """
    env = os.environ.get("EXAMPLE_ROBOT_DATA_DIR")
    candidates = [Path(env)] if env else []
    for prefix in {sys.prefix, sys.base_prefix}:
        base = Path(prefix)
        candidates += [base / "share/example-robot-data/robots"]
        candidates += sorted(
            base.glob("lib/python3*/site-packages/cmeel.prefix/share/example-robot-data/robots")
        )
    for entry in sys.path:
        candidates.append(Path(entry) / "cmeel.prefix/share/example-robot-data/robots")
    for c in candidates:
        if c.is_dir():
            return c
    raise RobotNotFoundError("example-robot-data folder", "robots", ["install example-robot-data"])


def _own_robots_dir() -> Path:
    installed = Path(__file__).parent / "robots"
    if installed.is_dir():
        return installed
    checkout = Path(__file__).resolve().parents[2] / "robots"
    if checkout.is_dir():
        return checkout
    raise RobotNotFoundError("ptpin robots folder", "robots", [str(installed), str(checkout)])


def available_robots() -> dict[str, RobotInfo]:
    """All robots :func:`load_robot` accepts by name, ptpin's own first."""
    return {**_OWN_ROBOTS, **_ERD_ROBOTS}


def _finite_or_inf(x: np.ndarray, *, zero_means_none: bool) -> np.ndarray:
    out = np.asarray(x, dtype=float).copy()
    out[~np.isfinite(out) | (np.abs(out) > 1e10)] = np.inf
    if zero_means_none:
        out[out <= 0.0] = np.inf
    return out


@dataclass(eq=False)
class Robot:
    """A loaded robot: Pinocchio model plus per-joint limits and passive dynamics.

    Build it with :func:`load_robot`. All per-joint arrays have size ``nv``.

    Attributes:
        name: Robot name (the registry name or the URDF file stem).
        model: Pinocchio model (joints locked already removed).
        urdf_path: URDF file the model was built from.
        package_dirs: Folders searched for ``package://`` mesh paths.
        q0: Start configuration (SRDF reference pose, or neutral) [nq].
        locked_joints: Names of the joints removed by locking.
        srdf_path: SRDF file, if any.
        mimic_joints: Names of the mimic joints the model honours (no DOF of their own).
        mimic_relations: mimic joint -> (master, multiplier, offset): q = m q_master + c.
    """

    name: str
    model: pin.Model
    urdf_path: Path
    package_dirs: tuple[str, ...]
    q0: np.ndarray
    locked_joints: tuple[str, ...] = ()
    srdf_path: Path | None = None
    _locked_ids: tuple[int, ...] = field(default=(), repr=False)
    _full_q_ref: np.ndarray | None = field(default=None, repr=False)
    mimic_joints: tuple[str, ...] = ()
    mimic_relations: dict[str, tuple[str, float, float]] = field(default_factory=dict, repr=False)
    _urdf_has_mimic: bool = field(default=False, repr=False)
    _urdf_mimics: dict[str, tuple[str, float, float]] = field(default_factory=dict, repr=False)

    # --- sizes and names -------------------------------------------------
    @property
    def nq(self) -> int:
        """Configuration size."""
        return int(self.model.nq)

    @property
    def nv(self) -> int:
        """Velocity size (number of joint degrees of freedom)."""
        return int(self.model.nv)

    @cached_property
    def joint_names(self) -> tuple[str, ...]:
        """One name per velocity coordinate (a joint of nv = k appears k times)."""
        names: list[str] = []
        for jid in range(1, self.model.njoints):
            names += [self.model.names[jid]] * self.model.joints[jid].nv
        return tuple(names)

    @cached_property
    def continuous(self) -> np.ndarray:
        """Boolean mask [nv]: velocity coordinates of continuous (unbounded) joints."""
        mask = np.zeros(self.nv, dtype=bool)
        for jid in range(1, self.model.njoints):
            j = self.model.joints[jid]
            if j.nq == 2 and j.nv == 1:
                mask[j.idx_v] = True
        return mask

    @cached_property
    def prismatic(self) -> np.ndarray:
        """Boolean mask [nv]: velocity coordinates of prismatic (sliding) joints."""
        mask = np.zeros(self.nv, dtype=bool)
        for jid in range(1, self.model.njoints):
            j = self.model.joints[jid]
            kind = j.shortname()
            if j.nv == 1 and kind.startswith("JointModelP") and "Planar" not in kind:
                mask[j.idx_v] = True
        return mask

    @cached_property
    def joint_units(self) -> tuple[tuple[str, str, str], ...]:
        """Per velocity coordinate, the (position, velocity, effort) units:
        ("rad", "rad/s", "N·m"), or ("m", "m/s", "N") for a prismatic joint."""
        return tuple(("m", "m/s", "N") if p else ("rad", "rad/s", "N·m") for p in self.prismatic)

    @cached_property
    def one_dof(self) -> bool:
        """True when every joint has nv = 1 (revolute, prismatic or continuous;
        mimic joints, with nv = 0, follow their master)."""
        return all(self.model.joints[j].nv in (0, 1) for j in range(1, self.model.njoints))

    # --- limits ----------------------------------------------------------
    @cached_property
    def position_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) joint position limits [rad or m], ``inf`` where none."""
        lo = np.full(self.nv, -np.inf)
        hi = np.full(self.nv, np.inf)
        for jid in range(1, self.model.njoints):
            j = self.model.joints[jid]
            if j.nq != j.nv:
                continue  # continuous, spherical, free-flyer: no angle limits
            lq = self.model.lowerPositionLimit[j.idx_q : j.idx_q + j.nq]
            uq = self.model.upperPositionLimit[j.idx_q : j.idx_q + j.nq]
            given = (uq > lq) & (np.abs(lq) < 1e10) & (np.abs(uq) < 1e10)
            lo[j.idx_v : j.idx_v + j.nv] = np.where(given, lq, -np.inf)
            hi[j.idx_v : j.idx_v + j.nv] = np.where(given, uq, np.inf)
        return lo, hi

    @cached_property
    def velocity_limit(self) -> np.ndarray:
        """Joint speed limits [rad/s or m/s], ``inf`` where the URDF gives none."""
        return _finite_or_inf(self.model.velocityLimit, zero_means_none=True)

    @cached_property
    def effort_limit(self) -> np.ndarray:
        """Joint effort limits [N·m or N], ``inf`` where the URDF gives none."""
        return _finite_or_inf(self.model.effortLimit, zero_means_none=True)

    @property
    def damping(self) -> np.ndarray:
        """URDF viscous damping per joint [N·m·s/rad]."""
        return np.asarray(self.model.damping, dtype=float).copy()

    @property
    def friction(self) -> np.ndarray:
        """URDF Coulomb (dry) friction per joint [N·m]."""
        return np.asarray(self.model.friction, dtype=float).copy()

    @property
    def armature(self) -> np.ndarray:
        """Rotor inertia added to each joint's diagonal of M [kg·m²]."""
        return np.asarray(self.model.armature, dtype=float).copy()

    @property
    def total_mass(self) -> float:
        """Sum of the link masses [kg]."""
        return float(sum(inertia.mass for inertia in self.model.inertias))

    # --- joint coordinates -------------------------------------------------
    def joint_positions(self, q: np.ndarray) -> np.ndarray:
        """Joint angles [nv] of a configuration [nq] (or a batch, (B, nq) -> (B, nv));
        continuous joints in (-pi, pi].

        Only for robots whose joints all have nv = 1 (see :attr:`one_dof`).
        """
        self._require_one_dof()
        return self._to_angles(np.asarray(q, dtype=float))

    def configuration(self, theta: np.ndarray) -> np.ndarray:
        """The configuration [nq] for joint angles ``theta`` [nv] (inverse of
        :meth:`joint_positions`)."""
        self._require_one_dof()
        theta = np.asarray(theta, dtype=float)
        if theta.shape != (self.nv,):
            raise ConfigurationError(
                f"joint positions must have shape ({self.nv},), got {theta.shape}"
            )
        q = np.empty(self.nq)
        q[self._q_lin] = theta[~self.continuous]
        q[self._q_cos] = np.cos(theta[self.continuous])
        q[self._q_sin] = np.sin(theta[self.continuous])
        return q

    def joint_error(self, q: np.ndarray, theta_ref: np.ndarray) -> np.ndarray:
        """Position error q - q_ref per joint [nv] (or (B, nv) for a batch), wrapped
        to (-pi, pi] on continuous joints.

        Equals ``pin.difference(model, configuration(theta_ref), q)`` for robots
        of 1-DOF joints, without building the reference configuration.
        """
        if not self._has_continuous:
            return q - theta_ref
        e = self._to_angles(np.asarray(q, dtype=float)) - theta_ref
        c = self.continuous
        e[..., c] = np.remainder(e[..., c] + np.pi, 2 * np.pi) - np.pi
        return e

    @cached_property
    def _has_continuous(self) -> bool:
        return bool(self.continuous.any())

    @cached_property
    def _q_lin(self) -> np.ndarray:
        return self._q_indices()[0]

    @cached_property
    def _q_cos(self) -> np.ndarray:
        return self._q_indices()[1]

    @cached_property
    def _q_sin(self) -> np.ndarray:
        return self._q_indices()[1] + 1

    def _q_indices(self) -> tuple[np.ndarray, np.ndarray]:
        lin, cos = [], []
        for jid in range(1, self.model.njoints):
            j = self.model.joints[jid]
            if j.nq > 0:  # mimic joints have no coordinate of their own
                (cos if j.nq == 2 else lin).append(j.idx_q)
        return np.array(lin, dtype=int), np.array(cos, dtype=int)

    def _to_angles(self, q: np.ndarray) -> np.ndarray:
        if not self._has_continuous:
            return q.copy()
        theta = np.empty((*q.shape[:-1], self.nv))
        theta[..., ~self.continuous] = q[..., self._q_lin]
        theta[..., self.continuous] = np.arctan2(q[..., self._q_sin], q[..., self._q_cos])
        return theta

    # public views of the coordinate layout (for batch integration and compiled code)
    @property
    def has_continuous(self) -> bool:
        """Whether some joint is continuous (nq = 2, nv = 1: (cos, sin) in q)."""
        return self._has_continuous

    @property
    def q_linear(self) -> np.ndarray:
        """Indices in q of the revolute and prismatic joints' coordinates."""
        return self._q_lin

    @property
    def q_cos(self) -> np.ndarray:
        """Indices in q of the continuous joints' cos coordinate."""
        return self._q_cos

    @property
    def q_sin(self) -> np.ndarray:
        """Indices in q of the continuous joints' sin coordinate."""
        return self._q_sin

    def require_one_dof(self) -> None:
        """Refuse (ConfigurationError) a robot with joints of more than one DOF."""
        self._require_one_dof()

    def _require_one_dof(self) -> None:
        if not self.one_dof:
            raise ConfigurationError(
                f"robot {self.name!r} has joints with more than one DOF; joint-space "
                "tracking needs revolute, prismatic or continuous joints only"
            )

    @cached_property
    def locked_positions(self) -> dict[str, float]:
        """Locked joint -> the position it is locked at [rad or m] (1-DOF joints;
        a continuous joint's angle)."""
        if not self._locked_ids:
            return {}
        full = _build_model(self.urdf_path, self._urdf_has_mimic)
        assert self._full_q_ref is not None
        out = {}
        for jid in self._locked_ids:
            j = full.joints[jid]
            x = self._full_q_ref[j.idx_q : j.idx_q + j.nq]
            if j.nq == 1:
                out[str(full.names[jid])] = float(x[0])
            elif j.nq == 2 and j.nv == 1:
                out[str(full.names[jid])] = float(np.arctan2(x[1], x[0]))
        for name, (master, mult, offset) in self._urdf_mimics.items():
            if name in self.locked_joints and master in out:  # a locked mimic follows its master
                out[name] = mult * out[master] + offset
        return out

    # --- geometry (loaded on first use) ---------------------------------------
    @cached_property
    def visual_model(self) -> pin.GeometryModel:
        """Visual geometry (meshes), loaded on first use.

        Raises:
            MeshNotFoundError: A mesh file cannot be found in :attr:`package_dirs`.
        """
        return self._geometry(pin.GeometryType.VISUAL)

    @cached_property
    def collision_model(self) -> pin.GeometryModel:
        """Collision geometry, loaded on first use (see :attr:`visual_model`)."""
        return self._geometry(pin.GeometryType.COLLISION)

    def _geometry(self, kind: pin.GeometryType) -> pin.GeometryModel:
        dirs = _mesh_dirs(self.urdf_path, self.package_dirs)
        _check_meshes(self.urdf_path, dirs)
        full = _build_model(self.urdf_path, self._urdf_has_mimic)
        try:
            geom = pin.buildGeomFromUrdf(full, str(self.urdf_path), kind, None, dirs)
        except (ValueError, RuntimeError) as exc:
            raise MeshNotFoundError(f"cannot load geometry of {self.urdf_path}: {exc}") from exc
        if self._locked_ids:
            assert self._full_q_ref is not None
            _, geom = pin.buildReducedModel(full, geom, list(self._locked_ids), self._full_q_ref)
        return geom

    def __repr__(self) -> str:
        return f"Robot({self.name!r}, nq={self.nq}, nv={self.nv}, urdf={str(self.urdf_path)!r})"


def _mesh_paths(urdf: Path) -> list[str]:
    try:
        root = ET.parse(urdf).getroot()
    except ET.ParseError:
        return []
    return [m.attrib["filename"] for m in root.iter("mesh") if "filename" in m.attrib]


def _mesh_dirs(urdf: Path, package_dirs: Sequence[str]) -> list[str]:
    """The folders Pinocchio is given to resolve the URDF's meshes: ``package_dirs``,
    then, when a mesh is named ``package:///path``, every folder above the URDF and
    ``/`` last. Pinocchio joins ``folder + "/" + "/path"``: ``package:///a/b.stl`` is
    ``a/b.stl`` under some folder (example-robot-data writes
    ``package:///example-robot-data/robots/...``, found under its ``share``), or the
    absolute path ``/a/b.stl`` (found through ``/``)."""
    dirs = list(package_dirs)
    if any(f.startswith("package:///") for f in _mesh_paths(urdf)):
        dirs += [str(p) for p in urdf.resolve().parents if str(p) not in dirs]
    return dirs


def _ros_paths() -> list[str]:
    """The folders Pinocchio adds to every mesh search: ``ROS_PACKAGE_PATH``'s, and
    ``share`` of each ``AMENT_PREFIX_PATH`` entry (its ``rosPaths()``)."""
    out = []
    for var, suffix in (("ROS_PACKAGE_PATH", ""), ("AMENT_PREFIX_PATH", "/share")):
        out += [p + suffix for p in os.environ.get(var, "").split(os.pathsep) if p]
    return out


def _resolve_mesh(filename: str, package_dirs: Sequence[str]) -> Path | None:
    """The file Pinocchio reads for a mesh ``filename``, as its ``retrieveResourcePath``
    resolves it: ``package://`` and ``model://`` paths (and relative ones) are
    ``folder + "/" + path`` for the first folder where that exists, ``file://`` and
    absolute paths are taken as they are; ``None`` when nothing exists."""
    scheme, sep, rest = filename.partition("://")
    if sep and scheme == "file":
        return Path(rest) if Path(rest).is_file() else None
    if sep and scheme not in ("package", "model"):
        return None  # Pinocchio refuses other schemes
    if sep or not Path(filename).is_absolute():
        rel = rest if sep else filename
        return next(
            (Path(d + "/" + rel) for d in package_dirs if Path(d + "/" + rel).is_file()), None
        )
    return Path(filename) if Path(filename).is_file() else None


def _check_meshes(urdf: Path, package_dirs: Sequence[str]) -> None:
    for filename in _mesh_paths(urdf):
        if _resolve_mesh(filename, [*package_dirs, *_ros_paths()]) is None:
            raise MeshNotFoundError(
                f"mesh {filename!r} of {urdf} not found; searched package_dirs={list(package_dirs)}"
            )


def _resolve_source(
    source: str | os.PathLike[str],
) -> tuple[str, Path, Path | None, RobotInfo | None, list[str]]:
    text = os.fspath(source)
    registry = available_robots()
    if text in registry:
        info = registry[text]
        if info.source == "ptpin":
            base = _own_robots_dir()
            dirs = [str(base)]
        else:
            base = example_robot_data_dir()
            dirs = [str(base.parents[1]), str(base.parent)]  # share/ and share/example-robot-data
        srdf = base / info.srdf if info.srdf else None
        return text, base / info.urdf, srdf, info, dirs
    path = Path(text).expanduser()
    looks_like_path = path.suffix.lower() in {".urdf", ".xml"} or os.sep in text
    if not looks_like_path:
        raise RobotNotFoundError("robot", text, [*registry, "<path to a .urdf file>"])
    if not path.is_file():
        raise URDFNotFoundError(f"URDF file {str(path)!r} does not exist")
    # package://NAME/... resolves against a folder holding NAME: try the URDF's
    # folder and its ancestors (robot_description/urdf/robot.urdf is the usual layout)
    parents = [str(p) for p in list(path.resolve().parents)[:4]]
    return path.stem, path.resolve(), None, None, parents


def load_robot(
    source: str | os.PathLike[str],
    *,
    lock_joints: Sequence[str] | None = None,
    pose: str | None = None,
    srdf: str | os.PathLike[str] | None = None,
    package_dirs: Sequence[str | os.PathLike[str]] = (),
) -> Robot:
    """Load a robot from a URDF path or by name.

    Args:
        source: A URDF file path, one of ptpin's robots (``single_link``,
            ``planar_2dof``) or an ``example-robot-data`` robot name (see
            :func:`available_robots`).
        lock_joints: Joint names to lock at their start position with
            ``pin.buildReducedModel``. ``None`` uses the robot's default
            (Panda's fingers); ``()`` locks nothing.
        pose: SRDF reference pose to start from (e.g. ``"default"``). ``None``
            uses the robot's default pose if it has one, else the neutral
            configuration.
        srdf: An SRDF file with reference poses, overriding the robot's own.
        package_dirs: Extra folders to search for ``package://`` meshes.

    Returns:
        The loaded :class:`Robot`; visual and collision models load on first use.

    Raises:
        RobotNotFoundError: ``source`` is no file and no known name.
        URDFError: The file is missing, malformed, has no movable joint, has
            a joint whose lower limit exceeds its upper limit, or a moving link
            whose inertial data cannot be simulated (the message names the link
            and the value).
        UnknownNameError: A locked joint or pose name does not exist.

    Warns:
        URDFWarning: One line when the file loads although some of its data is
            ignored (links that never move: a Bullet-style static base of mass 0
            with an inertia) or not physical (moments breaking the triangle
            inequality, a mimic tag naming no joint).
    """
    name, urdf, default_srdf, info, dirs = _resolve_source(source)
    dirs = [*map(os.fspath, package_dirs), *dirs]
    full, mimics, notes = _full_model(urdf)
    srdf_path = Path(srdf) if srdf is not None else default_srdf
    q_full = _start_pose(
        full, srdf_path, pose if pose is not None else (info.pose if info else None)
    )
    lock = tuple(info.lock if (lock_joints is None and info) else (lock_joints or ()))
    lock = _with_locked_mimics(lock, mimics)
    ids = _joint_ids(full, lock)
    kept_mimics = {n: mm for n, mm in mimics.items() if n not in lock}
    model = _reduced_model(full, ids, q_full, kept_mimics, urdf, lock, name)
    if notes:  # accepted: one line on what was ignored or is not physical
        more = f"; and {len(notes) - 3} more" if len(notes) > 3 else ""
        text = f"URDF {str(urdf)!r}: " + "; ".join(notes[:3]) + more
        warnings.warn(text, URDFWarning, stacklevel=2)
    return Robot(
        name=name,
        model=model,
        urdf_path=urdf,
        package_dirs=tuple(dirs),
        q0=_kept_configuration(full, ids, q_full),
        locked_joints=lock,
        srdf_path=srdf_path,
        _locked_ids=tuple(ids),
        _full_q_ref=q_full,
        mimic_joints=tuple(kept_mimics),
        mimic_relations={n: (mm.master, mm.multiplier, mm.offset) for n, mm in kept_mimics.items()},
        _urdf_has_mimic=bool(mimics),
        _urdf_mimics={n: (mm.master, mm.multiplier, mm.offset) for n, mm in mimics.items()},
    )


def _full_model(urdf: Path) -> tuple[pin.Model, dict[str, _Mimic], list[str]]:
    """The URDF's model before any joint is locked, checked, its mimic joints, and the
    notes on what is accepted although ignored or not physical.

    Raises:
        URDFError: Malformed XML, bad inertials on a moving link, unparsable, no
            movable joint, or a lower limit above the upper one.
    """
    try:
        root = ET.parse(urdf).getroot()
    except ET.ParseError as exc:
        raise URDFError(f"URDF file {str(urdf)!r} is not well-formed XML: {exc}") from exc
    ignored, notes = _check_inertials(root, urdf, _world_fixed_links(root))
    mimics = _urdf_mimics(urdf)
    joints = {j.get("name") for j in root.findall("joint")}
    for j in root.findall("joint"):
        tag = j.find("mimic")
        if tag is not None and j.get("type") != "fixed" and tag.get("joint") not in joints:
            notes.append(
                f"joint {j.get('name')!r} mimics {tag.get('joint')!r}, which is no joint of "
                "the URDF: it is an independent joint"
            )
    try:
        full = _build_model(urdf, bool(mimics))
    except (ValueError, RuntimeError) as exc:
        raise URDFError(f"URDF file {str(urdf)!r} could not be parsed: {exc}") from exc
    if full.nv == 0:
        raise URDFError(f"URDF file {str(urdf)!r} has no movable joint")
    _check_limits(full, urdf)
    if ignored:  # they never move; their (unphysical) data would only reach total_mass
        full.inertias[0] = pin.Inertia.Zero()
        notes.insert(
            0, f"links {ignored} never move (fixed to the world): their inertial data is ignored"
        )
    return full, mimics, notes


def _build_model(urdf: Path, mimic: bool) -> pin.Model:
    """``pin.buildModelFromUrdf(urdf, mimic=mimic)``; for a URDF whose mimic joints
    come before their master in Pinocchio's depth-first order (siblings in name
    order), which Pinocchio's parser refuses ("The parent joint of the mimic joint
    is not in the kinematic tree"), the same URDF with siblings reordered so that
    every master comes first, its joints keeping their names.

    Raises:
        ValueError: Pinocchio cannot parse the URDF (or no order puts the masters first).
    """
    try:
        return pin.buildModelFromUrdf(str(urdf), mimic=mimic)
    except (ValueError, RuntimeError):
        if not mimic:
            raise
        reordered = _masters_first(ET.parse(urdf).getroot())
        if reordered is None:
            raise
    xml, original = reordered
    model = pin.buildModelFromXML(xml, mimic=True)
    for i, name in enumerate(model.names):
        model.names[i] = original.get(name, name)
    for i in range(len(model.frames)):
        if model.frames[i].name in original:
            model.frames[i].name = original[model.frames[i].name]
    return model


def _masters_first(root: ET.Element) -> tuple[str, dict[str, str]] | None:
    """URDF text whose sibling joints are renamed so that Pinocchio visits each mimic
    joint's master first, and new name -> original name; ``None`` when no sibling
    order does it. Mimic tags naming no joint are dropped (the joint is a free one)."""
    joints = root.findall("joint")
    names = {j.get("name") for j in joints}
    kids: dict[str, list[ET.Element]] = {}
    dropped = False
    for j in joints:
        tag = j.find("mimic")
        if tag is not None and tag.get("joint") not in names:
            j.remove(tag)
            dropped = True
        parent = j.find("parent")
        kids.setdefault(parent.get("link", "") if parent is not None else "", []).append(j)
    provides: dict[str, set[str]] = {}
    needs: dict[str, set[str]] = {}

    def visit(j: ET.Element) -> None:
        name, child = j.get("name", ""), j.find("child")
        below = kids.get(child.get("link", "") if child is not None else "", [])
        for k in below:
            visit(k)
        provides[name] = {name}.union(*(provides[k.get("name", "")] for k in below))
        tag = j.find("mimic")
        own = {tag.get("joint", "")} if tag is not None else set()
        needs[name] = own.union(*(needs[k.get("name", "")] for k in below)) - provides[name]

    children = {c.get("link") for j in joints if (c := j.find("child")) is not None}
    for link in set(kids) - children:
        for j in kids[link]:
            visit(j)
    rename: dict[str, str] = {}
    for siblings in kids.values():
        todo = sorted(siblings, key=lambda j: j.get("name", ""))
        order: list[ET.Element] = []
        while todo:
            ready = [
                j
                for j in todo
                if not any(needs[j.get("name", "")] & provides[k.get("name", "")] for k in todo)
            ]
            if not ready:
                return None
            order.append(ready[0])
            todo.remove(ready[0])
        if [j.get("name") for j in order] != sorted(j.get("name", "") for j in siblings):
            rename.update(
                {j.get("name", ""): f"!{k:04d}!{j.get('name')}" for k, j in enumerate(order)}
            )
    if not (rename or dropped):
        return None
    for j in joints:
        j.set("name", rename.get(j.get("name", ""), j.get("name", "")))
        tag = j.find("mimic")
        if tag is not None:
            tag.set("joint", rename.get(tag.get("joint", ""), tag.get("joint", "")))
    return ET.tostring(root, encoding="unicode"), {v: k for k, v in rename.items()}


def _start_pose(full: pin.Model, srdf_path: Path | None, pose_name: str | None) -> np.ndarray:
    """The full model's start configuration: the SRDF pose ``pose_name`` (its poses
    loaded into ``full``), else the neutral one [nq of the full model].

    Raises:
        URDFNotFoundError: The SRDF file does not exist.
        URDFError: It cannot be read (not XML, a pose name that is not UTF-8...).
        UnknownNameError: No pose of that name.
    """
    if srdf_path is not None and not srdf_path.is_file():
        raise URDFNotFoundError(f"SRDF file {str(srdf_path)!r} does not exist")
    try:
        if srdf_path is not None:
            pin.loadReferenceConfigurations(full, str(srdf_path), False)
        poses = {
            str(e.key()): np.array(e.data(), dtype=float) for e in full.referenceConfigurations
        }
    except (ValueError, RuntimeError) as exc:  # UnicodeDecodeError is a ValueError
        raise URDFError(f"SRDF file {str(srdf_path)!r} could not be read: {exc}") from exc
    if pose_name is not None and pose_name not in poses:
        raise UnknownNameError("pose", pose_name, sorted(poses) or ["(robot has no SRDF poses)"])
    return poses[pose_name] if pose_name is not None else pin.neutral(full)


def _reduced_model(
    full: pin.Model,
    ids: list[int],
    q_full: np.ndarray,
    mimics: dict[str, _Mimic],
    urdf: Path,
    lock: tuple[str, ...],
    name: str,
) -> pin.Model:
    """``full`` with the joints ``ids`` locked at ``q_full`` and the dynamics of the
    kept ``mimics`` folded in, checked.

    Raises:
        URDFError: Nothing movable is left, or a moving body has no mass.
    """
    model = pin.buildReducedModel(full, ids, q_full) if ids else full
    _fold_mimic_dynamics(model, mimics)
    if model.nv == 0:
        raise URDFError(f"locking {list(lock)} leaves robot {name!r} with no movable joint")
    _check_moving_bodies(model, urdf)
    return model


def _joint_ids(full: pin.Model, names: Sequence[str]) -> list[int]:
    """The ids of the joints to lock.

    Raises:
        UnknownNameError: A name is no joint of the model (the message lists them).
    """
    ids = []
    for joint in names:
        if not full.existJointName(joint):
            raise UnknownNameError("joint to lock", joint, list(full.names)[1:])
        ids.append(full.getJointId(joint))
    return ids


def _kept_configuration(full: pin.Model, locked: list[int], q_full: np.ndarray) -> np.ndarray:
    """The part of ``q_full`` of the joints not locked, in model order [nq of the reduced model]."""
    keep = [j for j in range(1, full.njoints) if j not in locked]
    if not keep:
        return np.zeros(0)
    return np.concatenate([q_full[full.idx_qs[j] : full.idx_qs[j] + full.nqs[j]] for j in keep])


def _check_limits(model: pin.Model, urdf: Path) -> None:
    for jid in range(1, model.njoints):
        j = model.joints[jid]
        if j.nq != j.nv:
            continue
        lo = model.lowerPositionLimit[j.idx_q : j.idx_q + j.nq]
        hi = model.upperPositionLimit[j.idx_q : j.idx_q + j.nq]
        if np.any(lo > hi):
            raise URDFError(
                f"joint {model.names[jid]!r} of {str(urdf)!r} has lower limit {lo.tolist()} "
                f"above upper limit {hi.tolist()}"
            )


def _world_fixed_links(root: ET.Element) -> set[str]:
    """The links that never move: the URDF's root and every link joined to it by
    ``fixed`` joints only (Pinocchio merges them into its universe body)."""
    joints = root.findall("joint")
    children = {c.get("link") for j in joints if (c := j.find("child")) is not None}
    fixed = {n for link in root.findall("link") if (n := link.get("name")) not in children}
    grew = True
    while grew:
        grew = False
        for j in joints:
            parent, child = j.find("parent"), j.find("child")
            if j.get("type") == "fixed" and parent is not None and child is not None:
                if parent.get("link") in fixed and child.get("link") not in fixed:
                    fixed.add(child.get("link", ""))
                    grew = True
    return fixed


_INERTIA_KEYS = ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")


def _link_inertia(inertial: ET.Element) -> tuple[str | None, np.ndarray, list[str]]:
    """The mass text (``None`` without ``<mass value=>``), the 3x3 inertia matrix of a URDF
    ``<inertial>`` element (0 where not given) and the inertia attributes it lacks."""
    mass_el = inertial.find("mass")
    mass = mass_el.get("value") if mass_el is not None else None
    it = inertial.find("inertia")
    attrs = it.attrib if it is not None else {}
    missing = [k for k in _INERTIA_KEYS if k not in attrs]
    try:
        v = {k: float(attrs.get(k, "0")) for k in _INERTIA_KEYS}
    except ValueError:
        v = {k: float("nan") for k in _INERTIA_KEYS}
    matrix = np.array(
        [
            [v["ixx"], v["ixy"], v["ixz"]],
            [v["ixy"], v["iyy"], v["iyz"]],
            [v["ixz"], v["iyz"], v["izz"]],
        ]
    )
    return mass, matrix, missing


#: Round-off allowed below zero on a principal moment [kg·m²] (beside 1e-9 of the largest).
_INERTIA_ATOL = 1e-12


def _check_inertials(root: ET.Element, urdf: Path, fixed: set[str]) -> tuple[list[str], list[str]]:
    """Refuse a moving link whose mass is missing, negative or not finite, or whose
    inertia is missing, not finite or not positive semi-definite (none can be simulated);
    return the links of ``fixed`` whose data is ignored, and one note per moving link
    accepted although odd.

    A link in ``fixed`` never moves: its inertial data is ignored whatever it is (the
    Bullet convention gives a static base mass 0 and a non-zero inertia); such links
    are returned when their data would be refused or noted on a moving link. On a moving
    link, moments that break the triangle inequality (no rigid body has them, but
    they simulate) and a zero mass with an inertia (added to the body it is fixed
    to; a body that ends up with no mass but an inertia is refused by
    :func:`_check_moving_bodies`) give a note. A zero eigenvalue is allowed (a thin
    rod about its axis, as the paper's plant).
    """
    notes, ignored = [], []
    for link in root.iter("link"):
        inertial = link.find("inertial")
        if inertial is None:
            continue
        name = link.get("name", "?")
        where = f"link {name!r} of {str(urdf)!r}"
        mass_text, inertia, missing = _link_inertia(inertial)
        try:
            mass = float(mass_text) if mass_text is not None else float("nan")
        except ValueError:
            mass = float("nan")
        eig = np.linalg.eigvalsh(inertia) if np.all(np.isfinite(inertia)) else np.full(3, np.nan)
        tol = 1e-9 * float(np.max(np.abs(eig))) + _INERTIA_ATOL
        triangle = bool(eig[2] > eig[0] + eig[1] + tol)
        massless = mass == 0 and bool(np.any(inertia))
        odd = not (np.isfinite(mass) and mass >= 0 and np.all(np.isfinite(eig)) and eig[0] >= -tol)
        if name in fixed:
            if odd or missing or triangle or massless or inertial.find("inertia") is None:
                ignored.append(name)
            continue
        if mass_text is None:
            raise URDFError(
                f"{where} has an <inertial> without <mass value=...>; Pinocchio's parser "
                "would drop it (give the mass [kg], or remove the <inertial> of a massless link)"
            )
        if not (np.isfinite(mass) and mass >= 0):
            raise URDFError(f"{where} has mass {mass_text!r}; a mass must be finite and >= 0 [kg]")
        if inertial.find("inertia") is None or missing:
            raise URDFError(
                f"{where} has an <inertial> whose <inertia> lacks "
                f"{', '.join(missing or _INERTIA_KEYS)}; Pinocchio's parser would drop its "
                f"inertia (give all of {', '.join(_INERTIA_KEYS)} [kg·m²])"
            )
        if not np.all(np.isfinite(inertia)):
            raise URDFError(f"{where} has a non-finite inertia {inertia.tolist()}")
        if eig[0] < -tol:
            raise URDFError(
                f"{where} has an inertia with principal moments "
                f"{np.array2string(eig, precision=4)} [kg·m²]; they must be >= 0 "
                "(positive semi-definite) on a moving link"
            )
        if massless:
            notes.append(
                f"link {name!r} has zero mass but a non-zero inertia (kept, added to the body "
                "it is fixed to)"
            )
        elif triangle:
            notes.append(
                f"link {name!r} has principal moments {np.array2string(eig, precision=4)} "
                "[kg·m²] breaking the triangle inequality (no rigid body has them; simulated "
                "as given)"
            )
    return ignored, notes


def _check_moving_bodies(model: pin.Model, urdf: Path) -> None:
    """Refuse a moving body (a joint's link with the links fixed to it) that has no mass
    but an inertia, a moving joint that carries no mass at all (nothing after it has mass
    or inertia, so its row of the mass matrix is zero and ABA divides by zero), and a mass
    matrix that is not positive definite at the neutral configuration."""
    for jid in range(1, model.njoints):
        link = next(
            (f.name for f in model.frames if f.parentJoint == jid and f.type == pin.FrameType.BODY),
            model.names[jid],
        )
        body = model.inertias[jid]
        if body.mass <= 0 and np.any(body.inertia):
            raise URDFError(
                f"link {link!r} of {str(urdf)!r} has zero mass but a non-zero inertia "
                f"{np.asarray(body.inertia).tolist()} [kg·m²] (with what is fixed to it); "
                "a body without mass has no inertia"
            )
        sub = model.subtrees[jid]
        if all(model.inertias[k].mass <= 0 and not np.any(model.inertias[k].inertia) for k in sub):
            raise URDFError(
                f"link {link!r} of {str(urdf)!r}, moved by joint {model.names[jid]!r}, has zero mass "
                "and nothing with mass is attached after it; every moving link needs mass > 0 [kg] "
                f"(or lock the joint: lock_joints=[{model.names[jid]!r}])"
            )
    M = pin.crba(model, model.createData(), pin.neutral(model))
    M = 0.5 * (M + M.T) + np.diag(np.asarray(model.armature, dtype=float))
    eig = np.linalg.eigvalsh(M)
    if not (np.all(np.isfinite(eig)) and eig[0] > 1e-12 * max(eig[-1], 1e-300)):
        j = int(np.argmin(np.diag(M)))
        names = [model.names[i] for i in range(1, model.njoints) for _ in range(model.nvs[i])]
        mode = np.linalg.eigh(M)[1][:, 0] if np.all(np.isfinite(M)) else np.zeros(len(M))
        moved = [names[i] for i in np.argsort(-np.abs(mode))[:4] if abs(mode[i]) > 0.1]
        raise URDFError(
            f"the mass matrix of {str(urdf)!r} is not positive definite at the neutral configuration "
            f"(smallest eigenvalue {eig[0]:.3g}, largest {eig[-1]:.3g}, a motion of joints "
            f"{moved} that needs no effort; joint {names[j]!r} has M_jj = {M[j, j]:.3g}): a "
            "moving link's mass or inertia is missing, or joint axes line up there"
        )


@dataclass(frozen=True)
class _Mimic:
    """A URDF mimic joint: q = multiplier * q_master + offset, and its own dynamics."""

    master: str
    multiplier: float
    offset: float
    lower: float
    upper: float
    damping: float
    friction: float


def _urdf_mimics(urdf: Path) -> dict[str, _Mimic]:
    """The URDF's mimic joints by name (an empty dict when it has none)."""
    out: dict[str, _Mimic] = {}
    root = ET.parse(urdf).getroot()
    names = {j.get("name") for j in root.findall("joint")}
    for joint in root.iter("joint"):
        tag = joint.find("mimic")
        if tag is None or joint.attrib.get("type") == "fixed":
            continue
        limit = joint.find("limit")
        dyn = joint.find("dynamics")
        lim = limit.attrib if limit is not None else {}
        dy = dyn.attrib if dyn is not None else {}
        if tag.attrib.get("joint") not in names:
            continue  # names no joint: an independent joint (load_robot warns)
        try:
            out[joint.attrib["name"]] = _Mimic(
                master=tag.attrib["joint"],
                multiplier=float(tag.attrib.get("multiplier", 1.0)),
                offset=float(tag.attrib.get("offset", 0.0)),
                lower=float(lim.get("lower", -np.inf))
                if joint.attrib.get("type") != "continuous"
                else -np.inf,
                upper=float(lim.get("upper", np.inf))
                if joint.attrib.get("type") != "continuous"
                else np.inf,
                damping=float(dy.get("damping", 0.0)),
                friction=float(dy.get("friction", 0.0)),
            )
        except (KeyError, ValueError) as exc:
            raise URDFError(
                f"mimic joint {joint.attrib.get('name')!r} of {str(urdf)!r} has a missing or "
                f"non-numeric attribute: {exc}"
            ) from exc
    return out


def _with_locked_mimics(lock: tuple[str, ...], mimics: dict[str, _Mimic]) -> tuple[str, ...]:
    """``lock`` plus the mimic joints of every locked master (a mimic cannot outlive it)."""
    extra = tuple(n for n, m in mimics.items() if m.master in lock and n not in lock)
    return lock + extra


def _fold_mimic_dynamics(model: pin.Model, mimics: dict[str, _Mimic]) -> None:
    """Map what Pinocchio's parser drops of each mimic joint onto its master.

    The mimic's damping d and friction f act on q_m = m q + c, so they add
    m² d and |m| f on the master; its range [lo, hi] bounds q to
    [(lo - c) / m, (hi - c) / m] (swapped for m < 0), which narrows the
    master's range.
    """
    damping, friction = model.damping.copy(), model.friction.copy()
    lower, upper = model.lowerPositionLimit.copy(), model.upperPositionLimit.copy()
    for name, mm in mimics.items():
        if not model.existJointName(mm.master) or mm.multiplier == 0.0:
            continue
        j = model.joints[model.getJointId(mm.master)]
        damping[j.idx_v] += mm.multiplier**2 * mm.damping
        friction[j.idx_v] += abs(mm.multiplier) * mm.friction
        if j.nq != 1 or not (np.isfinite(mm.lower) and np.isfinite(mm.upper)):
            continue
        a, b = sorted(
            ((mm.lower - mm.offset) / mm.multiplier, (mm.upper - mm.offset) / mm.multiplier)
        )
        lower[j.idx_q] = max(lower[j.idx_q], a)
        upper[j.idx_q] = min(upper[j.idx_q], b)
        if lower[j.idx_q] > upper[j.idx_q]:
            raise URDFError(
                f"mimic joint {name!r} (q = {mm.multiplier} {mm.master} + {mm.offset}) leaves "
                f"its master {mm.master!r} no range: its own limits are [{mm.lower}, {mm.upper}]"
            )
    model.damping, model.friction = damping, friction
    model.lowerPositionLimit, model.upperPositionLimit = lower, upper


def has_mimic(model: pin.Model) -> bool:
    """Whether ``model`` has mimic joints (which Pinocchio's ABA refuses)."""
    return len(model.mimicking_joints) > 0


def forward_dynamics(
    model: pin.Model, data: pin.Data, q: np.ndarray, v: np.ndarray, tau: np.ndarray
) -> np.ndarray:
    """q'' = M(q)^-1 (tau - C(q, v) v - G(q)) [rad/s² or m/s²]: ``pin.aba``, or for
    a model with mimic joints CRBA and RNEA (which honour them) and a linear solve."""
    if not has_mimic(model):
        return pin.aba(model, data, q, v, tau)
    M = pin.crba(model, data, q)
    b = pin.nonLinearEffects(model, data, q, v)
    return np.linalg.solve(M, tau - b)


def describe(robot: Robot) -> dict[str, Any]:
    """A plain-data summary of a robot's joints (for printing or JSON)."""
    lo, hi = robot.position_limits
    return {
        "name": robot.name,
        "nq": robot.nq,
        "nv": robot.nv,
        "joints": [
            {
                "name": robot.joint_names[i],
                "lower": float(lo[i]),
                "upper": float(hi[i]),
                "velocity": float(robot.velocity_limit[i]),
                "effort": float(robot.effort_limit[i]),
                "damping": float(robot.damping[i]),
                "friction": float(robot.friction[i]),
                "continuous": bool(robot.continuous[i]),
                "units": list(robot.joint_units[i]),
            }
            for i in range(robot.nv)
        ],
        "mimic_joints": {n: list(r) for n, r in robot.mimic_relations.items()},
    }
