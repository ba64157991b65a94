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
        frame: Frame the payload is attached to; default the last frame of the
            last joint (the end effector or flange).
        offset: Position of the payload in that frame [m].

    Returns:
        A new robot whose link inertia includes the payload.
    """
    mass = float(mass)
    if not (np.isfinite(mass) and mass >= 0):
        raise ConfigurationError(f"payload mass must be finite and >= 0 [kg], got {mass}")
    model = robot.model.copy()
    if frame is None:
        last = model.njoints - 1
        ids = [i for i, f in enumerate(model.frames) if f.parentJoint == last]
        fid = ids[-1]
    else:
        if not model.existFrame(frame):
            raise UnknownNameError("frame", frame, [f.name for f in model.frames])
        fid = model.getFrameId(frame)
    f = model.frames[fid]
    lever = f.placement.act(np.asarray(offset, dtype=float).reshape(3))
    model.inertias[f.parentJoint] = model.inertias[f.parentJoint] + pin.Inertia(
        mass, lever, np.zeros((3, 3))
    )
    return _copy(robot, model, f"+{mass:g}kg")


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
