"""Metrics: plain functions of a :class:`~ptpin.result.SimulationResult`.

Every function works per joint and returns arrays of size nv unless said
otherwise. "After T" means samples with t >= T. The run metrics come from
the one scorer and schema of :mod:`ptpin.scores`; :func:`summary` gives
them all.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .result import SimulationResult
from .scores import SCHEMA, score_result

__all__ = [
    "NOISE_FLOOR",
    "above_noise",
    "bound_violations",
    "eta_relaxation_max",
    "limit_violations",
    "max_abs_after",
    "max_abs_feedback_torque",
    "observer_errors",
    "position_limit_violations",
    "rms_after",
    "stop_contacts",
    "summary",
    "time_to_enter",
    "torque_total_variation",
    "total_disturbance",
    "unrelaxed_bound_violations",
    "velocity_limit_violations",
    "velocity_limit_violations_per_joint",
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
    """Number of samples in which some joint has |e1| >= eta (:mod:`ptpin.scores`).

    Args:
        result: A run.
        eta: The bound, shape (N, nv) or (nv,); default the controller's
            logged ``eta``.
    """
    bound = result.internal("eta") if eta is None else eta
    return int(score_result(result, np.inf, eta=bound)["bound_violations"])


def position_limit_violations(result: SimulationResult) -> int:
    """Number of samples in which some joint is outside its URDF position limits."""
    return int(score_result(result, np.inf)["position_limit_violations"])


def velocity_limit_violations(result: SimulationResult) -> int:
    """Number of samples in which some joint's |v| exceeds its URDF velocity limit."""
    return int(score_result(result, np.inf)["velocity_limit_violations"])


def velocity_limit_violations_per_joint(result: SimulationResult) -> list[int]:
    """Per joint, the number of samples in which its |v| exceeds its URDF velocity limit
    (the result's ``meta["velocity_limit"]``; none where it has none)."""
    vmax = np.asarray(result.meta.get("velocity_limit", [np.inf] * result.v.shape[1]), float)
    with np.errstate(invalid="ignore"):
        return np.sum(np.abs(result.v) > vmax, axis=0).astype(int).tolist()


#: The former name of :func:`position_limit_violations`.
limit_violations = position_limit_violations


#: Below this share of the bound (eta_T) a signed or absolute quantity [rad or m] is
#: rounding, not physics: 1e7 control steps of double-precision rounding (2.2e-16 each)
#: accumulate to about 2e-9 of the values they round. ``ptpin track`` prints such
#: values as 0 (:func:`above_noise`); metrics.json keeps the computed number.
NOISE_FLOOR = 1e-9


def above_noise(x: float, scale: float) -> float:
    """``x``, or 0.0 where ``|x| < NOISE_FLOOR * scale`` (``scale`` the bound it is
    measured against, e.g. eta_T [rad or m])."""
    return 0.0 if abs(x) < NOISE_FLOOR * abs(scale) else float(x)


def eta_relaxation_max(result: SimulationResult) -> float:
    """The largest relaxation of the bound the controller logged (``eta_relaxation``
    [rad]: how far it widened eta while the torque was not available); 0 if none."""
    r = result.internals.get("eta_relaxation")
    return float(np.max(r)) if r is not None and np.size(r) else 0.0


def unrelaxed_bound_violations(result: SimulationResult) -> int:
    """Samples in which some joint has |e1| >= eta - eta_relaxation: outside the bound the
    user set (eta_T + |delta| for the blend) before the controller relaxed it; 0 without a
    logged relaxation (then see :func:`bound_violations`)."""
    r = result.internals.get("eta_relaxation")
    if r is None or "eta" not in result.internals or not np.any(r):
        return 0
    return bound_violations(result, eta=result.internals["eta"] - r)


def max_abs_feedback_torque(result: SimulationResult, robot: Any) -> np.ndarray:
    """Per joint, the peak torque beyond what the reference alone needs [N·m].

    "What the reference alone needs" is the controller's torque at zero error:
    with the same model terms and disturbance estimate, the acceleration the
    reference asks for. For a controller that logs its law ``u`` [rad/s²] and
    disturbance estimate ``z3`` (the prescribed-time one), tau - tau(e = 0) =
    M(q) (u + z3 - a_ref). Otherwise it is tau_cmd - (M(q) a_ref + C(q, v) v
    + G(q) + URDF damping and friction), the torque beyond the reference's
    inverse dynamics at the measured state.
    """
    import pinocchio as pin

    model, data = robot.model, robot.model.createData()
    has_law = {"u", "z3"} <= result.internals.keys()
    peak = np.zeros(robot.nv)
    for k in range(len(result)):
        q = result.q[k]
        if has_law:
            M = pin.crba(model, data, q)
            M = np.triu(M) + np.triu(M, 1).T
            fb = M @ (result.internals["u"][k] + result.internals["z3"][k] - result.a_ref[k])
        else:
            v = result.v[k]
            ff = pin.rnea(model, data, q, v, result.a_ref[k])
            ff = ff + robot.damping * v + robot.friction * np.tanh(v / 0.1)
            fb = result.tau_cmd[k] - ff
        np.maximum(peak, np.abs(fb), out=peak)
    return peak


def stop_contacts(result: SimulationResult) -> int:
    """Number of samples in which some joint presses against a hard stop
    (0 when the run did not model stops; :mod:`ptpin.scores`)."""
    n = score_result(result, np.inf)["stop_contacts"]
    return int(n) if np.isfinite(n) else 0


def time_to_enter(result: SimulationResult, bound: np.ndarray | float) -> np.ndarray:
    """Per joint, the first time [s] after which |e1| < bound for the rest of the run.

    0 if the error never leaves the bound, inf if it is outside at the end.
    """
    return score_result(result, np.inf, final_bound=bound)["time_to_enter_final_bound"]


def torque_total_variation(result: SimulationResult) -> np.ndarray:
    """sum_k |tau_k+1 - tau_k| of the applied torque per joint [N·m]."""
    return score_result(result, np.inf)["torque_total_variation"]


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
    result: SimulationResult,
    T: float,
    eta_T: np.ndarray | float | None = None,
    *,
    eta: np.ndarray | None = None,
) -> dict[str, Any]:
    """Every metric of the schema (:data:`ptpin.scores.SCHEMA`) as plain data:
    a list per joint for per-joint metrics, a number per run otherwise,
    ``None`` where a metric does not apply (no bound, no such internals).

    Args:
        result: A run.
        T: Prescribed time [s]; "after T" metrics use t >= T (``nan`` with no such sample).
        eta_T: Final bound for ``time_to_enter_final_bound``; default the last logged eta.
        eta: The bound eta(t) for ``bound_violations``, (N, nv) or (nv,);
            default the controller's logged ``eta``.
    """
    if eta_T is None and "eta" in result.internals and len(result):
        eta_T = result.internals["eta"][-1]
    values = score_result(result, T, final_bound=eta_T, eta=eta)
    out: dict[str, Any] = {"joints": result.joint_names}
    for m in SCHEMA:
        val = values[m.name]
        if m.per_joint:
            out[m.name] = (
                None if np.all(np.isnan(val)) and not _nan_means_after(m.name) else val.tolist()
            )
        elif m.name == "diverged":
            out[m.name] = bool(val)
        elif m.unit == "samples":
            out[m.name] = int(val) if np.isfinite(val) else None
        else:
            out[m.name] = float(val)
    return out


def _nan_means_after(name: str) -> bool:
    """Metrics whose ``nan`` says "no sample after T" (kept as a list of nan)."""
    return name.endswith("_after_T")
