"""Metrics: plain functions of a :class:`~ptpin.result.SimulationResult`.

Every function works per joint and returns arrays of size nv unless said
otherwise. "After T" means samples with t >= T.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .result import SimulationResult

__all__ = [
    "bound_violations",
    "limit_violations",
    "max_abs_after",
    "observer_errors",
    "position_limit_violations",
    "rms_after",
    "stop_contacts",
    "summary",
    "time_to_enter",
    "torque_total_variation",
    "total_disturbance",
    "velocity_limit_violations",
]


def _after(result: SimulationResult, t0: float) -> np.ndarray:
    return result.t >= t0


def max_abs_after(x: np.ndarray, result: SimulationResult, t0: float) -> np.ndarray:
    """max |x| over samples with t >= t0, per column (nan if there are none)."""
    sel = _after(result, t0)
    if not sel.any():
        return np.full(x.shape[1:], np.nan)
    return np.max(np.abs(x[sel]), axis=0)


def rms_after(x: np.ndarray, result: SimulationResult, t0: float) -> np.ndarray:
    """Root mean square of x over samples with t >= t0, per column."""
    sel = _after(result, t0)
    if not sel.any():
        return np.full(x.shape[1:], np.nan)
    return np.sqrt(np.mean(np.square(x[sel]), axis=0))


def bound_violations(result: SimulationResult, eta: np.ndarray | None = None) -> int:
    """Number of samples in which some joint has |e1| >= eta.

    Args:
        result: A run.
        eta: The bound, shape (N, nv) or (nv,); default the controller's
            logged ``eta``.
    """
    bound = result.internal("eta") if eta is None else np.broadcast_to(eta, result.error.shape)
    return int(np.any(np.abs(result.error) >= bound, axis=1).sum())


def limit_violations(result: SimulationResult) -> int:
    """Number of samples in which some joint is outside its URDF position limits."""
    lo = np.asarray(result.meta.get("position_lower", []), dtype=float)
    hi = np.asarray(result.meta.get("position_upper", []), dtype=float)
    if lo.size == 0:
        return 0
    q = result.joint_pos
    return int(np.any((q < lo) | (q > hi), axis=1).sum())


def position_limit_violations(result: SimulationResult) -> int:
    """Number of samples in which some joint is outside its URDF position limits
    (with hard stops on, by at most the stops' penetration)."""
    return limit_violations(result)


def velocity_limit_violations(result: SimulationResult) -> int:
    """Number of samples in which some joint moves faster than its URDF velocity limit."""
    vmax = np.asarray(result.meta.get("velocity_limit", []), dtype=float)
    if vmax.size == 0 or len(result) == 0:
        return 0
    return int(np.any(np.abs(result.v) > vmax, axis=1).sum())


def stop_contacts(result: SimulationResult) -> int:
    """Number of samples in which some joint presses against a hard stop
    (0 when the run did not model stops)."""
    if result.stop_contact is None or len(result) == 0:
        return 0
    return int(np.any(result.stop_contact, axis=1).sum())


def time_to_enter(result: SimulationResult, bound: np.ndarray | float) -> np.ndarray:
    """Per joint, the first time [s] after which |e1| < bound for the rest of the run.

    0 if the error never leaves the bound, inf if it is outside at the end.
    """
    inside = np.abs(result.error) < np.broadcast_to(bound, result.error.shape)
    out = np.empty(inside.shape[1])
    for j in range(inside.shape[1]):
        outside = np.flatnonzero(~inside[:, j])
        if outside.size == 0:
            out[j] = 0.0
        elif outside[-1] == len(result) - 1:
            out[j] = np.inf
        else:
            out[j] = result.t[outside[-1] + 1]
    return out


def torque_total_variation(result: SimulationResult) -> np.ndarray:
    """sum_k |tau_k+1 - tau_k| of the applied torque per joint [N·m]."""
    if len(result) < 2:
        return np.zeros(result.tau.shape[1])
    return np.sum(np.abs(np.diff(result.tau, axis=0)), axis=0)


def total_disturbance(result: SimulationResult) -> np.ndarray:
    """The true extended state x3 = q'' - u [rad/s²], in the controller's coordinates.

    x2' = x3 + u (9), so x3 is what the ESO's z3 estimates: with
    compensation "none" all of -M^-1 (C v + G + F + tau_d); with "full" only
    what the model misses. Uses the input the plant received (``u_applied``,
    which differs from the law's ``u`` while the torque is scaled to the
    effort limits) when it was logged, else ``u``.
    """
    u = result.internals.get("u_applied")
    return result.ddq - (u if u is not None else result.internal("u"))


def observer_errors(result: SimulationResult) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """phi1 = x1 - z1 [rad], phi2 = x2 - z2 [rad/s], phi3 = x3 - z3 [rad/s²]."""
    phi1 = result.internal("phi1")
    phi2 = result.v - result.internal("z2")
    phi3 = total_disturbance(result) - result.internal("z3")
    return phi1, phi2, phi3


def summary(
    result: SimulationResult, T: float, eta_T: np.ndarray | float | None = None
) -> dict[str, Any]:
    """The standard per-run metrics as plain data (lists per joint).

    Args:
        result: A run.
        T: Prescribed time [s]; "after T" metrics use t >= T.
        eta_T: Final bound for ``time_to_enter``; default the last logged eta.
    """
    e = result.error
    has_eta = "eta" in result.internals
    if eta_T is None and has_eta:
        eta_T = result.internals["eta"][-1]
    out: dict[str, Any] = {
        "joints": result.joint_names,
        "bound_violations": bound_violations(result) if has_eta else None,
        "limit_violations": limit_violations(result),
        "position_limit_violations": position_limit_violations(result),
        "velocity_limit_violations": velocity_limit_violations(result),
        "stop_contacts": stop_contacts(result),
        "max_abs_e1_after_T": max_abs_after(e, result, T).tolist(),
        "rms_e1_after_T": rms_after(e, result, T).tolist(),
        "time_to_enter_final_bound": time_to_enter(result, eta_T).tolist()
        if eta_T is not None
        else None,
        "max_abs_tau": np.max(np.abs(result.tau), axis=0).tolist() if len(result) else [],
        "torque_total_variation": torque_total_variation(result).tolist(),
        "saturated_fraction": result.saturated_fraction.tolist(),
    }
    if "xi1" in result.internals:
        out["max_abs_xi1"] = np.max(np.abs(result.internals["xi1"]), axis=0).tolist()
        out["max_abs_xi2"] = np.max(np.abs(result.internals["xi2"]), axis=0).tolist()
    if {"u", "z2", "z3", "phi1"} <= result.internals.keys():
        _, _, phi3 = observer_errors(result)
        out["max_abs_phi3_after_T"] = max_abs_after(phi3, result, T).tolist()
    return out
