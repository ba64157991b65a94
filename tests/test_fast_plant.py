"""The compiled plant step (ptpin.fast.plant_step) equals one step of the Python
Simulator's plant (saturation, disturbance, friction, hard stops, forward
dynamics, semi-implicit Euler) from the same random states."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

import ptpin
from ptpin import fast

pytestmark = [
    pytest.mark.skipif(not fast.available(), reason="needs g++ and cmeel-eigen (the fast extra)"),
    pytest.mark.usefixtures("kernel"),  # built once per session
]


def _mimic_robot(tmp_path: Path) -> ptpin.Robot:
    sys.path.insert(0, str(Path(__file__).parent))
    from test_mimic import _urdf

    return ptpin.load_robot(_urdf(tmp_path / "mimic.urdf"))


def _python_step(sim, q, v, tau_cmd, tau_d):
    """One step as Simulator._Loop does it (clip, plant, integrator)."""
    dist = None if tau_d is None else (lambda t, q, v: tau_d)
    plant, step = sim.plant_for_run(dist)
    lim = sim.effort_limit
    tau = np.clip(tau_cmd, -lim, lim) if sim.saturate else tau_cmd
    q1, v1, a = step(0.0, q, v, tau)
    return q1, v1, a, tau, np.asarray(plant.last_contact, dtype=bool).copy()


def _states(robot, rng, k, *, into_stop):
    """k random (q, v, tau_cmd, tau_d); with ``into_stop`` joints pushed past their limits."""
    lo, hi = robot.position_limits
    lo = np.where(np.isfinite(lo), lo, -np.pi)
    hi = np.where(np.isfinite(hi), hi, np.pi)
    lim = np.where(np.isfinite(robot.effort_limit), robot.effort_limit, 50.0)
    for _ in range(k):
        theta = rng.uniform(lo, hi)
        if into_stop:  # a few mrad beyond, or heading out at speed from just inside
            side = rng.integers(0, 2, robot.nv).astype(bool)
            depth = rng.uniform(-2e-3, 5e-3, robot.nv)
            theta = np.where(side, hi + depth, lo - depth)
        v = rng.uniform(-3.0, 3.0, robot.nv)
        tau = rng.uniform(-1.5, 1.5, robot.nv) * lim  # some beyond the effort limits
        tau_d = rng.uniform(-2.0, 2.0, robot.nv) if rng.random() < 0.7 else None
        yield robot.configuration(theta), v, tau, tau_d


def _check(sim, rng, k=25, *, into_stop=False, atol=1e-10, batch=False):
    contacts = 0
    for q, v, tau, tau_d in _states(sim.robot, rng, k, into_stop=into_stop):
        q1, v1, a, tau_app, contact = _python_step(sim, q, v, tau, tau_d)
        out = fast.plant_step(sim, q, v, tau, tau_d, batch=batch)
        scale = 1.0 + np.abs(a).max()
        np.testing.assert_allclose(out["a"], a, rtol=1e-10, atol=atol * scale)
        np.testing.assert_allclose(out["v"], v1, rtol=1e-10, atol=atol * scale)
        np.testing.assert_allclose(out["q"], q1, rtol=1e-10, atol=atol)
        np.testing.assert_array_equal(out["tau"], tau_app)
        level = sim.saturation_level()
        sat = np.zeros(sim.robot.nv, bool) if level is None else np.abs(tau_app) >= level
        np.testing.assert_array_equal(out["saturated"], sat)
        np.testing.assert_array_equal(out["contact"], contact)
        contacts += int(contact.sum())
    return contacts


@pytest.mark.parametrize("name", ["panda", "xarm7", "double_pendulum_continuous"])
def test_plant_step_equals_python_from_random_states(name):
    robot = ptpin.load_robot(name)
    rng = np.random.default_rng(7)
    _check(ptpin.Simulator(robot, dt=1e-3), rng)
    _check(ptpin.Simulator(robot, dt=2e-3, saturate=False, stops=False), rng)


@pytest.mark.parametrize("name", ["panda", "double_pendulum_continuous"])
def test_a_batch_items_plant_step_equals_python_to_rounding(name):
    robot = ptpin.load_robot(name)
    _check(ptpin.Simulator(robot, dt=1e-3), np.random.default_rng(2), batch=True)


def test_a_batch_item_steps_with_abainparallels_world_aba_and_a_single_run_with_pin_aba():
    """Bit for bit: a compiled batch item runs Pinocchio's WORLD-convention ABA (what
    abaInParallel, the numpy batch's, runs), a single run pin.aba's LOCAL one."""
    import pinocchio as pin

    robot, h = ptpin.load_robot("panda"), 1e-3
    sim = ptpin.Simulator(robot, dt=h, saturate=False, stops=False)
    model = robot.model.copy()
    model.armature = model.armature + h * robot.damping  # the damping, linearly implicit
    data, rng = model.createData(), np.random.default_rng(1)
    for _ in range(10):
        q, v = robot.configuration(rng.uniform(-1, 1, 7)), rng.uniform(-2, 2, 7)
        tau = rng.uniform(-20, 20, 7)
        rhs = tau - robot.damping * v
        world = pin.aba(model, data, q, v, rhs, pin.Convention.WORLD).copy()
        local = pin.aba(model, data, q, v, rhs).copy()
        assert not np.array_equal(world, local)  # else this test could not tell them apart
        np.testing.assert_array_equal(fast.plant_step(sim, q, v, tau, batch=True)["a"], world)
        np.testing.assert_array_equal(fast.plant_step(sim, q, v, tau)["a"], local)


def test_plant_step_with_dry_friction_and_fine_smoothing():
    arm = ptpin.load_robot("xarm7")
    assert arm.friction.max() > 0 and arm.damping.max() > 0
    rng = np.random.default_rng(3)
    _check(ptpin.Simulator(arm, dt=1e-3, friction_smoothing=0.003), rng)


def test_plant_step_pushed_into_the_stops_engages_them_like_python():
    robot = ptpin.load_robot("panda")
    rng = np.random.default_rng(11)
    contacts = _check(ptpin.Simulator(robot, dt=1e-3), rng, into_stop=True)
    assert contacts > 50  # most of the 25 x 7 joints pressed on a stop
    stiff = ptpin.Simulator(robot, dt=1e-3, stops=ptpin.StopParams(omega_h=8.0))
    assert _check(stiff, rng, into_stop=True) > 50


def test_plant_step_on_a_mimic_robot(tmp_path):
    robot = _mimic_robot(tmp_path)
    assert robot.mimic_joints
    rng = np.random.default_rng(5)
    _check(ptpin.Simulator(robot, dt=1e-3), rng)
    assert _check(ptpin.Simulator(robot, dt=1e-3), rng, into_stop=True) > 0


def test_plant_block_is_refused_by_name_when_a_field_is_missing():
    from ptpin._fast.plant_layouts import PLANT

    with pytest.raises(ptpin.ConfigurationError, match="missing fields \\['dt'\\]"):
        PLANT.pack(2, {k: 0.0 for k in PLANT.names if k != "dt"})
