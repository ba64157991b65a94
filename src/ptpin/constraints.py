"""Constraints from the URDF: default error bounds, reference checks, and the
velocity bound the barrier implies.

Defaults for a robot (:func:`default_bounds`), per joint:

- eta_T (the error bound after T) = 2 % of the joint's range, clipped to
  [eta_min, 0.05] rad (or m); 0.05 for joints without limits (continuous).
  eta_min = (k_alpha + 2 c_alpha m / T) h / kappa is the smallest bound whose
  position loop, gain (k_alpha + c_alpha rho) / eta, the control step h still
  resolves up to rho = 2 m / T (twice the starting rate; 0.034 rad at 1 ms
  with the paper's gains): a tighter bound would cap rho below its starting
  value and the scaling would do nothing.
- L2 (the barrier on xi2 = x2 - alpha1) = the URDF velocity limit, clipped
  to [2 sqrt(k_alpha / eta_T), sqrt(kappa / (2 h) - k_u)]: the lower end
  keeps the velocity loop (gain k_u + L2^2) at least four times faster than
  the position loop (k_alpha / eta_T) after T, the upper end lets the fixed
  gain use at most half of what the control step h resolves, leaving the
  other half to the prescribed-time gain c_u rho (see
  :mod:`ptpin.controllers.prescribed_time`). 10 (the paper's) without a limit.

Before a run, :func:`check_reference` refuses a reference that leaves the
position limits, exceeds the velocity limits, or whose band
q_d(t) +- eta(t) leaves the position limits: the barrier keeps
|q - q_d| < eta, so with the band inside the limits q stays inside too.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ._validation import check_real, per_joint
from .errors import ConfigurationError
from .performance import PerformanceFunction
from .robot import Robot
from .trajectories import ReferenceSample, Trajectory

__all__ = [
    "DEFAULT_VARIANT",
    "ReferenceLimitError",
    "VelocityBound",
    "check_reference",
    "default_bounds",
    "default_performance",
    "implied_velocity_bound",
    "tracking_params",
]


class ReferenceLimitError(ConfigurationError):
    """A reference leaves a joint's position or velocity limits.

    Attributes:
        joint: Name of the joint.
        t: First time [s] at which the limit is left.
    """

    def __init__(self, message: str, *, joint: str, t: float) -> None:
        super().__init__(message)
        self.joint = joint
        self.t = t


#: The prescribed-time variant of :func:`tracking_params` (and so of ``make_controller("ptc")``
#: and ``ptpin track``): the arrival blend (:mod:`ptpin.arrival`). The bare
#: :class:`~ptpin.controllers.PrescribedTimeParams` keep the paper's Section 4 set-up.
DEFAULT_VARIANT = "blend"


def default_bounds(
    robot: Robot,
    *,
    dt: float = 1e-3,
    k_alpha: float = 1.0,
    c_alpha: float = 2.0,
    k_u: float = 1.0,
    gain_step: float = 0.5,
    T: float = 1.0,
    m: float = 4.0,
    variant: str = DEFAULT_VARIANT,
) -> dict[str, np.ndarray]:
    """Per-joint ``eta_T`` and ``L2`` from the robot's URDF limits (see the module doc).

    ``variant="blend"`` (:mod:`ptpin.arrival`): the bound no longer sets a loop
    gain (:mod:`ptpin.tuning`), so eta_T = 2 % of the range clipped to
    [1e-3, 0.05] only, which keeps the band inside any joint of at least 5 mm.
    """
    dt, T = check_real("dt", dt, gt=0, unit="s"), check_real("T", T, gt=0, unit="s")
    lo, hi = robot.position_limits
    span = hi - lo
    eta_min = min((k_alpha + 2.0 * c_alpha * m / T) * dt / gain_step, 0.05)
    if variant == "blend":
        eta_min = 1e-3
    eta_T = np.where(np.isfinite(span), np.clip(0.02 * span, eta_min, 0.05), 0.05)
    l_min = 2.0 * np.sqrt(k_alpha / eta_T)
    l_max = np.sqrt(max(0.5 * gain_step / dt - k_u, 0.0))
    vel = robot.velocity_limit
    L2 = np.minimum(np.maximum(np.where(np.isfinite(vel), vel, 10.0), l_min), l_max)
    return {"eta_T": eta_T, "L2": L2}


def tracking_params(
    robot: Robot, *, dt: float = 1e-3, compensation: str = "full", **overrides: Any
):
    """:class:`~ptpin.controllers.PrescribedTimeParams` for a robot: the
    :data:`DEFAULT_VARIANT` (the arrival blend; ``variant="paper"`` for the
    paper's laws), bounds from its URDF (:func:`default_bounds`), eta0 = 4 eta_T, ``auto_eta0`` on,
    the given compensation, and the variant's observer: the blend's own (``observer=None``,
    its linear ESO), the paper's PTESO kept linear after t_F
    (``after_t_F="linear"``: the paper's sign-based phase assumes a bound K
    on the disturbance's rate that an arbitrary robot and disturbance do not
    give); keyword arguments override any field."""
    from .controllers.prescribed_time import PrescribedTimeParams
    from .observer import PTESOParams

    def peak(name: str, default: float) -> float:  # the largest of a scalar or per-joint gain
        return float(np.max(per_joint(name, overrides.get(name, default), gt=0)))

    variant = str(overrides.get("variant", DEFAULT_VARIANT))
    b = default_bounds(
        robot,
        dt=dt,
        k_alpha=peak("k_alpha", 1.0),
        c_alpha=peak("c_alpha", 2.0),
        k_u=peak("k_u", 1.0),
        T=overrides.get("T", 1.0),
        m=check_real("m", overrides.get("m", 4.0), gt=0),
        variant=variant,
    )
    fields: dict[str, Any] = {
        "variant": DEFAULT_VARIANT,
        "eta_T": tuple(b["eta_T"].tolist()),
        "eta0": tuple((4.0 * b["eta_T"]).tolist()),
        "L2": tuple(b["L2"].tolist()),
        "compensation": compensation,
        "auto_eta0": True,
        "observer": PTESOParams(after_t_F="linear") if variant == "paper" else None,
    }
    fields.update(overrides)
    return PrescribedTimeParams(**fields)


def default_performance(robot: Robot, *, dt: float = 1e-3) -> PerformanceFunction:
    """The bound eta(t) the prescribed-time controller imposes with :func:`tracking_params`
    (to score other controllers against the same bound)."""
    from .performance import PrescribedTimePerformance

    p = tracking_params(robot, dt=dt)
    return PrescribedTimePerformance(eta0=p.eta0, eta_T=p.eta_T, k=p.k_eta, c=p.c_eta, T=p.T, m=p.m)


def _grid(duration: float, step: float | None) -> np.ndarray:
    if step is None:
        step = min(1e-3, duration / 2000.0)
    return np.arange(0.0, duration + 0.5 * step, step)


def _check_names(robot: Robot, reference: object) -> None:
    """A named reference (``reference.names``) names the robot's joints in its order, or
    names none of them (then by position, with a warning); else a ConfigurationError."""
    from .trajectories.spline import column_order

    names = getattr(reference, "names", None)
    joints = list(robot.joint_names)
    if names is None or list(names) == joints:
        return
    source = f"the reference's columns ({', '.join(names)})"
    order = column_order(names, joints, source=source)
    if order is not None:  # the same joints in another order: the file was read by position
        raise ConfigurationError(
            f"{source} name the joints of robot {robot.name!r} in another order than its own "
            f"({', '.join(joints)}); read the file with from_csv(path, "
            "joint_names=robot.joint_names) to match the columns by name"
        )


def check_reference(
    robot: Robot,
    reference: Trajectory | Callable[[float], ReferenceSample],
    duration: float,
    *,
    eta: PerformanceFunction | np.ndarray | float | None = None,
    step: float | None = None,
    velocity: bool = True,
) -> None:
    """Refuse a reference that the robot cannot follow inside its limits.

    Args:
        robot: The robot (its URDF limits).
        reference: The reference.
        duration: Time span to check [s].
        eta: The error bound: a performance function, or a constant; when
            given, q_d(t) +- eta(t) must stay inside the position limits.
        step: Sampling step [s]; default min(1 ms, duration / 2000).
        velocity: Also check |v_d| against the velocity limits.

    A reference that names its joints (a :class:`~ptpin.trajectories.Spline` read
    by :func:`~ptpin.trajectories.from_csv` without ``joint_names``) must name the
    robot's joints in the robot's order.

    Raises:
        ReferenceLimitError: Naming the joint, the time and the values.
        ConfigurationError: The reference's joint names are not the robot's, in its order.
    """
    _check_names(robot, reference)
    t = _grid(duration, step)
    names = robot.joint_names
    lo, hi = robot.position_limits
    vmax = robot.velocity_limit
    for ti in t:
        ref = reference(float(ti))
        q = np.asarray(ref.q, dtype=float)
        if eta is None:
            band = np.zeros(robot.nv)
        elif isinstance(eta, PerformanceFunction):
            band = np.broadcast_to(eta.value(float(ti)), (robot.nv,))
        else:
            band = np.broadcast_to(np.asarray(eta, dtype=float), (robot.nv,))
        below = q - band < lo
        above = q + band > hi
        if below.any() or above.any():
            j = int(np.argmax(below | above))
            side, limit = ("lower", lo[j]) if below[j] else ("upper", hi[j])
            what = "the reference" if eta is None else f"the band q_d +- eta (eta = {band[j]:.4g})"
            raise ReferenceLimitError(
                f"{what} leaves the {side} position limit of joint {names[j]!r} at t = {ti:.4g} s: "
                f"q_d = {q[j]:.4g}, limit = {limit:.4g}; allowed range [{lo[j]:.4g}, {hi[j]:.4g}]",
                joint=names[j],
                t=float(ti),
            )
        if velocity:
            fast = np.abs(np.asarray(ref.v, dtype=float)) > vmax
            if fast.any():
                j = int(np.argmax(fast))
                raise ReferenceLimitError(
                    f"the reference exceeds the velocity limit of joint {names[j]!r} at t = {ti:.4g} s: "
                    f"|v_d| = {abs(ref.v[j]):.4g} > {vmax[j]:.4g}",
                    joint=names[j],
                    t=float(ti),
                )


@dataclass(frozen=True)
class VelocityBound:
    """The joint-speed bound the barrier on xi2 implies, per joint [rad/s].

    |x2| < |x_d'| + |alpha1 - x_d'| + L2, with |alpha1 - x_d'| <=
    (|eta'| + k_alpha + c_alpha rho) since |xi1| < 1.

    Attributes:
        before_T: max over [0, T) (with rho at its cap).
        after_T: max over [T, duration] (rho = 0, eta' = 0).
        limit: The URDF velocity limit, for comparison.
    """

    before_T: np.ndarray
    after_T: np.ndarray
    limit: np.ndarray

    @property
    def within_limit_after_T(self) -> np.ndarray:
        """Per joint: does the bound after T respect the URDF limit?"""
        return self.after_T <= self.limit


def implied_velocity_bound(
    controller: Any, reference: Trajectory | Callable[[float], ReferenceSample], duration: float
) -> VelocityBound:
    """The speed bound a :class:`~ptpin.controllers.PrescribedTimeController` guarantees while its barriers hold.

    For the blend variant (:mod:`ptpin.arrival`) alpha1 - x_r' = -k_alpha xi1, so
    |x2| < |x_d' + delta'| + k_alpha + L2 (delta' from the controller's blend once it
    has started, else 0).
    """
    g = controller.gains.as_dict()
    T = controller.params.T
    t = _grid(duration, None)
    vd = np.abs(np.array([np.asarray(reference(float(ti)).v, dtype=float) for ti in t]))
    if controller.params.variant == "blend":
        return _blend_velocity_bound(controller, reference, t, g)
    before = t < T
    from .performance import PrescribedTimePerformance

    perf = PrescribedTimePerformance(
        eta0=g["eta0"], eta_T=g["eta_T"], k=g["k_eta"], c=g["c_eta"], T=T, m=controller.params.m
    )
    eta_dot = np.abs(np.array([perf.derivative(float(ti)) for ti in t[before]])).reshape(
        -1, controller.n
    )
    rho = np.array([controller.scaling.rate(float(ti), controller.rho_max) for ti in t[before]])[
        :, None
    ]
    gap_before = eta_dot + g["k_alpha"] + g["c_alpha"] * rho
    b_before = (
        (vd[before] + gap_before).max(axis=0) + g["L2"] if before.any() else np.zeros(controller.n)
    )
    b_after = (
        (vd[~before].max(axis=0) if (~before).any() else np.zeros(controller.n))
        + g["k_alpha"]
        + g["L2"]
    )
    return VelocityBound(before_T=b_before, after_T=b_after, limit=controller.robot.velocity_limit)


def _blend_velocity_bound(controller: Any, reference, t: np.ndarray, g: dict) -> VelocityBound:
    blend = getattr(controller, "blend", None)
    speed = []
    for ti in t:
        v = np.asarray(reference(float(ti)).v, dtype=float)
        dv = blend.evaluate(float(ti))[1] if blend is not None else 0.0
        speed.append(np.abs(v + dv))
    speed = np.array(speed) + g["k_alpha"] + g["L2"]
    before = t < controller.params.T
    n = controller.n
    return VelocityBound(
        before_T=speed[before].max(axis=0) if before.any() else np.zeros(n),
        after_T=speed[~before].max(axis=0) if (~before).any() else np.zeros(n),
        limit=controller.robot.velocity_limit,
    )
