"""Controllers: the paper's prescribed-time controller and the baselines
it is compared with. All follow :class:`Controller` (``reset``, ``step``).

Every module of this folder is imported here, so that each one's declarations
reach :mod:`ptpin.registry`: a new controller is one file in this folder.
"""

import importlib as _importlib
import pkgutil as _pkgutil

from .adrc import ADRCController, ADRCParams
from .base import Controller, ZeroTorque
from .computed_torque import ComputedTorqueController, ComputedTorqueParams
from .computed_torque_eso import (
    ADRCFeedforwardController,
    ComputedTorqueESOController,
    ComputedTorqueESOParams,
)
from .joint_space import JointSpaceController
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
    "JointSpaceController",
    "PDGravityController",
    "PDGravityParams",
    "PIDController",
    "PIDParams",
    "PrescribedTimeController",
    "PrescribedTimeParams",
    "ZeroTorque",
]

for _module in _pkgutil.iter_modules(__path__):
    _importlib.import_module(f"{__name__}.{_module.name}")
