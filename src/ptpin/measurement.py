"""Measurement models: controller wrappers that change what the controller sees.

- :class:`Noisy`: white Gaussian noise on the measured q and v. Position
  noise is a tangent vector, q_meas = pin.integrate(model, q, sigma_q n_q),
  so a continuous joint's (cos, sin) pair stays on the unit circle; velocity
  noise is added, v_meas = v + sigma_v n_v. Draws per call (``reset`` and
  every ``step``), from ``numpy.random.default_rng(seed)``: first nv normals
  for q, then nv for v.
- :class:`Delayed`: the controller sees the state of ``steps`` control steps
  before (measurement latency); until that many steps have passed it sees
  the first state. Time and reference are current.

Both pass ``report()`` and ``describe()`` through and take the wrapped
controller's control period (``control_dt``), so the simulator runs them as it
would the controller itself. They nest: ``Delayed(Noisy(c, ...), 1)``. The
compiled loop (:mod:`ptpin.fast`) runs both, nested either way, with the same
numbers: it takes the noise of a run from :meth:`Noisy.offsets`.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np
import pinocchio as pin

from ._validation import check_real
from .controllers.base import Controller, as_controller
from .errors import ConfigurationError
from .robot import Robot
from .trajectories import ReferenceSample

__all__ = ["Delayed", "MeasurementWrapper", "Noisy"]


class MeasurementWrapper(Controller):
    """A controller seen through a measurement model (base of :class:`Noisy`, :class:`Delayed`).

    Subclasses implement :meth:`measure` (t, q, v) -> (q_seen, v_seen) and
    :meth:`restart`.
    """

    def __init__(self, controller: Any) -> None:
        self.controller = as_controller(controller)  # a ConfigurationError if it is none
        self.control_dt = self.controller.control_dt
        self.dt = self.control_dt

    def restart(self) -> None:
        """Reset the measurement model's state (streams, buffers)."""

    def measure(self, t: float, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """What the controller sees of the state (q, v) at time t [s]."""
        raise NotImplementedError

    def reset(
        self, t: float, q: np.ndarray, v: np.ndarray, ref: ReferenceSample | None = None
    ) -> None:
        """Restart the measurement model, then the controller on the measured state."""
        self.restart()
        qm, vm = self.measure(t, q, v)
        self.controller.reset(t, qm, vm, ref=ref)

    def step(self, t: float, q: np.ndarray, v: np.ndarray, ref: ReferenceSample) -> np.ndarray:
        """The controller's torque [N·m] for the measured state."""
        qm, vm = self.measure(t, q, v)
        return self.controller.step(t, qm, vm, ref)

    def report(self) -> dict[str, Any]:
        """The wrapped controller's report."""
        return self.controller.report()

    @property
    def reports(self) -> bool:
        """Whether the wrapped controller reports anything."""
        return self.controller.reports

    def describe(self) -> dict[str, Any]:
        """The wrapped controller's description plus the measurement model's."""
        inner = self.controller.describe()
        return {**inner, "measurement": [*inner.get("measurement", []), self.settings()]}

    def settings(self) -> dict[str, Any]:
        """The measurement model's parameters, as plain data."""
        return {"type": type(self).__name__}


class Noisy(MeasurementWrapper):
    """White Gaussian measurement noise on q and v (module doc).

    Args:
        controller: The controller to wrap.
        robot: The model whose configuration space q lives in.
        sigma_q: Position noise standard deviation [rad] (tangent space), >= 0.
        sigma_v: Velocity noise standard deviation [rad/s], >= 0.
        seed: Seed of the noise stream (restarted by ``reset``).
    """

    def __init__(
        self, controller: Any, robot: Robot, *, sigma_q: float, sigma_v: float, seed: int
    ) -> None:
        super().__init__(controller)
        self.robot = robot
        self.sigma_q = check_real("sigma_q", sigma_q, ge=0, unit="rad")
        self.sigma_v = check_real("sigma_v", sigma_v, ge=0, unit="rad/s")
        if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
            raise ConfigurationError(f"noise seed must be an integer >= 0, got {seed!r}")
        self.seed = int(seed)
        self._rng = np.random.default_rng(self.seed)

    def restart(self) -> None:
        """Restart the noise stream at ``seed``."""
        self._rng = np.random.default_rng(self.seed)

    def measure(self, t: float, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(pin.integrate(q, sigma_q n_q), v + sigma_v n_v)."""
        nv = self.robot.nv
        dq = self.sigma_q * self._rng.standard_normal(nv)
        dv = self.sigma_v * self._rng.standard_normal(nv)
        return pin.integrate(self.robot.model, np.asarray(q, dtype=float), dq), v + dv

    def offsets(self, calls: int) -> tuple[np.ndarray, np.ndarray]:
        """The noise of the first ``calls`` measurements after a reset (the reset's
        first), from a fresh stream at ``seed``: what :meth:`measure` adds, bit for bit.

        Returns:
            (dq, dv), each (calls, nv): the tangent offset [rad] and the velocity
            offset [rad/s] of each call. The wrapper's own stream is not touched.
        """
        if not isinstance(calls, (int, np.integer)) or isinstance(calls, bool) or calls < 0:
            raise ConfigurationError(f"noise calls must be an integer >= 0, got {calls!r}")
        draws = np.random.default_rng(self.seed).standard_normal((int(calls), 2, self.robot.nv))
        return self.sigma_q * draws[:, 0], self.sigma_v * draws[:, 1]

    def settings(self) -> dict[str, Any]:
        """sigma_q [rad], sigma_v [rad/s] and the seed."""
        return {
            "type": "Noisy",
            "sigma_q": self.sigma_q,
            "sigma_v": self.sigma_v,
            "seed": self.seed,
        }


class Delayed(MeasurementWrapper):
    """The controller sees the state of ``steps`` control steps before (module doc).

    Args:
        controller: The controller to wrap.
        steps: Delay in control steps, an integer >= 0.
    """

    def __init__(self, controller: Any, steps: int) -> None:
        super().__init__(controller)
        if not isinstance(steps, (int, np.integer)) or isinstance(steps, bool) or steps < 0:
            raise ConfigurationError(f"delay steps must be an integer >= 0, got {steps!r}")
        self.steps = int(steps)
        self._buffer: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=self.steps + 1)

    def restart(self) -> None:
        """Forget the stored states."""
        self._buffer = deque(maxlen=self.steps + 1)

    def measure(self, t: float, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The state ``steps`` calls before this one (the first state until then)."""
        sample = (np.array(q, dtype=float), np.array(v, dtype=float))
        if not self._buffer:
            self._buffer.extend([sample] * self.steps)
        self._buffer.append(sample)
        return self._buffer[0]

    def settings(self) -> dict[str, Any]:
        """The delay in control steps."""
        return {"type": "Delayed", "steps": self.steps}
