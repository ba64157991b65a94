"""Pinocchio's RNEA and ABA for one configuration or a batch of them.

:class:`Dynamics` hides whether a controller or the simulator works on one
state (arrays of shape (n,)) or on B states at once (shape (B, n)). A batch
goes through Pinocchio's ``rneaInParallel`` / ``abaInParallel`` on a
``ModelPool``; arrays are kept C-ordered (B, n), whose transposes are the
column-major (n, B) matrices Pinocchio wants, so nothing is copied on the
way in. For a model with mimic joints ``rneaInParallel`` is right, but
``abaInParallel`` crashes (Pinocchio 4.1: a segmentation fault), so its
forward dynamics runs item by item through
:func:`ptpin.robot.forward_dynamics` (CRBA + RNEA and a linear solve).
"""

from __future__ import annotations

import multiprocessing
import os

import numpy as np
import pinocchio as pin

from .errors import ConfigurationError
from .robot import forward_dynamics, has_mimic

__all__ = ["Dynamics", "default_threads"]


def default_threads() -> int:
    """Threads for the parallel kernels: the machine's cores, or 1 in a worker
    process of a pool (a sweep's: its sibling workers use the other cores, and
    oversubscribed parallel kernels wait for each other: docs/benchmarks.md);
    ``PTPIN_THREADS`` overrides both."""
    env = os.environ.get("PTPIN_THREADS")
    if env:
        return max(1, int(env))
    if multiprocessing.parent_process() is not None:
        return 1
    return max(1, os.cpu_count() or 1)


class Dynamics:
    """RNEA and ABA on a copy of ``model``, for one state or ``batch`` states.

    Args:
        model: The Pinocchio model (copied).
        batch: ``None`` for one state, else the batch size B.
        gravity: Keep gravity (``False`` zeroes it: RNEA at v = 0 is then M a).
        num_threads: Threads of the parallel kernels (batch only).
    """

    def __init__(
        self,
        model: pin.Model,
        *,
        batch: int | None = None,
        gravity: bool = True,
        num_threads: int | None = None,
    ) -> None:
        self.model = model.copy()
        if not gravity:
            self.model.gravity = pin.Motion.Zero()
        self.batch = batch
        self.nv = self.model.nv
        self.data = self.model.createData()
        self.mimic = has_mimic(self.model)
        if batch is None:
            self.zero = np.zeros(self.nv)
        else:
            if not (isinstance(batch, int) and batch >= 1):
                raise ConfigurationError(f"batch size must be an integer >= 1, got {batch!r}")
            self.num_threads = min(num_threads or default_threads(), batch)
            # the parallel kernels use one (Model, Data) per thread, not per item
            self.pool = pin.ModelPool(self.model, self.num_threads)
            self.zero = np.zeros((batch, self.nv))

    def set_armature(self, armature: np.ndarray) -> None:
        """Use ``armature`` [kg·m²] (one per joint, the same for every batch item)."""
        self.model.armature = np.asarray(armature, dtype=float)
        if self.batch is not None:
            self.pool = pin.ModelPool(self.model, self.num_threads)

    def rnea(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """tau = M(q) a + C(q, v) v + G(q) (+ armature a) [N·m]."""
        if self.batch is None:
            return pin.rnea(self.model, self.data, q, v, a)
        out = np.empty((self.batch, self.nv))
        pin.rneaInParallel(self.num_threads, self.pool, _f(q), _f(v), _f(a), out.T)
        return out

    def aba(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """q'' = M(q)^-1 (tau - C(q, v) v - G(q)) [rad/s²]."""
        if self.batch is None:  # ABA, or CRBA + RNEA for mimic joints
            return forward_dynamics(self.model, self.data, q, v, tau)
        out = np.empty((self.batch, self.nv))
        if self.mimic:  # abaInParallel crashes on mimic joints: CRBA + RNEA per item
            for b in range(self.batch):
                out[b] = forward_dynamics(self.model, self.data, q[b], v[b], tau[b])
            return out
        pin.abaInParallel(self.num_threads, self.pool, _f(q), _f(v), _f(tau), out.T)
        return out


def _f(x: np.ndarray) -> np.ndarray:
    """The (n, B) column-major view of a C-ordered (B, n) array (a copy only if needed)."""
    return np.ascontiguousarray(x).T
