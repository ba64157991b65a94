"""ptpin: prescribed-time, constrained, disturbance-rejecting joint tracking on Pinocchio.

The controller follows Wang, Zheng, Zhang, "Prescribed-Time-Based
Anti-Disturbance Tracking Control of Manipulators Under Multiple Constraints",
Actuators 2025, 14(3), 157.
"""

from __future__ import annotations

from . import metrics
from .composition import ComposedController, with_arrival, with_governor
from .constraints import check_reference, default_bounds, tracking_params
from .controllers import PrescribedTimeController, PrescribedTimeParams
from .controllers.base import Controller, ZeroTorque
from .errors import (  # issue 10: typed errors for callbacks, infeasible runs, outputs, kernel
    AssumptionError,
    CallbackError,
    ConfigurationError,
    ControllerError,
    GainResolutionWarning,
    InfeasibleError,
    KernelBuildError,
    LateArrivalWarning,
    MeshNotFoundError,
    OutputExistsError,
    PositionalColumnsWarning,
    PtpinError,
    RobotNotFoundError,
    SimulationDivergedError,
    UnknownNameError,
    URDFError,
    URDFNotFoundError,
    URDFWarning,
    ViewerError,
    ViewerTimeoutError,
)
from .feasibility import FeasibilityReport, check_feasibility
from .integrators import RK4, Integrator, SemiImplicitEuler, get_integrator
from .joint_friction import JointFriction
from .joint_stops import JointStops, StopParams
from .model_error import scale_masses, with_payload
from .plant import Plant
from .result import SimulationResult
from .robot import Robot, available_robots, load_robot
from .simulator import Simulator
from .tracking import default_reference, run_tracking, start_configuration
from .trajectories import (
    Constant,
    MinimumJerk,
    Quintic,
    ReferenceSample,
    Sinusoid,
    Spline,
    Trajectory,
)

__version__ = "0.1.0"

__all__ = [
    "RK4",
    "AssumptionError",
    "ComposedController",
    "ConfigurationError",
    "Constant",
    "Controller",
    "FeasibilityReport",
    "GainResolutionWarning",
    "InfeasibleError",
    "Integrator",
    "JointFriction",
    "JointStops",
    "LateArrivalWarning",
    "MeshNotFoundError",
    "MinimumJerk",
    "Plant",
    "PositionalColumnsWarning",
    "PrescribedTimeController",
    "PrescribedTimeParams",
    "PtpinError",
    "Quintic",
    "ReferenceSample",
    "Robot",
    "RobotNotFoundError",
    "SemiImplicitEuler",
    "SimulationDivergedError",
    "SimulationResult",
    "Simulator",
    "Sinusoid",
    "Spline",
    "StopParams",
    "Trajectory",
    "URDFError",
    "UnknownNameError",
    "ZeroTorque",
    "__version__",
    "available_robots",
    "check_feasibility",
    "check_reference",
    "default_bounds",
    "default_reference",
    "get_integrator",
    "load_robot",
    "metrics",
    "plots",
    "run_tracking",
    "scale_masses",
    "start_configuration",
    "tracking_params",
    "with_arrival",
    "with_governor",
    "with_payload",
]

__all__ += [
    "CallbackError",
    "ControllerError",
    "InfeasibleError",
    "KernelBuildError",
    "OutputExistsError",
    "URDFNotFoundError",
    "URDFWarning",
    "ViewerError",
    "ViewerTimeoutError",
]


def __getattr__(name: str):
    """Import the optional, heavier parts on first use (matplotlib, meshcat)."""
    if name in ("plots", "viz", "paper", "comparison", "sweep", "batch", "fast", "mujoco_plant"):
        import importlib

        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module 'ptpin' has no attribute {name!r}")
