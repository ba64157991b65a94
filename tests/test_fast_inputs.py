"""What the compiled loop is given (ptpin._fast.inputs) and when it is chosen
(ptpin.fast.unsupported, Simulator/BatchSimulator ``backend``): no kernel needed."""

from __future__ import annotations

import numpy as np
import pytest

import ptpin
from ptpin import fast
from ptpin._fast import compiler, inputs
from ptpin._fast.plant_layouts import ITEM, PLANT, RUN
from ptpin.plant import SinusoidalDisturbance, StepDisturbance
from ptpin.scenarios import PhasedSinusoid
from ptpin.trajectories import MinimumJerk, Quintic, Sinusoid, Spline

N = 3
REFS = [
    Sinusoid(amplitude=[0.3, 0.2, 0.1], frequency=0.4, phase=[0.0, 1.0, 2.0], offset=0.1),
    Quintic(np.zeros(N), np.ones(N), duration=2.0, t0=0.5),
    MinimumJerk(np.array([np.zeros(N), np.ones(N), -np.ones(N)]), [1.5, 2.0], t0=0.3),
    Spline(np.array([0.0, 1.0, 2.5, 4.0]), np.random.default_rng(0).normal(size=(4, N))),
]


@pytest.mark.parametrize("ref", REFS, ids=lambda r: type(r).__name__)
def test_vectorised_sampling_equals_sampling_one_time_at_a_time(ref):
    t = np.arange(6000) * 1e-3  # across every knot, start and end
    table = inputs.reference_table(ref, N, 3000, 2, 1e-3, None)
    assert table.shape == (3000, 3, N)
    for k in (0, 1, 150, 250, 1000, 1899, 1900, 2999):
        s = ref.sample(float(t[2 * k]))
        np.testing.assert_allclose(table[k], [s.q, s.v, s.a], rtol=1e-13, atol=1e-13)


def test_a_batch_reference_with_per_item_parameters_gives_one_table_per_item():
    phase = np.arange(2 * N).reshape(2, N) * 0.1
    ref = Sinusoid(amplitude=0.2, frequency=0.5, phase=phase)
    table = inputs.reference_table(ref, N, 10, 1, 1e-2, 2)
    assert table.shape == (2, 10, 3, N)
    np.testing.assert_allclose(table[1, 4, 0], 0.2 * np.sin(2 * np.pi * 0.5 * 0.04 + phase[1]))


def test_disturbances_are_classified_and_sampled_as_python_evaluates_them():
    sine = SinusoidalDisturbance([1.0, 2.0, 3.0], 0.5, 0.2)
    phased = PhasedSinusoid([1.0, 0.5, 0.2], np.pi, [0.1, 0.2, 0.3], 0.0)
    step = StepDisturbance([1.0, -1.0, 2.0], 0.0105)
    assert inputs.classify_disturbance(None) == ("none", None)
    assert (
        inputs.classify_disturbance(sine)[0] == inputs.classify_disturbance(phased)[0] == "sinusoid"
    )
    assert inputs.classify_disturbance(step)[0] == "table"
    kind, why = inputs.classify_disturbance(lambda t, q, v: -v)
    assert kind == "python" and "may depend on (q, v)" in why and "time_only" in why
    table = inputs.disturbance_table(step, N, 30, 1e-3)
    for k in (0, 10, 11, 29):
        np.testing.assert_array_equal(table[k], step(k * 1e-3, None, None))
    for dist in (sine, phased):  # A sin(w t + phi) + c from the parameters
        p = ITEM.unpack(inputs.item_blocks(N, None, dist, None)[0], N)
        t = 0.37
        value = p["amplitude"] * np.sin(p["omega"] * t + p["phase"]) + p["offset"]
        np.testing.assert_allclose(value, dist(t, None, None), rtol=1e-14)


