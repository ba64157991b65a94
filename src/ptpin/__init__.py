"""ptpin: prescribed-time, constrained, disturbance-rejecting joint tracking on Pinocchio.

The controller follows Wang, Zheng, Zhang, "Prescribed-Time-Based
Anti-Disturbance Tracking Control of Manipulators Under Multiple Constraints",
Actuators 2025, 14(3), 157.
"""

from __future__ import annotations

from .controllers.base import Controller, ZeroTorque
from .errors import (
    AssumptionError,
    ConfigurationError,
    GainResolutionWarning,
    MeshNotFoundError,
    PtpinError,
    RobotNotFoundError,
    SimulationDivergedError,
    UnknownNameError,
    URDFError,
)
from .integrators import RK4, Integrator, SemiImplicitEuler, get_integrator
from .joint_friction import JointFriction
from .model_error import scale_masses, with_payload
from .plant import Plant
from .result import SimulationResult
from .robot import Robot, available_robots, load_robot
from .simulator import Simulator
from .trajectories import Constant, ReferenceSample, Sinusoid, Trajectory

__version__ = "0.1.0"

__all__ = [
    "RK4",
    "AssumptionError",
    "ConfigurationError",
    "Constant",
    "Controller",
    "GainResolutionWarning",
    "Integrator",
    "JointFriction",
    "MeshNotFoundError",
    "Plant",
    "PtpinError",
    "ReferenceSample",
    "Robot",
    "RobotNotFoundError",
    "SemiImplicitEuler",
    "SimulationDivergedError",
    "SimulationResult",
    "Simulator",
    "Sinusoid",
    "Trajectory",
    "URDFError",
    "UnknownNameError",
    "ZeroTorque",
    "__version__",
    "available_robots",
    "get_integrator",
    "load_robot",
    "scale_masses",
    "with_payload",
]
