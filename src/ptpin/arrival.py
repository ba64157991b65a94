"""The prescribed-time arrival: a blend of the reference from the start state.

Why a blend. The paper's rho(t) gains make the error converge at the fixed
gains' own pace (long before T when they are stiff), and its bound eta(t)
closes like (1 - t/T)^(c m), which no smooth motion from a large start error
can follow without a torque spike near the start. T then does not govern
anything a user sees. Here T governs the motion itself: the controller tracks

    x_r(t) = x_d(t) + delta(t),   delta(t) = e0 beta(t / T) + e0' T gamma(t / T)  on [0, T),
    delta = 0 after T,

with e0 = x(0) - x_d(0), e0' = x'(0) - x_d'(0) and the quintic Hermite blends

    beta(s)  = 1 - 10 s^3 + 15 s^4 - 6 s^5     (beta(0) = 1, beta'(0) = beta''(0) = 0),
    gamma(s) = s - 6 s^3 + 8 s^4 - 3 s^5       (gamma(0) = 0, gamma'(0) = 1, gamma''(0) = 0),

both with value, slope and curvature zero at s = 1. So x_r starts exactly at
the measured state (x_r(0) = x(0), x_r'(0) = x'(0): the barrier errors start
at zero, Assumption A2 holds by construction), reaches x_d at T with matching
velocity and acceleration, and its acceleration, the torque the transient
asks for, is at most 10 / sqrt(3) |e0| / T^2 + c |e0'| / T: T trades time for
torque, as 1 / T^2. Every joint's blend ends at the same T, so the joints
arrive together; the error to x_d falls below eta_T when |delta| does, at
0.6-0.9 T for e0 / eta_T from 3 to 50, never at the fixed gains' pace.

The bound the user sees is eta(t) = eta_T + |delta(t)| (the barrier keeps
|x - x_r| < eta_T), reaching eta_T at T.

Where the limits bind (:class:`SaturationRelaxation`). When the effort
limits cut the command u to u_a, the plant's error is driven by the missing
acceleration u_a - u. An auxiliary state zeta,

    zeta'' = -k_r' zeta' - k_r zeta + (u_a - u),

is added to the tracked reference (x_r = x_d + delta + zeta), with only its
own part, -k_r' zeta' - k_r zeta, fed forward (feeding the excess forward
too would command again what the limits just cut: windup). Then
w = x - x_r obeys the unsaturated loop w'' = -k_d w' - k_p w whatever k_r,
k_r' are: the barrier acts on w, not on the error the saturation made, so the
controller does not wind up against its barrier (which is what spins an arm
off). zeta returns to zero at its own, slower pace, omega_r = omega / 5
(k_r = omega_r^2, k_r' = 2 omega_r), so that the way back asks for
1/25 of the acceleration the loop itself would. The bound relaxes to eta_T + |delta| + |zeta|, logged
as ``eta_relaxation`` = |zeta|; once torque is available again zeta decays at
the loop's bandwidth and the bound recovers. x_d + delta + zeta is kept inside
the position limits less eta_T.

Two more cuts feed the same excess u_a - u, so that nothing the controller
cannot deliver winds the barrier up:

- the velocity limits: the acceleration asked of the plant, u + z3, is kept in
  omega ([-v_bar, v_bar] - v), v_bar = ``velocity_share`` x the URDF limit,
  so a joint approaches v_bar no faster than a first-order lag at the
  bandwidth and never passes it while the model holds (the controller's
  ``_govern``);
- the model: where |x - x_r| would pass ``barrier_hold`` x eta_T (a plant far
  from the model: a payload several times a wrist's inertia), zeta takes up
  the excess (:meth:`SaturationRelaxation.hold`) rather than the barrier's
  term growing without bound; so the barrier yields, the bound relaxes, and
  both recover at omega_r once the error falls back.

Dry friction. With full compensation the controller adds the URDF's Coulomb
friction at x_r' (the tracked reference's velocity, smooth by construction),
not at the measured velocity: cancelling it on the measured velocity needs a
smooth model lest the sampled loop chatter about v = 0, and the residual such
a model leaves at every velocity reversal is a feedback torque no T changes
(:class:`~ptpin.controllers.PrescribedTimeParams`, ``friction_smoothing``).

A relaxed bound is not the bound the user set: runs report the samples
outside eta_T + |delta| (``unrelaxed_bound_violations``), and ``ptpin track``
exits 3 on them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._validation import check_real

__all__ = [
    "BETA_PEAK_ACCELERATION",
    "GAMMA_PEAK_ACCELERATION",
    "PrescribedTimeBlend",
    "SaturationRelaxation",
]

#: max |beta''(s)| on [0, 1] (at s = 1/2 -+ sqrt(3)/6): 10 / sqrt(3).
BETA_PEAK_ACCELERATION = 10.0 / np.sqrt(3.0)
#: max |gamma''(s)| on [0, 1], numerically (at s = 1).
GAMMA_PEAK_ACCELERATION = float(
    np.max(np.abs([-36 * s + 96 * s**2 - 60 * s**3 for s in np.linspace(0, 1, 10001)]))
)


def _beta(s: float) -> tuple[float, float, float]:
    s2 = s * s
    return (
        1.0 - s2 * s * (10.0 - 15.0 * s + 6.0 * s2),
        -30.0 * s2 * (1.0 - s) ** 2,
        -60.0 * s * (1.0 - s) * (1.0 - 2.0 * s),
    )


def _gamma(s: float) -> tuple[float, float, float]:
    s2 = s * s
    return (
        s - 6.0 * s2 * s + 8.0 * s2 * s2 - 3.0 * s2 * s2 * s,
        1.0 - 18.0 * s2 + 32.0 * s2 * s - 15.0 * s2 * s2,
        -36.0 * s + 96.0 * s2 - 60.0 * s2 * s,
    )


@dataclass(frozen=True, kw_only=True)
class PrescribedTimeBlend:
    """delta(t), the offset of the tracked reference from x_d (module doc).

    Attributes:
        e0: Start position error x(0) - x_d(0) per joint [rad or m].
        de0: Start velocity error [rad/s or m/s].
        T: Arrival time [s], > 0.
    """

    e0: np.ndarray
    de0: np.ndarray
    T: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "T", check_real("T", self.T, gt=0, unit="s"))
        object.__setattr__(self, "e0", np.asarray(self.e0, dtype=float))
        object.__setattr__(self, "de0", np.asarray(self.de0, dtype=float))

    def evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(delta, delta', delta'') at t [s] since the start; zero from T on."""
        if t >= self.T:
            z = np.zeros(np.broadcast_shapes(self.e0.shape, self.de0.shape))
            return z, z, z.copy()
        T = self.T
        s = max(float(t), 0.0) / T
        b0, b1, b2 = _beta(s)
        g0, g1, g2 = _gamma(s)
        e0, de0 = self.e0, self.de0
        return (
            e0 * b0 + de0 * (T * g0),
            e0 * (b1 / T) + de0 * g1,
            e0 * (b2 / T**2) + de0 * (g2 / T),
        )

    def peak_acceleration(self) -> np.ndarray:
        """An upper bound on max_t |delta''(t)| per joint [rad/s²]."""
        return (
            BETA_PEAK_ACCELERATION * np.abs(self.e0) / self.T**2
            + GAMMA_PEAK_ACCELERATION * np.abs(self.de0) / self.T
        )


