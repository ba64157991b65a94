"""The exceptions and warnings ptpin raises.

Every error derives from :class:`PtpinError`, and also from the built-in
exception a caller would expect (``ValueError`` for bad values, ``KeyError``
for unknown names, ``FileNotFoundError`` for missing files), so that both
``except PtpinError`` and ``except ValueError`` work.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .result import SimulationResult

__all__ = [
    "AssumptionError",
    "ConfigurationError",
    "GainResolutionWarning",
    "MeshNotFoundError",
    "PtpinError",
    "RobotNotFoundError",
    "SimulationDivergedError",
    "URDFError",
    "UnknownNameError",
    "UnsupportedJointError",
]


class PtpinError(Exception):
    """Root of every error raised by ptpin."""


class ConfigurationError(PtpinError, ValueError):
    """A parameter, option or input array is outside its allowed range."""


class UnknownNameError(PtpinError, KeyError):
    """A name (robot, integrator, mode, joint...) is not one of the valid ones.

    Args:
        kind: What was looked up, e.g. ``"robot"``.
        name: The name that was given.
        valid: The names that would have been accepted.
    """

    def __init__(self, kind: str, name: str, valid: Iterable[str]) -> None:
        self.kind = kind
        self.name = name
        self.valid = tuple(valid)
        super().__init__(f"unknown {kind} {name!r}; valid: {', '.join(self.valid)}")

    def __str__(self) -> str:  # KeyError would otherwise quote the message
        return str(self.args[0])


class RobotNotFoundError(UnknownNameError):
    """A robot source is neither a URDF file nor a known robot name."""


class URDFError(PtpinError, ValueError):
    """A URDF file cannot be read, parsed or used (no movable joint, bad limits...)."""


class UnsupportedJointError(PtpinError, NotImplementedError):
    """A code path cannot honour a robot's joints (e.g. mimic joints in a batch).

    Args:
        path: What refuses them, e.g. ``"the batch simulator"``.
        robot: The robot's name.
        joints: The joints concerned.
        alternative: What to use instead.
    """

    def __init__(self, path: str, robot: str, joints: Iterable[str], alternative: str) -> None:
        self.joints = tuple(joints)
        super().__init__(
            f"{path} cannot honour the mimic joints {list(self.joints)} of robot {robot!r} "
            f"(Pinocchio's ABA refuses them); use {alternative}, or lock them with "
            "load_robot(..., lock_joints=[...])"
        )


class MeshNotFoundError(PtpinError, FileNotFoundError):
    """A mesh referenced by a URDF cannot be found (visual or collision models only)."""


class AssumptionError(PtpinError, ValueError):
    """A run would violate an assumption of the control law (e.g. |e1(0)| < eta(0))."""


class SimulationDivergedError(PtpinError, FloatingPointError):
    """A simulation produced a non-finite or runaway state.

    Attributes:
        t: Simulated time at which the divergence was detected [s].
        q: Configuration at that time.
        v: Velocity at that time.
        result: The logged result up to (not including) the divergent sample.
    """

    def __init__(
        self, message: str, *, t: float, q: Any, v: Any, result: SimulationResult | None
    ) -> None:
        super().__init__(message)
        self.t = t
        self.q = q
        self.v = v
        self.result = result


class GainResolutionWarning(UserWarning):
    """A time-varying gain is too large for the control step to resolve."""
