"""The compiled composition (kind ``composed``) equals the Python
:class:`~ptpin.composition.ComposedController`: every baseline with the arrival, the
governor or both, in the closed loop, to 1e-9 on torque, state and every logged
internal; the governor's relaxation driven by what the effort limits cut; the band of
the position limits; continuous joints; the prescribed-time controller as the inner
one. A composition the kernel cannot run is refused, named."""

from __future__ import annotations

import numpy as np
import pytest

import ptpin
from ptpin import fast
from ptpin._fast import controller_layouts as cl
from ptpin.composition import ComposedController, with_arrival, with_governor, with_parts
from ptpin.model_error import gravity_effort_limits, with_effort_limits
from ptpin.tracking import (
    default_initial_error,
    default_reference,
    initial_configuration,
    make_controller,
    start_configuration,
)

pytestmark = [
    pytest.mark.skipif(not fast.available(), reason="needs g++ and cmeel-eigen (the fast extra)"),
    pytest.mark.usefixtures("kernel"),  # built once per session
]

BASELINES = ("pd-gravity", "computed-torque", "pid", "adrc", "adrc-ff", "computed-torque-eso")
PARTS = {
    "arrival": {"arrival": True},
    "governor": {"governor": True},
    "both": {"arrival": True, "governor": True},
}


def _runs(robot, make, duration, *, plant=None, error=None, disturbance=None):
    """The Python and the compiled closed-loop run of ``make()`` from the default start."""
    q_ref0 = start_configuration(robot)
    ref = default_reference(robot, q_start=q_ref0)
    e0 = default_initial_error(robot) if error is None else error
    q0 = initial_configuration(robot, q_ref0, e0)
    plant = plant or robot

    def run(backend):
        sim = ptpin.Simulator(plant, dt=1e-3, backend=backend)
        return sim.run(make(), ref, duration, q0=q0, disturbance=disturbance)

    r_py, r_c = run("python"), run("compiled")
    assert r_c.meta["backend"] == "compiled"
    return r_py, r_c


def _assert_equal(r_py, r_c):
    for key in ("q", "v", "tau_cmd", "tau", "q_ref"):
        np.testing.assert_allclose(
            getattr(r_c, key), getattr(r_py, key), rtol=1e-9, atol=1e-9, err_msg=key
        )
    assert set(r_c.internals) == set(r_py.internals)
    for key, value in r_c.internals.items():
        np.testing.assert_allclose(value, r_py.internals[key], rtol=1e-9, atol=1e-9, err_msg=key)


@pytest.mark.parametrize("parts", PARTS, ids=list(PARTS))
@pytest.mark.parametrize("name", BASELINES)
def test_every_baseline_composed_equals_python(name, parts):
    robot = ptpin.load_robot("planar_2dof")
    on = PARTS[parts]
    make = lambda: with_parts(make_controller(name, robot, dt=1e-3), T=0.3, **on)  # noqa: E731
    packed = cl.pack_controller(make())
    inner = cl.pack_controller(make_controller(name, robot, dt=1e-3))
    assert packed.name == "composed"
    own = ("reference_offset", "eta_relaxation") if on.get("governor") else ("reference_offset",)
    assert packed.internals == (*inner.internals, *own)
    r_py, r_c = _runs(robot, make, 0.4)
    _assert_equal(r_py, r_c)
    offset = r_c.internals["reference_offset"]
    if on.get("arrival"):  # the blend from the measured start: x_r(0) = x(0)
        np.testing.assert_allclose(offset[0], r_c.error[0], atol=1e-12)
    if on.get("governor") and not on.get("arrival"):  # the hold takes up the start error
        assert np.all(r_c.internals["eta_relaxation"][0] > 0)


@pytest.mark.parametrize("name", ["computed-torque-eso", "adrc-ff", "pd-gravity"])
def test_the_relaxation_driven_by_the_effort_limits_equals_python(name):
    """Effort limits a little above gravity: the ESO laws' u_applied - u drives zeta, and the
    compiled loop reads it from the inner controller as the Python one does."""
    base = ptpin.load_robot("planar_2dof")
    ref = default_reference(base, q_start=start_configuration(base))
    robot = with_effort_limits(base, gravity_effort_limits(base, ref, 0.5, 0.2))

    def make():
        return with_parts(make_controller(name, robot, dt=1e-3), arrival=True, governor=True, T=0.3)

    r_py, r_c = _runs(robot, make, 0.5)
    _assert_equal(r_py, r_c)
    assert r_c.saturated.any()
    if name == "pd-gravity":  # it reports no cut: zeta only from the hold
        return
    assert np.max(np.abs(r_c.internals["u_applied"] - r_c.internals["u"])) > 1.0
    # the cut acts: the same loop with the excess ignored runs otherwise
    blind = make()
    blind._reads_cut = False  # ComposedController._govern then reads no u_applied - u
    q0 = initial_configuration(robot, start_configuration(robot), default_initial_error(robot))
    r_blind = ptpin.Simulator(robot, dt=1e-3, backend="python").run(blind, ref, 0.5, q0=q0)
    assert np.max(np.abs(r_blind.tau - r_py.tau)) > 1e-3


