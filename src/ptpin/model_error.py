"""Plants that differ from the controller's model, to study model error.

Each function returns a new :class:`~ptpin.robot.Robot`; the original is
unchanged. Give the modified robot to the :class:`~ptpin.Simulator` and the
original to the controller.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from .errors import ConfigurationError, UnknownNameError
from .robot import Robot

if TYPE_CHECKING:
    from .trajectories import Trajectory

__all__ = [
    "gravity_effort_limits",
    "payload_frame",
    "scale_effort_limits",
    "scale_masses",
    "with_effort_limits",
    "with_payload",
]


def _copy(robot: Robot, model: pin.Model, suffix: str) -> Robot:
    new = dataclasses.replace(robot, name=f"{robot.name}{suffix}", model=model)
    return new


def with_payload(
    robot: Robot, mass: float, *, frame: str | None = None, offset: object = (0.0, 0.0, 0.0)
) -> Robot:
    """The robot carrying a point mass.

    Args:
        robot: Robot to modify.
        mass: Payload mass [kg], >= 0.
        frame: Frame the payload is attached to; default :func:`payload_frame`
            (the end effector or flange of a serial arm).
        offset: Position of the payload in that frame [m].

    Returns:
        A new robot whose link inertia includes the payload.

    Raises:
        UnknownNameError: ``frame`` is no frame of the robot.
        ConfigurationError: No ``frame`` on a robot with no single end effector
            (:func:`payload_frame`).
    """
    mass = float(mass)
    if not (np.isfinite(mass) and mass >= 0):
        raise ConfigurationError(f"payload mass must be finite and >= 0 [kg], got {mass}")
    model = robot.model.copy()
    fid = model.getFrameId(payload_frame(robot, frame))
    f = model.frames[fid]
    lever = f.placement.act(np.asarray(offset, dtype=float).reshape(3))
    model.inertias[f.parentJoint] = model.inertias[f.parentJoint] + pin.Inertia(
        mass, lever, np.zeros((3, 3))
    )
    return _copy(robot, model, f"+{mass:g}kg")


def payload_frame(robot: Robot, frame: str | None = None) -> str:
    """The frame a payload is attached to: ``frame`` if given (checked), else the
    robot's end effector.

    - A serial chain (arms): the last frame of its last joint, the flange or tool frame.
    - A tree whose chains meet at a joint (a gripper's fingers): the last frame
      on the joint where they meet (the hand's tool frame).
    - A tree whose chains branch from the fixed base (a legged robot or humanoid
      loaded with its trunk fixed, two arms on one torso) has no single end
      effector, and a mass on the fixed base moves nothing: refused, naming the
      chains' end frames to choose from.

    Raises:
        UnknownNameError: ``frame`` is no frame of the robot (the frames listed).
        ConfigurationError: No ``frame`` on a robot branching from its fixed base.
    """
    model = robot.model
    if frame is not None:
        if not model.existFrame(frame):
            raise UnknownNameError("payload frame", frame, [f.name for f in model.frames])
        return str(frame)
    parents = list(model.parents)
    leaves = [j for j in range(1, model.njoints) if j not in parents[1:]]
    if len(leaves) == 1:
        last = leaves[0]
        return [f.name for f in model.frames if f.parentJoint == last][-1]
    chains = []
    for leaf in leaves:
        chain, j = set(), leaf
        while j > 0:
            chain.add(j)
            j = parents[j]
        chains.append(chain)
    common = set.intersection(*chains)
    if common:
        joint = max(common)  # the deepest joint every chain passes through
        on_it = [f for f in model.frames if f.parentJoint == joint and f.type != pin.JOINT]
        return on_it[-1].name
    ends = [[f.name for f in model.frames if f.parentJoint == leaf][-1] for leaf in leaves]
    raise ConfigurationError(
        f"robot {robot.name!r} branches from its fixed base into {len(leaves)} chains, ending "
        f"at {', '.join(ends)}: no single end effector carries the payload (and a mass on the "
        "fixed base moves nothing); name its frame with with_payload(..., frame=NAME) or "
        f"ptpin track --payload-frame NAME, e.g. {ends[0]!r}"
    )


def scale_masses(robot: Robot, factor: float) -> Robot:
    """The robot with every link's mass and rotational inertia scaled by ``factor`` (> 0)."""
    factor = float(factor)
    if not (np.isfinite(factor) and factor > 0):
        raise ConfigurationError(f"mass scale factor must be finite and > 0, got {factor}")
    model = robot.model.copy()
    for i in range(model.njoints):
        inertia = model.inertias[i]
        model.inertias[i] = pin.Inertia(
            factor * inertia.mass, inertia.lever, factor * inertia.inertia
        )
    return _copy(robot, model, f"x{factor:g}")


def with_effort_limits(robot: Robot, limits: object) -> Robot:
    """The robot with new effort limits [N·m], a scalar or one per joint (> 0)."""
    lim = np.broadcast_to(np.asarray(limits, dtype=float), (robot.nv,)).copy()
    if not (np.all(np.isfinite(lim)) and np.all(lim > 0)):
        raise ConfigurationError(f"effort limits must be finite and > 0 [N·m], got {lim.tolist()}")
    model = robot.model.copy()
    model.effortLimit = lim
    if hasattr(model, "upperEffortLimit"):  # Pinocchio >= 3.4 keeps signed bounds too
        model.upperEffortLimit = lim
        model.lowerEffortLimit = -lim
    return _copy(robot, model, "-limited")


def scale_effort_limits(robot: Robot, factor: float) -> Robot:
    """The robot with its URDF effort limits scaled by ``factor`` (> 0)."""
    factor = float(factor)
    if not (np.isfinite(factor) and factor > 0):
        raise ConfigurationError(f"effort limit scale factor must be finite and > 0, got {factor}")
    return with_effort_limits(robot, robot.effort_limit * factor)


def gravity_effort_limits(
    robot: Robot, reference: Trajectory, duration: float, margin: float
) -> np.ndarray:
    """(1 + margin) x max_t |G(q_d(t))| + 5 % of the URDF limit, capped at the URDF limit [N·m]."""
    data = robot.model.createData()
    g_max = np.zeros(robot.nv)
    for t in np.linspace(0.0, duration, 400):
        q = robot.configuration(np.asarray(reference(float(t)).q))
        g_max = np.maximum(g_max, np.abs(pin.computeGeneralizedGravity(robot.model, data, q)))
    urdf = robot.effort_limit
    extra = np.where(np.isfinite(urdf), 0.05 * urdf, 0.5)
    return np.minimum((1.0 + margin) * g_max + extra, urdf)