def test_the_plant_block_holds_the_simulators_public_settings():
    robot = ptpin.load_robot("xarm7")
    sim = ptpin.Simulator(robot, dt=2e-3, friction_smoothing=0.02, max_velocity=50.0)
    p = PLANT.unpack(inputs.plant_block(sim), robot.nv)
    assert (p["dt"], p["friction_smoothing"], p["max_velocity"], p["saturate"]) == (
        2e-3, 0.02, 50.0, 1.0,
    )  # fmt: skip
    np.testing.assert_array_equal(p["coulomb"], robot.friction)
    np.testing.assert_array_equal(p["stop_stiffness"], sim.stops.stiffness)
    assert p["stop"].sum() == sim.stops.v_index.size
    free = PLANT.unpack(inputs.plant_block(ptpin.Simulator(robot, stops=False)), robot.nv)
    assert free["stop"].sum() == 0 and np.all(free["stop_upper"] == np.inf)
    assert p["world_aba"] == 0.0  # a single run: pin.aba's LOCAL ABA; a batch item: WORLD
    assert PLANT.unpack(inputs.plant_block(sim, batch=True), robot.nv)["world_aba"] == 1.0


def test_the_run_block_points_at_the_controllers_e1_and_eta():
    robot = ptpin.load_robot("planar_2dof")
    kw = dict(n_steps=10, ratio=2, log_every=1, T_after=1.0, dist_table=False,
              ref_per_item=False, final_bound=True)  # fmt: skip
    r = RUN.unpack(inputs.run_block(robot, internals=("u", "eta", "e1"), **kw), robot.nv)
    assert (r["e_internal"], r["eta_internal"], r["ratio"]) == (2.0, 1.0, 2.0)
    r = RUN.unpack(inputs.run_block(robot, internals=(), **kw), robot.nv)
    assert (r["e_internal"], r["eta_internal"]) == (-1.0, -1.0)


def test_unsupported_names_the_reason():
    robot = ptpin.load_robot("planar_2dof")
    ctrl = ptpin.PrescribedTimeController(robot, ptpin.tracking_params(robot, variant="paper"))
    ref = Sinusoid(amplitude=0.1, n=2)
    rk4 = ptpin.Simulator(robot, integrator="rk4")
    if not fast.available():
        pytest.skip("no compiler: every reason is the missing compiler")
    assert "integrator is 'rk4'" in fast.unsupported(rk4, ctrl, ref, None)
    sim = ptpin.Simulator(robot)
    assert "live view" in fast.unsupported(sim, ctrl, ref, None, on_sample=print)
    assert "(q, v)" in fast.unsupported(sim, ctrl, ref, lambda t, q, v: -v)


def test_backend_names_are_checked_and_python_is_never_compiled():
    robot = ptpin.load_robot("planar_2dof")
    with pytest.raises(ptpin.UnknownNameError, match="backend"):
        ptpin.Simulator(robot, backend="gpu")
    from ptpin.batch import BatchSimulator

    with pytest.raises(ptpin.UnknownNameError, match="backend"):
        BatchSimulator(robot, 2, backend="fortran")
    res = ptpin.Simulator(robot, backend="python").run(None, None, 0.01)
    assert res.meta["loop"] == "Python (backend='python')"
    ctrl = ptpin.PrescribedTimeController(robot, ptpin.tracking_params(robot, variant="paper"))
    sim = ptpin.Simulator(robot, backend="compiled", integrator="rk4")
    with pytest.raises(ptpin.ConfigurationError, match="compiled loop cannot run this"):
        sim.run(ctrl, Sinusoid(amplitude=0.1, n=2), 0.01)


def test_kernel_status_and_the_loop_notice_say_what_runs(capsys, monkeypatch):
    from ptpin.cli import main

    assert main(["kernel", "status"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("kernel: ") and ("built" in out or "cannot be built" in out)
    monkeypatch.setattr(compiler, "is_built", lambda: False)
    if fast.available():
        assert fast.loop_notice() == f"Python ({fast.NOT_BUILT})"
        assert "ptpin kernel build, under a minute" in fast.loop_notice()
    assert fast.loop_line(None) == "compiled (ptpin.fast)"
