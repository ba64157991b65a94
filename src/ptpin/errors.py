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
    "CallbackError",
    "ConfigurationError",
    "ControllerError",
    "DamagedJournalWarning",
    "GainResolutionWarning",
    "InfeasibleError",
    "InputFileNotFoundError",
    "KernelBuildError",
    "KernelCacheWarning",
    "LateArrivalWarning",
    "MeshNotFoundError",
    "OutputExistsError",
    "OutputLockedError",
    "OutputWriteError",
    "PositionalColumnsWarning",
    "PtpinError",
    "RobotNotFoundError",
    "SimulationDivergedError",
    "StartClippedWarning",
    "URDFError",
    "URDFNotFoundError",
    "URDFWarning",
    "UnknownNameError",
    "ViewerError",
    "ViewerTimeoutError",
    "close_names",
]


class PtpinError(Exception):
    """Root of every error raised by ptpin."""


class ConfigurationError(PtpinError, ValueError):
    """A parameter, option or input array is outside its allowed range."""


class UnknownNameError(PtpinError, KeyError):
    """A name (robot, controller, scenario, joint...) is not one of the valid ones.

    The message lists the valid names and ends with "did you mean ...?" when some
    are close to the one given (:func:`close_names`).

    Args:
        kind: What was looked up, e.g. ``"robot"``.
        name: The name that was given.
        valid: The names that would have been accepted.

    Attributes:
        suggestions: The valid names close to ``name``, closest first (may be empty).
    """

    def __init__(self, kind: str, name: str, valid: Iterable[str]) -> None:
        self.kind = kind
        self.name = name
        self.valid = tuple(valid)
        self.suggestions = close_names(name, self.valid)
        hint = f"; did you mean {' or '.join(map(repr, self.suggestions))}?"
        super().__init__(
            f"unknown {kind} {name!r}; valid: {', '.join(self.valid)}"
            + (hint if self.suggestions else "")
        )

    def __str__(self) -> str:  # KeyError would otherwise quote the message
        return str(self.args[0])


def close_names(name: str, valid: Iterable[str], *, n: int = 3) -> tuple[str, ...]:
    """The names in ``valid`` close to ``name`` (``difflib.get_close_matches``, ratio
    >= 0.6; case ignored), closest first, at most ``n``: the "did you mean" of
    :class:`UnknownNameError`."""
    import difflib

    valid = [str(v) for v in valid]
    lower = {v.lower(): v for v in reversed(valid)}
    found = difflib.get_close_matches(str(name).lower(), list(lower), n=n, cutoff=0.6)
    return tuple(lower[f] for f in found)


class RobotNotFoundError(UnknownNameError):
    """A robot source is neither a URDF file nor a known robot name."""


class URDFError(PtpinError, ValueError):
    """A URDF file cannot be read, parsed or used (no movable joint, bad limits...)."""


class URDFNotFoundError(URDFError, FileNotFoundError):
    """A URDF (or SRDF) file given by path does not exist."""


class InputFileNotFoundError(ConfigurationError, FileNotFoundError):
    """An input file (trajectory CSV, sweep TOML...) given by path does not exist."""


class OutputExistsError(PtpinError, FileExistsError):
    """An output path already holds files ptpin would overwrite (pass ``--force`` / ``force=True``)."""


class OutputLockedError(PtpinError, FileExistsError):
    """An output folder (or a sweep's CSV) is claimed by another run that is still alive.

    Attributes:
        holder: What the lock file says of its holder (pid, host, command, start time).
    """

    def __init__(self, message: str, *, holder: dict[str, Any] | None = None) -> None:
        super().__init__(message)
        self.holder = holder or {}

    def __str__(self) -> str:  # OSError would otherwise format (errno, strerror)
        return str(self.args[0])


