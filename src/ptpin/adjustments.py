"""What a run changed of what it was asked: one record per reduction, never silent.

Where the package runs less than it was asked (an initial error shrunk to fit a short T
or a position limit, a trajectory's amplitude clipped to the room the limits leave, a
default frequency slowed to the velocity limits, a T the feasibility check chose with
``auto_T``), the function that changes it appends an :class:`Adjustment` to the run's
list: :func:`ptpin.run_tracking` puts them in ``metrics["adjustments"]`` (each
:meth:`Adjustment.to_dict`) and ``ptpin track`` prints one line each
(:meth:`Adjustment.line`). :func:`adjusted` builds the record only where something
changed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["Adjustment", "adjusted"]


@dataclass(frozen=True, kw_only=True)
class Adjustment:
    """One change to what was asked.

    Attributes:
        what: The quantity, e.g. ``"initial error"``, ``"T"``.
        asked: What was asked: a number, or one per joint.
        ran: What the run used instead (same shape as ``asked``).
        why: The rule that changed it.
        unit: The unit of ``asked`` and ``ran`` (``"rad or m"`` per joint, ``"s"``...).
        joints: Joint names, where ``asked`` and ``ran`` are per joint.
    """

    what: str
    asked: float | tuple[float, ...]
    ran: float | tuple[float, ...]
    why: str
    unit: str = ""
    joints: tuple[str, ...] | None = None

    def to_dict(self) -> dict[str, Any]:
        """Plain data for ``metrics.json``: what, asked, ran, why, unit (and joints)."""
        out: dict[str, Any] = {
            "what": self.what,
            "asked": list(self.asked) if isinstance(self.asked, tuple) else self.asked,
            "ran": list(self.ran) if isinstance(self.ran, tuple) else self.ran,
            "why": self.why,
            "unit": self.unit,
        }
        if self.joints is not None:
            out["joints"] = list(self.joints)
        return out

    def line(self) -> str:
        """One line for people: asked and ran (per joint: the most reduced joint and how
        many joints changed), and why."""
        unit = f" {self.unit}" if self.unit else ""
        if not isinstance(self.asked, tuple):
            return f"adjusted: {self.what} asked {self.asked:.3g}{unit}, ran {self.ran:.3g}{unit}: {self.why}"
        asked, ran = np.asarray(self.asked), np.asarray(self.ran)
        changed = ~np.isclose(asked, ran, rtol=1e-9, atol=0.0)
        j = int(np.argmax(np.where(changed, np.abs(asked - ran), -np.inf)))
        name = self.joints[j] if self.joints else f"joint {j}"
        return (
            f"adjusted: {self.what} asked {asked[j]:.3g}{unit}, ran {ran[j]:.3g}{unit} on {name} "
            f"({int(changed.sum())} of {changed.size} joints changed): {self.why}"
        )


def adjusted(
    what: str,
    asked: Any,
    ran: Any,
    why: str,
    *,
    unit: str = "",
    joints: Sequence[str] | None = None,
) -> Adjustment | None:
    """An :class:`Adjustment` if ``ran`` differs from ``asked`` (relative 1e-9; a scalar
    ``asked`` is broadcast to ``ran``'s joints), else ``None``."""
    a = np.asarray(asked, dtype=float)
    r = np.asarray(ran, dtype=float)
    if r.ndim == 0 and a.ndim == 0:
        if np.isclose(a, r, rtol=1e-9, atol=0.0):
            return None
        return Adjustment(what=what, asked=float(a), ran=float(r), why=why, unit=unit)
    a = np.broadcast_to(a, r.shape)
    if np.allclose(a, r, rtol=1e-9, atol=0.0):
        return None
    names = None if joints is None else tuple(joints)
    return Adjustment(
        what=what,
        asked=tuple(float(x) for x in a),
        ran=tuple(float(x) for x in r),
        why=why,
        unit=unit,
        joints=names,
    )
