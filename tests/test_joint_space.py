"""The joint-space composition (ptpin.controllers.JointSpaceController): every baseline is
one, a user can compose others from the same parts, and bad compositions are refused by
name (issue 21)."""

from __future__ import annotations

import numpy as np
import pytest

import ptpin
from ptpin.controllers.joint_space import ACTUATIONS, LIMITS, JointSpaceController
from ptpin.errors import ConfigurationError, UnknownNameError
from ptpin.feedback import JointPDLaw, PDLaw, PIDLaw
from ptpin.observer import LinearESOParams, NoObserverParams
from ptpin.plant import SinusoidalDisturbance
from ptpin.registry import spec
from ptpin.tracking import make_controller

#: Each baseline's declared law (registry), as the composition's law, feedback, actuation.
LAW_OF = {
    "pd-gravity": ("pd-gravity", JointPDLaw, None, "gravity"),
    "computed-torque": ("pd", PDLaw, "measured", "inverse-dynamics"),
    "pid": ("pid", PIDLaw, None, "torque"),
    "adrc": ("adrc", PDLaw, "observer", "inertia"),
    "adrc-ff": ("pd-observer", PDLaw, "observer", "inverse-dynamics"),
    "computed-torque-eso": ("pd", PDLaw, "measured", "inverse-dynamics"),
}


@pytest.mark.parametrize("name", sorted(LAW_OF))
def test_every_baseline_is_the_composition_its_declaration_names(name):
    robot = ptpin.load_robot("planar_2dof")
    ctrl = make_controller(name, robot)
    assert isinstance(ctrl, JointSpaceController)
    law, cls, feedback, actuation = LAW_OF[name]
    declared = spec(name).parts
    assert declared["law"] == law and ctrl.parts["observer"] == declared["observer"]
    assert type(ctrl.law) is cls and ctrl.actuation == actuation
    assert getattr(ctrl.law, "feedback", None) == feedback


def _run(ctrl, robot, *, T=0.6, disturbance=None, backend="python", amplitude=0.3):
    q0 = ptpin.start_configuration(robot)
    ref = ptpin.Sinusoid(amplitude=np.full(robot.nv, amplitude), frequency=0.5,
                         offset=robot.joint_positions(q0))  # fmt: skip
    sim = ptpin.Simulator(robot, dt=1e-3, backend=backend)
    return sim.run(ctrl, ref, T, q0=robot.configuration(robot.joint_positions(q0) + 0.05),
                   disturbance=disturbance)  # fmt: skip


@pytest.mark.parametrize("name", ["computed-torque-eso", "adrc", "pid", "pd-gravity"])
def test_a_hand_composition_of_the_parts_is_the_named_baseline(name):
    """The same parts, put together by hand, give the baseline's torques exactly."""
    robot = ptpin.load_robot("panda")
    omega = 20.0
    hand = {
        "computed-torque-eso": lambda: JointSpaceController(
            robot, law=PDLaw(kp=omega**2, kd=2 * omega),
            observer=LinearESOParams(bandwidth=4 * omega), limit="scale-closest"),
        "adrc": lambda: JointSpaceController(
            robot, law=PDLaw(kp=omega**2, kd=2 * omega, feedback="observer"),
            observer=LinearESOParams(bandwidth=4 * omega), actuation="inertia", limit="closest"),
        "pid": lambda: JointSpaceController(robot, law=PIDLaw(bandwidth=15.0)),
        "pd-gravity": lambda: JointSpaceController(
            robot, law=JointPDLaw(bandwidth=omega, damping_ratio=1.0)),
    }[name]()  # fmt: skip
    dist = SinusoidalDisturbance(np.full(robot.nv, 2.0), 3.0)
    a = _run(make_controller(name, robot), robot, disturbance=dist)
    b = _run(hand, robot, disturbance=dist)
    np.testing.assert_array_equal(b.tau_cmd, a.tau_cmd)


