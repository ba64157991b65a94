"""The compiled loop (ptpin.fast) equals the Python one: every compiled controller x
every built-in reference, with and without disturbances, a coarse control step,
hard stops engaged, Coulomb friction in a batch, divergence; and it is chosen
automatically when the kernel is built."""

from __future__ import annotations

import dataclasses
import re
import shutil
import subprocess

import numpy as np
import pytest

import ptpin
from ptpin import fast
from ptpin.batch import BatchSimulator
from ptpin.plant import SinusoidalDisturbance, StepDisturbance
from ptpin.scenarios import PhasedSinusoid
from ptpin.tracking import CONTROLLERS, make_controller
from ptpin.trajectories import MinimumJerk, Quintic, Spline, from_csv

pytestmark = [
    pytest.mark.skipif(not fast.available(), reason="needs g++ and cmeel-eigen (the fast extra)"),
    pytest.mark.usefixtures("kernel"),  # built once per session
]

PANDA = ptpin.load_robot("panda")
Q0 = ptpin.start_configuration(PANDA)
COMPILED = [
    name for name in CONTROLLERS
    if fast.unsupported(ptpin.Simulator(PANDA), make_controller(name, PANDA), None, None) is None
]  # fmt: skip
#: Parity tolerance on states, torques and internals (absolute, plus relative 1e-9).
ATOL = 1e-9


def _references(robot, q0, duration, tmp_path=None):
    theta = robot.joint_positions(q0)
    half = 0.5 * duration
    times = np.linspace(0.0, duration, 5)
    wave = theta + 0.15 * np.sin(np.outer(times, np.arange(1, robot.nv + 1)))
    refs = {
        "sinusoid": ptpin.default_reference(robot, q_start=q0),
        "quintic": Quintic(theta, theta + 0.15, duration=half, t0=0.05),
        "minimum-jerk": MinimumJerk(np.array([theta, theta + 0.15, theta]), [half, half]),
        "spline": Spline(times, wave),
    }
    if tmp_path is not None:
        rows = "\n".join(",".join(map(str, [t, *w])) for t, w in zip(times, wave))
        (tmp_path / "ref.csv").write_text(rows + "\n")
        refs["csv"] = from_csv(tmp_path / "ref.csv")
    return refs


def _both(plant, make, ref, duration, sim_kw=None, **kw):
    sim_kw = dict(dt=1e-3, **(sim_kw or {}))
    r_py = ptpin.Simulator(plant, backend="python", **sim_kw).run(make(), ref, duration, **kw)
    r_c = ptpin.Simulator(plant, backend="compiled", **sim_kw).run(make(), ref, duration, **kw)
    assert r_c.meta["backend"] == "compiled" and r_c.meta["loop"] == "compiled (ptpin.fast)"
    return r_py, r_c


def _assert_equal(r_py, r_c, atol=ATOL):
    assert len(r_py) == len(r_c) > 0
    np.testing.assert_array_equal(r_c.t, r_py.t)
    for key in (
        "q",
        "v",
        "ddq",
        "tau_cmd",
        "tau",
        "error",
        "q_ref",
        "v_ref",
        "a_ref",
        "disturbance",
    ):
        np.testing.assert_allclose(
            getattr(r_c, key), getattr(r_py, key), rtol=1e-9, atol=atol, err_msg=key
        )
    assert np.array_equal(r_c.saturated, r_py.saturated)
    assert np.array_equal(r_c.stop_contact, r_py.stop_contact)
    for key, value in r_c.internals.items():
        np.testing.assert_allclose(value, r_py.internals[key], rtol=1e-9, atol=atol, err_msg=key)


#: Pinocchio's algorithms the kernel calls (``_fast/pin_util.hpp``, namespace ``algo``), named
#: where their implementation lives (rnea & co. are thin templates over ``impl::``).
ALGORITHMS = (
    "aba", "crba", "integrate", "impl::rnea", "impl::nonLinearEffects",
    "impl::computeGeneralizedGravity",
)  # fmt: skip


