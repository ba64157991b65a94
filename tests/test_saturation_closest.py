"""EffortLimiter "closest" solves its box least-squares problem to the optimum."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from scipy.optimize import minimize

import ptpin
from ptpin.saturation import EffortLimiter


def test_closest_is_optimal_when_many_limits_bind():
    robot = ptpin.load_robot("panda")
    lim = robot.effort_limit
    limiter = EffortLimiter(robot, "closest")
    rng = np.random.default_rng(3)
    q = robot.configuration(rng.uniform(-1, 1, robot.nv) * 0.5)
    M = pin.crba(robot.model, robot.model.createData(), q)
    M = np.triu(M) + np.triu(M, 1).T
    Minv = np.linalg.inv(M)
    for _ in range(20):
        u = rng.normal(0, 400, robot.nv)  # asks for far more than the limits give
        bias = rng.normal(0, 5, robot.nv)
        tau = bias + M @ u
        fitted, u_fit = limiter.fit(q, u, tau)
        assert np.all(np.abs(fitted) <= lim + 1e-9)
        np.testing.assert_allclose(u_fit, Minv @ (fitted - bias), rtol=1e-9, atol=1e-9)
        cost = np.sum((Minv @ (fitted - bias) - u) ** 2)
        # an independent solver of the same problem (L-BFGS-B on the box)
        ref = minimize(
            lambda x, b=bias, u=u: np.sum((Minv @ (x - b) - u) ** 2),
            np.clip(tau, -lim, lim),
            jac=lambda x, b=bias, u=u: 2 * Minv.T @ (Minv @ (x - b) - u),
            bounds=list(zip(-lim, lim, strict=True)),
            method="L-BFGS-B",
            options={"ftol": 1e-15, "gtol": 1e-12, "maxiter": 10000},
        )
        assert cost <= ref.fun * (1 + 1e-6) + 1e-9
