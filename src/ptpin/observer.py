"""Extended state observers of the total disturbance x3 = H = F + D.

With the extended state x3, each joint reads (9):

    x1' = x2,   x2' = x3 + u,   x3' = H'      (Assumption A3: |H'| <= H_bar)

:class:`PrescribedTimeESO` is the paper's PTESO, equation (10), with
phi1 = x1 - z1 and sig^a(s) = |s|^a sign(s):

    z1' = z2     + P W G1 phi1    + (1 - P) k1 K^(1/3) sig^(2/3)(phi1)
    z2' = z3 + u + P W^2 G2 phi1  + (1 - P) k2 K^(2/3) sig^(1/3)(phi1)
    z3' =          P W^3 G3 phi1  + (1 - P) k3 K      sig^0(phi1)

with P = 1 on [0, t_F) and 0 after, K >= H_bar, k3 > K,
k1 = 3.34 k3^(1/3), k2 = 5.3 k3^(2/3), and (our reading of the garbled text)
W(t) = csc^2(pi/2 - pi t / (2 t_F)) = 1 / cos^2(pi t / (2 t_F)): W(0) = 1 and
W grows without bound as t -> t_F. Before t_F it is a linear observer whose
poles are W times the roots of s^3 + G1 s^2 + G2 s + G3; after t_F a
sliding-mode (Levant-type) observer that holds the errors at zero only while
|H'| <= K. Lemma 1 (cited from the paper's [22]) claims convergence at t_F.

:class:`LinearESO` is the plain fixed-bandwidth ESO with Gao's
parameterisation (ACC 2003): gains 3 w0, 3 w0^2, w0^3 (all poles at -w0).
It may start faster (``LinearESOParams.start_bandwidth`` w_s > w0): started
at the measured state (z1 = x1, z2 = x2), its only initial error is the
unknown disturbance z3 - x3, which a loop at w0 must cover with feedback for
~3 / w0 (a T-independent transient in the feedback torque). The start window
holds the bandwidth at w_s for 6 / w_s (the estimate has then converged to a
few per cent), then lowers it to w0 along the quintic blend
1 - 10 s^3 + 15 s^4 - 6 s^5 over 10 / w0, and keeps w0 after: the paper's
idea of a time-varying observer gain, turned round (high first, where the
error is), at the price of a noisier estimate during the window.

Both advance by explicit Euler at the control step h. A linear observer with
pole lambda is stable under explicit Euler only if h |lambda| < 2, so W(t) is
capped at ``w_max``; :func:`default_w_max` derives it from h.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._validation import check_real
from .errors import ConfigurationError

__all__ = [
    "OBSERVERS",
    "LinearESO",
    "LinearESOParams",
    "NoObserver",
    "NoObserverParams",
    "PTESOParams",
    "PrescribedTimeESO",
    "after_t_F_bandwidth",
    "after_t_F_gain",
    "default_w_max",
    "eso_from_bandwidth",
    "pteso_from_bandwidth",
]

#: The observers a composition can use (issue 21): none, the linear ESO, the PTESO (10).
OBSERVERS = ("none", "eso", "pteso")


@dataclass(frozen=True, kw_only=True)
class PTESOParams:
    """Parameters of the PTESO (10).

    Attributes:
        G1, G2, G3: Gains of the prescribed-time phase; s^3 + G1 s^2 + G2 s + G3
            must be Hurwitz (all > 0 and G1 G2 > G3).
        K: Bound K >= H_bar on |H'| assumed by the sign-based phase.
        k3: Gain of that phase, > K.
        t_F: Observer convergence time [s]; ``None`` uses the controller's T.
        w_max: Cap on W(t); ``None`` derives it from the control step.
        after_t_F: ``"sign"`` (the paper: the sign-based phase, which holds
            the estimate only while |H'| <= K) or ``"linear"`` (keep the
            linear observer at a fixed W = ``w_after``, whose error stays
            bounded for any bounded H', without knowing a bound K).
        w_after: W after t_F in the ``"linear"`` phase; ``None`` is
            w_max / 4 (poles at a quarter of the cap: robust to the
            sampling and to model error on the robots tried, docs/benchmarks.md).
    """

    G1: float = 6.0
    G2: float = 8.0
    G3: float = 2.0
    K: float = 4.0
    k3: float = 5.0
    t_F: float | None = None
    w_max: float | None = None
    after_t_F: str = "sign"
    w_after: float | None = None

    def __post_init__(self) -> None:
        if self.after_t_F not in ("sign", "linear"):
            from .errors import UnknownNameError

            raise UnknownNameError("PTESO phase after t_F", str(self.after_t_F), ("sign", "linear"))
        for name in ("G1", "G2", "G3", "K"):
            object.__setattr__(self, name, check_real(name, getattr(self, name), gt=0))
        object.__setattr__(self, "k3", check_real("k3", self.k3, gt=self.K))
        if not self.G1 * self.G2 > self.G3:
            raise ConfigurationError(
                f"G1 G2 must exceed G3 for a stable observer (s^3 + G1 s^2 + G2 s + G3 Hurwitz), "
                f"got G1={self.G1}, G2={self.G2}, G3={self.G3}"
            )
        if self.t_F is not None:
            object.__setattr__(self, "t_F", check_real("t_F", self.t_F, gt=0, unit="s"))
        if self.w_max is not None:
            object.__setattr__(self, "w_max", check_real("w_max", self.w_max, ge=1))
        if self.w_after is not None:
            object.__setattr__(self, "w_after", check_real("w_after", self.w_after, ge=1))

    @property
    def k1(self) -> float:
        """k1 = 3.34 k3^(1/3)."""
        return 3.34 * self.k3 ** (1.0 / 3.0)

    @property
    def k2(self) -> float:
        """k2 = 5.3 k3^(2/3)."""
        return 5.3 * self.k3 ** (2.0 / 3.0)

    @property
    def fastest_pole(self) -> float:
        """Largest |root| of s^3 + G1 s^2 + G2 s + G3 (the observer's pole at W = 1) [1/s]."""
        return float(np.max(np.abs(np.roots([1.0, self.G1, self.G2, self.G3]))))


@dataclass(frozen=True, kw_only=True)
class LinearESOParams:
    """A fixed-bandwidth linear ESO (Gao, 2003).

    Attributes:
        bandwidth: Observer bandwidth w0 [rad/s]; all three poles at -w0.
        start_bandwidth: w_s >= w0 [rad/s] of the start window (module doc);
            ``None``: no start window.
    """

    bandwidth: float = 50.0
    start_bandwidth: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "bandwidth", check_real("bandwidth", self.bandwidth, gt=0, unit="rad/s")
        )
        if self.start_bandwidth is not None:
            object.__setattr__(
                self,
                "start_bandwidth",
                check_real(
                    "start_bandwidth", self.start_bandwidth, ge=self.bandwidth, unit="rad/s"
                ),
            )

    def bandwidth_at(self, t: float) -> float:
        """The bandwidth [rad/s] at t [s] since the start: w_s held for 6 / w_s, blended
        down to w0 over 10 / w0, then w0 (module doc)."""
        w0, ws = self.bandwidth, self.start_bandwidth
        if ws is None or ws == w0:
            return w0
        t_hold = 6.0 / ws
        if t < t_hold:
            return ws
        s = (t - t_hold) * w0 / 10.0
        if s >= 1.0:
            return w0
        return w0 + (ws - w0) * (1.0 - s**3 * (10.0 - 15.0 * s + 6.0 * s * s))

    @property
    def fastest_pole(self) -> float:
        """The largest bandwidth it runs at, w_s or w0 [rad/s]."""
        return self.bandwidth if self.start_bandwidth is None else self.start_bandwidth


@dataclass(frozen=True, kw_only=True)
class NoObserverParams:
    """No observer: z3 = 0, the feedback law alone meets what the model misses."""


def eso_from_bandwidth(
    omega: float, k_o: float = 4.0, *, start_bandwidth: float | None = None
) -> LinearESOParams:
    """The linear ESO of a loop at bandwidth omega [rad/s]: all three poles at k_o omega
    (``evaluation.md``, "Matching")."""
    omega = check_real("omega", omega, gt=0, unit="rad/s")
    k_o = check_real("k_o", k_o, gt=0)
    return LinearESOParams(bandwidth=k_o * omega, start_bandwidth=start_bandwidth)


def pteso_from_bandwidth(omega: float, k_o: float = 4.0, **params: float) -> PTESOParams:
    """The PTESO (10) of a loop at bandwidth omega [rad/s], matched after t_F to the linear
    ESO at w_o = k_o omega: the linear phase kept after t_F (``after_t_F="linear"``) with
    W = w_o / G3^(1/3), so that the product of its poles (W^3 G3, the gain on the
    disturbance estimate) is w_o^3, the ESO's; the poles themselves are W times the roots
    of s^3 + G1 s^2 + G2 s + G3 (for the default G = (6, 8, 2): 0.26, 1.16 and 3.34 w_o).
    ``params``: the other fields of :class:`PTESOParams` (G1, G2, G3, K, k3, t_F, w_max).

    The default ``w_after`` (a quarter of the cap W_max, for a 1 ms step W = 30 and the
    slowest pole at 9.6 rad/s) is a tuning choice this rule replaces on purpose: it is
    ``ptc-paper``'s observer wherever it is given a bandwidth (``compare``; the default
    stays ``ptc-paper-section4``'s, :mod:`ptpin.controllers.ptc`)."""
    omega = check_real("omega", omega, gt=0, unit="rad/s")
    k_o = check_real("k_o", k_o, gt=0)
    base = PTESOParams(**params)
    w_after = max(1.0, k_o * omega / base.G3 ** (1.0 / 3.0))
    return PTESOParams(**{**params, "after_t_F": "linear", "w_after": w_after})


def after_t_F_gain(params: PTESOParams, w_max: float) -> float:
    """W after t_F in the ``"linear"`` phase: ``w_after``, or w_max / 4 where it is ``None``."""
    return params.w_after if params.w_after is not None else max(1.0, 0.25 * w_max)


def after_t_F_bandwidth(params: PTESOParams, w_max: float) -> float:
    """The PTESO's bandwidth after t_F [rad/s], as a linear ESO's: the cube root of the
    product of its poles, W G3^(1/3) with W = :func:`after_t_F_gain` (the linear ESO at
    w_o has w_o^3); ``nan`` in the sign phase (no poles)."""
    if params.after_t_F != "linear":
        return math.nan
    return after_t_F_gain(params, w_max) * params.G3 ** (1.0 / 3.0)


def default_w_max(params: PTESOParams, dt: float, gain_step: float) -> float:
    """The cap on W such that dt W |lambda_max| = gain_step (explicit Euler needs < 2)."""
    return max(1.0, gain_step / (dt * params.fastest_pole))


class _ESOBase:
    """State (z1, z2, z3), one entry per joint (``n`` an int, or a shape such as (B, n))."""

    def __init__(self, n: int | tuple[int, ...]) -> None:
        self.n = n
        self.z1 = np.zeros(n)
        self.z2 = np.zeros(n)
        self.z3 = np.zeros(n)

    def reset(self, z1: np.ndarray, z2: np.ndarray, z3: np.ndarray) -> None:
        """Set the estimates of position [rad], velocity [rad/s] and total disturbance [rad/s²]."""
        self.z1 = np.array(z1, dtype=float).reshape(self.n)
        self.z2 = np.array(z2, dtype=float).reshape(self.n)
        self.z3 = np.array(z3, dtype=float).reshape(self.n)


class PrescribedTimeESO(_ESOBase):
    """The PTESO (10), advanced by explicit Euler.

    Args:
        params: Observer parameters.
        n: Number of joints.
        t_F: Convergence time [s] (resolved from the controller's T if the
            parameters leave it open).
        w_max: Cap on W(t).
    """

    def __init__(
        self, params: PTESOParams, n: int | tuple[int, ...], *, t_F: float, w_max: float
    ) -> None:
        super().__init__(n)
        self.params = params
        self.t_F = t_F
        self.w_max = w_max
        p = params
        self._c1 = p.k1 * p.K ** (1.0 / 3.0)
        self._c2 = p.k2 * p.K ** (2.0 / 3.0)
        self._c3 = p.k3 * p.K
        self._linear_after = p.after_t_F == "linear"
        self.w_after = after_t_F_gain(p, w_max)

    def W(self, t: float) -> float:
        """W(t) = 1 / cos^2(pi t / (2 t_F)) on [0, t_F), capped at ``w_max``; after t_F
        0 (P = 0, the sign phase) or ``w_after`` (``after_t_F="linear"``)."""
        if t >= self.t_F:
            return self.w_after if self._linear_after else 0.0
        c = math.cos(0.5 * math.pi * t / self.t_F)
        c2 = c * c
        return self.w_max if c2 * self.w_max <= 1.0 else 1.0 / c2

    def update(self, t: float, phi1: np.ndarray, u: np.ndarray, h: float) -> None:
        """Advance from t to t + h with the error phi1 = x1 - z1 [rad] and input u [rad/s²] at t."""
        p = self.params
        if t < self.t_F or self._linear_after:
            w = self.W(t)
            d1 = self.z2 + (w * p.G1) * phi1
            d2 = self.z3 + u + (w * w * p.G2) * phi1
            d3 = (w * w * w * p.G3) * phi1
        else:
            a = np.abs(phi1)
            s = np.sign(phi1)
            d1 = self.z2 + self._c1 * np.cbrt(a * a) * s
            d2 = self.z3 + u + self._c2 * np.cbrt(phi1)
            d3 = self._c3 * s
        self.z1 = self.z1 + h * d1
        self.z2 = self.z2 + h * d2
        self.z3 = self.z3 + h * d3


class LinearESO(_ESOBase):
    """Linear ESO with all poles at -w(t), advanced by explicit Euler: w(t) = w0, or
    the start window's schedule (:meth:`LinearESOParams.bandwidth_at`)."""

    def __init__(self, params: LinearESOParams, n: int | tuple[int, ...]) -> None:
        super().__init__(n)
        self.params = params

    def W(self, t: float) -> float:
        """w(t) / w0 (1 outside the start window), for logs comparable with the PTESO."""
        return self.params.bandwidth_at(t) / self.params.bandwidth

    def update(self, t: float, phi1: np.ndarray, u: np.ndarray, h: float) -> None:
        """Advance from t to t + h (see :meth:`PrescribedTimeESO.update`)."""
        w = self.params.bandwidth_at(t)
        d1 = self.z2 + (3.0 * w) * phi1
        d2 = self.z3 + u + (3.0 * w * w) * phi1
        d3 = (w * w * w) * phi1
        self.z1 = self.z1 + h * d1
        self.z2 = self.z2 + h * d2
        self.z3 = self.z3 + h * d3


class NoObserver(_ESOBase):
    """No observer (:class:`NoObserverParams`): z3 stays 0; z1 follows the measured
    position (z1 + phi1), z2 stays at its start value. ``W`` is 0."""

    def __init__(self, params: NoObserverParams, n: int | tuple[int, ...]) -> None:
        super().__init__(n)
        self.params = params

    def W(self, t: float) -> float:
        """0: no observer gain."""
        return 0.0

    def update(self, t: float, phi1: np.ndarray, u: np.ndarray, h: float) -> None:
        """z1 moves to the last measured position; z2, z3 unchanged."""
        self.z1 = self.z1 + phi1
