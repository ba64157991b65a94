"""Controllers: the paper's prescribed-time controller and baselines."""

from .base import Controller, ZeroTorque
from .prescribed_time import COMPENSATIONS, PrescribedTimeController, PrescribedTimeParams

__all__ = ["COMPENSATIONS", "Controller", "PrescribedTimeController", "PrescribedTimeParams", "ZeroTorque"]