def _hold(ctrl, robot, c):
    """The single link held at its start under a constant disturbance torque c [N·m]."""
    q0 = ptpin.start_configuration(robot)
    ref = ptpin.Sinusoid(amplitude=np.zeros(1), frequency=0.5, offset=robot.joint_positions(q0))
    sim = ptpin.Simulator(robot, dt=1e-3, backend="python")
    res = sim.run(ctrl, ref, 8.0, q0=q0, disturbance=SinusoidalDisturbance(0.0, 1.0, c))
    return float(ref(0.0).q[0] - res.q[-1, 0])


def test_computed_torque_leaves_the_pd_offset_and_its_eso_removes_it():
    """Constant tau_d = c on the single link (M = J constant, model exact, its damping not
    compensated: it vanishes at rest): at rest q'' = u - c / J, so the PD alone settles at
    e = c / (J k_p); with the ESO, z3 -> -c / J and e -> 0 (an independent formula, exact at
    the equilibrium). With the damping compensated the input gain is M + h D instead."""
    robot = ptpin.load_robot("single_link")
    J = float(np.diag(__import__("pinocchio").crba(robot.model, robot.model.createData(),
                                                   ptpin.start_configuration(robot)))[0])  # fmt: skip
    kp, kd, c = 100.0, 20.0, 0.5
    pd = JointSpaceController(robot, law=PDLaw(kp=kp, kd=kd), friction=False)
    assert _hold(pd, robot, c) == pytest.approx(c / (J * kp), rel=1e-6)
    h, D = 1e-3, float(robot.damping[0])
    with_friction = JointSpaceController(robot, law=PDLaw(kp=kp, kd=kd))
    assert _hold(with_friction, robot, c) == pytest.approx(c / ((J + h * D) * kp), rel=1e-6)
    eso = JointSpaceController(robot, law=PDLaw(kp=kp, kd=kd),
                               observer=LinearESOParams(bandwidth=60.0))  # fmt: skip
    assert abs(_hold(eso, robot, c)) < 1e-6 * c / (J * kp)