@pytest.mark.skipif(shutil.which("nm") is None, reason="needs binutils' nm")
def test_the_kernel_calls_pinocchios_compiled_algorithms_and_instantiates_none(kernel):
    """Every algorithm is imported from libpinocchio_default, none compiled into the
    kernel: a call with a non-instantiated signature (an Eigen::Map, say) would compile
    the whole algorithm again, minutes of build time."""

    def symbols(which: str) -> str:
        args = ["nm", "-C", which, str(kernel)]
        return subprocess.run(args, capture_output=True, text=True, check=True).stdout

    pattern = r"pinocchio::{}<double"
    defined, imported = symbols("--defined-only"), symbols("--undefined-only")
    for name in ALGORITHMS:
        assert re.search(pattern.format(name), imported), f"{name} is not imported"
        assert not re.search(pattern.format(name), defined), f"{name} is compiled in the kernel"


@pytest.mark.parametrize("name", COMPILED)
def test_every_compiled_controller_on_every_reference_equals_python(name, tmp_path):
    duration = 0.6
    dist = SinusoidalDisturbance(np.full(7, 1.0), 0.5, 0.2)
    make = lambda: make_controller(name, PANDA)  # noqa: E731
    refs = _references(PANDA, Q0, duration, tmp_path)
    assert len(refs) == 5
    for i, ref in enumerate(refs.values()):
        kw = {"disturbance": dist} if i % 2 == 0 else {}
        r_py, r_c = _both(PANDA, make, ref, duration, q0=Q0, **kw)
        _assert_equal(r_py, r_c)


def test_a_coarse_control_step_holds_the_torque_like_python():
    name = COMPILED[0]
    ref = ptpin.default_reference(PANDA, q_start=Q0)
    make = lambda: make_controller(name, PANDA, dt=4e-3)  # noqa: E731
    r_py, r_c = _both(PANDA, make, ref, 0.5, q0=Q0, control_dt=4e-3, log_every=2)
    assert r_c.t[1] == pytest.approx(8e-3)  # one sample every second control instant
    _assert_equal(r_py, r_c)


def test_time_only_disturbances_step_and_phased_sinusoid_are_compiled():
    name = COMPILED[0]
    ref = ptpin.default_reference(PANDA, q_start=Q0)
    make = lambda: make_controller(name, PANDA)  # noqa: E731
    for dist in (StepDisturbance(np.full(7, 2.0), 0.2),
                 PhasedSinusoid(np.full(7, 1.5), np.pi, np.linspace(0, 3, 7), 0.1)):  # fmt: skip
        r_py, r_c = _both(PANDA, make, ref, 0.4, q0=Q0, disturbance=dist)
        _assert_equal(r_py, r_c)
        assert np.abs(r_c.disturbance).max() > 1.0


def test_hard_stops_engage_like_python():
    """A reference beyond joint 4's upper limit drives it into its stop."""
    _, hi = PANDA.position_limits
    theta = PANDA.joint_positions(Q0)
    target = theta.copy()
    target[3] = hi[3] + 0.3
    ref = Quintic(theta, target, duration=0.3)
    name = "pd-gravity" if "pd-gravity" in COMPILED else COMPILED[0]
    make = lambda: make_controller(name, PANDA)  # noqa: E731
    r_py, r_c = _both(PANDA, make, ref, 0.8, q0=Q0)
    assert r_c.stop_contact[:, 3].sum() > 50
    _assert_equal(r_py, r_c, atol=1e-8)


@pytest.mark.parametrize("robot_name", ["double_pendulum_continuous", "xarm7"])
def test_continuous_joints_and_dry_friction_equal_python(robot_name):
    robot = ptpin.load_robot(robot_name)
    q0 = ptpin.start_configuration(robot)
    ref = ptpin.default_reference(robot, q_start=q0)
    for name in COMPILED[:2]:
        make = lambda name=name: make_controller(name, robot)  # noqa: E731
        # stiff dry friction amplifies rounding (see the plant-step test), so 0.5 s
        r_py, r_c = _both(robot, make, ref, 0.5, q0=q0)
        _assert_equal(r_py, r_c, atol=1e-7)


def test_divergence_stops_with_time_state_and_log_like_python():
    rod = ptpin.load_robot("single_link")
    ref = ptpin.Sinusoid(amplitude=2.0, frequency=1 / np.pi)
    kick = SinusoidalDisturbance(0.0, 0.0, 5e3)  # far beyond the 50 N.m motor
    name = COMPILED[0]
    errors = []
    for backend in ("python", "compiled"):
        sim = ptpin.Simulator(rod, dt=1e-3, max_velocity=50.0, backend=backend)
        with pytest.raises(ptpin.SimulationDivergedError, match="diverged at t = ") as exc:
            sim.run(make_controller(name, rod), ref, 5.0, q0=[0.5], disturbance=kick)
        errors.append(exc.value)
    py, c = errors
    assert c.t == pytest.approx(py.t) and len(c.result) == len(py.result) > 0
    np.testing.assert_allclose(c.v, py.v, rtol=1e-9)
    assert str(c).split(". The run")[0] == str(py).split(". The run")[0] or c.t == py.t


