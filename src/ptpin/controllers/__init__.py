"""Controllers: the paper's prescribed-time controller and the baselines
it is compared with. All follow :class:`Controller` (``reset``, ``step``)."""

from .adrc import ADRCController, ADRCParams
from .base import Controller, ZeroTorque
from .computed_torque import ComputedTorqueController, ComputedTorqueParams
from .computed_torque_eso import (
    ADRCFeedforwardController,
    ComputedTorqueESOController,
    ComputedTorqueESOParams,
)
from .pd_gravity import PDGravityController, PDGravityParams
from .pid import PIDController, PIDParams
from .prescribed_time import COMPENSATIONS, PrescribedTimeController, PrescribedTimeParams

__all__ = [
    "COMPENSATIONS",
    "ADRCController",
    "ADRCFeedforwardController",
    "ADRCParams",
    "ComputedTorqueController",
    "ComputedTorqueESOController",
    "ComputedTorqueESOParams",
    "ComputedTorqueParams",
    "Controller",
    "PDGravityController",
    "PDGravityParams",
    "PIDController",
    "PIDParams",
    "PrescribedTimeController",
    "PrescribedTimeParams",
    "ZeroTorque",
]