def test_a_composition_no_baseline_has_runs_compiled_and_tracks():
    """Computed torque with an ESO, its start window and the joint-by-joint clip (no
    baseline has them) runs in the compiled loop, equal to the Python loop, and tracks
    (tests/test_fast_controllers.py drives the limits)."""
    from ptpin import fast

    if not fast.available():
        pytest.skip("needs the compiled kernel")
    robot = ptpin.load_robot("panda")

    def make():
        return JointSpaceController(robot, law=PDLaw(kp=400.0, kd=40.0),
                                    observer=LinearESOParams(bandwidth=80.0, start_bandwidth=160.0))  # fmt: skip

    dist = SinusoidalDisturbance(np.full(robot.nv, 0.2), 1.0)
    a = _run(make(), robot, disturbance=dist, amplitude=0.1)
    b = _run(make(), robot, disturbance=dist, backend="compiled", amplitude=0.1)
    assert b.meta["loop"].startswith("compiled"), b.meta["loop"]
    np.testing.assert_allclose(b.tau_cmd, a.tau_cmd, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(b.internals["z3"], a.internals["z3"], rtol=1e-9, atol=1e-9)
    plain = _run(JointSpaceController(robot, law=PDLaw(kp=400.0, kd=40.0)), robot,
                 disturbance=dist, amplitude=0.1)  # fmt: skip
    rms = [float(np.sqrt(np.mean(r.error[300:] ** 2))) for r in (a, plain)]
    assert rms[0] < 0.2 * rms[1], rms  # the ESO rejects the disturbance the PD leaves


def test_bad_compositions_are_refused_by_name():
    robot = ptpin.load_robot("planar_2dof")
    pd = PDLaw(kp=1.0, kd=1.0)
    with pytest.raises(UnknownNameError, match=r"actuation.*inverse-dynamics.*inertia"):
        JointSpaceController(robot, law=pd, actuation="rnea")
    with pytest.raises(UnknownNameError, match=r"limit.*clip.*scale-closest.*closest"):
        JointSpaceController(robot, law=pd, limit="scale")
    with pytest.raises(ConfigurationError, match="observer needs a law commanding an acceleration"):
        JointSpaceController(robot, law=PIDLaw(bandwidth=5.0), observer=LinearESOParams())
    with pytest.raises(ConfigurationError, match="PDLaw commands an acceleration: actuation"):
        JointSpaceController(robot, law=pd, actuation="gravity")
    with pytest.raises(ConfigurationError, match="JointPDLaw commands a torque: actuation"):
        JointSpaceController(robot, law=JointPDLaw(bandwidth=5.0, damping_ratio=1.0),
                             actuation="inertia")  # fmt: skip
    with pytest.raises(ConfigurationError, match="limit 'closest' shortens an acceleration"):
        JointSpaceController(robot, law=PIDLaw(bandwidth=5.0), limit="closest")
    with pytest.raises(ConfigurationError, match="z1, z2 needs an observer"):
        JointSpaceController(robot, law=PDLaw(kp=1.0, kd=1.0, feedback="observer"))
    with pytest.raises(ConfigurationError, match="law kp"):
        JointSpaceController(robot, law=PDLaw(kp=[1.0, 2.0, 3.0], kd=1.0))
    with pytest.raises(ConfigurationError, match="law kd"):
        JointSpaceController(robot, law=PDLaw(kp=1.0, kd=-1.0))
    with pytest.raises(ConfigurationError, match="has no reset, command, settle: a law has"):
        JointSpaceController(robot, law=object())
    with pytest.raises(ConfigurationError, match="observer must be NoObserverParams or Linear"):
        JointSpaceController(robot, law=pd, observer=ptpin.observer.PTESOParams())
    with pytest.raises(ConfigurationError, match=r"cannot resolve the ESO bandwidth 3000 rad/s"):
        JointSpaceController(robot, law=pd, observer=LinearESOParams(bandwidth=3000.0))
    assert set(ACTUATIONS) >= {"inverse-dynamics", "inertia", "gravity", "torque"}
    assert "none" in LIMITS
    assert JointSpaceController(robot, law=pd, observer=NoObserverParams()).reports is False


_USER_FILE = '''
"""Computed torque + ESO with the closest-torque limit: a controller in one file."""
from ptpin.controllers import ComputedTorqueESOParams, JointSpaceController
from ptpin.feedback import PDLaw
from ptpin.observer import LinearESOParams
from ptpin.registry import ControllerSpec, builder, register, tuned_values


class ClosestESO(JointSpaceController):
    def __init__(self, robot, params=None, *, dt=1e-3):
        p = params or ComputedTorqueESOParams()
        w = p.bandwidth
        self.params = p
        super().__init__(robot, law=PDLaw(kp=w**2, kd=2 * p.damping_ratio * w),
                         observer=LinearESOParams(bandwidth=p.observer_bandwidth),
                         limit="closest", dt=dt)


def _tune(robot, omega, dt, k_o, zeta):
    p = ComputedTorqueESOParams(bandwidth=omega, damping_ratio=zeta, observer_ratio=k_o)
    return ClosestESO(robot, p, dt=dt), tuned_values(omega, zeta, k_o, omega**2, 2 * zeta * omega)


register(ControllerSpec(
    name="closest-eso", rank=50, summary="computed torque + ESO, the closest torque",
    parts={"shaping": "none", "observer": "eso", "law": "pd", "governor": "off"},
    cls=ClosestESO, params=ComputedTorqueESOParams,
    build=builder(ClosestESO, ComputedTorqueESOParams), tune=_tune,
    default_bandwidth=20.0, compiled="joint-space",
))
'''


def test_a_controller_is_one_file_and_every_front_door_reads_its_declaration(tmp_path):
    """One declaration (issue 21, point 4), registered after ``import ptpin``: built by
    name, tuned to a bandwidth, compiled without C++ of its own, compared, and on the
    CLI's list; it leaves the registry after the test."""
    import importlib.util

    from ptpin import comparison, fast, matching, registry
    from ptpin.cli import _build_parser

    path = tmp_path / "closest_eso.py"
    path.write_text(_USER_FILE)
    mod_spec = importlib.util.spec_from_file_location("closest_eso", path)
    module = importlib.util.module_from_spec(mod_spec)
    try:
        mod_spec.loader.exec_module(module)
        robot = ptpin.load_robot("planar_2dof")
        assert "closest-eso" in registry.names()
        ctrl = make_controller("closest-eso", robot, bandwidth=30.0)
        assert type(ctrl) is module.ClosestESO and ctrl.limit == "closest"
        tuned, values = matching.tune("closest-eso", robot, 40.0)
        assert tuned.law.kp == 1600.0 and values["kd"] == 80.0
        if fast.available():
            from ptpin._fast import controller_layouts as cl

            assert cl.pack_controller(ctrl).name == "joint-space"
        ev = comparison.compare(robot, comparison.CompareParams(
            controllers=("closest-eso", "computed-torque-eso"), scenarios=("nominal",),
            seeds=1, duration=1.3, workers=1))  # fmt: skip
        rows = {r["controller"]: r for r in comparison.csv_rows(ev)}
        assert set(rows) == {"closest-eso", "computed-torque-eso"}
        # nothing saturates in nominal: the two limits never act, the loops are one
        assert rows["closest-eso"]["rms_e1_after_T_median"] == pytest.approx(
            rows["computed-torque-eso"]["rms_e1_after_T_median"], rel=1e-9)  # fmt: skip
        args = _build_parser().parse_args(["track", "--controller", "closest-eso"])
        assert args.controller == "closest-eso"
    finally:
        registry._REGISTRY.pop("closest-eso", None)
    assert "closest-eso" not in registry.names()


def test_the_wrapped_governor_relaxes_on_the_cut_adrc_now_reports():
    """ADRC, a composition with an ESO, reports u and u_applied like the other ESO
    baselines, so the governor around it (without the hold: barrier_hold = inf) relaxes the
    reference by what its effort limit cut; the same ADRC with its report hidden (as it was
    before issue 21) leaves the reference where it is."""
    import math

    from ptpin.governor import GovernorParams
    from ptpin.model_error import with_effort_limits

    base = ptpin.load_robot("planar_2dof")
    robot = with_effort_limits(base, 0.35 * base.effort_limit)
    q0 = ptpin.start_configuration(robot)
    ref = ptpin.Sinusoid(amplitude=np.full(robot.nv, 0.6), frequency=1.0,
                         offset=robot.joint_positions(q0))  # fmt: skip
    no_hold = GovernorParams(barrier_hold=math.inf)

    class Hidden:  # the same controller, no report()
        def __init__(self, inner):
            self.inner, self.control_dt = inner, inner.control_dt

        def reset(self, t, q, v):
            self.inner.reset(t, q, v)

        def step(self, t, q, v, r):
            return self.inner.step(t, q, v, r)

    relaxed = []
    for wrap in (lambda c: c, Hidden):
        ctrl = ptpin.with_governor(wrap(make_controller("adrc", robot)), robot=robot,
                                   bandwidth=20.0, params=no_hold)  # fmt: skip
        res = ptpin.Simulator(robot, dt=1e-3, backend="python").run(ctrl, ref, 1.0, q0=q0)
        relaxed.append(float(res.internals["eta_relaxation"].max()))
        if wrap is not Hidden:
            cut = np.abs(res.internals["u_applied"] - res.internals["u"]).max()
            assert cut > 1.0  # the limit cut the acceleration [rad/s²]
    assert relaxed[0] > 1e-4 and relaxed[1] == 0.0, relaxed