def test_a_model_changed_in_place_is_run_as_changed_not_as_kept():
    """The model's text (loop._model_text) and its parsed model (plant.cpp, cached_model)
    are kept between runs: a run after the robot's model was changed in place must use
    the changed model, as the Python loop does."""
    import pinocchio as pin

    robot = ptpin.load_robot("panda")  # its own model: PANDA is not changed
    ref = ptpin.default_reference(robot, q_start=Q0)
    make = lambda: make_controller("pd-gravity", robot)  # noqa: E731
    before = ptpin.Simulator(robot, backend="compiled").run(make(), ref, 0.05, q0=Q0)
    body = robot.model.inertias[4]
    robot.model.inertias[4] = pin.Inertia(2.0 * body.mass, body.lever, body.inertia)
    r_py, r_c = _both(robot, make, ref, 0.05, q0=Q0)
    _assert_equal(r_py, r_c)
    assert np.abs(r_c.q - before.q).max() > 1e-6  # the change moved the run


def test_auto_uses_the_built_kernel_and_gives_the_python_result():
    name = COMPILED[0]
    ref = ptpin.default_reference(PANDA, q_start=Q0)
    auto = ptpin.Simulator(PANDA).run(make_controller(name, PANDA), ref, 0.3, q0=Q0)
    py = ptpin.Simulator(PANDA, backend="python").run(make_controller(name, PANDA), ref, 0.3, q0=Q0)
    assert auto.meta["loop"] == "compiled (ptpin.fast)"
    assert py.meta["loop"] == "Python (backend='python')"
    _assert_equal(py, auto)

    class Hold:  # a user's own controller runs in Python, saying so
        def reset(self, t, q, v):
            pass

        def step(self, t, q, v, ref):
            return np.zeros(7)

    user = ptpin.Simulator(PANDA).run(Hold(), ref, 0.01, q0=Q0)
    assert user.meta["loop"].startswith("Python (") and "backend" not in user.meta


def _batch_case(robot, B, rng):
    q0 = ptpin.start_configuration(robot)
    base = ptpin.default_reference(robot, q_start=q0)
    phase = base.phase + rng.uniform(-0.2, 0.2, (B, robot.nv))
    ref = ptpin.Sinusoid(
        amplitude=base.amplitude, frequency=base.frequency, phase=phase, offset=base.offset
    )
    q0s = np.tile(q0, (B, 1)) + rng.uniform(-0.02, 0.02, (B, robot.nq))
    dist = SinusoidalDisturbance(rng.uniform(0.0, 2.0, (B, 1)) * np.ones((1, robot.nv)), 0.5, 0.0)
    return ref, q0s, dist


def _skip_unless_compiled_batch(sim, make, ref):
    why = fast.unsupported(sim, make(), ref, None)
    if why is not None:
        pytest.skip(f"the compiled batch does not run this controller yet: {why}")


