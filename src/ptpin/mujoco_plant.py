"""MuJoCo as a second, independent plant (the ``sim`` extra: ``pip install ".[sim]"``).

``Simulator(robot, plant="mujoco")`` (``ptpin track --plant mujoco``) loads the
robot's URDF into MuJoCo and steps it there, while the controller keeps
Pinocchio's model; :class:`ptpin.realtime.SimulatedRobot` on such a simulator
puts it behind the real-time loop's robot interface. What is mapped, and how:

============================  ==================================================
URDF / ptpin                  MuJoCo
============================  ==================================================
links, joints, axes           MuJoCo's own URDF compiler (bodies, hinge/slide)
masses, inertias              copied from the Pinocchio model after compiling
                              (so a payload or scaled masses reach MuJoCo too;
                              fixed links are fused into their parent body)
position limits               ``jnt_range``, limited (MuJoCo's soft joint-limit
                              constraint, ``solref = (2 dt, 1)``) — off with
                              ``stops=False``; continuous joints unlimited
damping                       ``dof_damping`` (MuJoCo integrates it implicitly)
friction                      ``dof_frictionloss`` (a constraint: exact dry
                              friction, where ptpin uses a tanh)
armature                      ``dof_armature``
effort limits                 one motor per joint with ``forcerange`` = +-effort
                              (the Simulator clips first when ``saturate``)
gravity                       ``opt.gravity`` = the Pinocchio model's
locked joints                 fixed at their locked position (URDF rewritten)
mimic joints                  a joint equality q = m q_master + c
                              (``solref = (2 dt, 1)``)
disturbance tau_d             ``qfrc_applied = -tau_d`` (it opposes tau, as in (1))
integrator                    MuJoCo's Euler (semi-implicit, as ptpin's
                              ``euler``), step ``dt``
============================  ==================================================

What differs: contacts are off (visual and collision geometry are dropped
before loading, so no mesh file is needed and nothing collides, as in the
Pinocchio plant); MuJoCo's limits, dry friction and mimic equalities are soft
constraints (penetration and compliance set by ``solref``/``solimp``), where
ptpin's stops are an explicit spring-damper (:mod:`ptpin.joint_stops`) and
its mimic joints are exact. Massless bodies get MuJoCo's lower bound
(``boundmass`` 1e-9 kg, ``boundinertia`` 1e-12 kg·m²). With no limit hit and
no friction, a passive swing matches the Pinocchio plant to round-off
(tests/test_mujoco.py).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from typing import Any

import numpy as np
import pinocchio as pin

from .errors import ConfigurationError
from .joint_stops import JointStops
from .plant import Disturbance
from .robot import Robot

__all__ = ["MujocoPlant", "mujoco_model"]

_INSTALL = "the MuJoCo plant needs the 'sim' extra: pip install \".[sim]\" (mujoco>=3.3)"


def _mujoco() -> Any:
    try:
        import mujoco
    except ImportError as exc:
        raise ImportError(_INSTALL) from exc
    return mujoco


def _urdf_for_mujoco(robot: Robot) -> str:
    """The URDF without geometry, locked joints fixed at their position, and
    MuJoCo's compiler options."""
    root = ET.parse(robot.urdf_path).getroot()
    for link in root.iter("link"):
        for tag in ("visual", "collision"):
            for e in link.findall(tag):
                link.remove(e)
    locked = robot.locked_positions
    for joint in root.iter("joint"):
        name = joint.attrib.get("name")
        if name in locked:
            _fix_joint(joint, locked[name])
        for tag in joint.findall("mimic"):  # added back as equalities (mujoco_model)
            joint.remove(tag)
    for old in root.findall("mujoco"):
        root.remove(old)
    mj = ET.SubElement(root, "mujoco")
    ET.SubElement(
        mj,
        "compiler",
        {
            "discardvisual": "true",
            "fusestatic": "true",
            "balanceinertia": "false",
            "inertiafromgeom": "false",
            "boundmass": "1e-9",
            "boundinertia": "1e-12",
            "strippath": "false",
        },
    )
    return ET.tostring(root, encoding="unicode")


