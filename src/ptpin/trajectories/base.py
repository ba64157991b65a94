"""The reference interface: a trajectory gives position, velocity and
acceleration per joint at any time."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

__all__ = ["ReferenceSample", "Trajectory"]


@dataclass(frozen=True)
class ReferenceSample:
    """Desired joint motion at one instant, each of size nv.

    Attributes:
        q: Joint positions [rad or m] (angles for continuous joints).
        v: Joint velocities [rad/s or m/s].
        a: Joint accelerations [rad/s² or m/s²].
    """

    q: np.ndarray
    v: np.ndarray
    a: np.ndarray


class Trajectory(ABC):
    """A joint-space reference, evaluated at any time t ≥ 0."""

    #: Number of joints the trajectory drives.
    n: int

    @abstractmethod
    def sample(self, t: float) -> ReferenceSample:
        """Position, velocity and acceleration at time ``t`` [s]."""

    def __call__(self, t: float) -> ReferenceSample:
        return self.sample(t)

    def sample_many(self, t: np.ndarray) -> ReferenceSample:
        """Samples at many times, arrays of shape (len(t), n)."""
        samples = [self.sample(float(ti)) for ti in np.asarray(t, dtype=float)]
        return ReferenceSample(
            np.array([s.q for s in samples]).reshape(len(samples), self.n),
            np.array([s.v for s in samples]).reshape(len(samples), self.n),
            np.array([s.a for s in samples]).reshape(len(samples), self.n),
        )
