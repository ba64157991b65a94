"""Metrics against hand-computed cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ptpin.metrics import (
    bound_violations,
    limit_violations,
    max_abs_after,
    rms_after,
    time_to_enter,
    torque_total_variation,
)
from ptpin.result import SimulationResult


def _result(error, tau, q=None, eta=None):
    error = np.asarray(error, dtype=float).reshape(len(error), -1)
    n, nv = error.shape
    z = np.zeros((n, nv))
    q = error if q is None else np.asarray(q, dtype=float).reshape(n, nv)
    internals = {} if eta is None else {"eta": np.broadcast_to(eta, (n, nv)).copy()}
    return SimulationResult(
        t=np.arange(n, dtype=float),
        q=q,
        v=z,
        ddq=z,
        q_ref=z,
        v_ref=z,
        a_ref=z,
        tau_cmd=np.asarray(tau, dtype=float).reshape(n, nv),
        tau=np.asarray(tau, dtype=float).reshape(n, nv),
        saturated=np.zeros((n, nv), dtype=bool),
        disturbance=z,
        joint_pos=q,
        error=error,
        internals=internals,
        meta={"position_lower": [-0.3] * nv, "position_upper": [0.3] * nv},
    )


def test_hand_computed_case():
    r = _result([0.5, 0.2, -0.1, 0.05], [0.0, 1.0, -1.0, 0.0], eta=0.3)
    assert bound_violations(r) == 1
    assert bound_violations(r, eta=np.full(1, 0.15)) == 2
    assert time_to_enter(r, 0.15)[0] == 2.0
    assert time_to_enter(r, 1.0)[0] == 0.0
    assert time_to_enter(r, 0.01)[0] == math.inf
    assert rms_after(r.error, r, 2.0)[0] == pytest.approx(math.sqrt((0.01 + 0.0025) / 2))
    assert max_abs_after(r.error, r, 1.0)[0] == pytest.approx(0.2)
    assert torque_total_variation(r)[0] == pytest.approx(4.0)
    assert limit_violations(r) == 1  # q = 0.5 outside [-0.3, 0.3]


def test_two_joints_count_samples_not_joints():
    r = _result([[0.5, 0.5], [0.0, 0.4], [0.0, 0.0]], np.zeros((3, 2)), eta=np.array([0.3, 0.3]))
    assert bound_violations(r) == 2
    assert time_to_enter(r, 0.3).tolist() == [1.0, 2.0]