class SaturationRelaxation:
    """The auxiliary system zeta'' = -kd zeta' - kp zeta + (u_applied - u) (module doc).

    Args:
        kp: Stiffness of its return to zero per joint [1/s²] (omega_r^2).
        kd: Its damping [1/s] (2 omega_r).
        shape: (n,) or (B, n).
    """

    def __init__(self, kp: np.ndarray, kd: np.ndarray, shape: tuple[int, ...]) -> None:
        self.kp, self.kd = np.asarray(kp, dtype=float), np.asarray(kd, dtype=float)
        self.z = np.zeros(shape)
        self.zv = np.zeros(shape)
        self.za = np.zeros(shape)

    def update(self, excess: np.ndarray, h: float) -> None:
        """Advance by h [s] with the acceleration the limits removed, u_applied - u [rad/s²]
        (semi-implicit Euler: stable for h sqrt(kp) < 2). ``za`` is the loop part of
        zeta'', the feed-forward (module doc)."""
        self.zv = self.zv + h * (excess - self.kd * self.zv - self.kp * self.z)
        self.z = self.z + h * self.zv
        self.za = -self.kd * self.zv - self.kp * self.z

    def hold(self, offset: np.ndarray, limit: np.ndarray | float) -> None:
        """Move zeta by what |offset - zeta| exceeds ``limit`` (offset = x - x_d - delta, the
        error the relaxed reference must absorb): the barrier on x - x_r then never passes
        ``limit``; zeta returns at its own pace once the error falls back."""
        w = offset - self.z
        excess = w - np.clip(w, -limit, limit)
        if np.any(excess):
            self.z = self.z + excess

    def keep_inside(self, target: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
        """Clip zeta so that target + zeta stays in [lo, hi] (stopping it there)."""
        x = target + self.z
        stop = (x < lo) | (x > hi)
        if np.any(stop):
            moved = np.clip(x, lo, hi) - target
            self.z = np.where(stop, moved, self.z)
            self.zv = np.where(stop, 0.0, self.zv)
            self.za = np.where(stop, 0.0, self.za)
