"""Controllers: the paper's prescribed-time controller and baselines."""

from .base import Controller, ZeroTorque

__all__ = ["Controller", "ZeroTorque"]
