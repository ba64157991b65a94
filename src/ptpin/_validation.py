"""Checks shared by the parameter dataclasses (private)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .errors import ConfigurationError

__all__ = ["check_real", "per_joint"]


def check_real(
    name: str,
    value: Any,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    unit: str = "",
) -> float:
    """``value`` as a finite float, or a ConfigurationError naming the allowed range."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ConfigurationError(f"{name} must be a real number, got {value!r}") from None
    bad = not math.isfinite(x)
    bad |= gt is not None and not x > gt
    bad |= ge is not None and not x >= ge
    bad |= lt is not None and not x < lt
    if bad:
        raise ConfigurationError(f"{name} must be {_range(gt, ge, lt)}{_unit(unit)}, got {value!r}")
    return x


def per_joint(
    name: str,
    value: Any,
    n: int | None = None,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    unit: str = "",
) -> np.ndarray:
    """A scalar or per-joint value as a float array, checked elementwise.

    Returns a 0-d array for a scalar when ``n`` is None, else shape (n,).
    With ``n`` None a (B, n) array (one row per batch item) is accepted too.
    """
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigurationError(
            f"{name} must be a real number or one per joint, got {value!r}"
        ) from None
    if arr.ndim > (1 if n is not None else 2):
        raise ConfigurationError(
            f"{name} must be a scalar or one value per joint, got shape {arr.shape}"
        )
    if n is not None:
        if arr.ndim == 1 and arr.size != n:
            raise ConfigurationError(
                f"{name} must be a scalar or have {n} entries (one per joint), got {arr.size}"
            )
        arr = np.broadcast_to(arr, (n,)).copy()
    flat = np.atleast_1d(arr)
    bad = ~np.isfinite(flat)
    if gt is not None:
        bad |= ~(flat > gt)
    if ge is not None:
        bad |= ~(flat >= ge)
    if lt is not None:
        bad |= ~(flat < lt)
    if bad.any():
        where = f" (entry {int(np.argmax(bad))})" if flat.size > 1 else ""
        raise ConfigurationError(
            f"{name} must be {_range(gt, ge, lt)}{_unit(unit)}, got {flat.tolist() if flat.size > 1 else flat[0]}{where}"
        )
    return arr


def _range(gt: float | None, ge: float | None, lt: float | None) -> str:
    parts = []
    if gt is not None:
        parts.append(f"> {gt:g}")
    if ge is not None:
        parts.append(f">= {ge:g}")
    if lt is not None:
        parts.append(f"< {lt:g}")
    return "finite and " + " and ".join(parts) if parts else "finite"


def _unit(unit: str) -> str:
    return f" [{unit}]" if unit else ""
