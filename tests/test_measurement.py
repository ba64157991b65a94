"""Measurement wrappers: the wrapped controller sees exactly the noised / delayed states."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import ptpin
from conftest import one_joint_urdf
from ptpin.errors import ConfigurationError
from ptpin.measurement import Delayed, Noisy


class Recorder:
    """A controller that logs what it is given and returns a fixed torque."""

    def __init__(self, nv: int, dt: float = 2e-3) -> None:
        self.control_dt = dt
        self.nv = nv
        self.seen: list[tuple[float, np.ndarray, np.ndarray]] = []

    def reset(self, t, q, v):
        self.seen = [(t, np.array(q), np.array(v))]

    def step(self, t, q, v, ref):
        self.seen.append((t, np.array(q), np.array(v)))
        return 0.1 * np.ones(self.nv)

    def report(self):
        return {"calls": np.array([len(self.seen)])}


def test_noisy_draws_q_then_v_per_call_from_the_seeded_stream(single_link):
    rec = Recorder(1)
    noisy = Noisy(rec, single_link, sigma_q=1e-2, sigma_v=1e-1, seed=7)
    res = ptpin.Simulator(single_link, dt=1e-3).run(noisy, None, 0.02, q0=[0.3])
    assert noisy.dt == 2e-3 and len(rec.seen) == 1 + len(res)  # reset + one call per control step
    rng = np.random.default_rng(7)
    truth = [(0.0, res.q[0], res.v[0]), *list(zip(res.t, res.q, res.v))]
    for (t, q_seen, v_seen), (t_true, q, v) in zip(rec.seen, truth):
        assert t == t_true
        dq, dv = 1e-2 * rng.standard_normal(1), 1e-1 * rng.standard_normal(1)
        assert np.allclose(q_seen, q + dq, rtol=0, atol=1e-15)
        assert np.allclose(v_seen, v + dv, rtol=0, atol=1e-15)
    assert res.internals["calls"][-1, 0] == len(rec.seen)  # report passed through


def test_noisy_restarts_its_stream_on_reset(single_link):
    rec = Recorder(1)
    noisy = Noisy(rec, single_link, sigma_q=1e-2, sigma_v=0.0, seed=1)
    q, v = np.array([0.3]), np.zeros(1)
    noisy.reset(0.0, q, v)
    first = rec.seen[0][1]
    noisy.reset(0.0, q, v)
    assert np.array_equal(rec.seen[0][1], first) and not np.array_equal(first, q)


def test_noise_on_a_continuous_joint_stays_on_the_unit_circle(tmp_path):
    robot = ptpin.load_robot(str(one_joint_urdf(tmp_path / "c.urdf", joint_type="continuous")))
    assert robot.nq == 2
    rec = Recorder(1)
    noisy = Noisy(rec, robot, sigma_q=0.5, sigma_v=0.0, seed=2)
    q = robot.configuration(np.array([3.0]))
    noisy.reset(0.0, q, np.zeros(1))
    seen = rec.seen[0][1]
    dq = 0.5 * np.random.default_rng(2).standard_normal(1)
    assert np.hypot(*seen) == pytest.approx(1.0, abs=1e-12)
    assert np.allclose(seen, pin.integrate(robot.model, q, dq))
    assert robot.joint_positions(seen)[0] == pytest.approx(
        np.remainder(3.0 + dq[0] + np.pi, 2 * np.pi) - np.pi
    )


@pytest.mark.parametrize("steps", [0, 1, 3])
def test_delayed_controller_sees_the_state_steps_control_steps_before(single_link, steps):
    rec = Recorder(1)
    res = ptpin.Simulator(single_link, dt=1e-3).run(Delayed(rec, steps), None, 0.03, q0=[0.3])
    calls = rec.seen[1:]  # after reset
    assert len(calls) == len(res)
    for k, (t, q_seen, v_seen) in enumerate(calls):
        j = max(k - steps, 0)
        assert t == res.t[k]
        assert np.array_equal(q_seen, res.q[j]) and np.array_equal(v_seen, res.v[j])
    assert steps == 0 or not np.array_equal(res.q[0], res.q[steps])  # the state did move


def test_wrappers_nest_and_describe_both_models(single_link):
    rec = Recorder(1)
    wrapped = Delayed(Noisy(rec, single_link, sigma_q=1e-4, sigma_v=1e-3, seed=0), 2)
    d = wrapped.describe()
    assert d["type"] == "Recorder"
    assert [m["type"] for m in d["measurement"]] == ["Noisy", "Delayed"]
    assert d["measurement"][1]["steps"] == 2


def test_bad_measurement_parameters_are_refused(single_link):
    rec = Recorder(1)
    with pytest.raises(
        ConfigurationError, match=r"sigma_q must be finite and >= 0 \[rad\], got -1"
    ):
        Noisy(rec, single_link, sigma_q=-1, sigma_v=0, seed=0)
    with pytest.raises(ConfigurationError, match=r"noise seed must be an integer >= 0, got 1.5"):
        Noisy(rec, single_link, sigma_q=0, sigma_v=0, seed=1.5)
    with pytest.raises(ConfigurationError, match=r"delay steps must be an integer >= 0, got -2"):
        Delayed(rec, -2)
    with pytest.raises(ValueError, match="must have reset"):
        Delayed(object(), 1)
