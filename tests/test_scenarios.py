"""The seeded scenarios build what the protocol's table says, with common random numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest

import ptpin
from ptpin.comparison import gravity_effort_limits
from ptpin.controllers import ComputedTorqueController, PDGravityController
from ptpin.errors import ConfigurationError, UnknownNameError
from ptpin.measurement import Delayed, Noisy
from ptpin.scenarios import (
    PROTOCOL_SCENARIOS,
    SCENARIOS,
    SKIPPED,
    Draws,
    Scenario,
    default_scenarios,
    get_scenario,
)
from ptpin.tracking import default_disturbance_amplitude, default_reference, start_configuration


@pytest.fixture(scope="module")
def arm() -> ptpin.Robot:
    return ptpin.load_robot("planar_2dof")


def ct(model, dt):
    return ComputedTorqueController(model, dt=dt)


def pd(model, dt):
    return PDGravityController(model, dt=dt)


def test_the_table_has_the_protocols_scenarios():
    names = [s.name for s in PROTOCOL_SCENARIOS]
    assert names == [
        "nominal", "disturbance", "payload", "effort-limited", "noise", "slow-rate-2ms",
        "slow-rate-4ms", "latency-1", "latency-2", "initial-error", "friction-error",
        "step-disturbance", "impulse", "tight-bound", "low-bandwidth",
    ]  # fmt: skip
    with_mj, none = default_scenarios(True)
    assert [s.name for s in with_mj] == [*names, "mujoco-plant"] and none == ()
    without, notes = default_scenarios(False)
    assert [s.name for s in without] == names
    assert notes == (
        "mujoco-plant: skipped, the mujoco package is not installed (pip install 'ptpin[sim]')",
    )
    assert get_scenario("noise").sigma_q == 1e-4 and get_scenario("noise").sigma_v == 1e-3
    with pytest.raises(
        UnknownNameError, match="unknown scenario 'wind'; valid: nominal, disturbance"
    ):
        get_scenario("wind")


def test_start_and_disturbance_follow_the_seeds_draws_in_the_stated_order(arm):
    cell = get_scenario("disturbance").build(arm, 4, ct, duration=0.1)
    rng = np.random.default_rng(4)
    u, a, phi = rng.uniform(-1, 1, 2), rng.uniform(0.5, 1.5, 2), rng.uniform(0, 2 * math.pi, 2)
    ref = default_reference(arm, q_start=start_configuration(arm))
    assert np.allclose(cell.q0, ref(0.0).q - 0.02 * u)
    A = default_disturbance_amplitude(arm) * a
    t = 0.37
    assert np.allclose(
        cell.disturbance(t, cell.q0, np.zeros(2)), A * np.sin(math.pi * t + phi) + 0.4 * A
    )
    assert get_scenario("nominal").build(arm, 4, ct).disturbance is None


def test_common_random_numbers_same_seed_same_draws_for_every_controller(arm):
    sc = get_scenario("disturbance")
    a, b = sc.build(arm, 3, ct), sc.build(arm, 3, pd)
    assert np.array_equal(a.q0, b.q0)
    assert np.array_equal(a.disturbance(1.0, a.q0, a.q0), b.disturbance(1.0, b.q0, b.q0))
    c = sc.build(arm, 5, ct)
    assert not np.array_equal(a.q0, c.q0)
    n1 = get_scenario("noise").build(arm, 3, ct).controller
    n2 = get_scenario("noise").build(arm, 3, pd).controller
    assert isinstance(n1, Noisy) and n1.seed == n2.seed == Draws.of(3, 2).noise_seed


def test_payload_is_in_the_plant_only(arm):
    cell = get_scenario("payload").build(arm, 0, ct)
    assert cell.plant.total_mass == pytest.approx(1.2 * arm.total_mass)
    assert cell.model.total_mass == pytest.approx(arm.total_mass)
    assert cell.controller.robot is cell.model


def test_effort_limited_doubles_the_reference_speed_and_cuts_both_limits(arm):
    cell = get_scenario("effort-limited").build(arm, 0, ct, duration=5.0)
    base = default_reference(arm, q_start=start_configuration(arm))
    assert np.allclose(cell.reference.frequency, 2 * np.asarray(base.frequency))
    lim = gravity_effort_limits(arm, cell.reference, 5.0, 0.2)
    assert np.allclose(cell.plant.effort_limit, lim) and np.allclose(cell.model.effort_limit, lim)
    assert np.all(lim < arm.effort_limit)


def test_measurement_rate_and_model_scenarios(arm):
    seen = []

    def factory(model, dt):
        seen.append(dt)
        return ct(model, dt)

    cell = get_scenario("slow-rate-4ms").build(arm, 0, factory, duration=0.05)
    assert seen == [4e-3] and cell.control_dt == 4e-3 and cell.dt == 1e-3
    res = cell.run()
    assert np.allclose(np.diff(res.t), 4e-3) and res.meta["control_dt"] == 4e-3
    lat = get_scenario("latency-2").build(arm, 0, ct).controller
    assert isinstance(lat, Delayed) and lat.steps == 2
    fe = get_scenario("friction-error").build(arm, 0, ct)
    assert np.all(fe.model.damping == 0) and np.all(fe.model.friction == 0)
    assert np.array_equal(fe.plant.damping, arm.damping) and np.any(arm.damping > 0)


def test_initial_error_adds_an_alternating_offset_to_the_seeded_draw(arm):
    cell = get_scenario("initial-error").build(arm, 2, ct)
    u = Draws.of(2, 2).unit_error
    theta_d = default_reference(arm, q_start=start_configuration(arm))(0.0).q
    assert np.allclose(theta_d - cell.q0, 0.02 * u + np.array([0.1, -0.1]))
    literal = get_scenario("initial-error").with_(e0=0.0).build(arm, 2, ct)
    assert np.allclose(theta_d - literal.q0, [0.1, -0.1])


def test_bad_scenarios_are_refused():
    with pytest.raises(
        ConfigurationError, match=r"latency must be an integer >= 0 \[steps\], got 1.5"
    ):
        Scenario(name="x", latency=1.5)
    with pytest.raises(
        ConfigurationError, match=r"sigma_q must be finite and >= 0 \[rad\], got -1"
    ):
        Scenario(name="x", sigma_q=-1)
    with pytest.raises(ConfigurationError, match=r"scenario seed must be an integer >= 0, got -1"):
        Draws.of(-1, 2)


def test_mujoco_plant_is_run_by_default_where_mujoco_imports(arm):
    pytest.importorskip("mujoco")
    assert SCENARIOS[-1].name == "mujoco-plant" and SKIPPED == ()
    cell = get_scenario("mujoco-plant").build(arm, 0, ct, duration=0.3)
    res = cell.run()
    assert res.meta["plant"] == "mujoco" and cell.plant_engine == "mujoco"
    pin = get_scenario("nominal").build(arm, 0, ct, duration=0.3).run()
    # the same robot, start and controller in another engine: close, not identical
    assert np.max(np.abs(res.q - pin.q)) < 1e-3 and not np.array_equal(res.q, pin.q)


def test_step_and_impulse_scenarios_apply_the_seeded_amplitude_at_T_plus_half_a_second(arm):
    A = default_disturbance_amplitude(arm)
    draws = Draws.of(4, arm.nv)
    step = get_scenario("step-disturbance").build(arm, 4, ct)
    pulse = get_scenario("impulse").build(arm, 4, ct)
    z = np.zeros(arm.nv)
    for t, on in ((1.499, 0.0), (1.5, 1.0), (3.0, 1.0)):
        np.testing.assert_array_equal(step.disturbance(t, z, z), on * A * draws.amplitude)
    for t, on in ((1.499, 0.0), (1.5, 1.0), (1.519, 1.0), (1.52, 0.0), (3.0, 0.0)):
        np.testing.assert_array_equal(pulse.disturbance(t, z, z), on * 5 * A * draws.amplitude)
    t = np.arange(0.0, 2.0, 1e-3)
    samples = pulse.disturbance.sample_many(t)
    assert np.count_nonzero(samples[:, 0]) == 20  # 20 ms at 1 ms
    np.testing.assert_array_equal(samples, [pulse.disturbance(x, z, z) for x in t])
    # the impulse carries 5 x 0.02 = 0.1 A s of momentum per joint
    assert np.allclose(samples.sum(axis=0) * 1e-3, 0.1 * A * draws.amplitude)


def test_low_bandwidth_has_the_disturbance_and_the_payload_and_its_own_omega(arm):
    sc = get_scenario("low-bandwidth")
    assert sc.bandwidth == 10.0 and sc.disturbance and sc.payload_fraction == 0.2
    cell = sc.build(arm, 0, ct)
    assert cell.plant.total_mass == pytest.approx(1.2 * arm.total_mass)
    assert cell.disturbance is not None


def test_one_disturbance_at_a_time_and_bad_event_settings_are_refused():
    with pytest.raises(
        ConfigurationError, match=r"one disturbance at a time .* got disturbance, step"
    ):
        Scenario(name="x", disturbance=True, step=1.0)
    with pytest.raises(ConfigurationError, match="pulse_width"):
        Scenario(name="x", pulse=1.0, pulse_width=0.0)
    with pytest.raises(ConfigurationError, match="bandwidth"):
        Scenario(name="x", bandwidth=-1.0)
    with pytest.raises(ConfigurationError, match="pulse width must be a finite number > 0"):
        ptpin.plant.StepDisturbance([1.0], 0.5, width=float("nan"))