def test_the_governor_keeps_the_reference_inside_the_position_band_like_python():
    """A reference inside the position limits but within eta_T of one: zeta stops x_d + zeta
    at the band's edge (LimitGovernor.relax, keep_inside), step by step on random states."""
    robot = ptpin.load_robot("planar_2dof")
    make = lambda: with_governor(make_controller("computed-torque-eso", robot), eta_T=0.05)  # noqa: E731
    hi = robot.position_limits[1]
    n, times = robot.nv, 1e-3 * np.arange(200)
    rng = np.random.default_rng(3)
    qd = np.broadcast_to(hi - 0.02, (len(times), n)).copy()  # 0.03 inside the band's edge
    vd, ad = np.zeros_like(qd), np.zeros_like(qd)
    q = qd + 0.001 * rng.standard_normal(qd.shape)
    v = 0.1 * rng.standard_normal(qd.shape)
    tau_c, ints_c = cl.run_steps(make(), times, q, v, qd, vd, ad)
    ctrl = make()
    samples = [ptpin.ReferenceSample(q=qd[k], v=vd[k], a=ad[k]) for k in range(len(times))]
    ctrl.reset(times[0], q[0], v[0], samples[0])
    tau_p, offs = [], []
    for k, t in enumerate(times):
        tau_p.append(ctrl.step(t, q[k], v[k], samples[k]))
        offs.append(ctrl.report()["reference_offset"])
    np.testing.assert_allclose(tau_c, np.array(tau_p), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(ints_c["reference_offset"], np.array(offs), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(ints_c["reference_offset"], -0.03, atol=1e-12)  # at the band's edge


@pytest.mark.parametrize("name", ["pd-gravity", "computed-torque-eso", "adrc", "pid"])
def test_the_arrival_on_continuous_joints_equals_python(name):
    robot = ptpin.load_robot("double_pendulum_continuous")
    assert robot.nq != robot.nv

    def make():
        return with_parts(make_controller(name, robot, dt=1e-3), arrival=True, governor=True, T=0.3)

    r_py, r_c = _runs(robot, make, 0.4)
    _assert_equal(r_py, r_c)
    assert np.max(np.abs(r_c.internals["reference_offset"][0])) > 0.01


def test_panda_computed_torque_eso_composed_equals_python():
    robot = ptpin.load_robot("panda")

    def make():
        ctrl = make_controller("computed-torque-eso", robot, dt=1e-3)
        return with_parts(ctrl, arrival=True, governor=True)

    _assert_equal(*_runs(robot, make, 0.5))


@pytest.mark.parametrize(
    "wrap",
    [lambda c: with_arrival(c, 0.3), lambda c: with_governor(c, bandwidth=30.0)],
    ids=["arrival", "governor"],
)
def test_the_prescribed_time_controller_composed_equals_python(wrap):
    """ptc-paper (which reports u and u_applied, and eta_relaxation of its own) wrapped."""
    robot = ptpin.load_robot("planar_2dof")
    make = lambda: wrap(make_controller("ptc-paper", robot, dt=1e-3))  # noqa: E731
    r_py, r_c = _runs(robot, make, 0.3, error=0.02)
    _assert_equal(r_py, r_c)


def _sine(robot, amplitude=2.0):
    from ptpin.plant import SinusoidalDisturbance

    return SinusoidalDisturbance(np.full(robot.nv, amplitude), 3.0, 0.3)


@pytest.mark.parametrize("init", ["measured", "zero"])
@pytest.mark.parametrize("robot_name", ["planar_2dof", "panda"])
def test_the_papers_law_with_the_arrival_equals_python(robot_name, init):
    """ptc-paper with the arrival (``with_parts(ptc_paper, arrival=True)``, what ``compare
    --arrival on`` runs): its own compiled kind, the laws on x - x_r, x_r = x_d + delta,
    equal to the Python loop past T with the disturbance, either observer start."""
    robot = ptpin.load_robot(robot_name)

    def make():
        ctrl = make_controller("ptc-paper", robot, dt=1e-3, observer_init=init)
        return with_parts(ctrl, arrival=True)

    ctrl = make()
    assert ctrl.params.parts["shaping"] == "arrival" and ctrl.params.observer_init == init
    assert cl.pack_controller(ctrl).name == "ptc"  # the law itself, not a composition
    r_py, r_c = _runs(robot, make, 1.3, disturbance=_sine(robot))
    _assert_equal(r_py, r_c)
    e1, eta, xi1 = (r_c.internals[k] for k in ("e1", "eta", "xi1"))
    assert np.min(np.abs(e1[0])) > 0.01 and np.max(np.abs(xi1[0])) < 1e-12  # x(0) - x_r(0) = 0
    ref0 = default_reference(robot, q_start=start_configuration(robot))(0.0)
    ctrl.reset(0.0, r_c.q[0], r_c.v[0], ref0)  # eta0_used: A2 on x - x_r (0), eta0 kept
    np.testing.assert_allclose(eta[0], ctrl.eta0_used + np.abs(e1[0]), rtol=1e-12)
    after = r_c.t >= 1.0  # delta = 0 from T on: the paper's eta_T
    np.testing.assert_allclose(eta[after], np.broadcast_to(ctrl.gains.eta_T, eta[after].shape))


def test_the_papers_law_section4_with_the_arrival_equals_python():
    """ptc-paper-section4 (the Section-4 PTESO, W = W_max / 4 after t_F) with the arrival on
    Panda with the disturbance, past t_F."""
    robot = ptpin.load_robot("panda")
    make = lambda: make_controller("ptc-paper-section4", robot, dt=1e-3, arrival=True)  # noqa: E731
    assert make().params.arrival and cl.pack_controller(make()).name == "ptc"
    r_py, r_c = _runs(robot, make, 1.3, disturbance=_sine(robot))
    _assert_equal(r_py, r_c)
    P, W = r_c.internals["P"], r_c.internals["W"]
    assert P[0] == 1.0 and P[-1] == 0.0  # t_F passed: the observer's second phase too
    assert W[-1] == pytest.approx(make().w_max / 4, rel=1e-12)


class _UserPD:
    """A user's PD (reset/step only)."""

    def reset(self, t, q, v):
        pass

    def step(self, t, q, v, ref):
        return 100.0 * (np.asarray(ref.q) - q) + 20.0 * (np.asarray(ref.v) - v)


def test_a_composition_the_kernel_cannot_run_is_refused_named():
    robot = ptpin.load_robot("planar_2dof")
    ref = default_reference(robot)
    user = with_arrival(_UserPD(), 0.3, robot=robot)
    with pytest.raises(
        ptpin.ConfigurationError, match=r"does not compose shaping around _UserPD: .*no law for"
    ):
        cl.pack_controller(user)
    with pytest.raises(ptpin.ConfigurationError, match=r"compiled loop cannot run this: .*_UserPD"):
        ptpin.Simulator(robot, dt=1e-3, backend="compiled").run(user, ref, 0.01)
    auto = ptpin.Simulator(robot, dt=1e-3).run(with_arrival(_UserPD(), 0.3, robot=robot), ref, 0.01)
    assert auto.meta["loop"].startswith("Python (the compiled kernel does not compose shaping")
    nested = ComposedController(with_arrival(make_controller("pid", robot), 0.3))
    with pytest.raises(ptpin.ConfigurationError, match="a composition inside a composition"):
        cl.pack_controller(nested)
    other = ptpin.load_robot("planar_2dof")  # the same robot loaded again: another model
    with pytest.raises(ptpin.ConfigurationError, match="another robot model than its own"):
        cl.pack_controller(with_governor(make_controller("pid", robot), robot=other))


def test_the_governor_without_the_hold_equals_python_and_relaxes_only_on_the_cut():
    """barrier_hold = inf around a baseline: compiled = Python, and with no effort limit
    to cut nothing relaxes the reference, where the hold (0.5) takes up the start error."""
    import math

    from ptpin.governor import GovernorParams

    robot = ptpin.load_robot("planar_2dof")
    relax = {}
    for hold in (0.5, math.inf):

        def make(hold=hold):
            params = GovernorParams(barrier_hold=hold)
            return with_governor(
                make_controller("computed-torque-eso", robot), eta_T=0.005, params=params
            )

        r_py, r_c = _runs(robot, make, 0.4)
        _assert_equal(r_py, r_c)
        relax[hold] = float(np.max(r_c.internals["eta_relaxation"]))
    assert relax[0.5] > 1e-3 and relax[math.inf] == 0.0