class OutputWriteError(PtpinError, OSError):
    """An output file could not be written (disk full, quota, read-only file system...).

    Attributes:
        path: The file that could not be written.
        errno: The operating system's error number (``errno.ENOSPC``...).
        kept: What was kept (journal, files already written), as text; set by the caller
            that knows it.
    """

    def __init__(self, message: str, *, path: str, errno: int | None = None) -> None:
        super().__init__(message)
        self.path = path
        self.filename = path
        self.errno = errno
        self.kept = ""

    @classmethod
    def of(cls, path: Any, exc: OSError) -> OutputWriteError:
        """The error for ``exc`` raised while writing ``path``, naming the file."""
        reason = exc.strerror or str(exc) or type(exc).__name__
        code = f" [Errno {exc.errno}]" if exc.errno is not None else ""
        return cls(
            f"could not write {str(path)!r}: {reason}{code}", path=str(path), errno=exc.errno
        )

    def __str__(self) -> str:
        return str(self.args[0]) + (f"; kept: {self.kept}" if self.kept else "")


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


class CallbackError(PtpinError, RuntimeError):
    """User code called by the simulator (disturbance, ``on_sample``, reference) raised.

    The original exception is the ``__cause__``.

    Attributes:
        what: Which callback raised (``"disturbance"``, ``"on_sample"``...).
        t: Simulated time at which it raised [s].
        result: The logged result up to (not including) that control instant.
    """

    def __init__(
        self, message: str, *, what: str, t: float, result: SimulationResult | None
    ) -> None:
        super().__init__(message)
        self.what = what
        self.t = t
        self.result = result


class ControllerError(CallbackError):
    """A controller's ``step`` (or ``reset``) raised; see :class:`CallbackError`."""


class InfeasibleError(PtpinError, ValueError):
    """A run is refused because a joint cannot meet its bound with the effort it has.

    Attributes:
        joint: Name of the joint.
        time: Time at which the need exceeds what is available [s].
        needed: Effort the bound needs there [N·m or N].
        available: Effort the joint has [N·m or N].
        min_T: Smallest prescribed time T that would be feasible [s] (``nan`` if none).
    """

    def __init__(
        self,
        message: str,
        *,
        joint: str,
        time: float,
        needed: float,
        available: float,
        min_T: float = float("nan"),
    ) -> None:
        super().__init__(message)
        self.joint = joint
        self.time = time
        self.needed = needed
        self.available = available
        self.min_T = min_T


class KernelBuildError(PtpinError, RuntimeError):
    """The compiled kernel cannot be built or loaded.

    Attributes:
        output: The compiler's (or loader's) output, as text.
    """

    def __init__(self, message: str, *, output: str = "") -> None:
        super().__init__(message)
        self.output = output


class ViewerError(PtpinError, RuntimeError):
    """The meshcat viewer cannot start its server or talk to it."""


class ViewerTimeoutError(ViewerError, TimeoutError):
    """The meshcat server did not answer (or start) within the viewer's timeout.

    Attributes:
        timeout: The timeout that ran out [s].
    """

    def __init__(self, message: str, *, timeout: float) -> None:
        super().__init__(message)
        self.timeout = timeout


class KernelCacheWarning(UserWarning):
    """The kernel cache cannot be written; a private temporary folder is used instead."""


class DamagedJournalWarning(UserWarning):
    """A line of a journal cannot be read (cut short, not UTF-8, wrong fields): it is
    skipped and its scenario or cell is run again."""


class GainResolutionWarning(UserWarning):
    """A time-varying gain is too large for the control step to resolve."""


class StartClippedWarning(GainResolutionWarning):
    """Assumption A2 fails on the velocity half at the start of a prescribed-time run
    with ``auto_eta0`` on: the law starts clipped at its barrier; the message names the
    T that would meet it (a :class:`~ptpin.GainResolutionWarning`, so that its filters apply)."""


class LateArrivalWarning(UserWarning):
    """A prescribed-time run that keeps its promises but arrives late: its bound's
    relaxation (what a limit cut) is not over by T (:func:`ptpin.check_feasibility`);
    the message names the T that arrives on time."""


class PositionalColumnsWarning(UserWarning):
    """A table's columns are taken in file order because its header names no joint
    (pass ``by_position=True`` to say so and silence this)."""


class URDFWarning(UserWarning):
    """A URDF loads, but some of its data is ignored or not physical (a world-fixed
    link's inertial data, moments breaking the triangle inequality, a mimic tag naming
    no joint); the message names the links and joints."""