def _fix_joint(joint: ET.Element, value: float) -> None:
    """Turn a URDF joint into a fixed one at ``value`` [rad or m]."""
    origin = joint.find("origin")
    xyz = np.fromstring(origin.attrib.get("xyz", "0 0 0"), sep=" ") if origin is not None else None
    rpy = np.fromstring(origin.attrib.get("rpy", "0 0 0"), sep=" ") if origin is not None else None
    placement = pin.SE3(
        pin.rpy.rpyToMatrix(*(rpy if rpy is not None and rpy.size == 3 else np.zeros(3))),
        xyz if xyz is not None and xyz.size == 3 else np.zeros(3),
    )
    axis_tag = joint.find("axis")
    axis = (
        np.fromstring(axis_tag.attrib.get("xyz", "1 0 0"), sep=" ")
        if axis_tag is not None
        else np.array([1.0, 0, 0])
    )
    axis = axis / np.linalg.norm(axis)
    if joint.attrib.get("type") == "prismatic":
        motion = pin.SE3(np.eye(3), axis * value)
    else:
        motion = pin.SE3(pin.exp3(axis * value), np.zeros(3))
    new = placement * motion
    for tag in list(joint):
        if tag.tag in (
            "origin",
            "axis",
            "limit",
            "dynamics",
            "mimic",
            "calibration",
            "safety_controller",
        ):
            joint.remove(tag)
    joint.attrib["type"] = "fixed"
    rpy_new = pin.rpy.matrixToRpy(new.rotation)
    ET.SubElement(
        joint,
        "origin",
        {
            "xyz": " ".join(f"{x:.17g}" for x in new.translation),
            "rpy": " ".join(f"{x:.17g}" for x in rpy_new),
        },
    )


def mujoco_model(robot: Robot, dt: float, *, limits: bool = True) -> Any:
    """The MuJoCo model (``mujoco.MjModel``) of ``robot`` for a step ``dt`` [s]
    (the mapping in the module docstring)."""
    mujoco = _mujoco()
    spec = mujoco.MjSpec.from_string(_urdf_for_mujoco(robot))
    spec.option.timestep = dt
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    spec.option.gravity = np.asarray(robot.model.gravity.linear, dtype=float)
    names = _dof_joint_names(robot)
    for i, name in enumerate(names):
        j = spec.joint(name)
        j.armature = float(robot.armature[i])
        j.damping = [float(robot.damping[i]), 0.0, 0.0]  # linear; a mimic's is folded in
        j.frictionloss = float(robot.friction[i])
        j.solref_limit = [2.0 * dt, 1.0]
        if not limits:
            j.limited = mujoco.mjtLimited.mjLIMITED_FALSE
        act = spec.add_actuator(
            name=f"motor_{name}", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT
        )
        act.set_to_motor()
        eff = float(robot.effort_limit[i])
        if np.isfinite(eff):
            act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
            act.forcerange = [-eff, eff]
    for mimic, (master, mult, offset) in robot.mimic_relations.items():
        spec.joint(mimic).solref_limit = [2.0 * dt, 1.0]
        spec.joint(mimic).damping = [0.0, 0.0, 0.0]  # folded into the master's, as in Pinocchio
        spec.joint(mimic).frictionloss = 0.0
        if not limits:
            spec.joint(mimic).limited = mujoco.mjtLimited.mjLIMITED_FALSE
        eq = spec.add_equality(type=mujoco.mjtEq.mjEQ_JOINT, name1=mimic, name2=master)
        eq.data[:5] = [offset, mult, 0.0, 0.0, 0.0]
        eq.solref = [2.0 * dt, 1.0]
        eq.solimp[:3] = [0.99, 0.999, 0.001]
    model = spec.compile()
    _copy_inertias(robot, model, mujoco)
    return model


def _dof_joint_names(robot: Robot) -> list[str]:
    """Joint names in Pinocchio's velocity order (one per DOF)."""
    return list(robot.joint_names)


def _copy_inertias(robot: Robot, model: Any, mujoco: Any) -> None:
    """Masses and inertias of the Pinocchio model onto MuJoCo's bodies (one per joint)."""
    pm = robot.model
    for jid in range(1, pm.njoints):
        mj_joint = model.joint(pm.names[jid])
        body = int(model.jnt_bodyid[mj_joint.id])
        inertia = pm.inertias[jid]
        mass = float(inertia.mass)
        if mass <= 0.0:
            continue
        eigval, eigvec = np.linalg.eigh(inertia.inertia)
        if np.linalg.det(eigvec) < 0:
            eigvec[:, 0] *= -1.0
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, np.ascontiguousarray(eigvec).reshape(-1))
        model.body_mass[body] = mass
        model.body_ipos[body] = inertia.lever
        model.body_iquat[body] = quat
        model.body_inertia[body] = np.maximum(eigval, 1e-12)
    data = mujoco.MjData(model)
    mujoco.mj_setConst(model, data)


