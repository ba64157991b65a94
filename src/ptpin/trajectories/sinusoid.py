"""Per-joint sinusoids and constant references."""

from __future__ import annotations

import numpy as np

from ..errors import ConfigurationError
from .base import ReferenceSample, Trajectory

__all__ = ["Constant", "Sinusoid"]


def _per_joint(name: str, value: object, n: int | None, *, batch: bool = False) -> np.ndarray:
    arr = np.atleast_1d(np.asarray(value, dtype=float))
    if arr.ndim > (2 if batch else 1):
        raise ConfigurationError(
            f"{name} must be a scalar, one value per joint{' or a (B, n) array' if batch else ''}, got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ConfigurationError(f"{name} must be finite, got {arr.tolist()}")
    if n is not None and arr.shape[-1] not in (1, n):
        raise ConfigurationError(f"{name} must have 1 or {n} entries, got {arr.shape[-1]}")
    return arr


class Sinusoid(Trajectory):
    """q_d(t) = offset + amplitude · sin(2π·frequency·t + phase), per joint.

    Args:
        amplitude: Amplitude per joint [rad or m] (scalar broadcasts).
        frequency: Frequency per joint [Hz].
        phase: Phase per joint [rad].
        offset: Centre per joint [rad or m].
        n: Number of joints; inferred from the longest argument if omitted.

    The paper's reference x_d = 2 sin(2t) is ``Sinusoid(amplitude=2,
    frequency=1/np.pi)``. For a batch of runs (:mod:`ptpin.batch`) the
    parameters may have shape (B, n), one row per run.
    """

    def __init__(
        self,
        *,
        amplitude: object = 1.0,
        frequency: object = 0.5,
        phase: object = 0.0,
        offset: object = 0.0,
        n: int | None = None,
    ) -> None:
        args = {"amplitude": amplitude, "frequency": frequency, "phase": phase, "offset": offset}
        arrays = {k: _per_joint(k, v, n, batch=True) for k, v in args.items()}
        size = n if n is not None else max(a.shape[-1] for a in arrays.values())
        for k, a in arrays.items():
            if a.shape[-1] not in (1, size):
                raise ConfigurationError(f"{k} must have 1 or {size} entries, got {a.shape[-1]}")
        self.n = int(size)
        try:
            shape = np.broadcast_shapes(*(a.shape for a in arrays.values()), (self.n,))
        except ValueError:
            raise ConfigurationError(
                f"sinusoid parameters do not broadcast together: {[a.shape for a in arrays.values()]}"
            ) from None
        b = {k: np.broadcast_to(a, shape).copy() for k, a in arrays.items()}
        self.amplitude, self.frequency = b["amplitude"], b["frequency"]
        self.phase, self.offset = b["phase"], b["offset"]
        self._omega = 2 * np.pi * self.frequency
        self._v_amp = self.amplitude * self._omega  # A w and -A w^2, once
        self._a_amp = -self.amplitude * self._omega**2
        if not all(np.all(np.isfinite(x)) for x in (self._omega, self._v_amp, self._a_amp)):
            raise ConfigurationError(
                "sinusoid frequency and amplitude must give a finite velocity A 2 pi f and "
                f"acceleration A (2 pi f)^2, got amplitude {self.amplitude.tolist()}, "
                f"frequency {self.frequency.tolist()} [Hz]"
            )

    @property
    def angular_frequency(self) -> np.ndarray:
        """2π·frequency [rad/s], per joint (and per run of a batch)."""
        return self._omega

    @property
    def velocity_amplitude(self) -> np.ndarray:
        """A·ω, the amplitude of q_d' [rad/s] (the value :meth:`sample` multiplies)."""
        return self._v_amp

    @property
    def acceleration_amplitude(self) -> np.ndarray:
        """-A·ω², the factor of sin in q_d'' [rad/s²] (the value :meth:`sample` multiplies)."""
        return self._a_amp

    def sample(self, t: float) -> ReferenceSample:
        arg = self._omega * t + self.phase
        s, c = np.sin(arg), np.cos(arg)
        return ReferenceSample(self.offset + self.amplitude * s, self._v_amp * c, self._a_amp * s)

    def sample_many(self, t: np.ndarray) -> ReferenceSample:
        """Samples at many times, arrays of shape ``(len(t),) + parameter shape`` (vectorised)."""
        tt = np.asarray(t, dtype=float).reshape((-1,) + (1,) * self.amplitude.ndim)
        arg = self._omega * tt + self.phase
        s, c = np.sin(arg), np.cos(arg)
        return ReferenceSample(self.offset + self.amplitude * s, self._v_amp * c, self._a_amp * s)

    def __repr__(self) -> str:
        return (
            f"Sinusoid(amplitude={self.amplitude.tolist()}, frequency={self.frequency.tolist()}, "
            f"phase={self.phase.tolist()}, offset={self.offset.tolist()})"
        )


class Constant(Trajectory):
    """Hold a fixed joint position: q_d = value, zero velocity and acceleration.

    Args:
        value: Joint positions [rad or m], size n.
    """

    def __init__(self, value: object) -> None:
        self.value = _per_joint("value", value, None).copy()
        self.n = int(self.value.size)
        self._zero = np.zeros(self.n)

    def sample(self, t: float) -> ReferenceSample:
        return ReferenceSample(self.value.copy(), self._zero.copy(), self._zero.copy())

    def __repr__(self) -> str:
        return f"Constant({self.value.tolist()})"