def _assert_batches_equal(a, b):
    for name, value in a.metrics.items():
        np.testing.assert_allclose(
            b.metrics[name], value, rtol=1e-9, atol=1e-10, err_msg=name, equal_nan=True
        )
    np.testing.assert_allclose(b.q_final, a.q_final, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(b.v_final, a.v_final, rtol=1e-9, atol=1e-10)


def test_compiled_batch_equals_the_numpy_batch_in_every_metric():
    B = 5
    rng = np.random.default_rng(1)
    ref, q0s, dist = _batch_case(PANDA, B, rng)
    plant = ptpin.with_payload(PANDA, 1.0)
    make = lambda: ptpin.PrescribedTimeController(  # noqa: E731
        PANDA, ptpin.tracking_params(PANDA, variant="paper"), batch=B
    )
    _skip_unless_compiled_batch(BatchSimulator(plant, B), make, ref)
    a = BatchSimulator(plant, B, backend="python").run(make(), ref, 1.2, q0=q0s, disturbance=dist)
    b = BatchSimulator(plant, B, backend="compiled").run(make(), ref, 1.2, q0=q0s, disturbance=dist)
    assert (
        np.isfinite(b.metrics["time_to_1mrad"]).any()
        and np.isfinite(b.metrics["rms_e1_after_T"]).all()
    )
    _assert_batches_equal(a, b)


def test_compiled_batch_with_coulomb_friction_stops_and_a_diverging_item():
    arm = ptpin.load_robot("xarm7")
    assert arm.friction.max() > 0
    B = 4
    ref, q0s, dist = _batch_case(arm, B, np.random.default_rng(2))
    amp = dist.amplitude.copy()
    amp[2] = 1e5  # item 2 runs away
    dist = SinusoidalDisturbance(amp, 0.5, 0.0)
    # the batch law compensates gravity only (its full model refuses dry friction);
    # the plant has the URDF damping and Coulomb friction
    params = dataclasses.replace(
        ptpin.tracking_params(arm, variant="paper"), compensation="gravity"
    )
    make = lambda: ptpin.PrescribedTimeController(arm, params, batch=B)  # noqa: E731
    kw = dict(max_velocity=100.0)
    _skip_unless_compiled_batch(BatchSimulator(arm, B), make, ref)
    try:
        a = BatchSimulator(arm, B, backend="python", **kw).run(
            make(), ref, 0.4, q0=q0s, disturbance=dist
        )
    except ptpin.ConfigurationError as exc:  # the numpy batch controller refuses dry friction
        pytest.skip(f"no numpy reference: {exc}")
    b = BatchSimulator(arm, B, backend="compiled", **kw).run(
        make(), ref, 0.4, q0=q0s, disturbance=dist
    )
    assert np.isfinite(b.diverged_at[2]) and np.isnan(np.delete(b.diverged_at, 2)).all()
    _assert_batches_equal(a, b)


def test_a_thread_reusing_its_controller_gives_each_item_its_own_run():
    """One thread runs every item on one reconfigured controller: items with their own
    bounds score as each run alone in a fresh kernel controller (the bandwidth, which
    sets the batch's shared observer, is left alike)."""
    B = 4
    ref, q0s, dist = _batch_case(PANDA, B, np.random.default_rng(3))
    base = ptpin.tracking_params(PANDA)
    plist = [dataclasses.replace(base, eta_T=e) for e in (0.01, 0.02, 0.005, 0.015)]
    make = lambda: ptpin.PrescribedTimeController(PANDA, plist, batch=B)  # noqa: E731
    sim = BatchSimulator(PANDA, B, backend="compiled", num_threads=1)
    together = sim.run(make(), ref, 1.5, q0=q0s, disturbance=dist)
    for b in range(B):
        one = BatchSimulator(PANDA, 1, backend="compiled", num_threads=1).run(
            ptpin.PrescribedTimeController(PANDA, [plist[b]], batch=1),
            ptpin.Sinusoid(amplitude=ref.amplitude[b : b + 1], frequency=ref.frequency[b : b + 1],
                           phase=ref.phase[b : b + 1], offset=ref.offset[b : b + 1]),
            1.5, q0=q0s[b : b + 1],
            disturbance=SinusoidalDisturbance(dist.amplitude[b : b + 1], 0.5, 0.0),
        )  # fmt: skip
        for name, value in one.metrics.items():
            assert np.array_equal(together.metrics[name][b], value[0], equal_nan=True), name
    assert len(np.unique(together.metrics["rms_e1_after_T"], axis=0)) == B  # items differ


class _SampledSinusoid(ptpin.Sinusoid):
    """The same reference through the sampled-table path (a subclass is not compiled)."""


def test_a_per_item_sinusoid_reference_equals_its_sampled_table():
    B = 3
    ref, q0s, dist = _batch_case(PANDA, B, np.random.default_rng(4))
    table = _SampledSinusoid(
        amplitude=ref.amplitude, frequency=ref.frequency, phase=ref.phase, offset=ref.offset
    )
    make = lambda: ptpin.PrescribedTimeController(  # noqa: E731
        PANDA, ptpin.tracking_params(PANDA), batch=B
    )
    sim = BatchSimulator(PANDA, B, backend="compiled")
    a = sim.run(make(), ref, 0.6, q0=q0s, disturbance=dist)
    b = sim.run(make(), table, 0.6, q0=q0s, disturbance=dist)
    _assert_batches_equal(a, b)
    from ptpin._fast import inputs

    assert inputs.item_sinusoid(ref, B, PANDA.nv) is not None
    assert inputs.item_sinusoid(table, B, PANDA.nv) is None
