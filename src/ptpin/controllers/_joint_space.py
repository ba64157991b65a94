"""Pieces shared by the joint-space baselines (private)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pinocchio as pin

from .._validation import per_joint
from ..robot import Robot
from .base import Controller

__all__ = ["JointSpaceBase"]


class JointSpaceBase(Controller):
    """Robot model, effort limits and the per-joint inertia used for tuning.

    Subclasses set ``self.params`` before calling ``__init__``'s body via
    ``super().__init__``.
    """

    def __init__(self, robot: Robot, *, dt: float) -> None:
        robot.require_one_dof()
        self.robot = robot
        self.n = robot.nv
        self.dt = float(dt)
        self.control_dt = self.dt
        self.model = robot.model.copy()
        self.data = self.model.createData()
        self.effort = robot.effort_limit
        self._zero = np.zeros(self.n)

    def inertia_diagonal(self, q: np.ndarray) -> np.ndarray:
        """diag M(q) [kg·m²], the per-joint inertia a joint-level tuning uses."""
        return np.diag(pin.crba(self.model, self.data, q)).copy()

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """G(q) [N·m]."""
        return pin.computeGeneralizedGravity(self.model, self.data, q)

    def clip(self, tau: np.ndarray) -> np.ndarray:
        """tau clipped to the URDF effort limits."""
        return np.clip(tau, -self.effort, self.effort)

    def gains(self, name: str, value: Any) -> np.ndarray:
        """An explicit per-joint gain, validated."""
        return per_joint(name, value, self.n, ge=0)

    def errors(self, q: np.ndarray, v: np.ndarray, ref: Any) -> tuple[np.ndarray, np.ndarray]:
        """(q_d - q, v_d - v), wrapped on continuous joints."""
        return -self.robot.joint_error(q, ref.q), np.asarray(ref.v) - v