class MujocoPlant:
    """The robot stepped by MuJoCo, seen by the Simulator in Pinocchio's coordinates.

    Args:
        robot: The simulated robot (its URDF is loaded; masses come from its model).
        dt: Physics step [s].
        disturbance: tau_d(t, q, v) [N·m], or ``None``.
        stops: The Pinocchio plant's stops, used only to switch MuJoCo's joint
            limits on (not ``None``) or off (``None``).
    """

    def __init__(
        self,
        robot: Robot,
        *,
        dt: float,
        disturbance: Disturbance | None = None,
        stops: JointStops | None = None,
    ) -> None:
        self.check(robot)
        mujoco = _mujoco()
        self._mj = mujoco
        self.robot = robot
        self.model = mujoco_model(robot, dt, limits=stops is not None)
        self.data = mujoco.MjData(self.model)
        self.disturbance = disturbance
        nv = robot.nv
        self.last_disturbance = np.zeros(nv)
        self.last_contact = np.zeros(nv, dtype=bool)
        names = _dof_joint_names(robot)
        ids = [self.model.joint(n).id for n in names]
        self._qadr = np.array([self.model.jnt_qposadr[i] for i in ids], dtype=int)
        self._vadr = np.array([self.model.jnt_dofadr[i] for i in ids], dtype=int)
        self._jid_to_dof = {jid: k for k, jid in enumerate(ids)}
        self._cont = robot.continuous
        self._mimics = [
            (
                self.model.joint(m).qposadr[0],
                self.model.joint(m).dofadr[0],
                names.index(master),
                mult,
                off,
            )
            for m, (master, mult, off) in robot.mimic_relations.items()
        ]
        self._ctrl = np.array([self.model.actuator(f"motor_{n}").id for n in names], dtype=int)

    @staticmethod
    def check(robot: Robot) -> None:
        """Refuse, by name, what this plant cannot run (raises before any run)."""
        _mujoco()
        if not robot.one_dof:
            raise ConfigurationError(
                f"the MuJoCo plant runs robots of 1-DOF joints only; {robot.name!r} has others"
            )

    def _write_state(self, q: np.ndarray, v: np.ndarray) -> None:
        theta = self.robot.joint_positions(q)
        d = self.data
        d.qpos[self._qadr] = theta
        d.qvel[self._vadr] = v
        for qadr, vadr, k, mult, off in self._mimics:
            d.qpos[qadr] = mult * theta[k] + off
            d.qvel[vadr] = mult * v[k]

    def step(
        self, t: float, q: np.ndarray, v: np.ndarray, tau: np.ndarray, dt: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One MuJoCo step from (q, v) under ``tau``: (q_next, v_next, a0)."""
        mj, d = self._mj, self.data
        self._write_state(q, v)
        tau_d = (
            np.zeros(self.robot.nv)
            if self.disturbance is None
            else np.broadcast_to(
                np.asarray(self.disturbance(t, q, v), dtype=float), (self.robot.nv,)
            )
        )
        self.last_disturbance = tau_d
        d.ctrl[self._ctrl] = tau
        d.qfrc_applied[:] = 0.0
        d.qfrc_applied[self._vadr] = -tau_d
        mj.mj_step(self.model, d)
        a0 = d.qacc[self._vadr].copy()
        self.last_contact = self._limit_contacts()
        theta = d.qpos[self._qadr]
        return (
            self.robot.configuration(np.asarray(theta, dtype=float)),
            d.qvel[self._vadr].copy(),
            a0,
        )

    def _limit_contacts(self) -> np.ndarray:
        """Joints whose MuJoCo limit constraint was active in the last step."""
        out = np.zeros(self.robot.nv, dtype=bool)
        d = self.data
        limit = self._mj.mjtConstraint.mjCNSTR_LIMIT_JOINT
        for i in range(d.nefc):
            if d.efc_type[i] == limit:
                k = self._jid_to_dof.get(int(d.efc_id[i]))
                if k is not None:
                    out[k] = True
        return out
