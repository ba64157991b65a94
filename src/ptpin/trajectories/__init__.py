"""Joint-space reference trajectories: position, velocity and acceleration at any t."""

from .base import ReferenceSample, Trajectory
from .sinusoid import Constant, Sinusoid

__all__ = ["Constant", "ReferenceSample", "Sinusoid", "Trajectory"]
