"""Every controller from one closed-loop bandwidth, and peak-torque matching
(``/shared/spec/evaluation.md``, "Matching").

After the transient every controller here linearises, per joint and model
compensated, to e'' + k_d e' + k_p e = residual. :func:`tune` builds a
controller by name for a bandwidth omega [rad/s] and returns what it was
tuned to (omega, zeta, k_o, k_p [1/s²], k_d [1/s]):

- ``pd-gravity``, ``computed-torque``: k_p = omega^2, k_d = 2 zeta omega
  (PD + gravity per joint with the start inertia M_jj(q0) as the torque gain);
- ``pid``: the same omega_n = omega with its three closed-loop poles together
  (the usual PID design), i.e. the triple pole at -omega / sqrt(3): k_p =
  omega^2, k_d = sqrt(3) omega, k_i = omega^3 / (3 sqrt(3)); its zeta is fixed
  at sqrt(3) / 2 ~ 0.87 (:data:`PID_ZETA`; the ``zeta`` argument does not apply);
- ``adrc`` (no model but M), ``adrc-ff`` (ADRC with model feed-forward),
  ``computed-torque-eso``: k_p = omega^2, k_d = 2 zeta omega, ESO poles at
  k_o omega (``adrc`` has zeta = 1 built in and refuses another);
- ``ptc`` (the prescribed-time controller users get: the blend variant, full
  model compensation, a linear ESO at k_o omega), ``ptc-paper`` (the
  paper's laws, full model compensation, its PTESO tuned from omega: after t_F
  the product of its poles is (k_o omega)^3, :func:`~ptpin.observer.pteso_from_bandwidth`)
  and ``ptc-paper-section4`` (the same with the Section-4 PTESO, W = W_max / 4 after
  t_F, whatever omega): the gains derived from omega and zeta (:mod:`ptpin.tuning`);
  kp and kd are read back from
  :meth:`~ptpin.controllers.PrescribedTimeController.linearised_gains`
  (:func:`linearised_values`), and a PTESO's k_o is its bandwidth after t_F over
  omega (:func:`~ptpin.observer.after_t_F_bandwidth`). The paper's tau = M u form is
  no named controller (``compensation="none"`` of the parameters).

:func:`match_peak_torque` finds the bandwidth at which a controller's peak
|tau| equals a target within a relative tolerance (default 2 %), by
a bracketing root search on log omega (Brent's method, then bisection),
assuming the peak grows with omega; a diverged run counts as an infinite peak.
It refuses (a :class:`~ptpin.errors.ConfigurationError` saying why) rather
than return a bracket edge: a target met only at the upper bound (a flat,
e.g. saturated, peak) or a peak that jumps across it (not monotone there).
:func:`saturation_note` says whether a run's peak is an effort limit (a
saturated reference is no target: see :mod:`ptpin.evaluation`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._validation import check_real
from .controllers import pid as _pid
from .errors import ConfigurationError, SimulationDivergedError, UnknownNameError
from .registry import linearised_values, names, spec
from .robot import Robot
from .tracking import CONTROLLERS

__all__ = [
    "PID_ZETA",
    "SATURATION_RTOL",
    "TUNABLE",
    "Match",
    "factory",
    "linearised_values",
    "match_peak_torque",
    "saturation_note",
    "tune",
]

#: Controllers :func:`tune` builds from one bandwidth: every named controller.
TUNABLE = CONTROLLERS

#: A peak |tau| within this share of the joint's effort limit is saturated (:func:`saturation_note`).
SATURATION_RTOL = 0.02
#: The PID's damping ratio (declared with the PID, :mod:`ptpin.controllers.pid`).
PID_ZETA = _pid.PID_ZETA


def tune(
    name: str,
    robot: Robot,
    bandwidth: float,
    *,
    dt: float = 1e-3,
    k_o: float = 4.0,
    zeta: float = 1.0,
) -> tuple[Any, dict[str, float]]:
    """A controller of :data:`TUNABLE` tuned to one closed-loop bandwidth.

    Args:
        name: Controller name.
        robot: The controller's model.
        bandwidth: omega [rad/s], > 0.
        dt: Control period [s].
        k_o: Observer poles at k_o omega (ESO-based controllers), > 0.
        zeta: Damping ratio, > 0.

    Returns:
        (controller, {"omega", "zeta", "k_o", "kp", "kd"} as tuned, nan where
        the controller has no such value, and "asked": ``bandwidth``; a
        prescribed-time controller's "omega" is its linearised omega_n, which
        need not equal it).
    """
    omega = check_real("bandwidth", bandwidth, gt=0, unit="rad/s")
    k_o = check_real("k_o", k_o, gt=0)
    zeta = check_real("zeta", zeta, gt=0)
    if name not in names():
        raise UnknownNameError("controller", name, names())
    ctrl, values = spec(name).tune(robot, omega, float(dt), k_o, zeta)
    return ctrl, {**values, "asked": omega}


def factory(
    name: str, bandwidth: float, *, k_o: float = 4.0, zeta: float = 1.0
) -> Callable[[Robot, float], Any]:
    """(model, control period) -> :func:`tune`'s controller: a scenario's controller factory."""

    def make(model: Robot, dt: float) -> Any:
        return tune(name, model, bandwidth, dt=dt, k_o=k_o, zeta=zeta)[0]

    return make


@dataclass(frozen=True)
class Match:
    """The outcome of :func:`match_peak_torque`.

    Attributes:
        omega: The matched bandwidth [rad/s].
        peak: The peak |tau| there [N·m].
        target: The target peak [N·m].
        evaluations: Runs made.
        tuned: :func:`tune`'s values at ``omega``.
    """

    omega: float
    peak: float
    target: float
    evaluations: int
    tuned: dict[str, float] = field(default_factory=dict)


def saturation_note(tau: np.ndarray, limit: np.ndarray, rtol: float = SATURATION_RTOL) -> str:
    """Why a run's peak |tau| is an effort limit, or "" where it is not.

    The peak saturates where, on the joint where |tau| peaks, it is within
    ``rtol`` of that joint's (finite) effort limit: the applied torque is
    capped there, so it says nothing of what the controller asked for.

    Args:
        tau: Applied torque [N·m], (N, nv).
        limit: Effort limits [N·m], (nv,) (inf: none).
        rtol: Relative closeness to the limit, in (0, 1).
    """
    rtol = check_real("rtol", rtol, gt=0, lt=1)
    peaks = np.max(np.abs(np.asarray(tau, dtype=float)), axis=0)
    j = int(np.argmax(peaks))
    lim = float(np.asarray(limit, dtype=float)[j])
    if not (math.isfinite(lim) and peaks[j] >= (1.0 - rtol) * lim):
        return ""
    return (
        f"its peak |tau| {peaks[j]:.4g} N·m on joint {j} is within {100 * rtol:g} % of that "
        f"joint's effort limit {lim:.4g} N·m"
    )


def _log_peak(peak_of: Callable[[float], float], omega: float, target: float) -> float:
    """log(peak / target) at omega, +inf where the run diverged or the
    controller cannot be built (e.g. a bandwidth the control step cannot resolve)."""
    try:
        peak = float(peak_of(omega))
    except (SimulationDivergedError, ConfigurationError):
        return math.inf
    return math.log(peak / target) if peak > 0 else -math.inf


def match_peak_torque(
    name: str,
    robot: Robot,
    target: float,
    peak_of: Callable[[float], float],
    *,
    dt: float = 1e-3,
    k_o: float = 4.0,
    zeta: float = 1.0,
    start: float | None = None,
    bounds: tuple[float, float] | None = None,
    rtol: float = 0.02,
    xtol: float = 0.01,
    max_evaluations: int = 40,
) -> Match:
    """The largest bandwidth whose peak |tau| is at most ``target`` (1 + rtol),
    found to ``xtol`` (relative, in omega), and whose peak is at least
    ``target`` (1 - rtol): the peak equals the target within ``rtol``.

    The bracket grows from ``start`` by factors of 2 (a very soft loop lets
    the disturbance swing the arm into its limits, so the peak is not
    monotone far below any sensible bandwidth); where the peak hardly depends
    on omega, the largest of the bandwidths that meet it is taken.

    Args:
        name: Controller name (for the tuned values and messages).
        robot: The controller's model.
        target: Peak |tau| to reach [N·m], > 0.
        peak_of: omega [rad/s] -> peak |tau| [N·m] (diverged or unbuildable: infinite).
        dt, k_o, zeta: As for :func:`tune`.
        start: First bandwidth tried [rad/s]; default the geometric mean of the bounds.
        bounds: Search interval [rad/s]; default (1, 1.9 / (k_o dt)).
        rtol: Relative tolerance on the peak, in (0, 1).
        xtol: Relative tolerance on omega, in (0, 1); max_evaluations: runs allowed.

    Raises:
        ConfigurationError: The target is not reached inside the bounds, is
        met only at the upper bound (the peak is flat there: no crossing), or
        the peak jumps across it (not monotone there, e.g. where a run
        diverges). The message names the bandwidths and peaks seen.
    """
    target = check_real("target peak torque", target, gt=0, unit="N·m")
    tol = math.log1p(check_real("rtol", rtol, gt=0, lt=1))
    width = math.log1p(check_real("xtol", xtol, gt=0, lt=1))
    limits, x0 = _search_interval(bounds, start, k_o, dt)

    def f(log_omega: float) -> float:  # log(peak / (target (1 + rtol)))
        return _log_peak(peak_of, math.exp(log_omega), target) - tol

    low, high, n = _bracket(f, x0, limits)
    a, fa, n = _settle(f, low, high, n, (name, target, tol, width, max_evaluations))
    return _matched(name, robot, a, fa + tol, target, n, dt, k_o, zeta)


def _search_interval(bounds, start, k_o: float, dt: float) -> tuple[tuple[float, float], float]:
    """((log lo, log hi), log of the first omega tried), checked."""
    lo, hi = bounds if bounds is not None else (1.0, 1.9 / (k_o * dt))
    check_real("lower bound", lo, gt=0)
    check_real("upper bound", hi, gt=lo)
    x0 = math.sqrt(lo * hi) if start is None else min(max(check_real("start", start, gt=0), lo), hi)
    return (math.log(lo), math.log(hi)), math.log(x0)


def _settle(f: Callable[[float], float], low, high, n: int, job: tuple) -> tuple:
    """(log omega, f there, runs) of the match from the bracket (low, high), or
    a ConfigurationError saying why there is none."""
    name, target, tol, width, max_evaluations = job
    if high is None and low[1] + 2 * tol >= 0:  # the target met only at the upper bound
        raise ConfigurationError(
            f"{name}: the peak torque reaches the target {target:.4g} N·m only at the upper "
            f"bound omega = {math.exp(low[0]):.4g} rad/s ({target * math.exp(low[1] + tol):.4g} "
            "N·m there) and does not rise through it inside the bounds (flat in omega, e.g. "
            "saturated at an effort limit): no bandwidth is identified"
        )
    if low is None or high is None:
        ends = [p for p in (low, high) if p is not None]
        raise _unreachable(
            name, target, [(math.exp(x), target * math.exp(v + tol)) for x, v in ends]
        )
    a, fa, n = _crossing(f, low, high, width, max_evaluations, name, n)
    if fa + 2 * tol < 0:
        raise ConfigurationError(
            f"{name}: the peak torque jumps across the target {target:.4g} N·m between "
            f"omega = {math.exp(a):.4g} and {math.exp(a + width):.4g} rad/s"
        )
    return a, fa, n


def _bracket(f: Callable[[float], float], x0: float, limits: tuple[float, float]) -> tuple:
    """(low, high, runs): points (x, f(x)) with f(low) <= 0 < f(high), found by
    doubling or halving omega from x0 within ``limits``; None for a side not found."""
    step, n = math.log(2.0), 1
    low, high = None, None
    point = (x0, f(x0))
    while True:
        if point[1] <= 0:
            low = point
            if high is not None or point[0] >= limits[1]:
                return low, high, n
            x = min(point[0] + step, limits[1])
        else:
            high = point
            if low is not None or point[0] <= limits[0]:
                return low, high, n
            x = max(point[0] - step, limits[0])
        point = (x, f(x))
        n += 1


def _unreachable(name: str, target: float, peaks: list) -> ConfigurationError:
    seen = ", ".join(f"{p:.4g} N·m at omega = {w:.4g} rad/s" for w, p in peaks)
    return ConfigurationError(
        f"{name}: no bandwidth within the bounds reaches the target peak torque {target:.4g} N·m "
        f"(peaks found: {seen}); widen the bounds"
    )


def _crossing(
    f: Callable[[float], float],
    low: tuple[float, float],
    high: tuple[float, float],
    width: float,
    max_evaluations: int,
    name: str,
    runs: int = 2,
) -> tuple[float, float, int]:
    """(a, f(a), runs) with f(a) <= 0 < f(b) for some evaluated b <= a + width:
    the bracket (low, high) narrowed by Brent's method (scipy's ``brentq``),
    finished by bisection."""
    from scipy.optimize import brentq

    seen = dict((low, high))
    extra = runs - 2  # runs made before (the bracket)

    def g(x: float) -> float:
        if x not in seen:
            if len(seen) + extra >= max_evaluations:
                raise ConfigurationError(
                    f"{name}: the peak-torque match did not converge in {max_evaluations} runs"
                )
            seen[x] = f(x)
        return min(seen[x], 50.0)  # brentq needs finite values; diverged is +inf

    brentq(g, low[0], high[0], xtol=0.5 * width)
    while True:
        a = max(x for x, v in seen.items() if v <= 0)
        b = min(x for x, v in seen.items() if v > 0 and x > a)
        if b - a <= width:
            return a, seen[a], len(seen) + extra
        g(0.5 * (a + b))


def _matched(name, robot, x, fx, target, n, dt, k_o, zeta) -> Match:
    omega = math.exp(x)
    _, tuned = tune(name, robot, omega, dt=dt, k_o=k_o, zeta=zeta)
    return Match(omega=omega, peak=target * math.exp(fx), target=target, evaluations=n, tuned=tuned)
